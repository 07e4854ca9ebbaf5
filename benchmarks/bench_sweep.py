"""Sweep wall time in-process, on a local process pool and on local Ray, side by side.

The study is the chapter's feed-price sweep on the CSTR (``cstr_rto``, 40 to 70 $/kg).
Two series, each on every executor, repeated:

* growth with the number of points (no multi-start: a few ms of IPOPT per point);
* growth with the cost per point: ``multistart`` extra starts per point make each point
  cost (1 + multistart) solves, which shows from what cost per point the pool and Ray pay
  back their per-task overhead.

Executors are started once (their start-up is timed separately) and warmed by one sweep,
so each worker has built its optimiser before the timed runs, as in a long study.

Run: ``python -m benchmarks.bench_sweep`` (a few minutes).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks.report import machine_line, write_section
from chem_apc.optimization.executor import InProcessExecutor, PoolExecutor, RayExecutor
from chem_apc.studies.problem import ModelSpec
from chem_apc.studies.sweep import SweepSpec, run_sweep

WORKERS = 2
REPEATS = 5
POINTS = (16, 64, 256)
MULTISTARTS = (0, 4, 16, 64)
COST_POINTS = 32


def _spec(points: int, multistart: int = 0) -> SweepSpec:
    values = tuple(float(v) for v in np.linspace(40.0, 70.0, points))
    return SweepSpec(ModelSpec.of("cstr_rto"), "feed_price", values, multistart=multistart)


def noop(item: int) -> int:
    """An empty task: what an executor costs per task, without any solve."""
    return item


def _overhead(executor, tasks: int = 100) -> float:
    """Median wall time per empty task [ms] over the repeats."""
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        executor.map(noop, list(range(tasks)))
        times.append((time.perf_counter() - t0) / tasks)
    return 1000 * float(np.median(times))


def _time_all(spec: SweepSpec, executors: dict) -> dict[str, list[float]]:
    """Wall times of ``spec`` on every executor, the executors interleaved in each repeat
    so that a burst of load from other users falls on all of them alike."""
    out: dict[str, list[float]] = {k: [] for k in executors}
    for _ in range(REPEATS):
        for name, executor in executors.items():
            t0 = time.perf_counter()
            rows = run_sweep(spec, executor).rows
            out[name].append(time.perf_counter() - t0)
            assert all(r["status"] == "optimal" for r in rows)
    return out


def _cell(times: list[float]) -> str:
    t = np.asarray(times)
    return f"{np.median(t):.3f} ({t.min():.3f}-{t.max():.3f})"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    load = os.getloadavg()[0]
    started = {}
    t0 = time.perf_counter()
    started["inprocess"] = (InProcessExecutor(), 0.0)
    t0 = time.perf_counter()
    pool = PoolExecutor(WORKERS)
    started["pool"] = (pool, time.perf_counter() - t0)
    t0 = time.perf_counter()
    ray = RayExecutor("local", WORKERS)
    started["ray"] = (ray, time.perf_counter() - t0)
    for ex, _ in started.values():
        run_sweep(_spec(16, 4), ex)  # warm: every worker builds its optimiser
    overhead = {k: _overhead(ex) for k, (ex, _) in started.items()}
    executors = {k: ex for k, (ex, _) in started.items()}
    growth = {n: _time_all(_spec(n), executors) for n in POINTS}
    cost = {m: _time_all(_spec(COST_POINTS, m), executors) for m in MULTISTARTS}
    for ex, _ in started.values():
        ex.close()
    text = _report(started, overhead, growth, cost, load)
    print(text)
    if args.write_docs:
        write_section("sweep", text)


def _report(started, overhead, growth, cost, load) -> str:
    names = list(started)
    lines = [
        "## Sweeps: in-process, local process pool and local Ray (CSTR feed-price sweep)",
        "",
        f"Machine: {machine_line()}; load average {load:.1f} at the start (the 2 cores are "
        f"shared with other agents). Script: `benchmarks/bench_sweep.py`; {WORKERS} workers "
        f"for the pool and for Ray; {REPEATS} repeats with the executors interleaved, median "
        "(min-max) wall time in s; speed-ups and cost per point from the fastest repeat "
        "(the least disturbed by other users). "
        "Executors started once and warmed; start-up: pool "
        f"{started['pool'][1]:.2f} s, local Ray {started['ray'][1]:.2f} s. Cost of an empty "
        "task (median of 100): "
        + ", ".join(f"{k} {v:.3f} ms" for k, v in overhead.items())
        + ". A sweep sends one task per chunk (10 chunks here).",
        "",
        "Growth with the number of points (one IPOPT solve per point):",
        "",
        "| points | " + " | ".join(names) + " |",
        "|---|" + "---|" * len(names),
    ]
    for n, by in growth.items():
        lines.append(f"| {n} | " + " | ".join(_cell(by[k]) for k in names) + " |")
    lines += [
        "",
        f"Cost per point ({COST_POINTS} points; 1 + multistart solves per point):",
        "",
        "| multistart | in-process cost per point [ms] | "
        + " | ".join(names)
        + " | speed-up pool | speed-up Ray |",
        "|---|---|" + "---|" * (len(names) + 2),
    ]
    speedups = []
    for m, by in cost.items():
        best = {k: float(np.min(by[k])) for k in names}
        per_point = 1000 * best["inprocess"] / COST_POINTS
        s_pool, s_ray = best["inprocess"] / best["pool"], best["inprocess"] / best["ray"]
        speedups.append((per_point, s_ray))
        lines.append(
            f"| {m} | {per_point:.1f} | "
            + " | ".join(_cell(by[k]) for k in names)
            + f" | {s_pool:.2f} | {s_ray:.2f} |"
        )
    per_solve = 1000 * float(np.min(growth[POINTS[-1]]["inprocess"])) / POINTS[-1]
    chunk_share = overhead["ray"] / (per_solve * POINTS[0] / 10)
    # Ray pays off from the cheapest cost from which it is faster at every higher cost.
    payoff = None
    for per_point, s_ray in sorted(speedups, reverse=True):
        if s_ray <= 1.0:
            break
        payoff = per_point
    lines += [
        "",
        (
            f"Ray was faster than in-process at every cost from about {payoff:.0f} ms per "
            "point up in this run."
            if payoff is not None
            else "Ray was not faster than in-process at the highest cost tested in this run."
        )
        + f" With {os.cpu_count()} cores at a load average of {load:.1f} (other agents) the "
        "parallel timings above are dominated by the other users' load and can show "
        "speed-ups above the worker count or below 1 by chance: read them as noise, not as "
        "scaling, unless the load average is below the core count.",
        "",
        f"What the measured costs say: one IPOPT solve of this sweep takes {per_solve:.1f} ms "
        f"(in-process, {POINTS[-1]} points); a sweep sends one task per chunk (10 chunks, so "
        f"{POINTS[0] / 10:.1f} points a task at {POINTS[0]} points), and Ray's "
        f"{overhead['ray']:.2f} ms a task is {100 * chunk_share:.0f} % of that chunk's "
        "solving. What Ray must earn back is its start-up "
        f"({started['ray'][1]:.1f} s here): with n workers and an in-process time T it takes "
        "about start-up + T / n, so on a machine with n free cores a study started from "
        f"scratch pays off once T > start-up x n / (n - 1) (about {2 * started['ray'][1]:.0f} "
        "s of solving for n = 2); on an already running cluster (`ray:<address>`) there is no "
        "start-up to earn back. The process pool starts in "
        f"{1000 * started['pool'][1]:.0f} ms and costs {overhead['pool']:.2f} ms a task: the "
        "default for one machine.",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
