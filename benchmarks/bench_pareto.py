"""Pareto fronts of the 3.8 reactor: the chapter's genetic algorithm, pymoo's NSGA-II and
NSGA-II + IPOPT refinement against the exact epsilon-constraint front, side by side.

For each pair of declared objectives of ``yield_energy`` the exact front (201 IPOPT
points) fixes the reference point (its nadir + 10 % of its range) and the reference
hypervolume (the continuous front through its points). Every method then runs with
several seeds; the table gives the median and the range over seeds of the hypervolume
ratio and the wall time. Like for like: the chapter's algorithm and NSGA-II run at the
chapter's budget (50 x 100) and at the studies' budget (200 x 200), on the same
objectives, bounds and evaluation code.

Run: ``python -m benchmarks.bench_pareto`` (a few minutes on a loaded 2-core machine).
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks.chapter_ga import chapter_ga
from benchmarks.report import machine_line, write_section
from chem_apc.studies.exact_front import exact_front, refine
from chem_apc.studies.hypervolume import hypervolume_2d, hypervolume_continuous, reference_point
from chem_apc.studies.nsga import NSGA2Settings, run_nsga2
from chem_apc.studies.problem import ModelSpec, ProblemSpec, build_problem

PAIRS = (
    ("productivity", "operating_cost"),
    ("yield_fraction", "energy"),
    ("productivity", "energy"),  # the chapter's own pair
)
SEEDS = (1, 2, 3, 4, 5)
BUDGETS = ((50, 100), (200, 200))


def _stats(values) -> str:
    v = np.asarray(values, float)
    return f"{np.median(v):.4g} ({v.min():.4g} to {v.max():.4g})"


def _pct(values) -> str:
    v = 100 * np.asarray(values, float)
    return f"{np.median(v):.2f} % ({v.min():.2f} to {v.max():.2f})"


def bench_pair(pair: tuple[str, str]) -> list[str]:
    spec = ProblemSpec(ModelSpec.of("yield_energy"), pair)
    problem = build_problem(spec)
    exact_front(spec, 21, progress="")  # build the solver once before timing
    t0 = time.perf_counter()
    exact = exact_front(spec, 201, progress="")
    exact_s = time.perf_counter() - t0
    ref = reference_point(exact.F)
    hv = hypervolume_continuous(exact.F, ref)
    rows = [
        f"| exact, epsilon-constraint (IPOPT) | 201 points | 100 % (staircase of its "
        f"points: {100 * hypervolume_2d(exact.F, ref) / hv:.2f} %) | {exact_s:.2f} | "
        f"{exact.solves} NLP solves |"
    ]
    for pop, gen in BUDGETS:
        runs: dict[str, list[tuple[float, float, int]]] = {}
        for seed in SEEDS:
            ga = chapter_ga(problem, pop, gen, seed)
            runs.setdefault("chapter GA", []).append(
                (hypervolume_2d(ga.F, ref) / hv, ga.solve_time_s, len(ga.F))
            )
            population = run_nsga2(problem, NSGA2Settings(pop, gen, seed), progress="")
            front = population.non_dominated()
            runs.setdefault("NSGA-II (pymoo)", []).append(
                (hypervolume_2d(front.F, ref) / hv, population.solve_time_s, len(front.F))
            )
            refined = refine(spec, population, progress="")
            runs.setdefault("NSGA-II + IPOPT refinement", []).append(
                (
                    hypervolume_2d(refined.F, ref) / hv,
                    population.solve_time_s + refined.solve_time_s,
                    len(refined.F),
                )
            )
        for method, results in runs.items():
            ratio, wall, points = zip(*results)
            extra = " + one IPOPT solve per point" if "IPOPT" in method else ""
            rows.append(
                f"| {method} | {pop} x {gen} | {_pct(ratio)} | {_stats(wall)} | "
                f"{pop * (gen + 1)} evaluations{extra}; {int(np.median(points))} "
                "front points |"
            )
    r = problem.natural(ref[:, None]).ravel()
    head = [
        f"### {pair[0]} against {pair[1]}",
        "",
        f"Reference point: {pair[0]} = {r[0]:.6g}, {pair[1]} = {r[1]:.6g}; exact "
        f"hypervolume {hv:.6g}.",
        "",
        "| method | population x generations | hypervolume of exact (median, range) | "
        "wall time [s] (median, range) | work |",
        "|---|---|---|---|---|",
    ]
    return head + rows + [""]


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    lines = [
        "## Pareto fronts: chapter GA, NSGA-II, NSGA-II + IPOPT against the exact front "
        "(3.8 reactor)",
        "",
        f"Machine: {machine_line()}. Script: `benchmarks/bench_pareto.py`; seeds "
        f"{list(SEEDS)}. The machine is shared by several agents, so wall times are noisy.",
        "",
        "Reference point of each pair: the exact front's nadir moved out by 10 % of the "
        "exact front's range in each objective (the same point for every method; the exact "
        "front's two ends then count). Reference hypervolume: the continuous front through "
        "the 201 exact points (trapezoid rule). A method's hypervolume is the exact "
        "staircase hypervolume of its points, so N points can reach only about 1 - O(1/N) "
        "of it. The chapter's GA is reimplemented in `benchmarks/chapter_ga.py` from its "
        "source (no elitism, blend crossover, Gaussian mutation; SEED_NOTES row 7) and run "
        "on the same objectives.",
        "",
    ]
    for pair in PAIRS:
        lines += bench_pair(pair)
        print("\n".join(lines[-12:]), flush=True)
    if args.write_docs:
        write_section("pareto", "\n".join(lines))


if __name__ == "__main__":
    main()
