"""Typed parameter schemas: one per node, in the core, so that nodes, the scenario runner
and unit tests validate configuration the same way.

A :class:`ParamSpec` says a parameter's type, default, unit, range and whether it may
change at run time. :class:`Schema` validates a whole configuration (missing, unknown,
mistyped and out-of-range keys are refused with a message naming the key) and a
run-time change (returning the reason it is refused).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml

from chem_apc.errors import ConfigError

REQUIRED = object()
"""Marker: the parameter has no default and must be given."""

KINDS = ("double", "integer", "string", "bool", "double_array", "string_array", "integer_array")

CrossCheck = Callable[[Mapping[str, Any]], "str | None"]


@dataclass(frozen=True)
class ParamSpec:
    """One parameter of a node.

    Attributes:
        name: the ROS parameter name (dots allowed for groups).
        kind: one of :data:`KINDS`.
        default: the value when the YAML omits it, or :data:`REQUIRED`.
        description: what it does, with its unit, shown by ``ros2 param describe``.
        unit: engineering unit, empty if none.
        lower, upper: inclusive numeric range (applied to every element of an array).
        choices: the allowed values of a string parameter.
        read_only: structural parameters that are fixed once the node runs.
        allow_infinite: accept ``inf``/``-inf`` (for limits where infinite means "none");
            otherwise a non-finite double is refused.
        unique: the elements of an array must not repeat (variable names).
        lower_open: ``lower`` itself is excluded (a volume ``> 0``).
    """

    name: str
    kind: str
    default: Any = REQUIRED
    description: str = ""
    unit: str = ""
    lower: float | None = None
    upper: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    allow_infinite: bool = False
    unique: bool = False
    lower_open: bool = False

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ValueError(f"ParamSpec '{self.name}': kind must be one of {KINDS}")

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def full_description(self) -> str:
        unit = f" [{self.unit}]" if self.unit else ""
        return f"{self.description}{unit}"

    def check(self, value: Any) -> tuple[Any, str | None]:
        """Coerce ``value`` to this kind; return (value, reason) with reason None if valid."""
        value, reason = _coerce(self, value)
        if reason:
            return value, reason
        return value, self._range_reason(value)

    def _range_reason(self, value: Any) -> str | None:
        items = value if self.kind.endswith("_array") else [value]
        if self.kind in ("double", "double_array"):
            if any(math.isnan(v) for v in items):
                return f"'{self.name}' must not be NaN"
            if not self.allow_infinite and any(math.isinf(v) for v in items):
                return f"'{self.name}' must be finite, got {value!r}"
        if self.unique and len(set(items)) != len(items):
            repeated = sorted({v for v in items if items.count(v) > 1})
            return f"'{self.name}' must not repeat names, got {repeated} more than once"
        if self.choices is not None and any(v not in self.choices for v in items):
            return f"'{self.name}' must be one of {list(self.choices)}, got {value!r}"
        if self.lower_open and self.lower is not None and any(v <= self.lower for v in items):
            return f"'{self.name}' must be > {self.lower:g}{_u(self)}, got {value!r}"
        if self.lower is not None and any(v < self.lower for v in items):
            return f"'{self.name}' must be >= {self.lower:g}{_u(self)}, got {value!r}"
        if self.upper is not None and any(v > self.upper for v in items):
            return f"'{self.name}' must be <= {self.upper:g}{_u(self)}, got {value!r}"
        return None


def model_parameter_spec(parameter: Any, description: str, read_only: bool) -> ParamSpec:
    """The ``model_parameters.<name>`` parameter of a model constant, with its declared
    range (:class:`chem_apc.models.parameters.Parameter`) and its current value."""
    return ParamSpec(
        f"model_parameters.{parameter.name}",
        "double",
        float(parameter.value),
        description,
        parameter.unit,
        lower=parameter.lower if math.isfinite(parameter.lower) else None,
        upper=parameter.upper if math.isfinite(parameter.upper) else None,
        read_only=read_only,
        lower_open=parameter.lower_open,
    )


def _u(spec: ParamSpec) -> str:
    return f" {spec.unit}" if spec.unit else ""


def _coerce(spec: ParamSpec, value: Any) -> tuple[Any, str | None]:
    kind = spec.kind
    wrong = f"'{spec.name}' must be of type {kind}, got {value!r} ({type(value).__name__})"
    if kind == "bool":
        return (value, None) if isinstance(value, bool) else (value, wrong)
    if kind == "string":
        return (value, None) if isinstance(value, str) else (value, wrong)
    if kind == "integer":
        ok = isinstance(value, int) and not isinstance(value, bool)
        return (value, None) if ok else (value, wrong)
    if kind == "double":
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return value, wrong
        return float(value), None
    if value is None:
        # rcl reads an explicit `[]` in a params file as "not set": the documented
        # "empty = default" value.
        return (), None
    if not isinstance(value, (list, tuple)):
        return value, wrong
    element = kind[: -len("_array")]
    inner = ParamSpec(spec.name, element)
    out = []
    for item in value:
        coerced, reason = _coerce(inner, item)
        if reason:
            return value, f"'{spec.name}' must be a list of {element}, got {value!r}"
        out.append(coerced)
    return tuple(out), None


class Schema:
    """The parameters of one node, with optional cross-parameter checks."""

    def __init__(
        self, node: str, specs: Sequence[ParamSpec], cross_checks: Sequence[CrossCheck] = ()
    ) -> None:
        self.node = node
        self.specs = {s.name: s for s in specs}
        self.cross_checks = tuple(cross_checks)

    def __iter__(self):
        return iter(self.specs.values())

    def validate(self, values: Mapping[str, Any], allow_prefixes: Sequence[str] = ()) -> dict:
        """Return a complete, coerced configuration or raise :class:`ConfigError`.

        Keys that start with one of ``allow_prefixes`` are passed through unchecked
        (for groups whose names depend on the model, such as ``model_parameters.``).
        """
        unknown = [
            k
            for k in values
            if k not in self.specs and not any(k.startswith(p) for p in allow_prefixes)
        ]
        if unknown:
            raise ConfigError(
                f"{self.node}: unknown parameter(s) {sorted(unknown)}; known: {sorted(self.specs)}"
            )
        out: dict[str, Any] = {k: v for k, v in values.items() if k not in self.specs}
        for spec in self:
            if spec.name not in values:
                if spec.required:
                    raise ConfigError(
                        f"{self.node}: missing required parameter '{spec.name}' "
                        f"({spec.full_description()})"
                    )
                out[spec.name] = spec.default
                continue
            coerced, reason = spec.check(values[spec.name])
            if reason:
                raise ConfigError(f"{self.node}: {reason}")
            out[spec.name] = coerced
        reason = self.cross_reason(out)
        if reason:
            raise ConfigError(f"{self.node}: {reason}")
        return out

    def cross_reason(self, values: Mapping[str, Any]) -> str | None:
        for check in self.cross_checks:
            reason = check(values)
            if reason:
                return reason
        return None

    def change_reason(self, current: Mapping[str, Any], changes: Mapping[str, Any]) -> str | None:
        """Why a run-time change is refused, or ``None`` if it is accepted."""
        merged = {s.name: s.default for s in self if not s.required}
        merged.update(current)
        for name, value in changes.items():
            spec = self.specs.get(name)
            if spec is None:
                continue
            if spec.read_only:
                return f"'{name}' is structural and read-only while the node runs"
            coerced, reason = spec.check(value)
            if reason:
                return reason
            merged[name] = coerced
        return self.cross_reason(merged)


def load_node_parameters(path: str | Path, node_name: str) -> dict[str, Any]:
    """The flattened ``ros__parameters`` of ``node_name`` in a ROS params YAML file.

    Accepts the keys ``node_name``, ``/node_name``, ``/<ns>/node_name`` and ``/**``,
    merged in that order of increasing precedence, as rcl does.
    """
    path = Path(path)
    try:
        doc = yaml.safe_load(path.read_text())
    except FileNotFoundError as exc:
        raise ConfigError(f"parameter file '{path}' does not exist") from exc
    except yaml.YAMLError as exc:
        raise ConfigError(f"parameter file '{path}' is not valid YAML: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"parameter file '{path}' must map node names to ros__parameters")
    merged: dict[str, Any] = {}
    for key, block in doc.items():
        if key == "/**" or str(key).rsplit("/", 1)[-1] == node_name:
            if not isinstance(block, dict) or "ros__parameters" not in block:
                raise ConfigError(f"'{path}': '{key}' must contain 'ros__parameters'")
            merged.update(flatten(block["ros__parameters"] or {}))
    return merged


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested YAML mappings to ROS-style dotted parameter names."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


MODEL_SELECTION_SPECS = (
    ParamSpec(
        "model",
        "string",
        "",
        "registered model name (empty with model_file: the file's)",
        read_only=True,
    ),
    ParamSpec(
        "model_module",
        "string",
        "",
        "a user's model module (.py path or dotted name)",
        read_only=True,
    ),
    ParamSpec(
        "model_file",
        "string",
        "",
        "a model JSON file (an identified model of chem_apc_ident); its name is the model's",
        read_only=True,
    ),
)
"""Which model a node runs: shared by plant_sim_node and mpc_node."""
