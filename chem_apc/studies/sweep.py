"""Sensitivity sweeps: the economic optimum as one parameter, price or disturbance moves.

For each value of the swept quantity the study solves the model's economic optimum
(:class:`~chem_apc.optimization.economic.EconomicOptimizer`, built once per process; a
price or constant is an NLP parameter, so nothing is rebuilt between points). The values
are cut into contiguous chunks (up to ten, or one per worker if more); each chunk starts from
the model's nominal point and warm-starts every later point from the previous optimum.
A point whose solve fails is kept in the table with its status; the sweep goes on.

The table has one row per value: the value, status, profit, the optimal inputs, states and
outputs, every constraint's value and the active set (limits within tolerance).
"""

from __future__ import annotations

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.optimization.economic import EconomicOptimizer
from chem_apc.optimization.executor import Executor, InProcessExecutor, chunk_count, chunks
from chem_apc.studies.problem import ModelSpec


@dataclass(frozen=True)
class SweepSpec:
    """What to sweep.

    Attributes:
        model: the model (name, user module, parameter overrides).
        parameter: a model parameter (prices are parameters) or a disturbance name.
        values: the swept values, in order.
        limits: extra limits ``((name, (lower, upper)), ...)`` for the optimiser.
        multistart: extra multi-start solves per point (global check; 0: none).
    """

    model: ModelSpec
    parameter: str
    values: tuple[float, ...]
    limits: tuple[tuple[str, tuple[float, float]], ...] = ()
    multistart: int = 0

    def validate(self) -> None:
        """ConfigError naming the key when the model, parameter or range is unusable."""
        model = self.model.create()
        if model.profit is None:
            raise ConfigError(
                f"model: '{model.name}' has no economics(); a sweep optimises the profit rate"
            )
        if self.parameter not in (*model.parameter_names, *model.disturbance_names):
            raise ConfigError(
                f"sweep.parameter: model '{model.name}' has no parameter or disturbance "
                f"'{self.parameter}'; parameters: {list(model.parameter_names)}, "
                f"disturbances: {list(model.disturbance_names)}"
            )
        if self.limits:
            try:
                EconomicOptimizer(model, dict(self.limits))
            except ConfigError as exc:
                raise ConfigError(f"sweep.limits: {exc}") from exc
        if not self.values:
            raise ConfigError("sweep: the range is empty; give 'values' or start < stop, points")
        if not all(math.isfinite(v) for v in self.values):
            raise ConfigError(f"sweep.values must be finite numbers, got {list(self.values)}")
        if self.parameter in model.disturbance_names:
            self._within_declared_range(
                model.disturbances[model.index("disturbances", self.parameter)]
            )

    def _within_declared_range(self, var) -> None:
        """ConfigError when a swept disturbance leaves the range its model declares."""
        outside = [v for v in self.values if not var.lower <= v <= var.upper]
        if outside:
            raise ConfigError(
                f"sweep.values: {outside[0]:g} {var.unit} lies outside the range model "
                f"'{self.model.name}' declares for '{var.name}' [{var.lower:g}, {var.upper:g}] "
                f"{var.unit}; sweep within it (the model is not valid beyond)"
            )


@dataclass
class SweepResult:
    """The sweep's table (one dict per value, in order) and what it was run on."""

    spec: SweepSpec
    rows: list[dict]
    input_names: tuple[str, ...]
    state_names: tuple[str, ...]
    output_names: tuple[str, ...]
    constraint_names: tuple[str, ...] = field(default=())
    units: dict[str, str] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)

    def column(self, name: str) -> np.ndarray:
        return np.array([r[name] for r in self.rows], dtype=float)


_OPTIMIZERS: dict[tuple, EconomicOptimizer] = {}


def _optimizer(spec: SweepSpec) -> EconomicOptimizer:
    key = (spec.model, spec.limits, spec.multistart)
    opt = _OPTIMIZERS.get(key)
    if opt is None:
        model = spec.model.create()
        opt = EconomicOptimizer(model, dict(spec.limits) or None, multistart=spec.multistart)
        _OPTIMIZERS[key] = opt
    return opt


def _row(spec: SweepSpec, opt: EconomicOptimizer, value: float, res) -> dict:
    m = opt.model
    row: dict = {
        spec.parameter: float(value),
        "status": str(res.status),
        "solver_status": res.solver_status,
        "profit": float(res.profit),
    }
    row.update({n: float(v) for n, v in zip(m.input_names, res.u)})
    row.update({n: float(v) for n, v in zip(m.state_names, res.x)})
    row.update({n: float(v) for n, v in zip(m.output_names, res.y)})
    row.update({f"constraint:{k}": float(v) for k, v in res.constraints.items()})
    row["active"] = ";".join(res.active)
    row["iterations"] = int(res.iterations)
    row["solve_time_s"] = float(res.solve_time_s)
    return row


def sweep_chunk(task: tuple[SweepSpec, list[float]]) -> list[dict]:
    """Executor task: solve one contiguous chunk, warm-starting along it."""
    spec, values = task
    opt = _optimizer(spec)
    m = opt.model
    guess = (m.nominal_state(), m.nominal_input())
    is_disturbance = spec.parameter in m.disturbance_names
    rows = []
    for v in values:
        if is_disturbance:
            d = m.nominal_disturbance()
            d[m.disturbance_names.index(spec.parameter)] = v
            res = opt.optimize(d=d, initial_guess=guess)
        else:
            res = opt.optimize(parameters={spec.parameter: v}, initial_guess=guess)
        rows.append(_row(spec, opt, v, res))
        if res.ok:
            guess = res
    return rows


