"""The economics of a unit under an RTO, over time, for the report (definitions: the
``economics`` item of :mod:`chem_apc.bags.kpis`): the model's steady state at each recorded
MV sample, its profit rate and the margins of its operating constraints and MV limits.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from chem_apc.bags.kpis import UnitContext, _floats, profit_kpis, topic_in
from chem_apc.bags.reader import BagData, NamedSeries
from chem_apc.errors import SolverError

__all__ = ["EconomicsSeries", "economics_kpis", "economics_series", "margin_to_bounds"]


@dataclass
class EconomicsSeries:
    """The model's economics at each recorded MV sample (see the module docstring).

    Attributes:
        t_s: stamps of the MV samples [s].
        profit: steady-state profit rate at each sample (NaN where no steady state).
        margins: constraint or MV name -> margin at each sample, at the steady state.
        measured_margins: constraint name -> (t_s, margin) on the measured output.
        bounds: constraint name -> (lower, upper).
        unsolved: samples without a steady state.
    """

    t_s: np.ndarray
    profit: np.ndarray | None
    margins: dict[str, np.ndarray]
    measured_margins: dict[str, tuple[np.ndarray, np.ndarray]]
    bounds: dict[str, tuple[float, float]]
    unsolved: int = 0
    constraint_names: tuple[str, ...] = ()
    """The model's steady-state constraints among ``margins`` (the rest are MVs)."""


def margin_to_bounds(g: np.ndarray, lower: float, upper: float) -> np.ndarray:
    """``min(g - lower, upper - g)`` over the finite bounds (inf when neither is)."""
    out = np.full(np.shape(g), np.inf)
    if math.isfinite(lower):
        out = np.minimum(out, g - lower)
    if math.isfinite(upper):
        out = np.minimum(out, upper - g)
    return out


def _disturbance_series(data: BagData, namespace: str, nd: int) -> NamedSeries | None:
    prefix = topic_in(namespace, "")
    rows, stamps = [], []
    for rec in data.diagnostics:
        if rec.name.startswith(prefix) and rec.name.endswith(": plant"):
            values = _floats(rec.values.get("disturbances", ""))
            if values is not None and len(values) == nd:
                rows.append(values)
                stamps.append(round(rec.t_s * 1e9))
    if not rows:
        return None
    t_ns = np.asarray(stamps, dtype=np.int64)
    names = tuple(f"d{j}" for j in range(nd))
    return NamedSeries(t_ns * 1e-9, names, np.asarray(rows, dtype=float), t_ns)


def _steady_states(model: Any, u: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, int]:
    """x_k with f(x_k, u_k, d_k) = 0 per row (NaN rows where none is found); an unchanged
    (u, d) reuses the last solve, and each solve starts from the last steady state."""
    xs = np.full((len(u), model.nx), np.nan)
    guess, last_key, unsolved = None, None, 0
    for k in range(len(u)):
        key = (tuple(u[k]), tuple(d[k]))
        if key == last_key:
            xs[k] = xs[k - 1]
            continue
        last_key = key
        try:
            xs[k] = model.solve_steady_state(u[k], d[k], x_guess=guess)
            guess = xs[k]
        except SolverError:
            unsolved += 1
    return xs, unsolved


def economics_series(data: BagData, namespace: str, ctx: UnitContext) -> EconomicsSeries | None:
    """The model's steady-state profit and constraint margins at each recorded MV sample,
    or ``None`` without an RTO on the unit (a ``*economics`` topic: a regulatory layer's
    MVs, noisy and fast, have no meaningful steady state), without a model that has
    economics or constraints, or without MVs."""
    if profit_kpis(data, namespace) is None:
        return None
    model = ctx.process_model
    mv = data.get(topic_in(namespace, "mv_applied")) or data.get(topic_in(namespace, "mv"))
    if model is None or mv is None or not len(mv) or set(model.input_names) - set(mv.names):
        return None
    if model.profit is None and not model.constraint_names:
        return None
    u = np.column_stack([mv.column(n) for n in model.input_names])
    dist = _disturbance_series(data, namespace, model.nd)
    d = np.tile(model.nominal_disturbance(), (len(mv), 1))
    if dist is not None:
        held = dist.hold_at(mv.t_s)
        d = np.where(np.isnan(held), d, held)
    xs, unsolved = _steady_states(model, u, d)
    ok = ~np.isnan(xs).any(axis=1)
    profit = None
    if model.profit is not None:
        profit = np.full(len(mv), np.nan)
        for k in np.flatnonzero(ok):
            profit[k] = float(model.profit(xs[k], u[k], d[k]))
    result = EconomicsSeries(mv.t_s, profit, {}, {}, {}, unsolved)
    _constraint_margins(data, namespace, model, xs, u, d, ok, result)
    for j, name in enumerate(model.input_names):
        lo, hi = ctx.mv_limits.get(name, (-math.inf, math.inf))
        result.bounds[name] = (lo, hi)
        result.margins[name] = margin_to_bounds(u[:, j], lo, hi)
    return result


