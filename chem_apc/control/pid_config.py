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
bumpless (the integral is reset to reproduce the output in force), and so is a switch
from manual to auto. Every tunable has a range, checked at start and at ``ros2 param
set`` (:func:`loop_reason`), partly from the plant model (loop ``i`` measures plant output
``y`` and drives plant input ``u``; ``dt`` is the plant's sample time):

* ``kp``: finite, not 0 (a loop that should not act is put in ``manual``), and
  ``|kp| <= KP_SPAN_RATIO x span(u) / span(y)`` [u unit / y unit];
* ``ti``: ``dt <= ti <= TIME_SPAN x dt`` [plant time unit], or ``.inf`` for no integral
  action (0 is refused: it does not mean "none");
* ``td``: ``0 <= td <= TIME_SPAN x dt``;
* ``u_min < u_max``, both within the plant input's physical limits [u unit];
* ``rate_limit``: ``> 0`` [u unit per plant time unit], ``.inf`` for none (0 is refused:
  it would freeze the output).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

from chem_apc.config.diagnostics import DIAGNOSTICS_PERIOD_SPEC
from chem_apc.config.schema import MODEL_SELECTION_SPECS, REQUIRED, ParamSpec, Schema
from chem_apc.control.pid import PIDTuning
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

LOOP_ARRAYS = ("kp", "ti", "td", "u_min", "u_max", "rate_limit")

KP_SPAN_RATIO = 1.0e3
"""Largest |kp| in units of span(loop output) / span(loop measurement): beyond it a
measurement error of 0.1 % of its span moves the output over its whole span."""
TIME_SPAN = 1.0e6
"""Largest finite ti and td, in plant sample times."""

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
        "kp",
        "double_array",
        REQUIRED,
        "proportional gain per loop, not 0, |kp| <= 1000 x span(output) / span(measurement) "
        "[output/measurement unit]",
    ),
    ParamSpec(
        "ti",
        "double_array",
        REQUIRED,
        "integral time per loop, >= the plant's sample time; .inf: no integral action "
        "(0 is refused) [plant time unit]",
        lower=0.0,
        lower_open=True,
        allow_infinite=True,
    ),
    ParamSpec(
        "td", "double_array", (), "derivative time per loop (empty: 0) [plant time unit]", lower=0.0
    ),
    ParamSpec(
        "u_min",
        "double_array",
        (),
        "output lower limit per loop, within the plant input's limits (empty: its lower "
        "limit) [plant input unit]",
        allow_infinite=True,
    ),
    ParamSpec(
        "u_max",
        "double_array",
        (),
        "output upper limit per loop, within the plant input's limits (empty: its upper "
        "limit) [plant input unit]",
        allow_infinite=True,
    ),
    ParamSpec(
        "rate_limit",
        "double_array",
        (),
        "output rate limit per loop, > 0; .inf or empty: none (0 is refused) "
        "[output unit per plant time unit]",
        lower=0.0,
        lower_open=True,
        allow_infinite=True,
    ),
    ParamSpec(
        "manual",
        "string_array",
        (),
        "loops (by loop_setpoints name) in manual: their output held (bumpless back to auto)",
    ),
    DIAGNOSTICS_PERIOD_SPEC,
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


def _span(variable) -> float:
    return variable.scale


def _one_loop_reason(model: ProcessModel, values: Mapping[str, Any], i: int) -> str | None:
    """Why loop ``i``'s tuning is refused (name, value, range, unit), or ``None``."""
    loop = values["loop_setpoints"][i]
    y = model.outputs[model.index("outputs", values["loop_measurements"][i])]
    u = model.inputs[model.index("inputs", values["loop_outputs"][i])]
    dt, tu = model.sample_time, model.time_unit
    kp = float(values["kp"][i])
    kp_max = KP_SPAN_RATIO * _span(u) / _span(y)
    kp_unit = f"{u.unit}/{y.unit}"
    if kp == 0.0 or not abs(kp) <= kp_max:
        return (
            f"kp of loop '{loop}' = {kp:g} {kp_unit} is outside its range: not 0 (put the "
            f"loop in 'manual' to hold its output) and |kp| <= {kp_max:.6g} {kp_unit} "
            f"({KP_SPAN_RATIO:g} x span of {u.name} / span of {y.name})"
        )
    ti = float(values["ti"][i])
    if ti == 0.0:
        return (
            f"ti of loop '{loop}' = 0: no integral action is written .inf (ti: [.inf]); "
            f"an integral time is >= the sample time {dt:g} {tu}"
        )
    if not (math.isinf(ti) and ti > 0) and not dt <= ti <= TIME_SPAN * dt:
        return (
            f"ti of loop '{loop}' = {ti:g} {tu} is outside [{dt:g}, {TIME_SPAN * dt:g}] {tu} "
            f"(sample time .. {TIME_SPAN:g} sample times), or .inf for no integral action"
        )
    td = float(values["td"][i]) if values["td"] else 0.0
    if not 0.0 <= td <= TIME_SPAN * dt:
        return f"td of loop '{loop}' = {td:g} {tu} is outside [0, {TIME_SPAN * dt:g}] {tu}"
    lo = float(values["u_min"][i]) if values["u_min"] else u.lower
    hi = float(values["u_max"][i]) if values["u_max"] else u.upper
    if not (u.lower <= lo < hi <= u.upper):
        return (
            f"output limits of loop '{loop}' [u_min {lo:g}, u_max {hi:g}] {u.unit} must "
            f"satisfy u_min < u_max within the physical range of plant input {u.name} "
            f"[{u.lower:g}, {u.upper:g}] {u.unit}"
        )
    rate = float(values["rate_limit"][i]) if values["rate_limit"] else math.inf
    if not rate > 0.0:
        return (
            f"rate_limit of loop '{loop}' = {rate:g} would freeze the output: give a rate "
            f"> 0 {u.unit}/{tu}, or .inf for none"
        )
    return None


def loop_reason(model: ProcessModel, values: Mapping[str, Any]) -> str | None:
    """Why the loops' tunings are refused for ``model`` (the first reason), or ``None``."""
    for i in range(len(values["loop_setpoints"])):
        reason = _one_loop_reason(model, values, i)
        if reason:
            return reason
    return None


def tunings(model: ProcessModel, values: Mapping[str, Any]) -> list[PIDTuning]:
    """One :class:`PIDTuning` per loop from a validated configuration.

    Raises:
        ConfigError: naming the loop, the value and its range (:func:`loop_reason`).
    """
    reason = loop_reason(model, values)
    if reason:
        raise ConfigError(f"pid_node: {reason}")
    out = []
    for i, name in enumerate(values["loop_outputs"]):
        var = model.inputs[model.index("inputs", name)]

        def pick(key: str, default: float, i: int = i) -> float:
            return float(values[key][i]) if values[key] else default

        out.append(
            PIDTuning(
                kp=float(values["kp"][i]),
                ti=float(values["ti"][i]),
                td=pick("td", 0.0),
                u_min=pick("u_min", var.lower),
                u_max=pick("u_max", var.upper),
                rate_limit=pick("rate_limit", math.inf),
            )
        )
    return out
