"""What the operator page shows, kept from the nodes' public surface (no ROS here).

The ROS bridge (:mod:`chem_apc.ros.apc_view_node`) feeds a :class:`UnitView` per plant unit
with plain Python values: named samples of ``measurements``, ``mv`` and ``mv_applied``,
the controller's ``mpc/prediction``, its ``/diagnostics`` status and parameters, and the
RTO's ``rto/economics`` and status. :meth:`UnitView.snapshot` turns them into the JSON the
page draws: the CV table (value, setpoint, reachable target, limits, prediction end,
status), the MV table (value, limits, target, in/out of service), trends over the last
``history_s`` seconds of sim time, the controller's status and last message, and the RTO's
economics. Every value carries the sim-time stamp [ns] of its message's arrival (the
bridge's clock: sim time under ``use_sim_time``); when sim time goes back (a new run, a
restarted plant) the trends start anew.
"""

from __future__ import annotations

import math
import threading
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any

__all__ = ["ModelInfo", "UnitView", "ViewState"]

LEVELS = ("OK", "WARN", "ERROR", "STALE")


@dataclass
class ModelInfo:
    """Names, units, limits and deviation flags of a unit's model (``{}`` until known)."""

    name: str = ""
    units: dict[str, str] = field(default_factory=dict)
    bounds: dict[str, tuple[float, float]] = field(default_factory=dict)
    deviation: frozenset[str] = frozenset()
    input_names: tuple[str, ...] = ()
    output_names: tuple[str, ...] = ()
    time_unit: str = "s"
    seconds_per_time_unit: float = 1.0
    sample_time: float = 0.0
    """The model's control interval [time unit]."""

    @classmethod
    def of(cls, model: Any) -> ModelInfo:
        """From a :class:`chem_apc.models.base.ProcessModel`."""
        variables = (*model.inputs, *model.outputs)
        return cls(
            name=model.name,
            units={v.name: v.unit for v in variables},
            bounds={v.name: (float(v.lower), float(v.upper)) for v in variables},
            deviation=frozenset(v.name for v in variables if getattr(v, "deviation", False)),
            input_names=tuple(model.input_names),
            output_names=tuple(model.output_names),
            time_unit=model.time_unit,
            seconds_per_time_unit=float(model.seconds_per_time_unit),
            sample_time=float(model.sample_time),
        )


def _num(value: Any) -> float | None:
    """A JSON-safe number (None for NaN, inf or no number)."""
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def _floats(text: str) -> list[float] | None:
    try:
        return [float(x) for x in text.split(",")] if text else None
    except ValueError:
        return None


@dataclass
class _Series:
    names: tuple[str, ...] = ()
    samples: deque = field(default_factory=deque)  # (t_ns, values)

    def add(self, t_ns: int, names: Sequence[str], values: Sequence[float], keep_ns: int) -> None:
        if tuple(names) != self.names:
            self.names, self.samples = tuple(names), deque()
        self.samples.append((int(t_ns), [float(v) for v in values]))
        while self.samples and self.samples[-1][0] - self.samples[0][0] > keep_ns:
            self.samples.popleft()

    def last(self) -> tuple[int, dict[str, float]] | None:
        if not self.samples:
            return None
        t_ns, values = self.samples[-1]
        return t_ns, dict(zip(self.names, values))