def _constraint_margins(
    data: BagData,
    namespace: str,
    model: Any,
    xs: np.ndarray,
    u: np.ndarray,
    d: np.ndarray,
    ok: np.ndarray,
    result: EconomicsSeries,
) -> None:
    names = model.constraint_names
    if not names:
        return
    result.constraint_names = tuple(names)
    pv = model.parameter_vector()
    g = np.full((len(xs), len(names)), np.nan)
    lo = hi = None
    for k in np.flatnonzero(ok):
        gk, lo, hi = (
            np.asarray(v, float).ravel() for v in model.constraints_p(xs[k], u[k], d[k], pv)
        )
        g[k] = gk
    if lo is None:
        lo = hi = np.full(len(names), np.nan)
    meas = data.get(topic_in(namespace, "measurements"))
    for j, name in enumerate(names):
        result.bounds[name] = (float(lo[j]), float(hi[j]))
        result.margins[name] = margin_to_bounds(g[:, j], float(lo[j]), float(hi[j]))
        if meas is not None and name in meas.names:
            margin = margin_to_bounds(meas.column(name), float(lo[j]), float(hi[j]))
            result.measured_margins[name] = (meas.t_s, margin)


def _time_mean(t: np.ndarray, v: np.ndarray) -> float | None:
    keep = np.isfinite(v)
    t, v = t[keep], v[keep]
    if v.size == 0:
        return None
    if v.size == 1 or t[-1] == t[0]:
        return float(np.mean(v))
    return float(np.trapezoid(v, t) / (t[-1] - t[0]))


def _finite_min(v: np.ndarray) -> float | None:
    v = v[np.isfinite(v)]
    return float(v.min()) if v.size else None


def economics_kpis(
    econ: EconomicsSeries | None, rto: dict[str, Any] | None
) -> dict[str, Any] | None:
    """Profit and margin KPIs of :func:`economics_series` (see the module docstring)."""
    if econ is None:
        return None
    out: dict[str, Any] = {
        "basis": "steady state of the model at the applied MVs and the plant's disturbances",
        "samples": int(len(econ.t_s)),
        "unsolved": econ.unsolved,
        "constraints": {},
        "constraint_kinds": {
            n: "model constraint" if n in econ.constraint_names else "MV limits"
            for n in econ.margins
        },
    }
    if econ.profit is not None:
        finite = econ.profit[np.isfinite(econ.profit)]
        out["profit_mean"] = _time_mean(econ.t_s, econ.profit)
        out["profit_last"] = float(finite[-1]) if finite.size else None
        if rto is not None and out["profit_last"] is not None:
            out["rto_optimum_last"] = rto["last"]
            out["gap_to_rto_last"] = rto["last"] - out["profit_last"]
    for name, margin in econ.margins.items():
        entry: dict[str, Any] = {
            "bounds": list(econ.bounds[name]),
            "min_margin": _finite_min(margin),
            "last_margin": float(margin[-1]) if np.isfinite(margin[-1]) else None,
            "samples_violated": int(np.sum(margin < 0)),
        }
        if name in econ.measured_margins:
            measured = econ.measured_margins[name][1]
            entry["min_margin_measured"] = _finite_min(measured)
            entry["samples_violated_measured"] = int(np.sum(measured < 0))
        out["constraints"][name] = entry
    return out
