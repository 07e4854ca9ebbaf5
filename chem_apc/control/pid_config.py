"""pid_node's parameter schema: the regulatory layer between a controller and a plant.

The node stands between an upper controller (mpc_node, on a model whose MVs are the
loops' setpoints) and the plant (on a model with the fast dynamics the loops act on):

* ``loop_setpoints[i]`` is the upper controller's MV that is loop i's setpoint,
  ``loop_measurements[i]`` the plant output the loop measures, ``loop_outputs[i]`` the
  plant input it manipulates;
* ``pass_through`` are upper MVs handed to plant inputs of the same name;
* ``upper_outputs`` are the plant outputs relayed to the upper controller as its
  ``measurements`` (its model's outputs, in order), every ``upper_every`` plant steps.

Gains (``kp``, ``ti``, ``td``), output limits and loop modes are tunable; a retune is
bumpless (the integral absorbs the change), and so is a switch from manual to auto.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from chem_apc.config.schema import MODEL_SELECTION_SPECS, REQUIRED, ParamSpec, Schema
from chem_apc.control.pid import PIDTuning
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

LOOP_ARRAYS = ("kp", "ti", "td", "u_min", "u_max", "rate_limit")

PID_NODE_SPECS = MODEL_SELECTION_SPECS + (
    ParamSpec(
        "loop_setpoints",
        "string_array",
        REQUIRED,
        "upper MV that is each loop's setpoint",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "loop_measurements",
        "string_array",
        REQUIRED,
        "plant output each loop measures",
        read_only=True,
    ),
    ParamSpec(
        "loop_outputs",
        "string_array",
        REQUIRED,
        "plant input each loop manipulates",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "pass_through",
        "string_array",
        (),
        "upper MVs passed to plant inputs of the same name",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "upper_outputs",
        "string_array",
        REQUIRED,
        "plant outputs relayed to the upper controller's measurements, in its model's order",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "upper_every",
        "integer",
        1,
        "plant steps per upper-controller step",
        lower=1,
        upper=100000,
        read_only=True,
    ),
    ParamSpec(
        "plant_prefix",
        "string",
        "plant/",
        "prefix of the plant's topics "
        "(measurements, mv, mv_applied) relative to this node's namespace",
        read_only=True,
    ),
    ParamSpec(
        "upper_timeout_s",
        "double",
        10.0,
        "wall-clock wait for the upper controller's "
        "answer before the loops go on with the last setpoints",
        "s",
        lower=0.0,
        upper=3600.0,
    ),
    ParamSpec(
        "rto_measurement_topic",
        "string",
        "",
        "if set (with rto_ack_topic): on an upper step relay the measurement here first and "
        "wait for the RTO's acknowledgement before the upper controller's measurement "
        "(deterministic lockstep through the RTO)",
        read_only=True,
    ),
    ParamSpec(
        "rto_ack_topic",
        "string",
        "",
        "the RTO's acknowledgement topic (rto_node ack_topic)",
        read_only=True,
    ),
    ParamSpec(
        "kp", "double_array", REQUIRED, "proportional gain per loop [output/measurement unit]"
    ),
    ParamSpec(
        "ti",
        "double_array",
        REQUIRED,
        "integral time per loop (inf: none) [plant time unit]",
        lower=0.0,
        allow_infinite=True,
    ),
    ParamSpec(
        "td", "double_array", (), "derivative time per loop (empty: 0) [plant time unit]", lower=0.0
    ),
    ParamSpec(
        "u_min",
        "double_array",
        (),
        "output lower limit per loop (empty: the plant input's bound)",
        allow_infinite=True,
    ),
    ParamSpec(
        "u_max",
        "double_array",
        (),
        "output upper limit per loop (empty: the plant input's bound)",
        allow_infinite=True,
    ),
    ParamSpec(
        "rate_limit",
        "double_array",
        (),
        "output rate limit per loop (empty: none) [output unit per plant time unit]",
        lower=0.0,
        allow_infinite=True,
    ),
    ParamSpec(
        "manual",
        "string_array",
        (),
        "loops (by loop_setpoints name) in manual: their output held (bumpless back to auto)",
    ),
)


def _lengths(values: Mapping[str, Any]) -> str | None:
    n = len(values["loop_setpoints"])
    if len(values["loop_measurements"]) != n or len(values["loop_outputs"]) != n:
        return "loop_setpoints, loop_measurements and loop_outputs need one entry per loop"
    for key in LOOP_ARRAYS:
        if values[key] and len(values[key]) != n:
            return f"'{key}' needs one value per loop ({n})"
    unknown = [m for m in values["manual"] if m not in values["loop_setpoints"]]
    if unknown:
        return f"'manual' names {unknown}, which are not loops {list(values['loop_setpoints'])}"
    return None


PID_NODE_SCHEMA = Schema("pid_node", PID_NODE_SPECS, (_lengths,))


def check_against_model(model: ProcessModel, values: Mapping[str, Any]) -> None:
    """Every name exists in the plant model and every plant input is driven exactly once."""
    for key, kind in (("loop_measurements", "outputs"), ("upper_outputs", "outputs")):
        for name in values[key]:
            model.index(kind, name)
    driven = list(values["loop_outputs"]) + list(values["pass_through"])
    if sorted(driven) != sorted(model.input_names):
        raise ConfigError(
            f"pid_node: loop_outputs + pass_through must drive each plant input of "
            f"'{model.name}' exactly once: {list(model.input_names)}; got {driven}"
        )


def tunings(model: ProcessModel, values: Mapping[str, Any]) -> list[PIDTuning]:
    """One :class:`PIDTuning` per loop from a validated configuration."""
    out = []
    for i, name in enumerate(values["loop_outputs"]):
        var = model.inputs[model.index("inputs", name)]

        def pick(key: str, default: float, i: int = i) -> float:
            return float(values[key][i]) if values[key] else default

        out.append(
            PIDTuning(
                kp=float(values["kp"][i]),
                ti=float(values["ti"][i]) if values["ti"][i] > 0 else math.inf,
                td=pick("td", 0.0),
                u_min=pick("u_min", var.lower),
                u_max=pick("u_max", var.upper),
                rate_limit=pick("rate_limit", math.inf) or math.inf,
            )
        )
    return out