def run_sweep(spec: SweepSpec, executor: Executor | None = None) -> SweepResult:
    """Solve the economic optimum at every value of ``spec``; see the module docstring."""
    spec.validate()
    executor = executor or InProcessExecutor()
    values = list(spec.values)
    tasks = [(spec, part) for part in chunks(values, chunk_count(executor, len(values)))]
    rows = [r for part in executor.map(sweep_chunk, tasks, progress="sweep") for r in part]
    model = spec.model.create()
    units = {v.name: v.unit for v in (*model.inputs, *model.states, *model.outputs)}
    units.update({p.name: p.unit for p in model.parameters})
    units.update({v.name: v.unit for v in model.disturbances})
    bounds = {v.name: (v.lower, v.upper) for v in model.inputs}
    return SweepResult(
        spec,
        rows,
        model.input_names,
        model.state_names,
        model.output_names,
        model.constraint_names,
        units,
        bounds,
    )


# ---------------------------------------------------------------------- output
def write_csv(result: SweepResult, path: Path) -> None:
    """The table as CSV, one row per swept value."""
    columns: list[str] = []
    for row in result.rows:
        columns += [k for k in row if k not in columns]
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=columns)
        writer.writeheader()
        for row in result.rows:
            writer.writerow(
                {k: (f"{v:.10g}" if isinstance(v, float) else v) for k, v in row.items()}
            )


def _active_names(result: SweepResult) -> list[str]:
    names: list[str] = []
    for row in result.rows:
        names += [n for n in row["active"].split(";") if n and n not in names]
    return names


def plot_sweep(result: SweepResult, path: Path, title: str = "") -> None:
    """PNG: optimal inputs, profit and the active constraints against the swept value."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s, u = result.spec, result.units
    xs = result.column(s.parameter)
    ok = np.array([r["status"] == "optimal" for r in result.rows])
    active = _active_names(result)
    n = len(result.input_names) + 2
    fig, axes = plt.subplots(n, 1, figsize=(7, 1.7 * n + 0.8), sharex=True)
    for ax, name in zip(axes, result.input_names):
        ax.plot(xs[ok], result.column(name)[ok], "o-", ms=4)
        lo, hi = result.bounds[name]
        ax.axhline(lo, ls="--", color="grey", lw=0.8)
        ax.axhline(hi, ls="--", color="grey", lw=0.8)
        ax.set_ylim(lo - 0.05 * (hi - lo), hi + 0.05 * (hi - lo))
        ax.set_ylabel(f"{name}\n[{u.get(name, '')}]")
    axes[-2].plot(xs[ok], result.column("profit")[ok], "o-", ms=4, color="tab:green")
    axes[-2].set_ylabel("profit\n[$/h]")
    if np.any(~ok):
        axes[-2].plot(xs[~ok], np.zeros(int((~ok).sum())), "x", color="red", label="not optimal")
        axes[-2].legend(fontsize=8)
    for k, name in enumerate(active):
        on = [name in r["active"].split(";") for r in result.rows]
        axes[-1].plot(xs[np.array(on)], np.full(sum(on), k), "s", ms=6)
    axes[-1].set_yticks(range(len(active)), active or [])
    axes[-1].set_ylim(-0.5, max(len(active), 1) - 0.5)
    axes[-1].set_ylabel("active")
    axes[-1].set_xlabel(f"{s.parameter} [{u.get(s.parameter, '')}]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    fig.suptitle(title or f"{s.model.name}: optimum against {s.parameter}")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def summary_markdown(result: SweepResult, title: str = "") -> str:
    """A short summary: the table and where the active set changes."""
    s, u = result.spec, result.units
    cols = [s.parameter, "profit", *result.input_names]
    lines = [
        f"# {title or 'Sensitivity sweep'}",
        "",
        f"Model `{s.model.name}`, economic optimum against `{s.parameter}` "
        f"[{u.get(s.parameter, '')}], {len(result.rows)} points.",
        "",
        "| "
        + " | ".join(f"{c} [{u.get(c, '$/h' if c == 'profit' else '')}]" for c in cols)
        + " | status | active |",
        "|" + "---|" * (len(cols) + 2),
    ]
    for r in result.rows:
        cells = [f"{r[c]:.6g}" for c in cols]
        lines.append("| " + " | ".join(cells) + f" | {r['status']} | {r['active'] or '-'} |")
    changes = []
    for a, b in zip(result.rows, result.rows[1:]):
        if a["active"] != b["active"]:
            changes.append(
                f"- between {a[s.parameter]:g} and {b[s.parameter]:g}: "
                f"{a['active'] or 'none'} -> {b['active'] or 'none'}"
            )
    lines += ["", "Active-set changes:" if changes else "The active set does not change."]
    lines += changes
    failed = [r for r in result.rows if r["status"] != "optimal"]
    if failed:
        lines += [
            "",
            "Not optimal: "
            + ", ".join(
                f"{r[s.parameter]:g} ({r['status']}, {r['solver_status']})" for r in failed
            ),
        ]
    return "\n".join(lines) + "\n"


def write_sweep(result: SweepResult, outdir: Path, stem: str, title: str = "") -> dict:
    """Write ``<stem>.csv``, ``<stem>.png`` and ``<stem>.md``; return their paths."""
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    paths = {k: outdir / f"{stem}.{k}" for k in ("csv", "png", "md")}
    write_csv(result, paths["csv"])
    plot_sweep(result, paths["png"], title)
    paths["md"].write_text(summary_markdown(result, title))
    return paths
