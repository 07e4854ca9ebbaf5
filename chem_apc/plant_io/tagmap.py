"""The tag map: which OPC UA node carries which model variable, in which unit.

A tag map is a YAML file (``config/tagmap_cstr.yaml`` is the shipped example)::

    model: nonlinear_cstr            # the model whose names and units the tags carry
    sampling_interval_ms: 1000       # OPC UA sampling interval of every monitored item
    publishing_interval_ms: 50       # the subscription's publishing interval
    clock: ns=2;s=DCS.SIM_TIME       # optional: the DCS's simulated time [s]
    apc:                             # the APC handshake tags on the DCS
      heartbeat: ns=2;s=APC.HEARTBEAT    # written every cycle (an incrementing counter)
      status: ns=2;s=APC.STATUS          # read: 0 off, 1 on, 2 shed
      reason: ns=2;s=APC.REASON          # read: why (text)
      on_request: ns=2;s=APC.ON_REQUEST  # written true to ask the DCS for APC on
    cvs:
      - {name: T, node: ns=2;s=TI101.PV, unit: K}
      - {name: C, node: ns=2;s=AI101.PV, unit: mol/L, scale: 1.0, offset: 0.0}
    mvs:
      - name: F
        setpoint: ns=2;s=FIC101.RSP      # written: the loop's remote (cascade) setpoint
        readback: ns=2;s=FIC101.SP       # read: the loop's working setpoint
        mode: ns=2;s=FIC101.MODE         # read: 0 manual, 1 auto (local), 2 cascade (remote)
        unit: m3/min
    disturbances:
      - {name: C_in, node: ns=2;s=AI100.PV, unit: kmol/m3}

Scaling: ``model value = scale * tag value + offset`` (both default to the identity), so a
tag in L/min feeds a model in m3/min with ``scale: 0.001``. ``unit`` is the *model's* unit
and must match it: the check catches a tag map written for another model. Every variable
of the model's outputs must be mapped (the controller nodes check the names), every input
must be an MV, and a disturbance may be left out (its nominal value is published).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

LOOP_MANUAL, LOOP_AUTO, LOOP_CASCADE = 0, 1, 2
"""Loop modes as the DCS serves them on a loop's ``MODE`` tag."""
LOOP_MODE_NAMES = {LOOP_MANUAL: "manual", LOOP_AUTO: "auto", LOOP_CASCADE: "cascade"}

APC_OFF, APC_ON, APC_SHED = 0, 1, 2
"""APC status as the DCS serves it on the ``apc.status`` tag."""
APC_STATUS_NAMES = {APC_OFF: "off", APC_ON: "on", APC_SHED: "shed"}


@dataclass(frozen=True)
class Scaling:
    """``model = scale * tag + offset``."""

    scale: float = 1.0
    offset: float = 0.0

    def to_model(self, raw: float) -> float:
        return self.scale * float(raw) + self.offset

    def to_tag(self, value: float) -> float:
        return (float(value) - self.offset) / self.scale


@dataclass(frozen=True)
class MeasuredTag:
    """A CV or measured disturbance: one node read by subscription."""

    name: str
    node: str
    unit: str
    scaling: Scaling


@dataclass(frozen=True)
class ManipulatedTag:
    """An MV: the loop's remote setpoint (written), working setpoint and mode (read)."""

    name: str
    setpoint: str
    readback: str
    mode: str
    unit: str
    scaling: Scaling


@dataclass(frozen=True)
class ApcTags:
    heartbeat: str
    status: str
    reason: str
    on_request: str


@dataclass(frozen=True)
class TagMap:
    """A validated tag map (see the module docstring)."""

    model: str
    sampling_interval_ms: float
    publishing_interval_ms: float
    cvs: tuple[MeasuredTag, ...]
    mvs: tuple[ManipulatedTag, ...]
    disturbances: tuple[MeasuredTag, ...]
    apc: ApcTags
    clock: str = ""

    def read_nodes(self) -> dict[str, str]:
        """Every node read by subscription: key (``cv:T``, ``mv_mode:F``...) -> node id."""
        nodes = {f"cv:{t.name}": t.node for t in self.cvs}
        nodes.update({f"d:{t.name}": t.node for t in self.disturbances})
        for m in self.mvs:
            nodes[f"mv:{m.name}"] = m.readback
            nodes[f"mv_mode:{m.name}"] = m.mode
        nodes["apc:status"] = self.apc.status
        nodes["apc:reason"] = self.apc.reason
        if self.clock:
            nodes["clock"] = self.clock
        return nodes

    def check_against(self, model: ProcessModel) -> None:
        """Raise :class:`ConfigError` unless the tags carry ``model``'s names and units."""
        if model.name != self.model:
            raise ConfigError(f"tag map is for model '{self.model}', the node runs '{model.name}'")
        _same_names("cvs", [t.name for t in self.cvs], model.output_names)
        _same_names("mvs", [t.name for t in self.mvs], model.input_names)
        unknown = [t.name for t in self.disturbances if t.name not in model.disturbance_names]
        if unknown:
            raise ConfigError(
                f"tag map 'disturbances' names {unknown}, not disturbances of '{model.name}' "
                f"{list(model.disturbance_names)}"
            )
        for kind, tags in (("outputs", self.cvs), ("inputs", self.mvs)):
            for t in tags:
                _same_unit(t.name, t.unit, model, kind)
        for t in self.disturbances:
            _same_unit(t.name, t.unit, model, "disturbances")


