"""A Pareto study: NSGA-II, its IPOPT refinement, and the exact front as the reference.

:func:`run_pareto` computes, for two declared objectives of a model,

1. the exact front by the epsilon-constraint sweep (:mod:`chem_apc.studies.exact_front`),
2. NSGA-II's front (pymoo) with a fixed seed,
3. NSGA-II's final population refined locally by IPOPT (each point's ``F1`` improved at
   its own ``F2``),

and their hypervolumes against one reference point: the exact front's nadir moved out by
``reference_margin`` (10 %) of the front's range in each objective
(:func:`~chem_apc.studies.hypervolume.reference_point`). The exact front's hypervolume is
that of the continuous front through its points (trapezoid rule, error O(1/N^2)); each
method's is the exact staircase hypervolume of its points. A set of N points cannot reach
the continuous front's hypervolume (it misses O(1/N) of it), which is why a front needs a
population of a couple of hundred for the 99.5 % target.
"""

from __future__ import annotations

import csv
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chem_apc.optimization.executor import Executor, InProcessExecutor
from chem_apc.studies.choose import FrontPoint, choose_point, parse_rule
from chem_apc.studies.exact_front import Front, exact_front, refine
from chem_apc.studies.hypervolume import (
    hypervolume_2d,
    hypervolume_continuous,
    reference_point,
)
from chem_apc.studies.nsga import NSGA2Settings, run_nsga2
from chem_apc.studies.problem import ObjectiveProblem, ProblemSpec, build_problem

TARGET_RATIO = 0.995


@dataclass(frozen=True)
class ParetoSettings:
    """What a Pareto study computes.

    Attributes:
        exact_points: epsilon grid size of the exact front (>= 200 for a reference).
        nsga2: NSGA-II budget and seed.
        refine: also refine NSGA-II's final population with IPOPT.
        reference_margin: reference point = exact nadir + margin * exact range.
        choose: ``"knee"`` or ``{"weights": {objective: weight}}``.
    """

    exact_points: int = 201
    nsga2: NSGA2Settings = field(default_factory=NSGA2Settings)
    refine: bool = True
    reference_margin: float = 0.1
    choose: str | Mapping = "knee"


@dataclass
class ParetoRow:
    """One method's line of the comparison table."""

    method: str
    points: int
    hypervolume: float
    ratio: float
    wall_s: float
    evaluations: int


@dataclass
class ParetoResult:
    """Fronts (minimisation form), reference point, table and chosen point of a study."""

    problem: ObjectiveProblem
    exact: Front
    fronts: dict[str, Front]
    reference: np.ndarray
    exact_hypervolume: float
    exact_staircase: float
    rows: list[ParetoRow]
    chosen: FrontPoint

    def row(self, method: str) -> ParetoRow:
        return next(r for r in self.rows if r.method == method)


def run_pareto(
    spec: ProblemSpec, settings: ParetoSettings, executor: Executor | None = None
) -> ParetoResult:
    """Exact front, NSGA-II and NSGA-II + IPOPT on ``spec``; see the module docstring."""
    executor = executor or InProcessExecutor()
    problem = build_problem(spec)
    parse_rule(settings.choose, problem.names)  # refuse a bad rule before the work
    exact = exact_front(spec, settings.exact_points, executor)
    reference = reference_point(exact.F, settings.reference_margin)
    hv_exact = hypervolume_continuous(exact.F, reference)
    rows = [
        ParetoRow(
            "exact (epsilon-constraint, IPOPT)",
            len(exact.F),
            hv_exact,
            1.0,
            exact.solve_time_s,
            exact.solves,
        )
    ]
    population = run_nsga2(problem, settings.nsga2)
    fronts = {"nsga2": population.non_dominated()}
    if settings.refine:
        refined = refine(spec, population, executor)
        refined.solve_time_s += population.solve_time_s
        refined.solves += population.solves
        fronts["nsga2+ipopt"] = refined
    labels = {"nsga2": "NSGA-II (pymoo)", "nsga2+ipopt": "NSGA-II + IPOPT refinement"}
    for key, front in fronts.items():
        hv = hypervolume_2d(front.F, reference)
        rows.append(
            ParetoRow(
                labels[key], len(front.F), hv, hv / hv_exact, front.solve_time_s, front.solves
            )
        )
    return ParetoResult(
        problem,
        exact,
        fronts,
        reference,
        hv_exact,
        hypervolume_2d(exact.F, reference),
        rows,
        choose_point(problem, exact, settings.choose),
    )


# ---------------------------------------------------------------------- output
def _label(problem: ObjectiveProblem, i: int) -> str:
    o = problem.objectives[i]
    return f"{o.name} [{o.unit}] ({o.sense})"


