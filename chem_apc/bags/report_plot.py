"""The plot of a unit's report (:func:`report_figure`): every CV with the setpoint the
controller tracked and its reachable target, every MV with its limits and target, the
disturbance steps, the economics and the solve times; every axis with its unit, and
``deviation`` where the model declares a deviation variable.

A measured output that repeats an MV (the plant's reported duty Q and its heating power,
both the MV Q itself in the model) is drawn on that MV's panel, so that a variable has one
panel.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
from matplotlib.axes import Axes
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from chem_apc.bags import references
from chem_apc.bags.kpis import UnitContext, disturbance_steps, solve_time_series, topic_in
from chem_apc.bags.reader import BagData, NamedSeries
from chem_apc.bags.report_economics import EconomicsSeries

__all__ = ["report_figure", "repeated_outputs"]


def _step_to_end(series: NamedSeries, name: str, t_end: float, spu: float):
    t, v = series.t_s / spu, series.column(name)
    if len(t) and t_end > t[-1]:  # hold the last value to the end
        t, v = np.append(t, t_end), np.append(v, v[-1])
    return t, v


def repeated_outputs(
    meas: NamedSeries, mv: NamedSeries | None, model: Any = None
) -> dict[str, str]:
    """Measured outputs that repeat an MV: name -> the MV's panel. An output repeats an MV
    when it has the MV's name, or when the model's measurement function returns that
    input itself (``h(x, u, d)_j`` is the symbol ``u_i``: a duty reported as measured)."""
    mv_names = mv.names if mv is not None else ()
    out = {n: n for n in meas.names if n in mv_names}
    if model is None or not mv_names:
        return out
    try:
        import casadi as ca

        x = ca.SX.sym("x", model.nx)
        u = ca.SX.sym("u", len(model.input_names))
        d = ca.SX.sym("d", len(model.disturbance_names))
        y = model.h(x, u, d)
    except Exception:  # noqa: BLE001 - a decoration: without it, every output is drawn
        return out
    for j, name in enumerate(model.output_names):
        for i, mv_name in enumerate(model.input_names):
            if name in meas.names and mv_name in mv_names and ca.is_equal(y[j], u[i]):
                out.setdefault(name, mv_name)
    return out


def _draw_cv(ax: Axes, name: str, meas, sp, target, ctx: UnitContext, t_end: float) -> None:
    spu = ctx.seconds_per_unit
    ax.plot(meas.t_s / spu, meas.column(name), lw=1.2, label=name)
    if sp is not None and name in sp.names:
        t, r = _step_to_end(sp, name, t_end, spu)
        ax.step(t, r, where="post", ls="--", color="k", lw=1.0, label="setpoint")
    if target is not None and name in target.names:
        t, r = _step_to_end(target, name, t_end, spu)
        ax.step(t, r, where="post", ls=":", color="tab:orange", lw=1.4, label="reachable target")


def _draw_mv(ax: Axes, name: str, mv, mvt, limits, ctx: UnitContext, t_end: float) -> None:
    spu = ctx.seconds_per_unit
    ax.step(mv.t_s / spu, mv.column(name), where="post", color="tab:green", lw=1.2, label=name)
    if mvt is not None and name in mvt.names and not np.all(np.isnan(mvt.column(name))):
        t, r = _step_to_end(mvt, name, t_end, spu)
        ax.step(t, r, where="post", ls="--", color="k", lw=1.0, label="MV target")
    for limit in limits.get(name, ()):
        if math.isfinite(limit):
            ax.axhline(limit, ls=":", color="tab:red", lw=1.0)


def report_figure(
    data: BagData,
    namespace: str,
    title: str,
    ctx: UnitContext,
    mv_limits: Mapping[str, tuple[float, float]],
    econ: EconomicsSeries | None = None,
) -> Figure:
    """The report's figure (an Agg canvas: no global backend is changed)."""
    spu = ctx.seconds_per_unit
    meas = data[topic_in(namespace, "measurements")]
    ref = references.setpoint_reference(data, namespace, ctx)
    sp = ref.series if ref is not None else None
    target = references.reachable_target(data, namespace, ctx)
    mv = data.get(topic_in(namespace, "mv"))
    mv_names = mv.names if mv is not None else ()
    mvt = references.mv_targets(data, namespace, mv_names) if mv is not None else None
    repeats = repeated_outputs(meas, mv, ctx.process_model)
    cvs = [n for n in meas.names if n not in repeats]
    extra = _extra_panels(data, namespace, econ)
    rows = max(1, len(cvs) + len(mv_names) + len(extra))
    fig = Figure(figsize=(8.0, 1.9 * rows + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    t_end = meas.t_s[-1] / spu if len(meas) else 0.0
    panel: dict[str, Axes] = {}
    for ax, draw in zip(axes[len(cvs) + len(mv_names) :], extra):
        draw(ax, ctx, t_end)
    for ax, name in zip(axes, cvs):
        _draw_cv(ax, name, meas, sp, target, ctx, t_end)
        panel[name] = ax
    for ax, name in zip(axes[len(cvs) :], mv_names):
        assert mv is not None
        _draw_mv(ax, name, mv, mvt, mv_limits, ctx, t_end)
        panel[name] = ax
    for name, host in repeats.items():
        ax = panel[host]
        ax.plot(meas.t_s / spu, meas.column(name), lw=0.8, alpha=0.7, label=f"{name} (measured)")
    for name, ax in panel.items():
        also = [n for n, h in repeats.items() if h == name and n != name]
        ax.set_ylabel(", ".join([ctx.label(name), *also]))
        ax.legend(loc="best", fontsize=7)
    _mark_disturbances(data, namespace, ctx, axes)
    axes[-1].set_xlabel(f"time [{ctx.time_unit}]")
    heading = title or str(data.path.name)
    if data.cut_short:
        heading += f"  (CUT SHORT: {data.run_status})"
    fig.suptitle(heading, fontsize=10)
    fig.tight_layout(rect=(0.0, 0.0, 1.0, 1.0 - 0.3 / fig.get_figheight()))  # room for the title
    return fig


def _mark_disturbances(data: BagData, namespace: str, ctx: UnitContext, axes) -> None:
    spu = ctx.seconds_per_unit
    for t, name, before, after in disturbance_steps(data, namespace, ctx.disturbance_names):
        for ax in axes:
            ax.axvline(t / spu, color="0.5", ls="-.", lw=0.9)
        axes[0].annotate(
            f"{ctx.label(name)}: {before:g} -> {after:g}",
            (t / spu, 1.0),
            xycoords=("data", "axes fraction"),
            fontsize=7,
            va="bottom",
        )


def _rto_steps(data: BagData, namespace: str, column: str, t_end: float, spu: float):
    """The RTO's reported ``column`` as steps to the end, or ``None`` without one."""
    for topic, series in sorted(data.series.items()):
        if topic.startswith(topic_in(namespace, "")) and topic.endswith("economics"):
            if column in series.names and len(series):
                return _step_to_end(series, column, t_end, spu)
    return None


def _profit_panel(data: BagData, namespace: str, econ: EconomicsSeries):
    def profit(ax: Axes, ctx: UnitContext, t_end: float) -> None:
        spu = ctx.seconds_per_unit
        ax.plot(
            econ.t_s / spu,
            econ.profit,
            color="tab:purple",
            lw=1.2,
            label="model steady state at the applied MVs",
        )
        steps = _rto_steps(data, namespace, "profit", t_end, spu)
        if steps is not None:
            ax.step(*steps, where="post", ls="--", color="k", lw=1.0, label="RTO predicted optimum")
        unit = ctx.economics_unit or "the model declares no unit"
        ax.set_ylabel(f"profit rate [{unit}]")
        ax.legend(loc="best", fontsize=7)

    return profit


def _solve_panel(solve_times):
    def solve(ax: Axes, ctx: UnitContext, t_end: float) -> None:
        for status_name, (t, v) in solve_times.items():
            line = "-" if len(t) >= 20 else "none"  # a few RTO runs: points only
            ax.plot(
                t / ctx.seconds_per_unit, v, marker=".", ms=4, lw=0.8, ls=line, label=status_name
            )
        ax.set_yscale("log")
        ax.set_ylabel("solve time [ms]")
        ax.legend(loc="best", fontsize=7)

    return solve


def _extra_panels(data: BagData, namespace: str, econ: EconomicsSeries | None) -> list:
    """Drawers ``(ax, ctx, t_end)`` of the profit, constraint-margin and solve-time panels
    the unit has data for."""
    panels = []
    if econ is not None and econ.profit is not None:
        panels.append(_profit_panel(data, namespace, econ))
    for name in econ.constraint_names if econ is not None else ():
        panels.append(_margin_panel(data, namespace, econ, name))
    solve_times = solve_time_series(data, namespace)
    if solve_times:
        panels.append(_solve_panel(solve_times))
    return panels


def _margin_panel(data: BagData, namespace: str, econ: EconomicsSeries, name: str):
    lo, hi = econ.bounds[name]

    def margin(ax: Axes, ctx: UnitContext, t_end: float) -> None:
        spu = ctx.seconds_per_unit
        ax.plot(
            econ.t_s / spu,
            econ.margins[name],
            color="tab:purple",
            lw=1.2,
            label="steady state at the applied MVs",
        )
        if name in econ.measured_margins:
            t, m = econ.measured_margins[name]
            ax.plot(t / spu, m, color="tab:blue", lw=0.9, alpha=0.8, label="measured")
        steps = _rto_steps(data, namespace, f"margin.{name}", t_end, spu)
        if steps is not None:
            ax.step(*steps, where="post", ls="--", color="k", lw=1.0, label="RTO reported")
        ax.axhline(0.0, color="tab:red", ls=":", lw=1.0)
        ax.set_ylabel(f"margin {ctx.label(name)}")
        ax.set_title(
            f"{name} in [{lo:g}, {hi:g}]: distance to the nearest bound", fontsize=8, loc="left"
        )
        ax.legend(loc="best", fontsize=7)

    return margin
