"""KPIs of one unit of a recorded run, and what the report knows about the unit.

Definitions (t in the report's time unit: the model's, e.g. min, or s without a model):

- error ``e_k = y_k - r_k`` at each measurement, ``r_k`` the reference in force then (zero-
  order hold of its last message at or before ``t_k``); samples before the first reference
  are not counted. References: the setpoint (``setpoints`` or the first
  ``targets/*`` topic) and the controller's reachable target (``y_target`` of its
  ``/diagnostics``: where a setpoint cannot be reached, the best steady state it steers to);
- ``iae`` = trapezoid integral of ``|e|`` [unit x time unit]; ``ise`` of ``e^2``;
- ``final_mean_error``, ``steady_state_std``: mean and std (ddof 0) of ``e`` over the final
  window (the last ``final_window`` counted samples; default a tenth, at least one);
- the step response to the last change of the reference (or its first sample), up to the
  next disturbance step the plant reports (after it the response is a load response), with
  step size ``s = r_after - y_then``: ``overshoot_pct`` = largest excursion beyond
  ``r_after`` in the direction of ``s``, in % of ``|s|``, only when the CV reached the
  setpoint (crossed it) in that window, else ``None`` with ``reached`` False (an offset is
  not an overshoot); ``settling_band`` = the larger of ``SETTLING_BAND`` x ``|s|`` and
  ``NOISE_BANDS`` x the noise std the scenario gives the plant (measurement noise, or the
  process noise of the state of the same name) (a band inside
  the noise measures the noise); ``settling_time`` = time until ``|e|`` stays within the
  band to the end of the window (``None``: not settled, or ``|s|`` is 0);
- ``outside_limits``: samples outside the model's bounds (CVs) or the MV limits;
- ``travel``: sum of ``|u_k - u_{k-1}|``; ``max_abs_move``: its largest term; ``u_{-1}``
  is the MV in force before the first move (the first ``mv_applied`` sample at or before
  it), so the first move counts;
- controller: solve time p50/p99/max [ms] of its diagnostics, fallbacks (``fallback_*``),
  holds (``not_solved``);
- ``profit``: mean and last value of a ``profit`` column on a ``*economics`` topic (the
  RTO's predicted optimum, published at each RTO execution);
- ``economics`` (:mod:`chem_apc.bags.report_economics`; for a unit with such a topic,
  i.e. under an RTO, whose model has economics or steady-state constraints): at each
  recorded MV sample ``u_k`` (the ``mv_applied`` topic, else ``mv``) and the plant's
  reported disturbances ``d_k`` (the model's nominal ones when the plant reports none), the
  model's steady state ``x_k`` with ``f(x_k, u_k, d_k) = 0``; then ``profit(x_k, u_k, d_k)``
  [the model's profit unit], the steady-state profit rate the MVs in force lead to, and
  each steady-state constraint ``g(x_k, u_k, d_k)`` of the model. A margin is the distance
  to the nearest finite bound, ``min(g - lower, upper - g)`` (negative: violated); where
  the constraint names a measured output, it is also taken on the measurement itself; MV
  margins are the applied MVs' distance to the MV limits. The KPIs: time-weighted mean
  (trapezoid) and last profit, the RTO's last predicted optimum and the gap to it, and per
  constraint the smallest and last margin and the samples below zero;
- ``solve_times``: per diagnostics status name, p50/p99/max of ``solve_time_ms`` [ms];
- ``end_state``: per measured variable and MV its last value, the mean over the final
  window, its min and max over the run; the controller's last steady-state targets
  (``u_target``, ``y_target`` of its diagnostics). The docs quote end values from here.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from chem_apc.bags.reader import LEVEL_NAMES, BagData, BagError, NamedSeries

SETTLING_BAND = 0.05
"""Settling band, as a fraction of the step size."""
NOISE_BANDS = 3.0
"""The settling band is at least this many measurement-noise standard deviations."""
SCENARIO_KEY = "chem_apc.scenario"
"""custom_data key: the scenario YAML the runner ran (the report finds the model there)."""
FALLBACK_STATUSES = ("fallback_shifted", "fallback_hold")
HOLD_STATUSES = ("not_solved",)
REFERENCE_TOPICS = ("setpoints", "targets/operator", "targets/schedule", "targets/rto")


def topic_in(namespace: str, name: str) -> str:
    """Full topic name of ``name`` under ``namespace`` ('/cstr', 'cstr' or '')."""
    ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
    return f"{ns}/{name}"


@dataclass
class UnitContext:
    """What the report knows about a unit beyond its bag (from the scenario's model).

    Attributes:
        time_unit, seconds_per_unit: the time axis of plots and KPIs.
        units: variable name -> engineering unit.
        mv_limits, cv_limits: name -> (low, high).
        model: the model's name ('' when unknown); note: why it is unknown.
    """

    time_unit: str = "s"
    seconds_per_unit: float = 1.0
    units: dict[str, str] = field(default_factory=dict)
    mv_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    cv_limits: dict[str, tuple[float, float]] = field(default_factory=dict)
    disturbance_names: tuple[str, ...] = ()
    model: str = ""
    note: str = ""
    cv_names: tuple[str, ...] = ()
    """The controller's CVs (its ``cv_names``, else the model's outputs)."""
    deviation: frozenset[str] = frozenset()
    """Variables the model declares as deviations from an operating point."""
    economics_unit: str = ""
    noise_std: dict[str, float] = field(default_factory=dict)
    """Measurement noise std of the plant per output (the scenario's), 0 where none."""
    process_model: Any = None
    """The model object itself (for its economics), ``None`` when unknown."""

    def label(self, name: str) -> str:
        """``name [unit]``, with ``deviation`` where the model declares one."""
        unit = self.units.get(name)
        text = f"{name} [{unit}]" if unit else name
        return f"{text}, deviation" if name in self.deviation else text


def _block(doc: Mapping, namespace: str, node: str) -> dict:
    for key, value in doc.items():
        ns, _, name = str(key).rpartition("/")
        if name == node and ("/" + ns.strip("/")) == ("/" + namespace.strip("/")):
            return dict((value or {}).get("ros__parameters", {}) or {})
    return {}


def _model_block(doc: Mapping, namespace: str) -> dict:
    """The block of the node whose model describes the unit's topics: the plant's, else
    the controller's (a plant in a sub-namespace under a regulatory layer), else any."""
    nodes = [str(key).rpartition("/")[2] for key in doc]
    preferred = ["plant_sim_node", "mpc_node", "rl_policy_node", "rto_node"]
    for node in preferred + [n for n in nodes if n not in preferred]:
        block = _block(doc, namespace, node)
        if "model" in block or "model_file" in block:
            return block
    raise BagError(f"the scenario has no node naming a model in {namespace!r}")


def _noise_std(model: Any, plant: Mapping) -> dict[str, float]:
    """Per output, the larger of the plant's measurement noise std and the process noise std
    of the state of the same name (the scenario's ``measurement_noise_std``,
    ``process_noise_std``)."""
    meas = list(plant.get("measurement_noise_std") or [])
    proc = dict(zip(model.state_names, plant.get("process_noise_std") or []))
    out = {}
    for i, name in enumerate(model.output_names):
        out[name] = max(float(meas[i]) if i < len(meas) else 0.0, float(proc.get(name, 0.0)))
    return out


def context_for(data: BagData, namespace: str, scenario: str | Path | None = None) -> UnitContext:
    """The unit's model context from ``scenario`` (a YAML file) or the bag's own copy."""
    text = Path(scenario).read_text() if scenario is not None else data.custom.get(SCENARIO_KEY)
    if not text:
        return UnitContext(note="no scenario: time in s, no units or limits")
    try:
        doc = yaml.safe_load(text) or {}
        plant = _model_block(doc, namespace)
        from chem_apc.models.registry import create_model

        overrides = {
            k[len("model_parameters.") :]: v
            for k, v in plant.items()
            if k.startswith("model_parameters.")
        }
        model = create_model(
            plant.get("model", ""),
            overrides,
            plant.get("model_module", ""),
            plant.get("model_file", ""),
        )
    except Exception as exc:  # noqa: BLE001 - a report never fails over its decoration
        return UnitContext(note=f"model unknown ({type(exc).__name__}: {exc})")
    ctx = UnitContext(model.time_unit, float(model.seconds_per_time_unit), model=model.name)
    ctx.process_model = model
    for var in (*model.inputs, *model.outputs, *model.disturbances, *model.states):
        ctx.units.setdefault(var.name, var.unit)
    ctx.mv_limits = {v.name: (v.lower, v.upper) for v in model.inputs}
    ctx.cv_limits = {v.name: (v.lower, v.upper) for v in model.outputs}
    ctx.disturbance_names = model.disturbance_names
    ctx.deviation = frozenset(
        v.name
        for v in (*model.inputs, *model.outputs, *model.disturbances, *model.states)
        if getattr(v, "deviation", False)
    )
    ctx.economics_unit = getattr(model, "economics_unit", "")
    ctx.noise_std = _noise_std(model, plant)
    controller = _block(doc, namespace, "mpc_node") or _block(doc, namespace, "rl_policy_node")
    if controller:
        ctx.cv_names = tuple(controller.get("cv_names") or model.output_names)
    for i, name in enumerate(model.input_names):
        lo, hi = ctx.mv_limits[name]
        lower, upper = controller.get("mv_lower") or [], controller.get("mv_upper") or []
        ctx.mv_limits[name] = (
            float(lower[i]) if len(lower) > i else lo,
            float(upper[i]) if len(upper) > i else hi,
        )
    return ctx


# -- series derived from the bag ---------------------------------------------------------------


def controller_records(data: BagData, namespace: str) -> list:
    """The unit's controller statuses: those that carry ``y_target`` (an RTO's do not)."""
    prefix = topic_in(namespace, "")
    return [
        r
        for r in data.diagnostics
        if r.name.startswith(prefix) and "status" in r.values and "y_target" in r.values
    ]


def _floats(text: str) -> list[float] | None:
    try:
        return [float(x) for x in text.split(",")] if text else None
    except ValueError:
        return None


def disturbance_steps(
    data: BagData, namespace: str, names: tuple[str, ...]
) -> list[tuple[float, str, float, float]]:
    """(t_s, name, before, after) of each change of a disturbance the plant reports."""
    prefix = topic_in(namespace, "")
    steps, last = [], None
    for rec in data.diagnostics:
        if not (rec.name.startswith(prefix) and rec.name.endswith(": plant")):
            continue
        values = _floats(rec.values.get("disturbances", ""))
        if values is None:
            continue
        if last is not None and len(values) == len(last):
            for j, (a, b) in enumerate(zip(last, values)):
                if a != b:
                    name = names[j] if j < len(names) else f"d{j}"
                    steps.append((rec.t_s, name, a, b))
        last = values
    return steps


# -- KPIs --------------------------------------------------------------------------------------


def _window(n: int, final_window: int | None) -> int:
    if final_window is None:
        return max(1, n // 10)
    if final_window < 1:
        raise BagError(f"final_window must be a number of samples >= 1, got {final_window}")
    return min(int(final_window), n)


def _step_response(
    t: np.ndarray, y: np.ndarray, r: np.ndarray, t_stop: float, noise_std: float
) -> dict[str, Any]:
    """Overshoot and settling after the reference's last change, up to ``t_stop``."""
    changes = np.flatnonzero(np.diff(r) != 0) + 1
    k0 = int(changes[-1]) if changes.size else 0
    step = float(r[k0] - y[k0])
    if step == 0.0 or not math.isfinite(step):
        return {**_NO_STEP, "step_size": step}
    end = k0 + int(np.sum(t[k0:] < t_stop)) if t_stop > t[k0] else t.size
    e = (y[k0:end] - r[k0:end]) * math.copysign(1.0, step)
    band = max(SETTLING_BAND * abs(step), NOISE_BANDS * noise_std)
    reached = bool(np.any(e >= 0.0))
    overshoot = max(0.0, float(np.max(e))) / abs(step) * 100.0 if reached else None
    outside = np.flatnonzero(np.abs(e) > band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] + 1 < e.size:
        settling = float(t[k0 + outside[-1] + 1] - t[k0])
    else:
        settling = None
    return {
        "overshoot_pct": overshoot,
        "reached": reached,
        "settling_time": settling,
        "settling_band": band,
        "step_size": step,
        "step_window": [float(t[k0]), float(t[end - 1])],
    }


_NO_STEP = {
    "overshoot_pct": None,
    "reached": None,
    "settling_time": None,
    "settling_band": None,
    "step_size": None,
    "step_window": None,
}


def cv_kpis(
    measurements: NamedSeries,
    reference: NamedSeries,
    final_window: int | None = None,
    seconds_per_unit: float = 1.0,
    step_metrics: bool = True,
    disturbance_times: Sequence[float] = (),
    noise_std: Mapping[str, float] | None = None,
) -> dict[str, dict[str, Any]]:
    """KPIs of every measured variable that has a reference (see the module docstring).

    ``step_metrics``: overshoot and settling time after the reference's last change (off
    for a reachable target, which moves with every estimate); ``disturbance_times`` [s]
    end their window; ``noise_std``: the plant's measurement noise std per CV."""
    noise_std = noise_std or {}
    held = reference.hold_at(measurements.t_s)
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(reference.names):
        if name not in measurements.names:
            continue
        y, r = measurements.column(name), held[:, j]
        counted = ~np.isnan(r)
        t = measurements.t_s[counted] / seconds_per_unit
        e, y, r = (y - r)[counted], y[counted], r[counted]
        if e.size == 0:
            continue
        w = _window(e.size, final_window)
        out[name] = {
            "iae": float(np.trapezoid(np.abs(e), t)) if e.size > 1 else 0.0,
            "ise": float(np.trapezoid(e**2, t)) if e.size > 1 else 0.0,
            "final_mean_error": float(np.mean(e[-w:])),
            "steady_state_std": float(np.std(e[-w:])),
            "final_reference": float(r[-1]),
            "samples": int(e.size),
            "final_window_samples": int(w),
            **(
                _step_response(
                    t,
                    y,
                    r,
                    _next_after(disturbance_times, t, seconds_per_unit),
                    noise_std.get(name, 0.0),
                )
                if step_metrics
                else _NO_STEP
            ),
        }
    return out


def _next_after(times_s: Sequence[float], t: np.ndarray, spu: float) -> float:
    """The first of ``times_s`` [s] after the reference's last change, in the time unit
    (inf without one)."""
    later = [ts / spu for ts in times_s if t.size and ts / spu > t[0]]
    return min(later) if later else math.inf


def _outside(values: np.ndarray, limits: tuple[float, float]) -> int:
    lo, hi = limits
    return int(np.sum((values < lo) | (values > hi)))


def mv_kpis(
    mv: NamedSeries,
    limits: Mapping[str, tuple[float, float]] | None = None,
    applied: NamedSeries | None = None,
) -> dict[str, dict[str, Any]]:
    """Per MV: travel, max |move| per step, min, max, and samples outside ``limits``;
    ``applied`` (the plant's ``mv_applied``): its first sample at or before the first move
    is the MV in force before it, so the first move is counted."""
    limits = limits or {}
    values = mv.values
    if applied is not None and applied.names == mv.names and len(applied) and len(mv):
        if applied.t_ns[0] <= mv.t_ns[0]:
            values = np.vstack([applied.values[:1], values])
    moves = np.abs(np.diff(values, axis=0)) if len(values) > 1 else np.zeros((0, len(mv.names)))
    out: dict[str, dict[str, Any]] = {}
    for j, name in enumerate(mv.names):
        u = mv.values[:, j]
        entry: dict[str, Any] = {
            "travel": float(moves[:, j].sum()) if moves.shape[0] else 0.0,
            "max_abs_move": float(moves[:, j].max()) if moves.shape[0] else 0.0,
            "min": float(u.min()) if u.size else math.nan,
            "max": float(u.max()) if u.size else math.nan,
        }
        if name in limits:
            entry["limits"] = [float(limits[name][0]), float(limits[name][1])]
            entry["outside_limits"] = _outside(u, limits[name])
        out[name] = entry
    return out


def controller_kpis(data: BagData, namespace: str) -> dict[str, Any]:
    """Solve times, fallbacks and holds of the unit's controller."""
    records = controller_records(data, namespace)
    times = [
        float(r.values["solve_time_ms"])
        for r in records
        if _floats(r.values.get("solve_time_ms", "")) is not None
        and r.values.get("status") not in HOLD_STATUSES
    ]
    statuses = [r.values.get("status", "") for r in records]
    out: dict[str, Any] = {
        "statuses": len(records),
        "fallbacks": sum(s in FALLBACK_STATUSES for s in statuses),
        "holds": sum(s in HOLD_STATUSES for s in statuses),
    }
    if times:
        p50, p99 = np.percentile(times, [50, 99])
        out["solve_time_ms"] = {"p50": float(p50), "p99": float(p99), "max": float(max(times))}
    return out


def profit_kpis(data: BagData, namespace: str) -> dict[str, float] | None:
    """Mean and last profit of an economics topic of the unit, if the run has one."""
    for topic, series in sorted(data.series.items()):
        if topic.startswith(topic_in(namespace, "")) and topic.endswith("economics"):
            if "profit" in series.names and len(series):
                profit = series.column("profit")
                return {"topic": topic, "mean": float(np.mean(profit)), "last": float(profit[-1])}
    return None


def solve_time_series(data: BagData, namespace: str) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Per status name of the unit: (t_s, solve_time_ms) of every status that has one
    (holds, which solve nothing, are left out)."""
    prefix = topic_in(namespace, "")
    out: dict[str, tuple[list, list]] = {}
    for rec in data.diagnostics:
        if not rec.name.startswith(prefix) or rec.values.get("status") in HOLD_STATUSES:
            continue
        value = _floats(rec.values.get("solve_time_ms", ""))
        if value is not None and len(value) == 1 and math.isfinite(value[0]):
            t, v = out.setdefault(rec.name, ([], []))
            t.append(rec.t_s)
            v.append(value[0])
    return {n: (np.asarray(t), np.asarray(v)) for n, (t, v) in out.items()}


def solve_time_kpis(series: Mapping[str, tuple[np.ndarray, np.ndarray]]) -> dict[str, Any]:
    """p50/p99/max [ms] and count per status name of :func:`solve_time_series`."""
    out = {}
    for name, (_, v) in series.items():
        p50, p99 = np.percentile(v, [50, 99])
        out[name] = {"p50": float(p50), "p99": float(p99), "max": float(v.max()), "n": len(v)}
    return out


def _economics_kpis(economics: Any, rto: dict[str, Any] | None) -> dict[str, Any] | None:
    from chem_apc.bags.report_economics import economics_kpis

    return economics_kpis(economics, rto)


def _end(series: NamedSeries, w: int) -> dict[str, dict[str, float]]:
    return {
        name: {
            "last": float(series.values[-1, j]),
            "final_mean": float(np.mean(series.values[-w:, j])),
            "min": float(np.min(series.values[:, j])),
            "max": float(np.max(series.values[:, j])),
        }
        for j, name in enumerate(series.names)
    }


def end_state(
    data: BagData, namespace: str, final_window: int | None, ctx: UnitContext
) -> dict[str, Any]:
    """Last values, final-window means, extremes, and the controller's last targets."""
    out: dict[str, Any] = {}
    for key in ("measurements", "mv"):
        series = data.get(topic_in(namespace, key))
        if series is not None and len(series):
            out[key] = _end(series, _window(len(series), final_window))
    records = controller_records(data, namespace)
    mv = data.get(topic_in(namespace, "mv"))
    if records and mv is not None:
        u_target = _floats(records[-1].values.get("u_target", ""))
        if u_target is not None and len(u_target) == len(mv.names):
            out["u_target"] = dict(zip(mv.names, u_target))
        y_target = _floats(records[-1].values.get("y_target", ""))
        names = ctx.cv_names
        if y_target is not None and len(y_target) == len(names):
            out["y_target"] = dict(zip(names, y_target))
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
    context: UnitContext | None = None,
    economics: Any = None,
) -> dict[str, Any]:
    """All KPIs of one unit of a bag, as a JSON-ready dict (``economics``: the unit's
    :func:`chem_apc.bags.report_economics.economics_series` when the caller has it;
    evaluated here otherwise).

    Raises:
        BagError: the bag has no ``<namespace>/measurements`` series.
    """
    ctx = context or UnitContext()
    meas_topic = topic_in(namespace, "measurements")
    meas = data.get(meas_topic)
    if meas is None:
        raise BagError(
            f"{data.path}: no named series {meas_topic!r}; the bag's series are "
            f"{sorted(data.series)}: check the namespace"
        )
    from chem_apc.bags import references  # imports this module

    ref = references.setpoint_reference(data, namespace, ctx)
    sp = ref.series if ref is not None else None
    mv = data.get(topic_in(namespace, "mv"))
    target = references.reachable_target(data, namespace, ctx)
    steps = disturbance_steps(data, namespace, ctx.disturbance_names)
    limits = {**ctx.mv_limits, **dict(mv_limits or {})}
    spu = ctx.seconds_per_unit
    if economics is None:
        from chem_apc.bags.report_economics import economics_series  # imports this module

        economics = economics_series(data, namespace, ctx)
    return {
        "bag": str(data.path),
        "namespace": namespace,
        "run_status": data.run_status or "not recorded",
        "cut_short": data.cut_short,
        "model": ctx.model,
        "time_unit": ctx.time_unit,
        "units": {
            n: ctx.units[n] for n in (*meas.names, *(mv.names if mv else ())) if n in ctx.units
        },
        "steps": len(meas),
        "mv_messages": len(mv) if mv is not None else 0,
        "duration_s": float(meas.t_s[-1] - meas.t_s[0]) if len(meas) else 0.0,
        "duration": float(meas.t_s[-1] - meas.t_s[0]) / spu if len(meas) else 0.0,
        "iae_rule": "trapezoid",
        "reference_topic": ref.source if ref is not None else None,
        "cv": (
            cv_kpis(meas, sp, final_window, spu, True, [s[0] for s in steps], ctx.noise_std)
            if sp is not None
            else {}
        ),
        "cv_vs_target": (
            cv_kpis(meas, target, final_window, spu, step_metrics=False)
            if target is not None
            else {}
        ),
        "cv_outside_limits": {
            n: _outside(meas.column(n), ctx.cv_limits[n]) for n in meas.names if n in ctx.cv_limits
        },
        "mv": mv_kpis(mv, limits, data.get(topic_in(namespace, "mv_applied")))
        if mv is not None
        else {},
        "controller": controller_kpis(data, namespace),
        "profit": profit_kpis(data, namespace),
        "economics": _economics_kpis(economics, profit_kpis(data, namespace)),
        "solve_times": solve_time_kpis(solve_time_series(data, namespace)),
        "disturbance_steps": [
            {"t": t / spu, "name": n, "from": a, "to": b} for t, n, a, b in steps
        ],
        "diagnostics": diagnostic_counts(data),
        "end_state": end_state(data, namespace, final_window, ctx),
        "messages_left_out": sum(data.left_out.values()),
    }