def write_front_csv(result: ParetoResult, path: Path) -> None:
    """Every front's points: method, objectives (model units), inputs, states."""
    p = result.problem
    m = p.model
    header = ["method", *p.names, *m.input_names, *m.state_names]
    with open(path, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        for method, front in [("exact", result.exact), *result.fronts.items()]:
            f = p.natural(front.F.T)
            for k in range(front.F.shape[0]):
                writer.writerow(
                    [
                        method,
                        *(f"{v:.10g}" for v in f[:, k]),
                        *(f"{v:.10g}" for v in front.U[k]),
                        *(f"{v:.10g}" for v in front.X[k]),
                    ]
                )


def plot_fronts(result: ParetoResult, path: Path, title: str = "") -> None:
    """PNG: the exact front as a line, NSGA-II and refined points, the chosen point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = result.problem
    fig, ax = plt.subplots(figsize=(7, 5))
    f = p.natural(result.exact.F.T)
    ax.plot(f[0], f[1], "-", color="black", lw=1.5, label=f"exact ({f.shape[1]} points)")
    styles = {
        "nsga2": ("o", "tab:blue", "NSGA-II"),
        "nsga2+ipopt": ("x", "tab:red", "NSGA-II + IPOPT"),
    }
    for key, front in result.fronts.items():
        marker, color, name = styles[key]
        g = p.natural(front.F.T)
        ratio = result.row(
            {"nsga2": "NSGA-II (pymoo)", "nsga2+ipopt": "NSGA-II + IPOPT refinement"}[key]
        ).ratio
        ax.plot(
            g[0],
            g[1],
            marker,
            ms=4,
            color=color,
            mfc="none",
            label=f"{name} ({g.shape[1]} points, HV {100 * ratio:.2f} %)",
        )
    c = result.chosen
    ax.plot(
        [c.objectives[p.names[0]]],
        [c.objectives[p.names[1]]],
        "*",
        ms=14,
        color="gold",
        mec="black",
        label=f"chosen ({c.rule})",
    )
    ax.set_xlabel(_label(p, 0))
    ax.set_ylabel(_label(p, 1))
    ax.set_title(title or f"{p.model.name}: {p.names[0]} vs {p.names[1]}")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary_markdown(result: ParetoResult, title: str = "") -> str:
    """The comparison table, the reference point and the chosen point's targets."""
    p = result.problem
    ref = p.natural(result.reference[:, None]).ravel()
    lines = [
        f"# {title or 'Pareto study'}",
        "",
        f"Model `{p.model.name}`; objectives {_label(p, 0)} and {_label(p, 1)}.",
        "",
        f"Reference point: {p.names[0]} = {ref[0]:.6g}, {p.names[1]} = {ref[1]:.6g} (the "
        "exact front's nadir moved out by the margin of its range in each objective; the "
        "same point for every method). Exact hypervolume: the continuous front through the "
        f"exact points, {result.exact_hypervolume:.6g} (staircase of its points: "
        f"{result.exact_staircase:.6g}).",
        "",
        "| method | points | hypervolume | of exact | wall time [s] | evaluations or solves |",
        "|---|---|---|---|---|---|",
    ]
    for r in result.rows:
        lines.append(
            f"| {r.method} | {r.points} | {r.hypervolume:.6g} | {100 * r.ratio:.2f} % "
            f"| {r.wall_s:.2f} | {r.evaluations} |"
        )
    c = result.chosen
    lines += [
        "",
        f"Chosen point ({c.rule}): " + ", ".join(f"{k} = {v:.6g}" for k, v in c.objectives.items()),
        "",
        "RTO targets (inputs): " + ", ".join(f"{k} = {v:.6g}" for k, v in c.inputs.items()),
        "",
    ]
    return "\n".join(lines)


def write_pareto(result: ParetoResult, outdir: Path, stem: str, title: str = "") -> dict:
    """Write ``<stem>_front.csv``, ``.png``, ``.md`` and ``_targets.yaml``; return paths."""
    import yaml

    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = {
        "csv": outdir / f"{stem}_front.csv",
        "png": outdir / f"{stem}_front.png",
        "md": outdir / f"{stem}.md",
        "targets": outdir / f"{stem}_targets.yaml",
    }
    write_front_csv(result, paths["csv"])
    plot_fronts(result, paths["png"], title)
    paths["md"].write_text(summary_markdown(result, title))
    c = result.chosen
    doc = {
        "model": result.problem.model.name,
        "rule": c.rule,
        "objectives": c.objectives,
        "generated": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()),
        **c.rto_targets(),
    }
    paths["targets"].write_text(yaml.safe_dump(doc, sort_keys=False))
    return paths
