"""The OPC UA gateway's cycle times on the loopback, a closed loop at a 1 s sampling interval.

Starts the virtual DCS (Basic256Sha256 Sign&Encrypt, certificates in a temporary folder)
at a real-time factor of 30 with a 1 s scan (33 ms of wall time), so the 30 s control
interval of the nonlinear CSTR is one wall-clock second: the gateway publishes one
sample a second; ``opcua_gateway_node`` and ``mpc_node`` in their own processes, this
script as a subscriber in a third. It measures, per cycle:

* sample -> measurement: from the OPC UA source timestamp the DCS gave the CV sample to
  the ``measurements`` message's arrival here (its source timestamps travel in
  ``measurements_quality``, published just before it; one host clock). It contains the
  server's publishing interval (``publishing_interval_ms`` of the tag map, 20 ms), the
  gateway's poll (5 ms) and one DDS hop;
* mv -> confirmed write: from the gateway's OPC UA Write of a setpoint to the loop's
  working setpoint coming back equal (the gateway's ``write_latency_ms``); it contains
  up to one DCS scan (33 ms), in which the DCS takes the remote setpoint.

With ``--two-namespaces`` (root) the same loop also runs across two network namespaces
(``benchmarks/two_namespaces.py``): the DCS and the gateway on one, mpc_node and the
measuring subscriber on the other.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_gateway [--cycles 60]
[--two-namespaces] [--write-docs]`` (figures go into docs/benchmarks.md only with
``--write-docs``).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from benchmarks.report import machine_line, write_section

REPO = Path(__file__).resolve().parents[1]


def _start(cmd: list[str], log: Path, env: dict) -> subprocess.Popen:
    return subprocess.Popen(cmd, stdout=log.open("w"), stderr=subprocess.STDOUT, env=env)


def _pki(root: Path) -> dict[str, Path]:
    sys.path.insert(0, str(REPO / "test" / "ros"))
    from opcua_harness import make_pki

    return make_pki(root)


def run(cycles: int, publishing_ms: float, two_namespaces: bool) -> dict[str, np.ndarray]:
    """One closed loop; the cycle times of its cycles after the first five."""
    from chem_apc.ros.isolation import DomainLease, default_env

    with DomainLease(env={}) as lease:
        env = {**os.environ, **default_env(), "ROS_DOMAIN_ID": str(lease.domain)}
        tmp = Path(tempfile.mkdtemp(prefix="bench_gateway_"))
        if not two_namespaces:
            same = {"env": env, "prefix": []}
            return _loop(cycles, publishing_ms, tmp, {"dcs": same, "apc": same})
        from benchmarks.two_namespaces import two_hosts

        with two_hosts(tmp, env) as hosts:
            return _loop(cycles, publishing_ms, tmp, hosts)


def _loop(cycles: int, publishing_ms: float, tmp: Path, hosts: dict) -> dict[str, np.ndarray]:
    """The DCS and the gateway on host 'dcs'; mpc_node and the measuring probe on 'apc'."""
    pki = _pki(tmp / "pki")
    endpoint = "opc.tcp://127.0.0.1:48430/chem_apc/dcs"
    tagmap = tmp / "tagmap.yaml"
    text = (REPO / "config" / "tagmap_cstr.yaml").read_text()
    tagmap.write_text(
        text.replace("publishing_interval_ms: 20", f"publishing_interval_ms: {publishing_ms:g}")
    )
    gw = tmp / "gateway.yaml"
    gw.write_text(
        "/cstr/opcua_gateway_node:\n  ros__parameters:\n    model: nonlinear_cstr\n"
        f"    tag_map: {tagmap}\n    endpoint: {endpoint}\n"
        f"    security.certificate: {pki['gateway_cert']}\n"
        f"    security.private_key: {pki['gateway_key']}\n"
        f"    security.server_certificate: {pki['dcs_cert']}\n"
        "    security.username: apc\n"
        f"    security.password_file: {pki['password']}\n"
        "    reengage: auto\n    reengage_after_good_cycles: 3\n    use_sim_time: true\n"
    )
    lib = REPO / "install" / "chem_apc" / "lib" / "chem_apc"
    ros = ["--ros-args", "-r", "__ns:=/cstr", "--params-file"]
    dcs, apc = hosts["dcs"], hosts["apc"]
    scenario = str(REPO / "config" / "cstr_opcua.yaml")
    procs = [
        _start([*apc["prefix"], str(lib / "mpc_node"), *ros, scenario], tmp / "mpc.log",
               apc["env"]),
        _start([*dcs["prefix"], str(lib / "opcua_gateway_node"), *ros, str(gw)], tmp / "gw.log",
               dcs["env"]),
    ]  # fmt: skip
    probe = subprocess.Popen(
        [*apc["prefix"], sys.executable, "-m", "benchmarks.bench_gateway", "--probe", str(cycles)],
        stdout=subprocess.PIPE, stderr=(tmp / "probe.log").open("w"), text=True,
        env=apc["env"], cwd=REPO,
    )  # fmt: skip
    try:
        if probe.stdout.readline().strip() != "ready":  # mpc_node is up: start the DCS
            raise SystemExit(f"the probe did not start: {(tmp / 'probe.log').read_text()}")
        dcs_cmd = [*dcs["prefix"], sys.executable, "-m", "chem_apc.plant_io.virtual_dcs",
                   "--config", str(REPO / "config" / "virtual_dcs_cstr.yaml"),
                   "--endpoint", endpoint, "--real-time-factor", "30", "--scan-s", "1",
                   "--watchdog-scans", "60", "--certificate", str(pki["dcs_cert"]),
                   "--private-key", str(pki["dcs_key"]), "--trusted-dir",
                   str(pki["trusted"]), "--user", "apc:s3cret"]  # fmt: skip
        procs.append(_start(dcs_cmd, tmp / "dcs.log", dcs["env"]))
        out, _ = probe.communicate(timeout=90.0 + 3.0 * cycles)
    finally:
        if probe.poll() is None:
            probe.kill()
        for p in procs:
            p.terminate()
            p.wait(20)
    found = json.loads(out.strip().splitlines()[-1])
    return {k: np.array(v[5:]) for k, v in found.items()}


def probe(cycles: int) -> int:
    """The measuring subscriber (in its own process, on the controller's host): prints
    'ready' once mpc_node publishes 'mv', then one JSON line of the cycle times [ms]."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from std_msgs.msg import Float64MultiArray

    from chem_apc.ros import qos

    rclpy.init()
    node = rclpy.create_node("bench_gateway")
    sample_ms: list[float] = []
    write_ms: list[float] = []
    quality: list = []

    def on_quality(msg):
        names = msg.layout.dim[0].label.split(",")
        quality.append(dict(zip(names, msg.data)))

    def on_measurement(_msg):
        if quality:
            t = max(quality[-1]["C.source_time"], quality[-1]["T.source_time"])
            sample_ms.append((time.time() - t) * 1e3)

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith(": gateway"):
                v = {kv.key: kv.value for kv in s.values}
                write_ms.extend(float(x) for x in v.get("write_latency_ms", "").split(",") if x)

    node.create_subscription(
        Float64MultiArray, "/cstr/measurements_quality", on_quality, qos.MEASUREMENTS
    )
    node.create_subscription(
        Float64MultiArray, "/cstr/measurements", on_measurement, qos.MEASUREMENTS
    )
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
    try:
        deadline = time.monotonic() + 90.0
        while node.count_publishers("/cstr/mv") < 1 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
        print("ready", flush=True)
        deadline = time.monotonic() + 60.0 + 2.0 * cycles
        while len(sample_ms) < cycles + 5 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    print(json.dumps({"sample": sample_ms, "write": write_ms}), flush=True)
    return 0


def table(runs: dict[float, list[dict[str, np.ndarray]]]) -> str:
    """Per publishing interval and path: the pooled cycles of every run, and the spread
    of the runs' medians (the DCS's scan and the subscription's publishing phase are fixed
    within a run, so one run's cycles vary little and the runs differ)."""
    rows = [
        "| publishing interval [ms] | path | runs x samples | median [ms] | run medians [ms] "
        "| p99 [ms] | max [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for interval, repeats in runs.items():
        rows += _rows(interval, repeats)
    return "\n".join(rows)


def _rows(interval: float, repeats: list[dict[str, np.ndarray]]) -> list[str]:
    rows = []
    for key, label in (
        ("sample", "OPC UA sample (source timestamp) -> `measurements` received"),
        ("write", "`mv` -> setpoint write confirmed by its readback"),
    ):
        per_run = [r[key] for r in repeats if r[key].size]
        if not per_run:
            rows.append(f"| {interval:g} | {label} | 0 | - | - | - | - |")
            continue
        v = np.concatenate(per_run)
        medians = [float(np.median(r)) for r in per_run]
        rows.append(
            f"| {interval:g} | {label} | {len(per_run)} x {v.size // len(per_run)} | "
            f"{np.median(v):.1f} | {min(medians):.1f}-{max(medians):.1f} | "
            f"{np.percentile(v, 99):.1f} | {v.max():.1f} |"
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--cycles", type=int, default=60, help="measured cycles (1 s each)")
    parser.add_argument(
        "--publishing-interval-ms",
        type=float,
        nargs="+",
        default=[20.0, 5.0],
        help="publishing intervals to run, one after the other (the shipped tag map: 20)",
    )
    parser.add_argument(
        "--two-namespaces",
        action="store_true",
        help="also run across two network namespaces (DCS and gateway on one, mpc_node and "
        "the probe on the other, static DDS peers, multicast off; needs root)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="runs per interval and placement")
    parser.add_argument("--probe", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    if args.probe:
        return probe(args.probe)
    placements = [False, True] if args.two_namespaces else [False]
    sections = []
    for apart in placements:
        runs = {
            ms: [run(args.cycles, ms, apart) for _ in range(args.repeats)]
            for ms in args.publishing_interval_ms
        }
        where = (
            "Two network namespaces joined by a veth pair (multicast off, static DDS peers): "
            "the DCS and the gateway on one, mpc_node and the measuring subscriber on the "
            "other, so a sample crosses the link once to 'measurements' and a move once back."
            if apart
            else "Loopback: every process on one host."
        )
        sections.append(f"{where}\n\n{table(runs)}")
    text = (
        "## OPC UA gateway cycle times (`benchmarks/bench_gateway.py`)\n\n"
        f"{machine_line()}. Basic256Sha256 Sign&Encrypt, 1 s sampling "
        "(one published sample per wall-clock second: the virtual DCS at a real-time "
        "factor of 30, a 1 s scan), mpc_node in the loop, "
        f"{args.repeats} runs of {args.cycles} cycles per publishing interval of the "
        "subscription and placement. The write path waits for the DCS's next scan (33 "
        "ms apart) to take the remote setpoint.\n\n" + "\n\n".join(sections) + "\n"
    )
    print(text)
    if args.write_docs:
        write_section("bench_gateway", text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
