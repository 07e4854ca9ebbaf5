"""KPIs, plots and regression comparison of recorded runs.

KPI definitions (times are the bag's sim-time stamps in s; units are the variables'):

- error ``e_k = y_k - r_k`` at each measurement, with ``r_k`` the setpoint in force then
  (zero-order hold: the last setpoint message stamped at or before ``t_k``); measurements
  before the first setpoint are not counted;
- ``iae``: integral of ``|e|`` over time by the trapezoid rule on the measurement times,
  units x s;
- ``final_mean_error`` and ``steady_state_std``: mean and standard deviation (ddof 0) of
  ``e`` over the final window, the last ``final_window`` counted samples (default: a tenth,
  at least one);
- ``max_abs_move``: the largest ``|u_k - u_{k-1}|`` between consecutive ``mv`` messages.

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
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from chem_apc.bags.reader import LEVEL_NAMES, BagData, BagError, NamedSeries, read_bag

PNG_NAME = "report.png"
KPIS_NAME = "kpis.json"
MARKDOWN_NAME = "report.md"


def topic_in(namespace: str, name: str) -> str:
    """Full topic name of ``name`` under ``namespace`` ('/cstr', 'cstr' or '')."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


# -- KPIs ------------------------------------------------------------------------------------


def _window(n: int, final_window: int | None) -> int:
    if final_window is None:
        return max(1, n // 10)
    if final_window < 1:
        raise BagError(f"final_window must be a number of samples >= 1, got {final_window}")
    return min(int(final_window), n)


def cv_kpis(
    measurements: NamedSeries, setpoints: NamedSeries, final_window: int | None = None
) -> dict[str, dict[str, float]]:
    """KPIs of every measured variable that has a setpoint (see the module docstring)."""
    held = setpoints.hold_at(measurements.t_s)
    out: dict[str, dict[str, float]] = {}
    for j, name in enumerate(setpoints.names):
        if name not in measurements.names:
            continue
        y = measurements.column(name)
        r = held[:, j]
        counted = ~np.isnan(r)
        t, e = measurements.t_s[counted], (y - r)[counted]
        if e.size == 0:
            continue
        w = _window(e.size, final_window)
        out[name] = {
            "iae": float(np.trapezoid(np.abs(e), t)) if e.size > 1 else 0.0,
            "final_mean_error": float(np.mean(e[-w:])),
            "steady_state_std": float(np.std(e[-w:])),
            "final_setpoint": float(r[counted][-1]),
            "samples": int(e.size),
            "final_window_samples": int(w),
        }
    return out


def mv_kpis(
    mv: NamedSeries, limits: Mapping[str, tuple[float, float]] | None = None
) -> dict[str, dict[str, Any]]:
    """Per MV: max |move| per step, min and max value, and samples outside ``limits``."""
    limits = limits or {}
    moves = np.abs(np.diff(mv.values, axis=0)) if len(mv) > 1 else np.zeros((0, len(mv.names)))
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(mv.names):
        u = mv.values[:, j]
        entry: dict[str, Any] = {
            "max_abs_move": float(moves[:, j].max()) if moves.shape[0] else 0.0,
            "min": float(u.min()) if u.size else math.nan,
            "max": float(u.max()) if u.size else math.nan,
        }
        if name in limits:
            lo, hi = limits[name]
            entry["outside_limits"] = int(np.sum((u < lo) | (u > hi)))
        out[name] = entry
    return out


def diagnostic_counts(data: BagData) -> dict[str, Any]:
    """Diagnostic statuses counted by level, overall and per status name."""
    by_level = dict.fromkeys(LEVEL_NAMES, 0)
    by_name: dict[str, dict[str, int]] = {}
    for rec in data.diagnostics:
        level = LEVEL_NAMES[rec.level] if 0 <= rec.level < len(LEVEL_NAMES) else str(rec.level)
        by_level[level] = by_level.get(level, 0) + 1
        per = by_name.setdefault(rec.name, {})
        per[level] = per.get(level, 0) + 1
    return {"by_level": by_level, "by_name": by_name}


def compute_kpis(
    data: BagData,
    namespace: str = "/cstr",
    final_window: int | None = None,
    mv_limits: Mapping[str, tuple[float, float]] | None = None,
) -> dict[str, Any]:
    """All KPIs of one unit of a bag, as a JSON-ready dict.

    Raises:
        BagError: the bag has no ``<namespace>/measurements`` series.
    """
    meas_topic = topic_in(namespace, "measurements")
    meas = data.get(meas_topic)
    if meas is None:
        raise BagError(
            f"{data.path}: no named series {meas_topic!r}; the bag's series are "
            f"{sorted(data.series)}: check the namespace"
        )
    sp = data.get(topic_in(namespace, "setpoints"))
    mv = data.get(topic_in(namespace, "mv"))
    return {
        "bag": str(data.path),
        "namespace": namespace,
        "steps": len(meas),
        "mv_messages": len(mv) if mv is not None else 0,
        "duration_s": float(meas.t_s[-1] - meas.t_s[0]) if len(meas) else 0.0,
        "iae_rule": "trapezoid",
        "cv": cv_kpis(meas, sp, final_window) if sp is not None else {},
        "mv": mv_kpis(mv, mv_limits) if mv is not None else {},
        "diagnostics": diagnostic_counts(data),
        "messages_left_out": sum(data.left_out.values()),
    }


# -- report ----------------------------------------------------------------------------------


@dataclass
class Report:
    """What :func:`write_report` wrote, and the KPIs."""

    png: Path
    kpis_json: Path
    markdown: Path
    kpis: dict[str, Any]


def _plot(
    data: BagData,
    namespace: str,
    title: str,
    mv_limits: Mapping[str, tuple[float, float]],
    path: Path,
) -> None:
    meas = data[topic_in(namespace, "measurements")]
    sp = data.get(topic_in(namespace, "setpoints"))
    mv = data.get(topic_in(namespace, "mv"))
    mv_names = mv.names if mv is not None else ()
    rows = max(1, len(meas.names) + len(mv_names))
    fig = Figure(figsize=(8.0, 1.9 * rows + 0.6))
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, 1, sharex=True, squeeze=False)[:, 0]
    for ax, name in zip(axes, meas.names):
        ax.plot(meas.t_s, meas.column(name), lw=1.2, label=name)
        if sp is not None and name in sp.names:
            t_sp, r = sp.t_s, sp.column(name)
            if len(meas) and meas.t_s[-1] > t_sp[-1]:  # hold the last setpoint to the end
                t_sp, r = np.append(t_sp, meas.t_s[-1]), np.append(r, r[-1])
            ax.step(t_sp, r, where="post", ls="--", color="k", lw=1.0, label=f"{name} setpoint")
        ax.set_ylabel(name)
        ax.legend(loc="best", fontsize=7)
    for ax, name in zip(axes[len(meas.names) :], mv_names):
        assert mv is not None
        ax.step(mv.t_s, mv.column(name), where="post", color="tab:green", lw=1.2, label=name)
        if name in mv_limits:
            for limit in mv_limits[name]:
                ax.axhline(limit, ls=":", color="tab:red", lw=1.0)
        ax.set_ylabel(name)
        ax.legend(loc="best", fontsize=7)
    axes[-1].set_xlabel("sim time [s]")
    fig.suptitle(title or str(data.path.name), fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _json_ready(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _json_ready(v) for k, v in value.items()}
    return value


def _fmt(value: float) -> str:
    return f"{value:.6g}"


def _markdown(kpis: dict[str, Any], title: str, problems: list[str]) -> str:
    intro = (
        f"Bag: `{kpis['bag']}`, namespace `{kpis['namespace']}`: {kpis['steps']} "
        f"steps over {_fmt(kpis['duration_s'])} s of sim time."
    )
    lines = [f"# {title or 'Run report'}", "", intro, "", f"![plot]({PNG_NAME})", ""]
    if kpis["cv"]:
        lines += [
            "| CV | IAE (trapezoid) [unit s] | final mean error | steady-state std |",
            "|---|---|---|---|",
        ]
        lines += [
            f"| {n} | {_fmt(k['iae'])} | {_fmt(k['final_mean_error'])} | "
            f"{_fmt(k['steady_state_std'])} |"
            for n, k in kpis["cv"].items()
        ]
        lines.append("")
    if kpis["mv"]:
        lines += ["| MV | max abs move per step | min | max |", "|---|---|---|---|"]
        lines += [
            f"| {n} | {_fmt(k['max_abs_move'])} | {_fmt(k['min'])} | {_fmt(k['max'])} |"
            for n, k in kpis["mv"].items()
        ]
        lines.append("")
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
        mv_limits: optional ``{mv name: (low, high)}`` drawn on the MV plots and checked.
        final_window: samples of the final window (default: a tenth of the run).
    """
    data = read_bag(bag_path)
    limits = dict(mv_limits or {})
    kpis = compute_kpis(data, namespace, final_window, limits)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    report = Report(out / PNG_NAME, out / KPIS_NAME, out / MARKDOWN_NAME, kpis)
    _plot(data, namespace, title, limits, report.png)
    report.kpis_json.write_text(json.dumps(_json_ready(kpis), indent=2, sort_keys=True) + "\n")
    report.markdown.write_text(_markdown(kpis, title, data.problems))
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
    message and every value except the fields that measure wall time (``*_ms``, named in
    :mod:`chem_apc.bags.regression`) and solver iterations. Topics in ``ignore_topics``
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
