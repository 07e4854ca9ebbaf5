"""What a unit's controller tracked, recovered from its bag: CV setpoints, MV targets and the
reachable target, whichever source gave them.

The controller node reports, in every ``/diagnostics`` status, the setpoints it tracks
(``setpoints``), its MV targets (``mv_targets``, NaN = none), the reachable steady state it
steers to (``y_target``) and the target source (``target_source``). So the references do
not depend on how they were given:

- a ``setpoints`` or ``targets/<source>`` topic, when the run has one (the stamps of the
  messages, the earlier reports' convention);
- else the controller's ``setpoints`` diagnostics (setpoints given only as ``mpc_node``
  parameters, or changed with ``ros2 param set``);
- else, for a plant under a PID layer, each loop's ``<name>.setpoint`` of the PID node's
  diagnostics (the regulatory layer's setpoint, the upper controller's move).

MV targets come from the controller's ``mv_targets`` (an RTO's T and F in the hierarchy).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chem_apc.bags.kpis import (
    REFERENCE_TOPICS,
    UnitContext,
    _floats,
    controller_records,
    topic_in,
)
from chem_apc.bags.reader import BagData, NamedSeries

__all__ = ["Reference", "mv_targets", "reachable_target", "setpoint_reference"]


@dataclass
class Reference:
    """A reference over time and where it came from (``source``: a topic name, or a phrase
    naming the diagnostics field)."""

    series: NamedSeries
    source: str


def _series(stamps: list[int], rows: list[list[float]], names: tuple[str, ...]) -> NamedSeries:
    t_ns = np.asarray(stamps, dtype=np.int64)
    return NamedSeries(t_ns * 1e-9, names, np.asarray(rows, dtype=float), t_ns)


def _from_field(records: list, key: str, names: tuple[str, ...]) -> NamedSeries | None:
    rows, stamps = [], []
    for rec in records:
        values = _floats(rec.values.get(key, ""))
        if values is not None and len(values) == len(names):
            rows.append(values)
            stamps.append(round(rec.t_s * 1e9))
    return _series(stamps, rows, names) if rows else None


def controller_cv_names(data: BagData, namespace: str, ctx: UnitContext) -> tuple[str, ...]:
    """The controller's CVs: the scenario's ``cv_names`` (else the model's outputs); without
    a scenario, the measured variables when the controller's setpoints have as many."""
    if ctx.cv_names:
        return ctx.cv_names
    meas = data.get(topic_in(namespace, "measurements"))
    records = controller_records(data, namespace)
    if meas is not None and records:
        values = _floats(records[0].values.get("setpoints", ""))
        if values is not None and len(values) == len(meas.names):
            return meas.names
    return ()


def _pid_setpoints(data: BagData, namespace: str, measured: tuple[str, ...]) -> Reference | None:
    """Loop setpoints of a PID node above the unit (its namespace or the parent's)."""
    ns = "/" + namespace.strip("/")
    parent = ns.rpartition("/")[0] + "/"
    for rec in data.diagnostics:
        node_ns = rec.name.partition(":")[0].rpartition("/")[0] + "/"
        if node_ns not in (parent, ns + "/"):
            continue
        names = tuple(n for n in measured if f"{n}.setpoint" in rec.values)
        if not names:
            continue
        same = [r for r in data.diagnostics if r.name == rec.name]
        rows, stamps = [], []
        for r in same:
            values = [_floats(r.values.get(f"{n}.setpoint", "")) for n in names]
            if all(v is not None and len(v) == 1 for v in values):
                rows.append([v[0] for v in values])  # type: ignore[index]
                stamps.append(round(r.t_s * 1e9))
        if rows:
            return Reference(_series(stamps, rows, names), f"{rec.name} (loop setpoints)")
    return None


def setpoint_reference(data: BagData, namespace: str, ctx: UnitContext) -> Reference | None:
    """The CV setpoints the unit's controller tracked (see the module docstring)."""
    meas = data.get(topic_in(namespace, "measurements"))
    measured = meas.names if meas is not None else ()
    for name in REFERENCE_TOPICS:
        topic = topic_in(namespace, name)
        series = data.get(topic)
        if series is not None and set(series.names) & set(measured):
            return Reference(series, topic)
    names = controller_cv_names(data, namespace, ctx)
    records = controller_records(data, namespace)
    if names and records:
        series = _from_field(records, "setpoints", names)
        if series is not None:
            source = records[-1].values.get("target_source", "")
            how = f", target source '{source}'" if source else ""
            return Reference(series, f"the controller's setpoints (/diagnostics{how})")
    return _pid_setpoints(data, namespace, measured)


def reachable_target(data: BagData, namespace: str, ctx: UnitContext) -> NamedSeries | None:
    """The controller's reachable CV target over time (``y_target``)."""
    names = controller_cv_names(data, namespace, ctx)
    if not names:
        sp = setpoint_reference(data, namespace, ctx)
        names = sp.series.names if sp is not None else ()
    return _from_field(controller_records(data, namespace), "y_target", names) if names else None


def mv_targets(data: BagData, namespace: str, mv_names: tuple[str, ...]) -> NamedSeries | None:
    """The controller's MV targets over time (NaN where an MV has none), or ``None`` when no
    MV ever had one."""
    series = _from_field(controller_records(data, namespace), "mv_targets", mv_names)
    if series is None or np.all(np.isnan(series.values)):
        return None
    return series
