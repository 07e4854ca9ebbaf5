"""Discovery of late publishers: many ROS participants, each started late, each must meet
every other, under each DDS configuration of chem_apc.ros.isolation.

A round starts ``--peers`` processes one after another (``--gap`` s apart, so every one but
the first is a late joiner). Each process is one rclpy context (one DDS participant) with a
publisher and a subscriber on one topic (reliable, volatile, depth 10); it publishes its
index every 0.1 s and notes the wall time it first hears each other index. The round ends
when every process heard every other or ``--deadline`` s after the last one was ready.
Figures per configuration: ordered pairs (i hears j) never heard within the deadline
("misses"), and the discovery latency of the pairs that were heard (first sample heard
minus the later of the two start times), over ``--rounds`` rounds on one leased domain.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_discovery [--rounds 20]``.
Not part of the test suite (test/ros/test_isolation.py runs a few rounds of the default).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chem_apc.ros import isolation

TOPIC = "/chem_apc_discovery"

MULTICAST_LOOPBACK_PROFILE = """<?xml version="1.0" encoding="UTF-8" ?>
<!-- The loopback profile chem_apc had before (opt-in): UDPv4 on 127.0.0.1, used with
     ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET, so discovery by multicast 239.255.0.1 on lo. -->
<dds xmlns="http://www.eprosima.com">
  <profiles>
    <transport_descriptors>
      <transport_descriptor>
        <transport_id>old_loopback_udp</transport_id>
        <type>UDPv4</type>
        <interfaceWhiteList><address>127.0.0.1</address></interfaceWhiteList>
      </transport_descriptor>
    </transport_descriptors>
    <participant profile_name="old_loopback" is_default_profile="true">
      <rtps>
        <userTransports><transport_id>old_loopback_udp</transport_id></userTransports>
        <useBuiltinTransports>false</useBuiltinTransports>
      </rtps>
    </participant>
  </profiles>
</dds>
"""


def peer_main(index: int, out: Path) -> int:
    """One participant: publish ``index``, note when each other index is first heard."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Int32

    rclpy.init(args=[])
    node = rclpy.create_node(f"discovery_peer_{index}")
    qos = QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE)
    heard: set[int] = set()
    with out.open("w", buffering=1) as log:

        def on_msg(msg: Int32) -> None:
            if msg.data != index and msg.data not in heard:
                heard.add(msg.data)
                log.write(f"H {msg.data} {time.time():.6f}\n")

        node.create_subscription(Int32, TOPIC, on_msg, qos)
        pub = node.create_publisher(Int32, TOPIC, qos)
        node.create_timer(0.1, lambda: pub.publish(Int32(data=index)))
        log.write(f"R {time.time():.6f}\n")
        stop = []
        signal.signal(signal.SIGTERM, lambda *_: stop.append(1))
        try:
            while not stop:
                rclpy.spin_once(node, timeout_sec=0.1)
        except KeyboardInterrupt:
            pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


@dataclass
class RoundResult:
    """One round: misses (ordered pairs never heard) and the heard pairs' latencies [s]."""

    peers: int
    misses: list[tuple[int, int]] = field(default_factory=list)
    latencies: list[float] = field(default_factory=list)
    not_ready: list[int] = field(default_factory=list)


def _read(path: Path) -> tuple[float | None, dict[int, float]]:
    ready, heard = None, {}
    if not path.exists():
        return ready, heard
    for line in path.read_text().splitlines():
        parts = line.split()
        if parts and parts[0] == "R":
            ready = float(parts[1])
        elif len(parts) == 3 and parts[0] == "H":
            heard[int(parts[1])] = float(parts[2])
    return ready, heard


def run_round(
    env: dict[str, str], peers: int, gap_s: float, deadline_s: float, folder: Path
) -> RoundResult:
    """Start ``peers`` late-joining participants in ``env``; who heard whom, and when."""
    folder.mkdir(parents=True, exist_ok=True)
    files = [folder / f"peer{i}.txt" for i in range(peers)]
    procs = []
    try:
        for i, path in enumerate(files):
            cmd = [sys.executable, "-m", "benchmarks.bench_discovery", "peer", str(i), str(path)]
            procs.append(
                subprocess.Popen(
                    cmd,
                    env=env,
                    cwd=Path(__file__).resolve().parents[1],
                    stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL,
                )  # fmt: skip
            )
            time.sleep(gap_s)
        start_wait = time.monotonic()
        last_ready_seen = None
        while True:
            state = [_read(p) for p in files]
            if all(r is not None for r, _ in state) and last_ready_seen is None:
                last_ready_seen = time.monotonic()
            complete = all(len(h) == peers - 1 for _, h in state)
            limit = (last_ready_seen or start_wait) + deadline_s
            if complete or time.monotonic() > limit + (0 if last_ready_seen else 30.0):
                break
            time.sleep(0.1)
    finally:
        for proc in procs:
            proc.send_signal(signal.SIGINT)
        for proc in procs:
            try:
                proc.wait(10)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    state = [_read(p) for p in files]
    result = RoundResult(peers)
    for i, (ready_i, heard) in enumerate(state):
        if ready_i is None:
            result.not_ready.append(i)
            continue
        for j in range(peers):
            if j == i:
                continue
            ready_j = state[j][0]
            if j not in heard or ready_j is None:
                result.misses.append((i, j))
            else:
                result.latencies.append(heard[j] - max(ready_i, ready_j))
    return result


