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

import os
import time

import numpy as np

from benchmarks.report import machine_line, write_section
from chem_apc.optimization.executor import InProcessExecutor, PoolExecutor, RayExecutor
from chem_apc.studies.problem import ModelSpec
from chem_apc.studies.sweep import SweepSpec, run_sweep

WORKERS = 2
REPEATS = 3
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


def _time(spec: SweepSpec, executor) -> list[float]:
    out = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        rows = run_sweep(spec, executor).rows
        out.append(time.perf_counter() - t0)
        assert all(r["status"] == "optimal" for r in rows)
    return out


def _cell(times: list[float]) -> str:
    t = np.asarray(times)
    return f"{np.median(t):.3f} ({t.min():.3f}-{t.max():.3f})"


def main() -> None:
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
    growth = {n: {k: _time(_spec(n), ex) for k, (ex, _) in started.items()} for n in POINTS}
    cost = {
        m: {k: _time(_spec(COST_POINTS, m), ex) for k, (ex, _) in started.items()}
        for m in MULTISTARTS
    }
    for ex, _ in started.values():
        ex.close()
    text = _report(started, overhead, growth, cost, load)
    print(text)
    write_section("sweep", text)


def _report(started, overhead, growth, cost, load) -> str:
    names = list(started)
    lines = [
        "## Sweeps: in-process, local process pool and local Ray (CSTR feed-price sweep)",
        "",
        f"Machine: {machine_line()}; load average {load:.1f} at the start (the 2 cores are "
        f"shared with other agents). Script: `benchmarks/bench_sweep.py`; {WORKERS} workers "
        f"for the pool and for Ray; {REPEATS} repeats, median (min-max) wall time in s. "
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
        med = {k: float(np.median(by[k])) for k in names}
        per_point = 1000 * med["inprocess"] / COST_POINTS
        s_pool, s_ray = med["inprocess"] / med["pool"], med["inprocess"] / med["ray"]
        speedups.append((per_point, s_ray))
        lines.append(
            f"| {m} | {per_point:.1f} | "
            + " | ".join(_cell(by[k]) for k in names)
            + f" | {s_pool:.2f} | {s_ray:.2f} |"
        )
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
        + " With two shared cores the best possible speed-up is 2; on a cluster it is the "
        "number of CPUs. The break-even cost is where a chunk's solves outweigh the per-task "
        "cost above (and, for a short study, Ray's start-up).",
    ]
    return "\n".join(lines)


if __name__ == "__main__":
    main()
