"""The schema of setpoint_node (the operator's targets), in the core like every node's."""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from chem_apc.config.schema import REQUIRED, ParamSpec, Schema


def _consistent(values: Mapping[str, Any]) -> str | None:
    if len(values["setpoints"]) != len(values["names"]):
        return f"'setpoints' needs one value per name in {list(values['names'])}"
    if not all(math.isfinite(v) for v in values["setpoints"]):
        return "'setpoints' must be finite"
    return None


SETPOINT_SPECS = (
    ParamSpec(
        "names",
        "string_array",
        REQUIRED,
        "variables (CVs, and MVs on 'targets/operator'), in message order",
        read_only=True,
        unique=True,
    ),
    ParamSpec("setpoints", "double_array", REQUIRED, "current targets, one per name"),
    ParamSpec(
        "topic",
        "string",
        "setpoints",
        "'targets/operator' (the operator's source) or 'setpoints' (the shared topic)",
        choices=("setpoints", "targets/operator"),
        read_only=True,
    ),
)

SETPOINT_SCHEMA = Schema("setpoint_node", SETPOINT_SPECS, (_consistent,))