MAIN = (
    "localhost (discovery range LOCALHOST, no profile)",
    "old loopback profile (multicast on lo, opt-in before)",
    "unicast loopback profile (the default)",
)
"""The configurations compared over ``--rounds``; the others are diagnostic variants of
the default (``--variant-rounds``)."""


def configurations(folder: Path) -> dict[str, dict[str, str]]:
    """The compared environments, by name (see the module docstring of isolation)."""
    base = {k: v for k, v in os.environ.items() if not k.startswith(("FASTRTPS_", "FASTDDS_"))}
    base.pop(isolation.LOOPBACK_OPT_OUT, None)
    base.pop("ROS_AUTOMATIC_DISCOVERY_RANGE", None)
    localhost = isolation.localhost_env(base)
    old = folder / "old_multicast_loopback.xml"
    old.write_text(MULTICAST_LOOPBACK_PROFILE)
    old_env = dict(base, ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET")
    old_env["FASTRTPS_DEFAULT_PROFILES_FILE"] = old_env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(old)
    variants = {
        "unicast loopback profile, initial-peers range 4": isolation.loopback_profile_text(4),
        "unicast loopback profile without SHM": isolation.loopback_profile_text(shm=False),
        "unicast loopback profile, Fast DDS's announcement timing": (
            isolation.loopback_profile_text(fast_announce=False)
        ),
    }
    out = {
        "localhost (discovery range LOCALHOST, no profile)": localhost,
        "old loopback profile (multicast on lo, opt-in before)": old_env,
    }
    for k, (name, text) in enumerate(variants.items()):
        path = folder / f"variant{k}.xml"
        path.write_text(text)
        env = isolation.loopback_env(base)
        env["FASTRTPS_DEFAULT_PROFILES_FILE"] = env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(path)
        out[name] = env
    out["unicast loopback profile (the default)"] = isolation.loopback_env(base)
    return out


LATE_S = 1.5
"""A pair heard later than this counts as late: by then a node publishing every 0.1 s to
1 s (measurements, targets) has sent samples that a volatile reader never gets."""


def summary(results: list[RoundResult]) -> tuple[int, int, int, str, int]:
    """(rounds with a miss, missed pairs, pairs in all, latency text, pairs late)."""
    missed_rounds = sum(1 for r in results if r.misses or r.not_ready)
    missed = sum(len(r.misses) for r in results)
    total = sum(r.peers * (r.peers - 1) for r in results)
    lat = np.array([x for r in results for x in r.latencies])
    text = (
        f"{np.median(lat):.2f} / {np.percentile(lat, 95):.2f} / {lat.max():.2f}"
        if lat.size
        else "-"
    )
    return missed_rounds, missed, total, text, int((lat > LATE_S).sum())


HEADER = (
    "| configuration | rounds with a miss | pairs missed | pairs heard later than {} s "
    "| latency p50 / p95 / max [s] |\n|---|---|---|---|---|"
)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv and argv[0] == "peer":
        return peer_main(int(argv[1]), Path(argv[2]))
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--rounds", type=int, default=20)
    parser.add_argument(
        "--variant-rounds", type=int, default=5, help="rounds of the diagnostic variants"
    )
    parser.add_argument("--peers", type=int, default=8)
    parser.add_argument("--gap", type=float, default=0.3, help="seconds between starts")
    parser.add_argument("--deadline", type=float, default=10.0)
    parser.add_argument("--only", default="", help="run the configurations containing this")
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    from benchmarks.report import machine_line, write_section

    rows = []
    with isolation.DomainLease(env={}) as lease, tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        for name, env in configurations(folder).items():
            if args.only not in name:
                continue
            env = dict(env, ROS_DOMAIN_ID=str(lease.domain))
            rounds = args.rounds if name in MAIN else args.variant_rounds
            results = []
            for k in range(rounds):
                results.append(
                    run_round(env, args.peers, args.gap, args.deadline, folder / f"{name[:8]}{k}")
                )
                r = results[-1]
                print(f"{name}: round {k}: misses {len(r.misses)} {r.misses[:6]}", flush=True)
            bad, missed, total, lat, late = summary(results)
            rows.append(f"| {name} | {bad} of {rounds} | {missed} of {total} | {late} | {lat} |")
    load = os.getloadavg()
    text = f"""## Discovery of late publishers under each DDS configuration

Machine: {machine_line()}; load average {load[0]:.1f} at the end. Script:
`benchmarks/bench_discovery.py --rounds {args.rounds} --variant-rounds {args.variant_rounds}
--peers {args.peers} --gap {args.gap} --deadline {args.deadline}`.

Method: {__doc__.split(chr(10) + chr(10))[1].strip()}

{HEADER.format(LATE_S)}
{chr(10).join(rows)}
"""
    print(text)
    if args.write_docs:
        write_section("discovery", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
