"""rto_node's parameter schema and the RTO layer built from a validated configuration.

Every model parameter is a tunable ROS parameter ``model_parameters.<name>`` (prices,
costs and constants alike; defaults: the model's values), so ``ros2 param set`` on a price
re-optimises at once without rebuilding the NLP. Extra limits are three parallel arrays
(``limit_names``, ``limit_lower``, ``limit_upper``), tunable as well.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import replace
from typing import Any

from chem_apc.config.diagnostics import DIAGNOSTICS_PERIOD_SPEC
from chem_apc.config.schema import MODEL_SELECTION_SPECS, ParamSpec, Schema, model_parameter_spec
from chem_apc.models.base import ProcessModel
from chem_apc.models.registry import create_model
from chem_apc.optimization.executor import make_executor
from chem_apc.optimization.rto import TRIGGERS, RealTimeOptimizer, RTOSettings
from chem_apc.optimization.ss_detection import SteadyStateSettings

MODEL_PREFIX = "model_parameters."

RTO_SPECS = MODEL_SELECTION_SPECS + (
    ParamSpec(
        "target_names",
        "string_array",
        (),
        "published targets: model inputs (MV targets) and/or outputs (CV setpoints); "
        "empty: every input",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "max_target_move",
        "double_array",
        (),
        "largest target change per execution, one per target (empty: unlimited) [target unit]",
        lower=0.0,
        allow_infinite=True,
    ),
    ParamSpec("trigger", "string", "period", "when the RTO runs", choices=TRIGGERS),
    ParamSpec(
        "period_steps",
        "integer",
        30,
        "measurements between executions (trigger 'period'; 30 = the chapter's 30 MPC cycles)",
        lower=1,
        upper=1_000_000,
    ),
    ParamSpec(
        "min_steps_between",
        "integer",
        30,
        "least measurements between executions (trigger 'steady_state')",
        lower=1,
        upper=1_000_000,
    ),
    ParamSpec("limit_names", "string_array", (), "variables or constraints with extra limits"),
    ParamSpec(
        "limit_lower", "double_array", (), "lower limits, one per limit_names", allow_infinite=True
    ),
    ParamSpec(
        "limit_upper", "double_array", (), "upper limits, one per limit_names", allow_infinite=True
    ),
    ParamSpec(
        "disturbances",
        "double_array",
        (),
        "disturbance values the RTO optimises for, model order (empty: nominal)",
    ),
    ParamSpec(
        "estimated_parameters",
        "string_array",
        (),
        "model parameters adapted from steady-state measurements (empty: no adaptation)",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "estimation_outputs",
        "string_array",
        (),
        "measured outputs the estimation fits",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "estimation_sigma",
        "double_array",
        (),
        "noise standard deviation per estimation output (empty: 1) [output unit]",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_variables",
        "string_array",
        (),
        "outputs watched by steady-state detection (empty: estimation outputs, else all)",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "ss_noise_floor",
        "double_array",
        (),
        "sensor noise variance per ss variable (empty: (1e-3 scale)^2) [unit^2]",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_max_drift",
        "double_array",
        (),
        "largest change over the window still steady, per ss variable (empty: 1e-3 scale)",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_lambda1",
        "double",
        0.2,
        "filter factor of the mean",
        lower=0.001,
        upper=1.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_lambda2",
        "double",
        0.2,
        "filter factor of the deviation variance",
        lower=0.001,
        upper=1.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_lambda3",
        "double",
        0.2,
        "filter factor of the difference variance",
        lower=0.001,
        upper=1.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_r_steady",
        "double",
        2.0,
        "R below which a variable turns steady",
        lower=1.0,
        upper=100.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_r_transient",
        "double",
        2.5,
        "R above which it turns transient again",
        lower=1.0,
        upper=100.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_window",
        "integer",
        30,
        "samples of the slope test",
        lower=3,
        upper=100000,
        read_only=True,
    ),
    ParamSpec(
        "ss_t_critical",
        "double",
        4.0,
        "t statistic of a significant slope",
        lower=0.1,
        upper=100.0,
        read_only=True,
    ),
    ParamSpec(
        "ss_hold_samples",
        "integer",
        5,
        "consecutive passing samples for steady",
        lower=1,
        upper=100000,
        read_only=True,
    ),
    ParamSpec(
        "measurement_topic",
        "string",
        "measurements",
        "topic of the plant's measurements (a regulatory layer may give the RTO its own)",
        read_only=True,
    ),
    ParamSpec(
        "ack_topic",
        "string",
        "",
        "if set, a named array [step, executed] published after each measurement is "
        "handled (targets first): lets a lockstep layer wait for the RTO's answer",
        read_only=True,
    ),
    ParamSpec(
        "measured_disturbances",
        "string_array",
        (),
        "model disturbances taken from the plant's 'disturbances' topic (plant_sim_node "
        "measured_disturbances): the RTO optimises for their measured values, the rest "
        "from 'disturbances'; implausible values are refused with a diagnostic",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "disturbance_tolerance",
        "double_array",
        (),
        "per measured disturbance, the change since the last optimisation that "
        "re-optimises at once (as a price change does); empty: 1 % of its scale "
        "[disturbance unit]",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "drive_plant",
        "bool",
        False,
        "RTO-to-plant (a steady-state plant with no MPC): also publish the targets on 'mv' "
        "in answer to every measurement; target_names must hold every model input",
        read_only=True,
    ),
    ParamSpec(
        "multistart",
        "integer",
        0,
        "extra starts of the global check per optimisation",
        lower=0,
        upper=1000,
        read_only=True,
    ),
    ParamSpec(
        "executor",
        "string",
        "inprocess",
        "where multi-start solves run: inprocess, pool, ray, ray:<address>",
        read_only=True,
    ),
    DIAGNOSTICS_PERIOD_SPEC,
)


def _limits_consistent(values: Mapping[str, Any]) -> str | None:
    n = len(values["limit_names"])
    if len(values["limit_lower"]) != n or len(values["limit_upper"]) != n:
        return "limit_names, limit_lower and limit_upper need the same length"
    for name, lo, hi in zip(values["limit_names"], values["limit_lower"], values["limit_upper"]):
        if lo > hi:
            return f"limit on '{name}': lower {lo} > upper {hi}"
    return None


def _moves_consistent(values: Mapping[str, Any]) -> str | None:
    moves = values["max_target_move"]
    if moves and values["target_names"] and len(moves) != len(values["target_names"]):
        return "max_target_move needs one value per target_names entry (or none)"
    return None


def model_parameter_specs(model: ProcessModel) -> tuple[ParamSpec, ...]:
    """One tunable double per model parameter (prices, costs, constants)."""
    return tuple(
        model_parameter_spec(
            replace(p, value=float(model.p[p.name])), p.description or p.name, read_only=False
        )
        for p in model.parameters
    )


def rto_schema_for(values: Mapping[str, Any]) -> tuple[Schema, dict, ProcessModel]:
    """Validate an rto_node configuration (static keys, then the model's parameters)."""
    checks = (_limits_consistent, _moves_consistent)
    first = Schema("rto_node", RTO_SPECS, checks).validate(values, allow_prefixes=(MODEL_PREFIX,))
    overrides = {k[len(MODEL_PREFIX) :]: v for k, v in first.items() if k.startswith(MODEL_PREFIX)}
    model = create_model(first["model"], overrides, first["model_module"], first["model_file"])
    schema = Schema("rto_node", RTO_SPECS + model_parameter_specs(model), checks)
    return schema, schema.validate(values), model


def limits_of(values: Mapping[str, Any]) -> dict[str, tuple[float, float]]:
    return {
        n: (float(lo), float(hi))
        for n, lo, hi in zip(values["limit_names"], values["limit_lower"], values["limit_upper"])
    }


def targets_of(model: ProcessModel, values: Mapping[str, Any]) -> tuple[str, ...]:
    return tuple(values["target_names"]) or model.input_names


def settings_of(model: ProcessModel, values: Mapping[str, Any]) -> RTOSettings:
    targets = targets_of(model, values)
    moves = values["max_target_move"]
    return RTOSettings(
        target_names=targets,
        max_move={n: float(v) for n, v in zip(targets, moves) if math.isfinite(v)},
        trigger=values["trigger"],
        period_steps=int(values["period_steps"]),
        min_steps_between=int(values["min_steps_between"]),
        estimated=tuple(values["estimated_parameters"]),
        measured=tuple(values["estimation_outputs"]),
        sigma=tuple(values["estimation_sigma"]),
        ss_variables=tuple(values["ss_variables"]),
        ss_noise_floor=tuple(values["ss_noise_floor"]),
        ss_max_drift=tuple(values["ss_max_drift"]),
        ss=SteadyStateSettings(
            lambda1=values["ss_lambda1"],
            lambda2=values["ss_lambda2"],
            lambda3=values["ss_lambda3"],
            r_steady=values["ss_r_steady"],
            r_transient=values["ss_r_transient"],
            window=int(values["ss_window"]),
            t_critical=values["ss_t_critical"],
            hold_samples=int(values["ss_hold_samples"]),
        ),
    )


def operator_parameters(model: ProcessModel, values: Mapping[str, Any]) -> dict[str, float]:
    """The ``model_parameters.*`` values that differ from the model's own."""
    out = {}
    for p in model.parameters:
        v = float(values.get(f"{MODEL_PREFIX}{p.name}", model.p[p.name]))
        if v != model.p[p.name]:
            out[p.name] = v
    return out


def rto_from_config(model: ProcessModel, values: Mapping[str, Any]) -> RealTimeOptimizer:
    """The RTO layer of a validated rto_node configuration."""
    executor = make_executor(values["executor"]) if values["multistart"] else None
    rto = RealTimeOptimizer(
        model,
        settings_of(model, values),
        extra_limits=limits_of(values),
        multistart=int(values["multistart"]),
        executor=executor,
    )
    rto.set_parameters(operator_parameters(model, values))
    return rto


RTO_DOC_SCHEMA = Schema("rto_node", RTO_SPECS, (_limits_consistent, _moves_consistent))
"""rto_node's model-independent parameters, for its table in docs/nodes.md (the model's
``model_parameters.<name>`` come on top, one per model parameter)."""
