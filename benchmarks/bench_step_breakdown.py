"""Where a lockstep step's time goes over ROS, message by message.

For each scenario YAML and each executor (``CHEM_APC_EXECUTOR``), ``--repeats`` runs of
300 lockstep steps through the scenario runner (no bag, as ``bench_ros_overhead``), with
``CHEM_APC_STEP_TRACE`` set: plant_sim_node and mpc_node mark each step on
CLOCK_MONOTONIC (``chem_apc/ros/step_trace.py``), one clock for both processes. Each step
is cut into the segments of its critical path, from the plant's start of step k to its
start of step k+1; the plant's diagnostics, published while the controller works, are
listed apart. Steps 20 to 295 of each run; the median over every step of every repeat
and, in brackets, the lowest and highest repeat median.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_step_breakdown [--repeats 3]
[--write-docs]`` (docs/benchmarks.md only with ``--write-docs``).
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import yaml

from benchmarks.bench_ros_overhead import REPO, SCENARIOS, STEPS, Variant, write_steps_scenario
from benchmarks.report import machine_line, write_section
from chem_apc.ros.executors import EXECUTORS
from chem_apc.ros.step_trace import TRACE_VARIABLE, read_trace

# (label, process of the start mark, start mark, process of the end mark, end mark)
SEGMENTS = (
    ("plant: integrate one step (simulator)", "plant", "advance", "plant", "stepped"),
    ("plant: publish /clock", "plant", "stepped", "plant", "clock_out"),
    ("plant: publish setpoints, mv_applied, disturbances", "plant", "clock_out", "plant",
     "inputs_out"),
    ("plant: publish measurements", "plant", "inputs_out", "plant", "meas_out"),
    ("measurements -> controller's callback (DDS, executor)", "plant", "meas_out", "ctrl",
     "meas_in"),
    ("controller: parse and check the measurement", "ctrl", "meas_in", "ctrl", "solve"),
    ("controller: solve (controller.step, safety filter)", "ctrl", "solve", "ctrl", "solved"),
    ("controller: publish the prediction", "ctrl", "solved", "ctrl", "extra_out"),
    ("controller: build and publish /diagnostics", "ctrl", "extra_out", "ctrl", "diag_out"),
    ("controller: publish mv", "ctrl", "diag_out", "ctrl", "mv_out"),
    ("mv -> plant's callback (DDS, executor)", "ctrl", "mv_out", "plant", "mv_in"),
    ("plant: mv callback to the next step", "plant", "mv_in", "plant", "advance"),
)  # fmt: skip
PARALLEL = ("plant: build and publish /diagnostics (beside the controller)", "meas_out",
            "diag_out")  # fmt: skip
FIRST, LAST = 20, 295


def traced_run(doc: dict, name: str, variant: Variant) -> dict[str, list[tuple[int, str]]]:
    """The plant's and the controller's marks of one lockstep run of ``doc``."""
    with tempfile.TemporaryDirectory() as tmp:
        path = write_steps_scenario(doc, name, Path(tmp))
        env = {**variant.env(), TRACE_VARIABLE: str(Path(tmp) / "trace")}
        cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(path)]
        subprocess.run(
            [*cmd, "--out", str(Path(tmp) / "run"), "--storage", "none"],
            check=True, cwd=REPO, env=env, capture_output=True,
        )  # fmt: skip
        traces = {p.name.split(".")[0]: read_trace(p) for p in (Path(tmp) / "trace").iterdir()}
    return {"plant": traces["plant_sim_node"], "ctrl": traces["mpc_node"]}


def _times(marks: list[tuple[int, str]]) -> dict[str, np.ndarray]:
    out: dict[str, list[int]] = {}
    for ns, event in marks:
        out.setdefault(event, []).append(ns)
    return {k: np.array(v, np.int64) for k, v in out.items()}


def _after(times: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The first of ``times`` at or after each of ``t`` (int64 max where none)."""
    i = np.searchsorted(times, t)
    padded = np.append(times, np.iinfo(np.int64).max)
    return padded[i]


def segments(marks: dict[str, list[tuple[int, str]]]) -> dict[str, np.ndarray]:
    """Per segment, its duration [ms] in each step FIRST..LAST (each mark: the first of its
    kind after the previous mark of the chain, starting from the plant's 'advance')."""
    times = {proc: _times(m) for proc, m in marks.items()}
    start = times["plant"]["advance"][FIRST:LAST]
    chain = {("plant", "advance"): start}
    out = {}
    t = start
    for label, _p0, e0, p1, e1 in SEGMENTS:
        t0 = chain[(_p0, e0)]
        t = _after(times[p1][e1], t0 + (1 if (p1, e1) == ("plant", "advance") else 0))
        chain[(p1, e1)] = t
        out[label] = (t - t0) / 1e6
    out["step, plant start to plant start"] = (t - start) / 1e6
    meas = chain[("plant", "meas_out")]
    out[PARALLEL[0]] = (_after(times["plant"]["diag_out"], meas) - meas) / 1e6
    return out


def markdown(results: dict, repeats: int, load: str) -> str:
    lines = [
        "## Where a lockstep step's time goes, message by message",
        "",
        f"`benchmarks/bench_step_breakdown.py`, {machine_line()}; load average {load} at the "
        f"start. {repeats} runs of {STEPS} steps per scenario and executor; per segment the "
        "median over steps 20-295 of every run (lowest-highest run median), in ms.",
        "",
        "Method: plant_sim_node and mpc_node mark each step on CLOCK_MONOTONIC "
        "(`CHEM_APC_STEP_TRACE`, chem_apc/ros/step_trace.py); a segment runs from one mark "
        "to the next on the step's critical path (plant -> controller -> plant), so the "
        "segments add up to the step; the plant's diagnostics, published while the "
        "controller works, are listed apart.",
        "",
    ]
    for name, per_ex in results.items():
        labels = list(next(iter(per_ex.values()))[0])
        lines += [f"### {name}", "", "| segment | " + " | ".join(per_ex) + " |",
                  "|---|" + "---|" * len(per_ex)]  # fmt: skip
        for label in labels:
            cells = []
            for runs in per_ex.values():
                medians = [float(np.median(r[label])) for r in runs]
                pooled = float(np.median(np.concatenate([r[label] for r in runs])))
                cells.append(f"{pooled:.3f} ({min(medians):.3f}-{max(medians):.3f})")
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args()
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    variants = [Variant(ex, REPO, ex) for ex in EXECUTORS]
    results = {n: {v.label: [] for v in variants} for n in SCENARIOS}
    for rep in range(args.repeats):
        for name in SCENARIOS:
            for v in variants:
                doc = yaml.safe_load(v.scenario(name))
                results[name][v.label].append(segments(traced_run(doc, name, v)))
        print(f"repeat {rep + 1} done", flush=True)
    md = markdown(results, args.repeats, load)
    print(md)
    if args.write_docs:
        write_section("step_breakdown", md)


if __name__ == "__main__":
    main()
