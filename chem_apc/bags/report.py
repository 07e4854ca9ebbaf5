"""Reports an APC engineer reads, and the comparison of two recorded runs.

:func:`write_report` writes ``report.png`` (every CV with its setpoint and the controller's
reachable target, every MV with its limits, disturbance steps marked, units on every axis,
time in the model's unit; for a unit under an RTO the model's steady-state profit at the
applied MVs against the RTO's predicted optimum, and the margins of the model's operating
constraints; the solve time of every controller and the RTO over time),
``kpis.json`` and ``report.md`` (the KPI tables of
:mod:`chem_apc.bags.kpis`, a cut-short run marked as such) for one unit of a bag. The model
comes from the scenario YAML: given, or the copy the scenario runner stores in the bag.

Plots use matplotlib's Agg canvas directly, so no global backend is changed.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from chem_apc.bags.kpis import (
    UnitContext,
    compute_kpis,
    context_for,
    cv_kpis,
    diagnostic_counts,
    mv_kpis,
    topic_in,
)
from chem_apc.bags.reader import BagData, NamedSeries, read_bag
from chem_apc.bags.regression import IGNORED_FIELDS, is_wall_time_field
from chem_apc.bags.report_economics import economics_series
from chem_apc.bags.report_model_quality import model_quality_kpis, model_quality_lines
from chem_apc.bags.report_plot import report_figure

__all__ = [
    "Comparison",
    "Report",
    "compare_bags",
    "compute_kpis",
    "cv_kpis",
    "diagnostic_counts",
    "mv_kpis",
    "topic_in",
    "write_report",
]

PNG_NAME = "report.png"
KPIS_NAME = "kpis.json"
MARKDOWN_NAME = "report.md"


@dataclass
class Report:
    """What :func:`write_report` wrote, and the KPIs."""

    png: Path
    kpis_json: Path
    markdown: Path
    kpis: dict[str, Any]


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_json_ready(v) for v in value]
    return value


def _fmt(value: float | None) -> str:
    return "-" if value is None else f"{value:.6g}"


def _cv_table(kpis: dict, key: str, heading: str, ctx: UnitContext) -> list[str]:
    if not kpis[key]:
        return []
    tu = ctx.time_unit
    lines = [
        heading,
        "",
        f"| CV | IAE [CV unit x {tu}] | ISE [CV unit² x {tu}] | overshoot [%] "
        f"| settling time [{tu}] (band) | final mean error | steady-state std |",
        "|---|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {ctx.label(n)} | {_fmt(k['iae'])} | {_fmt(k['ise'])} | {_overshoot(k)} "
        f"| {_settling(k, ctx.units.get(n, ''))} | {_fmt(k['final_mean_error'])} "
        f"| {_fmt(k['steady_state_std'])} |"
        for n, k in kpis[key].items()
    ]
    if key == "cv":
        lines += [
            "",
            "Overshoot and settling: the response to the setpoint's last change, up to the "
            "next disturbance step; overshoot only where the CV reached the setpoint; the "
            "settling band is the larger of 5 % of the step and 3 x the plant's measurement "
            "noise std.",
        ]
    return [*lines, ""]


def _overshoot(k: dict) -> str:
    if k.get("reached") is False:
        return "- (setpoint not reached)"
    return _fmt(k.get("overshoot_pct"))


def _settling(k: dict, unit: str) -> str:
    band = k.get("settling_band")
    if band is None:
        return "-"
    within = f"(± {band:.3g} {unit})".replace(" )", ")")
    value = k.get("settling_time")
    return f"{_fmt(value)} {within}" if value is not None else f"not settled {within}"


def _mv_table(kpis: dict, ctx: UnitContext) -> list[str]:
    if not kpis["mv"]:
        return []
    lines = [
        "| MV | travel (from the MV in force before the first move) | max move per step "
        "| min | max | limits | samples outside |",
        "|---|---|---|---|---|---|---|",
    ]
    for n, k in kpis["mv"].items():
        limits = k.get("limits")
        shown = f"{_fmt(limits[0])} .. {_fmt(limits[1])}" if limits else "-"
        lines.append(
            f"| {ctx.label(n)} | {_fmt(k['travel'])} | {_fmt(k['max_abs_move'])} "
            f"| {_fmt(k['min'])} | {_fmt(k['max'])} | {shown} | {k.get('outside_limits', '-')} |"
        )
    return [*lines, ""]


def _controller_lines(kpis: dict) -> list[str]:
    c = kpis["controller"]
    if not c["statuses"]:
        return []
    times = c.get("solve_time_ms")
    solve = f"{_fmt(times['p50'])} / {_fmt(times['p99'])} / {_fmt(times['max'])}" if times else "-"
    lines = [
        "| controller | solve time p50 / p99 / max [ms] | fallbacks | holds | statuses |",
        "|---|---|---|---|---|",
        f"| {kpis['namespace']} | {solve} | {c['fallbacks']} | {c['holds']} | {c['statuses']} |",
        "",
    ]
    return lines


def _economics_lines(econ: dict | None, ctx: UnitContext) -> list[str]:
    if not econ:
        return []
    lines = [
        f"Economics, evaluated with the model `{ctx.model}` at each of the {econ['samples']} "
        "MV samples: its steady state at the applied MVs and the plant's disturbances, "
        f"then its profit rate and operating constraints there ({econ['unsolved']} samples "
        "without a steady state). Margin: distance to the nearest bound (negative: "
        "violated).",
        "",
    ]
    if "profit_mean" in econ:
        unit = f" {ctx.economics_unit}" if ctx.economics_unit else " (the model names no unit)"
        lines += [
            f"Steady-state profit rate [{ctx.economics_unit or '-'}]: time-weighted mean "
            f"{_fmt(econ['profit_mean'])}, last "
            f"{_fmt(econ['profit_last'])}; RTO's last predicted optimum "
            f"{_fmt(econ.get('rto_optimum_last'))}, gap {_fmt(econ.get('gap_to_rto_last'))}"
            f"{unit}.",
            "",
        ]
    lines += [
        "| constraint | kind | bounds | min margin | last margin | samples < 0 "
        "| min margin measured | samples < 0 measured |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for name, c in econ["constraints"].items():
        lo, hi = c["bounds"]
        lines.append(
            f"| {ctx.label(name)} | {econ['constraint_kinds'][name]} | {_fmt(lo)} .. {_fmt(hi)} "
            f"| {_fmt(c['min_margin'])} | {_fmt(c['last_margin'])} | {c['samples_violated']} "
            f"| {_fmt(c.get('min_margin_measured'))} "
            f"| {c.get('samples_violated_measured', '-')} |"
        )
    return [*lines, ""]


def _end_lines(end: dict, ctx: UnitContext) -> list[str]:
    """The end state table: last value, final-window mean, min and max of each variable."""
    if not end:
        return []
    lines = [
        "End state (final mean: over the final window; targets: the controller's last "
        "steady-state target):",
        "",
        "| variable | last | final mean | min | max | controller's target |",
        "|---|---|---|---|---|---|",
    ]
    targets = {**end.get("y_target", {}), **end.get("u_target", {})}
    for key in ("measurements", "mv"):
        for name, v in end.get(key, {}).items():
            kind = " (MV)" if key == "mv" else ""
            lines.append(
                f"| {ctx.label(name)}{kind} | {_fmt(v['last'])} | {_fmt(v['final_mean'])} "
                f"| {_fmt(v['min'])} | {_fmt(v['max'])} | {_fmt(targets.get(name))} |"
            )
    return [*lines, ""]


def _solve_time_lines(times: dict) -> list[str]:
    if not times:
        return []
    lines = ["| solver | solves | solve time p50 / p99 / max [ms] |", "|---|---|---|"]
    lines += [
        f"| {name} | {t['n']} | {_fmt(t['p50'])} / {_fmt(t['p99'])} / {_fmt(t['max'])} |"
        for name, t in times.items()
    ]
    return [*lines, ""]


def _status_label(status: str) -> str:
    """'CUT SHORT', 'CONTROL FAILED', ...: the kind of a run status that is not complete."""
    from chem_apc.bags.writer import run_status_kind

    kind = run_status_kind(status)
    return (kind if kind not in ("", "unknown") else "not complete").upper()


def _markdown(kpis: dict[str, Any], title: str, problems: list[str], ctx: UnitContext) -> str:
    lines = [f"# {title or 'Run report'}", ""]
    if kpis["cut_short"]:
        label = _status_label(kpis["run_status"]).capitalize()
        lines += [f"**{label}**: {kpis['run_status']}. The KPIs cover the recorded part.", ""]
    lines += [
        f"Bag: `{kpis['bag']}`, namespace `{kpis['namespace']}`, model "
        f"`{kpis['model'] or 'unknown'}`: {kpis['steps']} steps over "
        f"{_fmt(kpis['duration'])} {ctx.time_unit} of sim time; run status: "
        f"{kpis['run_status']}." + (f" ({ctx.note})" if ctx.note else ""),
        "",
        f"![plot]({PNG_NAME})",
        "",
    ]
    lines += _cv_table(kpis, "cv", f"Against the setpoint (`{kpis['reference_topic']}`):", ctx)
    lines += _cv_table(kpis, "cv_vs_target", "Against the controller's reachable target:", ctx)
    outside = {n: c for n, c in kpis["cv_outside_limits"].items() if c}
    if kpis["cv_outside_limits"]:
        lines += [f"CV samples outside the model's bounds: {outside or 'none'}.", ""]
    lines += _mv_table(kpis, ctx)
    lines += _controller_lines(kpis)
    if kpis["profit"]:
        p = kpis["profit"]
        lines += [
            f"RTO predicted profit (`{p['topic']}`, one message per execution) "
            f"[{ctx.economics_unit or '-'}]: mean {_fmt(p['mean'])}, last {_fmt(p['last'])}.",
            "",
        ]
    lines += _economics_lines(kpis.get("economics"), ctx)
    lines += model_quality_lines(kpis.get("model_quality"))
    lines += _solve_time_lines(kpis.get("solve_times") or {})
    for step in kpis["disturbance_steps"]:
        lines.append(
            f"- disturbance {ctx.label(step['name'])}: {_fmt(step['from'])} -> "
            f"{_fmt(step['to'])} at t = {_fmt(step['t'])} {ctx.time_unit}"
        )
    if kpis["disturbance_steps"]:
        lines.append("")
    lines += _end_lines(kpis.get("end_state") or {}, ctx)
    counts = ", ".join(f"{lvl} {n}" for lvl, n in kpis["diagnostics"]["by_level"].items())
    lines += [f"Diagnostics by level: {counts}.", ""]
    if problems:
        lines += [f"Messages left out ({kpis['messages_left_out']}):", ""]
        lines += [f"- {p}" for p in problems[:20]] + [""]
    return "\n".join(lines)


def write_report(
    bag_path: str | Path,
    out_dir: str | Path,
    namespace: str = "/cstr",
    title: str = "",
    mv_limits: Mapping[str, tuple[float, float]] | None = None,
    final_window: int | None = None,
    scenario: str | Path | None = None,
) -> Report:
    """Write ``report.png``, ``kpis.json`` and ``report.md`` for one unit of a bag.

    Args:
        bag_path: the bag (directory or storage file).
        out_dir: created if missing; existing report files in it are replaced.
        namespace: the unit's namespace, e.g. '/cstr'.
        title: heading of the plot and the summary.
        mv_limits: ``{mv name: (low, high)}`` drawn on the MV plots and checked; by
            default the model's bounds, narrowed by the controller's ``mv_lower/upper``.
        final_window: samples of the final window (default: a tenth of the run).
        scenario: the scenario YAML (units, limits, time unit); default: the copy the
            scenario runner keeps in the bag.
    """
    data = read_bag(bag_path)
    ctx = context_for(data, namespace, scenario)
    limits = {**ctx.mv_limits, **dict(mv_limits or {})}
    econ = economics_series(data, namespace, ctx)
    kpis = compute_kpis(data, namespace, final_window, limits, ctx, econ)
    kpis["model_quality"] = model_quality_kpis(data, namespace)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out / PNG_NAME, out / KPIS_NAME, out / MARKDOWN_NAME, kpis)
    fig = report_figure(data, namespace, title, ctx, limits, econ)
    fig.savefig(report.png, dpi=100)
    report.kpis_json.write_text(json.dumps(_json_ready(kpis), indent=2, sort_keys=True) + "\n")
    report.markdown.write_text(_markdown(kpis, title, data.problems, ctx))
    return report


# -- regression comparison -------------------------------------------------------------------


@dataclass
class Comparison:
    """Result of :func:`compare_bags`.

    Attributes:
        passed: same topics, counts, names and stamps, and all values within tolerance.
        problems: every difference that made it fail.
        max_abs_diff: ``{topic: {variable: max |a - b|}}`` for series and predictions
            (inf where only one side is NaN).
    """

    passed: bool
    problems: list[str] = field(default_factory=list)
    max_abs_diff: dict[str, dict[str, float]] = field(default_factory=dict)

    def summary(self) -> str:
        head = "bags match" if self.passed else f"bags differ ({len(self.problems)} problems)"
        return "\n".join([head, *self.problems])


def _abs_diff(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    both_nan = np.isnan(a) & np.isnan(b)
    diff = np.abs(a - b)
    diff[both_nan] = 0.0
    diff[np.isnan(diff)] = np.inf
    return diff


def _compare_values(
    topic: str,
    names: tuple[str, ...],
    a: np.ndarray,
    b: np.ndarray,
    rtol: float,
    atol: float,
    result: Comparison,
) -> None:
    """a, b: (..., len(names)) arrays of the same shape."""
    if not names:
        result.max_abs_diff[topic] = {}
        return
    diff = _abs_diff(a, b).reshape(-1, len(names))
    worst = diff.max(axis=0) if diff.shape[0] else np.zeros(len(names))
    result.max_abs_diff[topic] = {n: float(d) for n, d in zip(names, worst)}
    bad = ~np.isclose(a, b, rtol=rtol, atol=atol, equal_nan=True).reshape(-1, len(names))
    for j in np.flatnonzero(bad.any(axis=0)):
        if is_wall_time_field(names[j]) or names[j] in IGNORED_FIELDS:
            continue  # wall time and solver effort differ between equal runs
        result.problems.append(
            f"{topic}: {names[j]} differs by up to {worst[j]:.6g} "
            f"(rtol {rtol:g}, atol {atol:g}) in {int(bad[:, j].sum())} "
            "samples"
        )


def _compare_series(
    topic: str, a: NamedSeries, b: NamedSeries, rtol: float, atol: float, result: Comparison
) -> None:
    if a.names != b.names:
        result.problems.append(f"{topic}: names {list(a.names)} vs {list(b.names)}")
    elif len(a) != len(b):
        result.problems.append(f"{topic}: {len(a)} vs {len(b)} samples")
    else:
        if not np.array_equal(a.t_ns, b.t_ns):
            shift = int(np.max(np.abs(a.t_ns - b.t_ns)))
            result.problems.append(f"{topic}: stamps differ by up to {shift} ns")
        _compare_values(topic, a.names, a.values, b.values, rtol, atol, result)


def _compare_predictions(
    topic: str, a: BagData, b: BagData, rtol: float, atol: float, result: Comparison
) -> None:
    pa, pb = a.predictions[topic], b.predictions[topic]
    if len(pa) != len(pb):
        result.problems.append(f"{topic}: {len(pa)} vs {len(pb)} predictions")
        return
    if not pa:
        return
    same = all(
        x.names == y.names and x.values.shape == y.values.shape and x.t_s == y.t_s
        for x, y in zip(pa, pb)
    )
    if not same:
        result.problems.append(f"{topic}: prediction stamps, names or shapes differ")
        return
    va = np.concatenate([x.values for x in pa])
    vb = np.concatenate([y.values for y in pb])
    _compare_values(topic, pa[0].names, va, vb, rtol, atol, result)


def _kind(data: BagData, topic: str) -> str:
    if topic in data.series:
        return "named series"
    return "predictions" if topic in data.predictions else "other messages"


def _compare_diagnostics(a: BagData, b: BagData, result: Comparison) -> None:
    """Every status of ``a`` against ``b``'s, in bag order: same stamp and name, then the
    fields (:func:`chem_apc.bags.regression.compare_status`: wall-time fields skipped)."""
    from chem_apc.bags.regression import RegressionResult, compare_status

    def order(records):
        return sorted(records, key=lambda r: (r.t_s, r.name))

    da, db = order(a.diagnostics), order(b.diagnostics)
    if len(da) != len(db):
        result.problems.append(f"/diagnostics: {len(da)} vs {len(db)} statuses")
        return
    fields = RegressionResult()
    for x, y in zip(da, db):
        where = f"/diagnostics {x.name} at t={x.t_s:g} s"
        if (x.t_s, x.name) != (y.t_s, y.name):
            result.problems.append(f"{where}: the reference has {y.name} at t={y.t_s:g} s")
            return
        compare_status(where, y, x, fields)
    result.problems += fields.problems


def compare_bags(
    a: str | Path,
    b: str | Path,
    rtol: float = 1e-6,
    atol: float = 1e-9,
    ignore_topics: Iterable[str] = (),
) -> Comparison:
    """Compare bag ``a`` with reference bag ``b`` (the determinism check of two runs).

    Topics (name and type), message counts, names and stamps must be identical; values of
    named series, predictions and the clock must agree within ``|a-b| <= atol + rtol*|b|``
    (NaN equals NaN). Diagnostics are compared status by status: stamp, name, level,
    message and every value except the fields that measure wall time (``*_ms``,
    ``solve_time_s``, named in :mod:`chem_apc.bags.regression`) and solver iterations,
    in diagnostics and named series alike. Topics in ``ignore_topics``
    are skipped entirely.
    """
    da, db = read_bag(a), read_bag(b)
    ignore = set(ignore_topics)
    result = Comparison(passed=True)
    ta = {t: s for t, s in da.topics.items() if t not in ignore}
    tb = {t: s for t, s in db.topics.items() if t not in ignore}
    for topic in sorted(set(ta) | set(tb)):
        sa, sb = ta.get(topic), tb.get(topic)
        if sa is None or sb is None:
            result.problems.append(f"{topic}: only in {'b' if sa is None else 'a'}")
        elif sa.msgtype != sb.msgtype or sa.count != sb.count:
            result.problems.append(
                f"{topic}: {sa.msgtype} x {sa.count} vs {sb.msgtype} x {sb.count}"
            )
        elif topic in da.series and topic in db.series:
            _compare_series(topic, da.series[topic], db.series[topic], rtol, atol, result)
        elif topic in da.predictions and topic in db.predictions:
            _compare_predictions(topic, da, db, rtol, atol, result)
        elif _kind(da, topic) != _kind(db, topic):
            result.problems.append(f"{topic}: {_kind(da, topic)} in a, {_kind(db, topic)} in b")
    if (
        da.clock is not None
        and db.clock is not None
        and not {"/clock"} & ignore
        and len(da.clock) == len(db.clock)
    ):
        _compare_series("/clock", da.clock, db.clock, rtol, atol, result)
    if "/diagnostics" not in ignore:
        _compare_diagnostics(da, db, result)
    result.passed = not result.problems
    return result
