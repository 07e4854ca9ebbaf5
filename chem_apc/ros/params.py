"""Declare a node's parameters from its core schema and validate every change.

The YAML given with ``--params-file`` is checked as a whole before anything is declared:
a missing, unknown or mistyped key raises :class:`ConfigError` naming the key (rclpy alone
would silently ignore unknown keys). Run-time changes go through the schema's checks
plus a node-specific hook; a refusal returns its reason to ``ros2 param set``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from chem_apc.config.schema import ParamSpec, Schema
from chem_apc.ros.managed import MANAGED_PARAMETERS

# Parameters every rclpy node may receive that are not part of a node's own schema.
ROS_BUILTIN_PREFIXES = ("use_sim_time", "qos_overrides.", "start_type_description_service")

_TYPES = {
    "double": Parameter.Type.DOUBLE,
    "integer": Parameter.Type.INTEGER,
    "string": Parameter.Type.STRING,
    "bool": Parameter.Type.BOOL,
    "double_array": Parameter.Type.DOUBLE_ARRAY,
    "string_array": Parameter.Type.STRING_ARRAY,
    "integer_array": Parameter.Type.INTEGER_ARRAY,
}

ChangeHook = Callable[[Mapping[str, Any]], "str | None"]


def overrides_of(node: Node) -> dict[str, Any]:
    """The values given to the node (params file, ``-p``), without ROS built-ins."""
    raw = getattr(node, "_parameter_overrides", {})
    return {
        name: p.value
        for name, p in raw.items()
        if not any(name.startswith(b) for b in ROS_BUILTIN_PREFIXES)
        and name not in MANAGED_PARAMETERS
    }


def _descriptor(spec: ParamSpec) -> ParameterDescriptor:
    d = ParameterDescriptor(
        name=spec.name,
        type=_TYPES[spec.kind].value,
        description=spec.full_description(),
        read_only=spec.read_only,
    )
    if (
        spec.kind == "double"
        and spec.lower is not None
        and spec.upper is not None
        and math.isfinite(spec.lower)
        and math.isfinite(spec.upper)
    ):
        d.floating_point_range = [
            FloatingPointRange(from_value=float(spec.lower), to_value=float(spec.upper), step=0.0)
        ]
    if spec.kind == "integer" and spec.lower is not None and spec.upper is not None:
        d.integer_range = [
            IntegerRange(from_value=int(spec.lower), to_value=int(spec.upper), step=0)
        ]
    if spec.choices:
        d.additional_constraints = f"one of {list(spec.choices)}"
    return d


def _to_ros(spec: ParamSpec, value: Any) -> Any:
    return list(value) if spec.kind.endswith("_array") else value


def declare_schema(node: Node, schema: Schema, values: Mapping[str, Any]) -> None:
    """Declare every parameter of ``schema`` with its validated value."""
    for spec in schema:
        ptype = _TYPES[spec.kind]
        value = _to_ros(spec, values[spec.name])
        if value == []:
            # rclpy infers BYTE_ARRAY from an empty list, and a parameter declared typed but
            # unset cannot be given its value afterwards when it is read-only (it would stay
            # unset: `ros2 param get` answers nothing). Declare the explicitly typed empty
            # value through the path declare_parameters() itself takes.
            descriptor = _descriptor(spec)
            node._declare_parameter_common(  # noqa: SLF001
                [Parameter(spec.name, ptype, value)], {spec.name: descriptor}
            )
        else:
            node.declare_parameter(spec.name, value, _descriptor(spec), ignore_override=True)


class ParameterGuard:
    """Keeps a node's current configuration and validates every requested change.

    ``hook(changes)`` returns a reason to refuse or ``None``; it may apply the change
    (the guard stores the values after the hook accepted them).
    """

    def __init__(
        self, node: Node, schema: Schema, values: Mapping[str, Any], hook: ChangeHook | None = None
    ) -> None:
        self.schema = schema
        self.values = dict(values)
        self.hook = hook
        declare_schema(node, schema, values)
        node.add_on_set_parameters_callback(self._on_set)

    def _on_set(self, params: list[Parameter]) -> SetParametersResult:
        changes = {p.name: p.value for p in params if p.name in self.schema.specs}
        for name, value in list(changes.items()):
            spec = self.schema.specs[name]
            changes[name] = tuple(value) if spec.kind.endswith("_array") else value
        reason = self.schema.change_reason(self.values, changes)
        if reason is None and self.hook is not None and changes:
            try:
                reason = self.hook(changes)
            except ValueError as exc:  # ConfigError included: refuse, do not crash
                reason = str(exc)
        if reason:
            return SetParametersResult(successful=False, reason=reason)
        for name, value in changes.items():
            self.values[name] = self.schema.specs[name].check(value)[0]
        return SetParametersResult(successful=True)
