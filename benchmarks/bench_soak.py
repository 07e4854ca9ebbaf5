"""Soak: a lockstep closed loop of at least 100,000 control cycles through the scenario
runner, with every process's memory sampled.

The chapter's distillation column under linear MPC (config/distillation_mpc.yaml) runs
for ``--cycles`` steps of 1 min through ``python -m chem_apc.ros.scenario_runner``,
recording an MCAP bag (the real use: the recorder is part of the runner). Every
``--every`` seconds the resident set size (VmRSS) of the runner and of each node it
started is read from /proc. Figures: cycles, cycles/s, lockstep timeouts (missed or late
answers, from the plant's log), recorder loss (the bag's message counts against the
cycles), and memory growth per 10,000 cycles of each process (least-squares slope of RSS
against elapsed time over the last 80 % of the run, times the run's mean seconds per
cycle; again over the last 40 %, to see whether it levels off).

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_soak [--cycles 100000]``.
Not part of the test suite: it takes minutes.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks.report import machine_line, write_section
from chem_apc.ros.isolation import DomainLease, default_env

REPO = Path(__file__).resolve().parents[1]
SCENARIO = REPO / "config" / "distillation_mpc.yaml"


def _rss_kib(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        return None
    return None


def _name(pid: int) -> str:
    try:
        cmd = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
    except OSError:
        return str(pid)
    for part in cmd:
        for node in ("plant_sim_node", "mpc_node", "setpoint_node", "rto_node", "rl_policy_node"):
            if part.decode(errors="replace").endswith(node):
                return node
    return "scenario_runner" if b"chem_apc.ros.scenario_runner" in b" ".join(cmd) else str(pid)


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        try:
            out += [int(c) for c in (task / "children").read_text().split()]
        except OSError:
            pass
    return out


class Sampler(threading.Thread):
    """Samples (elapsed s, {process name: RSS KiB}) of a process tree until stopped."""

    def __init__(self, root: int, every_s: float) -> None:
        super().__init__(daemon=True)
        self.root, self.every_s = root, every_s
        self.samples: list[tuple[float, dict[str, int]]] = []
        self.stop = threading.Event()

    def run(self) -> None:
        start = time.monotonic()
        while not self.stop.wait(self.every_s):
            tree = [self.root, *_children(self.root)]
            rss = {_name(p): r for p in tree if (r := _rss_kib(p)) is not None}
            self.samples.append((time.monotonic() - start, rss))


def _scenario(cycles: int, folder: Path) -> Path:
    doc = yaml.safe_load(SCENARIO.read_text())
    plant = next(k for k in doc if k.endswith("plant_sim_node"))
    doc[plant]["ros__parameters"]["duration"] = float(cycles)
    doc.setdefault("scenario_runner", {"ros__parameters": {}})
    doc["scenario_runner"]["ros__parameters"]["timeout_s"] = 6 * 3600.0
    path = folder / "soak.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def _slope_per_10k(pts, seconds_per_cycle: float) -> float:
    t, r = np.array(pts, float).T
    return np.polyfit(t, r, 1)[0] * seconds_per_cycle * 10_000 / 1024.0


def _growth_per_10k(samples, seconds_per_cycle: float) -> dict[str, tuple[float, ...]]:
    """{process: (first RSS MiB, last RSS MiB, growth MiB per 10k cycles over the last
    80 % of the run, the same over its last 40 %)}: a second figure well below the first
    says the growth levels off."""
    names = sorted({n for _, rss in samples for n in rss})
    out = {}
    for name in names:
        pts = [(t, rss[name]) for t, rss in samples if name in rss]
        late = pts[len(pts) // 5 :]
        last = pts[len(pts) * 3 // 5 :]
        if len(last) < 3:
            continue
        first = pts[0][1] / 1024.0
        out[name] = (
            first,
            pts[-1][1] / 1024.0,
            _slope_per_10k(late, seconds_per_cycle),
            _slope_per_10k(last, seconds_per_cycle),
        )
    return out


TABLE_HEAD = (
    "| process | RSS at first sample [MiB] | RSS at end [MiB] "
    "| growth per 10,000 cycles, last 80 % of the run [MiB] | the same, last 40 % [MiB] |\n"
    "|---|---|---|---|---|"
)


def _bag_counts(bag: Path) -> dict[str, int]:
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    return {
        t["topic_metadata"]["name"]: int(t["message_count"])
        for t in meta["topics_with_message_count"]
    }


def _commit() -> str:
    try:
        head = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=REPO, capture_output=True, text=True
        ).stdout.strip()
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--", "chem_apc"], cwd=REPO, capture_output=True
        ).stdout
    except OSError:
        return "unknown"
    return f"commit {head}" + (" plus uncommitted changes under chem_apc/" if dirty else "")


def _dds() -> str:
    env = default_env()
    profile = env.get("FASTRTPS_DEFAULT_PROFILES_FILE")
    if profile and "fastdds_loopback" in profile:
        return "the runner's default, the Fast DDS loopback profile (every socket on 127.0.0.1)"
    return f"discovery range {env.get('ROS_AUTOMATIC_DISCOVERY_RANGE')}, profile {profile}"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--cycles", type=int, default=100_000)
    parser.add_argument("--every", type=float, default=2.0, help="sampling period [s]")
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    # a domain no other chem_apc run on this host holds (or the caller's ROS_DOMAIN_ID)
    with DomainLease() as lease, tempfile.TemporaryDirectory(prefix="chem_apc_soak_") as tmp:
        folder = Path(tmp)
        out = folder / "run"
        cmd = [
            sys.executable,
            "-m",
            "chem_apc.ros.scenario_runner",
            str(_scenario(args.cycles, folder)),
        ]
        cmd += ["--out", str(out), "--no-report", "--domain", str(lease.domain)]
        load_start = os.getloadavg()[0]
        start = time.monotonic()
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        sampler = Sampler(proc.pid, args.every)
        sampler.start()
        log, _ = proc.communicate()
        wall = time.monotonic() - start
        load_end = os.getloadavg()[0]
        sampler.stop.set()
        sampler.join()
        plant_log = next((out / "logs").glob("*plant_sim_node*"), None)
        plant_text = plant_log.read_text() if plant_log else ""
        timeouts = plant_text.count("no answer within")
        counts = _bag_counts(out / "bag") if (out / "bag" / "metadata.yaml").exists() else {}
    seconds_per_cycle = wall / args.cycles
    growth = _growth_per_10k(sampler.samples, seconds_per_cycle)
    meas = next((n for t, n in counts.items() if t.endswith("/measurements")), 0)
    moves = next((n for t, n in counts.items() if t.endswith("/mv")), 0)
    rows = "\n".join(
        f"| {name} | {a:.1f} | {b:.1f} | {g:+.3f} | {h:+.3f} |"
        for name, (a, b, g, h) in growth.items()
    )
    text = f"""## Soak: {args.cycles:,} lockstep control cycles through the scenario runner

Machine: {machine_line()}; load average {load_start:.1f} at the start, {load_end:.1f} at the
end (the machine is shared with other jobs). Code: {_commit()}. DDS: {_dds()}. Script:
`benchmarks/bench_soak.py --cycles {args.cycles}`, one run.

Method: {__doc__.split(chr(10) + chr(10))[1].strip()}

Result: runner exit code {proc.returncode}; {args.cycles:,} cycles in {wall:.0f} s
({args.cycles / wall:.0f} cycles/s, wall time including start-up and shutdown); lockstep
timeouts (missed or late answers) in the plant's log: {timeouts}; recorded measurements
{meas:,} and moves {moves:,} against {args.cycles:,} cycles
(recorder loss {max(args.cycles - meas, 0):,} measurements).

{TABLE_HEAD}
{rows}
"""
    if args.write_docs:
        write_section("soak", text)
    print(text)
    if proc.returncode != 0:
        print(log[-4000:], file=sys.stderr)
    return proc.returncode


if __name__ == "__main__":
    raise SystemExit(main())