class UnitView:
    """One plant unit (a namespace): its latest values and trends, thread-safe."""

    def __init__(self, namespace: str, history_s: float = 7200.0) -> None:
        self.namespace = "/" + namespace.strip("/")
        self.keep_ns = int(history_s * 1e9)
        self.model = ModelInfo()
        self.lock = threading.Lock()
        self.series: dict[str, _Series] = {}
        self.prediction: tuple[int, tuple[str, ...], list[list[float]]] | None = None
        self.controller: dict[str, Any] = {}
        self.controller_node = ""
        self.parameters: dict[str, Any] = {}
        self.parameters_error = ""
        self.rto: dict[str, Any] = {}
        self.economics: tuple[int, dict[str, float]] | None = None
        self.targets: dict[str, tuple[int, dict[str, float]]] = {}
        self.operator_source = ""  # how the page writes setpoints (set by the bridge)

    # -- feeding ------------------------------------------------------------------------------
    def add_samples(self, topic: str, t_ns: int, names: Sequence[str], values: Sequence[float]):
        """A named array of ``measurements``, ``mv`` or ``mv_applied`` at sim time ``t_ns``."""
        with self.lock:
            series = self.series.setdefault(topic, _Series())
            if series.samples and t_ns < series.samples[-1][0]:
                # sim time went back: a new run (or a restarted plant); its trends start anew
                self.series, self.prediction = {}, None
                series = self.series.setdefault(topic, _Series())
            series.add(t_ns, names, values, self.keep_ns)

    def add_prediction(self, t_ns: int, names: Sequence[str], rows: list[list[float]]) -> None:
        """The controller's CV prediction: rows k = 0..Np (k = 0: now), one column per CV."""
        with self.lock:
            self.prediction = (int(t_ns), tuple(names), [list(map(float, r)) for r in rows])

    def add_targets(self, source: str, t_ns: int, named: Mapping[str, float]) -> None:
        """A ``targets/<source>`` or ``setpoints`` message."""
        with self.lock:
            self.targets[source] = (int(t_ns), dict(named))

    def add_status(self, t_ns: int, name: str, level: int, message: str, values: dict) -> None:
        """A ``/diagnostics`` status of the unit: the controller's (it has ``y_target``) or
        the RTO's (``: rto``); others are ignored."""
        entry = {
            "t_ns": int(t_ns),
            "name": name,
            "level": LEVELS[level] if 0 <= level < len(LEVELS) else str(level),
            "message": message,
            "values": dict(values),
        }
        with self.lock:
            if "y_target" in values:
                self.controller = entry
                self.controller_node = name.partition(":")[0]
            elif name.endswith(": rto"):
                self.rto = entry

    def add_economics(self, t_ns: int, names: Sequence[str], values: Sequence[float]) -> None:
        with self.lock:
            self.economics = (int(t_ns), dict(zip(names, map(float, values))))

    def set_parameters(self, values: Mapping[str, Any], error: str = "") -> None:
        """The controller node's parameters as its GetParameters service answered."""
        with self.lock:
            if values:
                self.parameters = dict(values)
            self.parameters_error = error

    # -- reading ------------------------------------------------------------------------------
    def snapshot(self) -> dict[str, Any]:
        """Everything the page shows, JSON-ready."""
        with self.lock:
            return {
                "namespace": self.namespace,
                "model": self.model.name,
                "time_unit": self.model.time_unit,
                "seconds_per_time_unit": self.model.seconds_per_time_unit,
                "controller": self._controller(),
                "cvs": self._cv_rows(),
                "mvs": self._mv_rows(),
                "trends": self._trends(),
                "rto": self._rto(),
            }

    def _values(self) -> dict[str, Any]:
        return self.controller.get("values", {}) if self.controller else {}

    def _cv_names(self) -> tuple[str, ...]:
        names = self.parameters.get("cv_names") or ()
        return tuple(names) or self.model.output_names

    def _controller(self) -> dict[str, Any]:
        v = self._values()
        return {
            "node": self.controller_node,
            "status": v.get("status", "no status yet"),
            "enabled": self.parameters.get("enabled", v.get("enabled") == "True"),
            "level": self.controller.get("level", "STALE"),
            "message": self.controller.get("message", ""),
            "t_ns": self.controller.get("t_ns"),
            "solve_time_ms": _num(v.get("solve_time_ms")),
            "target_source": self.parameters.get("target_source", v.get("target_source", "")),
            "operator_source": self.operator_source,
            "parameters_error": self.parameters_error,
        }

    def _limit(self, key: str, names: Sequence[str], i: int, default: float) -> float | None:
        given = list(self.parameters.get(key) or [])
        return _num(given[i]) if i < len(given) else _num(default)

    def _cv_rows(self) -> list[dict[str, Any]]:
        meas = self.series.get("measurements")
        last = meas.last() if meas else None
        v = self._values()
        names = self._cv_names()
        setpoints = _floats(v.get("setpoints", "")) or list(self.parameters.get("setpoints") or [])
        y_target = _floats(v.get("y_target", "")) or []
        out_of_objective = set(self.parameters.get("cv_out_of_objective") or ())
        pred_end = {}
        if self.prediction is not None and self.prediction[2]:
            pred_end = dict(zip(self.prediction[1], self.prediction[2][-1]))
        rows = []
        for i, name in enumerate(names):
            lo_b, hi_b = self.model.bounds.get(name, (-math.inf, math.inf))
            value = last[1].get(name) if last else None
            lower = self._limit("cv_lower", names, i, -math.inf)
            upper = self._limit("cv_upper", names, i, math.inf)
            rows.append(
                {
                    "name": name,
                    "unit": self.model.units.get(name, ""),
                    "deviation": name in self.model.deviation,
                    "value": _num(value),
                    "t_ns": last[0] if last else None,
                    "setpoint": _num(setpoints[i]) if i < len(setpoints) else None,
                    "target": _num(y_target[i]) if i < len(y_target) else None,
                    "lower": lower,
                    "upper": upper,
                    "bounds": [_num(lo_b), _num(hi_b)],
                    "prediction_end": _num(pred_end.get(name)),
                    "status": _cv_status(name in out_of_objective, value, lower, upper),
                    "in_objective": name not in out_of_objective,
                }
            )
        return rows

    def _mv_rows(self) -> list[dict[str, Any]]:
        applied = self.series.get("mv_applied")
        moves = self.series.get("mv")
        last = (applied.last() if applied else None) or (moves.last() if moves else None)
        v = self._values()
        names = self.model.input_names or (last and tuple(last[1])) or ()
        u_target = _floats(v.get("u_target", "")) or []
        mv_targets = _floats(v.get("mv_targets", "")) or []
        out = set(self.parameters.get("mv_out_of_service") or ())
        active = set((v.get("active_constraints") or "").split(","))
        rows = []
        for i, name in enumerate(names):
            lo_b, hi_b = self.model.bounds.get(name, (-math.inf, math.inf))
            at = [side for side in ("lower", "upper") if f"{name}:{side}" in active]
            rows.append(
                {
                    "name": name,
                    "unit": self.model.units.get(name, ""),
                    "deviation": name in self.model.deviation,
                    "value": _num(last[1].get(name)) if last else None,
                    "t_ns": last[0] if last else None,
                    "lower": self._limit("mv_lower", names, i, lo_b),
                    "upper": self._limit("mv_upper", names, i, hi_b),
                    "target": _num(mv_targets[i]) if i < len(mv_targets) else None,
                    "steady_state_target": _num(u_target[i]) if i < len(u_target) else None,
                    "in_service": name not in out,
                    "status": "out of service"
                    if name in out
                    else (f"at {at[0]} limit" if at else "in service"),
                }
            )
        return rows

    def _trends(self) -> dict[str, Any]:
        out: dict[str, Any] = {}
        for topic in ("measurements", "mv_applied"):
            series = self.series.get(topic)
            if series and series.samples:
                out[topic] = {
                    "names": list(series.names),
                    "t_ns": [t for t, _ in series.samples],
                    "values": [[_num(x) for x in row] for _, row in series.samples],
                }
        if self.prediction is not None:
            t_ns, names, rows = self.prediction
            dt_ns = int(self._sample_time_s() * 1e9)
            out["prediction"] = {
                "names": list(names),
                "t_ns": [t_ns + k * dt_ns for k in range(len(rows))],
                "values": [[_num(x) for x in row] for row in rows],
            }
        return out

    def _sample_time_s(self) -> float:
        """The controller's interval [s]: its ``sample_time`` parameter, else the model's."""
        sample = _num(self.parameters.get("sample_time")) or 0.0
        if sample <= 0:
            sample = self.model.sample_time
        return sample * self.model.seconds_per_time_unit

    def _rto(self) -> dict[str, Any] | None:
        if not self.rto and self.economics is None:
            return None
        v = self.rto.get("values", {}) if self.rto else {}
        econ = self.economics[1] if self.economics else {}
        return {
            "status": v.get("status", ""),
            "message": self.rto.get("message", "") if self.rto else "",
            "level": self.rto.get("level", "STALE") if self.rto else "STALE",
            "profit": _num(econ.get("profit", v.get("profit"))),
            "targets": v.get("targets", ""),
            "active_constraints": v.get("active_constraints", ""),
            "executions": v.get("executions", ""),
            "t_ns": self.economics[0] if self.economics else self.rto.get("t_ns"),
            "margins": {k[7:]: _num(x) for k, x in econ.items() if k.startswith("margin.")},
        }


def _cv_status(out: bool, value: Any, lower: float | None, upper: float | None) -> str:
    if out:
        return "out of objective"
    x = _num(value)
    if x is None:
        return "no measurement"
    if lower is not None and x < lower:
        return "below low limit"
    if upper is not None and x > upper:
        return "above high limit"
    return "in objective"


class ViewState:
    """Every unit the view shows, in the order given."""

    def __init__(self, namespaces: Sequence[str], history_s: float = 7200.0) -> None:
        self.units = {("/" + ns.strip("/")): UnitView(ns, history_s) for ns in namespaces}
        self.history_s = history_s

    def snapshot(self) -> dict[str, Any]:
        return {"history_s": self.history_s, "units": [u.snapshot() for u in self.units.values()]}
