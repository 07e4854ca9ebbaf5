"""What an operator's request from the page becomes (no ROS here): a parameter change of
the controller node, the operator's targets, or a refusal with its reason.

Requests (JSON objects, ``unit`` the namespace):

=========================================================  ==================================
``{"action": "enable", "value": true}``                    parameter ``enabled``
``{"action": "cv_mode", "name": "C", "in_objective": b}``  parameter ``cv_out_of_objective``
``{"action": "mv_mode", "name": "Q", "in_service": b}``    parameter ``mv_out_of_service``
``{"action": "limit", "kind": "mv_upper", "name", "value"}``  ``cv_lower`` ... ``mv_upper``
``{"action": "setpoint", "name": "T", "value": 355.0}``    the operator's targets
=========================================================  ==================================

A limit array is sent whole: the node's current one with the one element changed (an empty
array, "none given", is first filled with the model's bounds for MVs and +-inf for CVs). A
setpoint is the operator's only when the controller's ``target_source`` is ``operator``;
otherwise the request is refused and says who owns the targets. Everything else is judged
by the node itself (its on-set callback), whose reason the page shows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from chem_apc.view.state import UnitView

__all__ = ["Plan", "plan"]

LIMIT_KINDS = ("cv_lower", "cv_upper", "mv_lower", "mv_upper")


@dataclass
class Plan:
    """What to do: ``parameters`` of the controller node, or ``targets`` for the operator's
    source, or nothing (``refusal`` says why)."""

    parameters: dict[str, Any] = field(default_factory=dict)
    targets: dict[str, float] = field(default_factory=dict)
    refusal: str = ""
    summary: str = ""


def _number(request: dict, key: str = "value") -> float:
    value = request.get(key)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"'{key}' must be a number, got {value!r}")
    if math.isnan(float(value)):
        raise ValueError(f"'{key}' must be a number, got NaN")
    return float(value)


def _flag(request: dict, key: str) -> bool:
    value = request.get(key)
    if not isinstance(value, bool):
        raise ValueError(f"'{key}' must be true or false, got {value!r}")
    return value


def _mode_list(current: list[str], name: str, member: bool) -> list[str]:
    names = [n for n in current if n != name]
    return [*names, name] if member else names


def _limit_array(unit: UnitView, kind: str, name: str, value: float) -> list[float]:
    is_cv = kind.startswith("cv")
    names = (
        list(unit.parameters.get("cv_names") or unit.model.output_names)
        if is_cv
        else list(unit.model.input_names)
    )
    if name not in names:
        raise ValueError(f"{name!r} is not one of the {'CVs' if is_cv else 'MVs'} {names}")
    current = list(unit.parameters.get(kind) or [])
    if len(current) != len(names):
        side = 0 if kind.endswith("lower") else 1
        if is_cv:
            current = [-math.inf if side == 0 else math.inf] * len(names)
        else:
            current = [unit.model.bounds.get(n, (-math.inf, math.inf))[side] for n in names]
    current[names.index(name)] = value
    return [float(x) for x in current]


def plan(unit: UnitView, request: dict[str, Any]) -> Plan:
    """The plan for ``request`` on ``unit`` (see the module docstring).

    Raises:
        ValueError: the request is malformed (unknown action, name or value type).
    """
    action = request.get("action")
    name = str(request.get("name", ""))
    if action == "enable":
        on = _flag(request, "value")
        return Plan(parameters={"enabled": on}, summary=f"controller {'on' if on else 'off'}")
    if action == "cv_mode":
        keep = _flag(request, "in_objective")
        if name not in (unit.parameters.get("cv_names") or unit.model.output_names):
            raise ValueError(f"{name!r} is not a CV of {unit.namespace}")
        current = list(unit.parameters.get("cv_out_of_objective") or [])
        return Plan(
            parameters={"cv_out_of_objective": _mode_list(current, name, not keep)},
            summary=f"CV {name} {'in' if keep else 'out of'} objective",
        )
    if action == "mv_mode":
        keep = _flag(request, "in_service")
        if name not in unit.model.input_names:
            raise ValueError(f"{name!r} is not an MV of {unit.namespace}")
        current = list(unit.parameters.get("mv_out_of_service") or [])
        return Plan(
            parameters={"mv_out_of_service": _mode_list(current, name, not keep)},
            summary=f"MV {name} {'in' if keep else 'out of'} service",
        )
    if action == "limit":
        kind = str(request.get("kind", ""))
        if kind not in LIMIT_KINDS:
            raise ValueError(f"'kind' must be one of {list(LIMIT_KINDS)}, got {kind!r}")
        value = _number(request)
        return Plan(
            parameters={kind: _limit_array(unit, kind, name, value)},
            summary=f"{kind} of {name} = {value:g}",
        )
    if action == "setpoint":
        value = _number(request)
        source = unit.parameters.get("target_source", "")
        if source != "operator":
            return Plan(
                refusal=(
                    f"the targets of {unit.namespace} come from '{source or 'unknown'}' "
                    "(the controller's target_source), not from the operator: the page writes "
                    "setpoints only when target_source is 'operator'"
                )
            )
        if name not in (unit.parameters.get("cv_names") or unit.model.output_names):
            raise ValueError(f"{name!r} is not a CV of {unit.namespace}")
        return Plan(targets={name: value}, summary=f"setpoint {name} = {value:g}")
    raise ValueError(f"unknown action {action!r}: one of enable, cv_mode, mv_mode, limit, setpoint")