def _same_names(key: str, given: list[str], wanted: tuple[str, ...]) -> None:
    if sorted(given) != sorted(wanted) or len(set(given)) != len(given):
        raise ConfigError(
            f"tag map '{key}' names {given}; the model needs each of {list(wanted)} exactly once"
        )


def _same_unit(name: str, unit: str, model: ProcessModel, kind: str) -> None:
    variables = {
        "outputs": model.outputs,
        "inputs": model.inputs,
        "disturbances": model.disturbances,
    }[kind]
    want = variables[model.index(kind, name)].unit
    if unit != want:
        raise ConfigError(
            f"tag map: '{name}' has unit '{unit}' but the model's unit is '{want}'; give the "
            "model's unit and convert with 'scale'/'offset' (model = scale * tag + offset)"
        )


def _scaling(entry: dict[str, Any], where: str) -> Scaling:
    scale = float(entry.get("scale", 1.0))
    if scale == 0.0:
        raise ConfigError(f"tag map {where}: 'scale' must not be 0")
    return Scaling(scale, float(entry.get("offset", 0.0)))


def _need(entry: dict[str, Any], keys: tuple[str, ...], where: str) -> None:
    if not isinstance(entry, dict):
        raise ConfigError(f"tag map {where}: expected a mapping, got {entry!r}")
    missing = [k for k in keys if not entry.get(k)]
    if missing:
        raise ConfigError(f"tag map {where}: missing {missing}")


def _measured(entries: list, key: str) -> tuple[MeasuredTag, ...]:
    out = []
    for i, e in enumerate(entries or []):
        where = f"'{key}'[{i}]"
        _need(e, ("name", "node", "unit"), where)
        out.append(MeasuredTag(str(e["name"]), str(e["node"]), str(e["unit"]), _scaling(e, where)))
    return tuple(out)


def _manipulated(entries: list) -> tuple[ManipulatedTag, ...]:
    out = []
    for i, e in enumerate(entries or []):
        where = f"'mvs'[{i}]"
        _need(e, ("name", "setpoint", "readback", "mode", "unit"), where)
        out.append(
            ManipulatedTag(
                str(e["name"]),
                str(e["setpoint"]),
                str(e["readback"]),
                str(e["mode"]),
                str(e["unit"]),
                _scaling(e, where),
            )
        )
    return tuple(out)


def tag_map_from_dict(data: dict[str, Any]) -> TagMap:
    """A :class:`TagMap` from the YAML's contents; :class:`ConfigError` names a bad key."""
    if not isinstance(data, dict):
        raise ConfigError("tag map: the file must hold a mapping (see chem_apc.plant_io.tagmap)")
    known = {
        "model",
        "sampling_interval_ms",
        "publishing_interval_ms",
        "clock",
        "apc",
        "cvs",
        "mvs",
        "disturbances",
    }
    unknown = sorted(set(data) - known)
    if unknown:
        raise ConfigError(f"tag map: unknown keys {unknown}; known: {sorted(known)}")
    _need(data, ("model", "cvs", "mvs", "apc"), "top level")
    _need(data["apc"], ("heartbeat", "status", "reason", "on_request"), "'apc'")
    sampling = float(data.get("sampling_interval_ms", 1000.0))
    publishing = float(data.get("publishing_interval_ms", 50.0))
    if not (sampling >= 0 and publishing > 0):
        raise ConfigError(
            "tag map: 'sampling_interval_ms' must be >= 0 and 'publishing_interval_ms' > 0"
        )
    apc = data["apc"]
    return TagMap(
        model=str(data["model"]),
        sampling_interval_ms=sampling,
        publishing_interval_ms=publishing,
        cvs=_measured(data["cvs"], "cvs"),
        mvs=_manipulated(data["mvs"]),
        disturbances=_measured(data.get("disturbances", []), "disturbances"),
        apc=ApcTags(
            str(apc["heartbeat"]), str(apc["status"]), str(apc["reason"]), str(apc["on_request"])
        ),
        clock=str(data.get("clock", "") or ""),
    )


def load_tag_map(path: str | Path) -> TagMap:
    """Read and validate a tag map YAML file."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(
            f"tag map file '{path}' not found; give an absolute path or one in config/"
        )
    with path.open() as fh:
        return tag_map_from_dict(yaml.safe_load(fh))
