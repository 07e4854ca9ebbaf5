"""The plant simulator's configuration: the schema of plant_sim_node, and building a
:class:`PlantSimulator` from a validated configuration.

Model-dependent groups are declared once the model is known:
``model_parameters.<name>`` (read-only overrides of model constants) and
``disturbances.<name>`` (initial value, changeable at run time as an override).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from chem_apc.config.diagnostics import DIAGNOSTICS_PERIOD_SPEC
from chem_apc.config.schema import MODEL_SELECTION_SPECS, ParamSpec, Schema, model_parameter_spec
from chem_apc.errors import ConfigError
from chem_apc.models import ProcessModel, create_model
from chem_apc.sim.schedule import DisturbanceSchedule
from chem_apc.sim.simulator import PlantSimulator

MODEL_PREFIXES = ("model_parameters.", "disturbances.")
NOISE_STD_MAX = 1.0e6
"""Largest noise standard deviation the schema takes [variable units]."""
NOISE_SCALE_MAX = 1.0
"""Largest noise standard deviation relative to its variable's scale (span of its
limits, else max(|nominal|, 1)): more is no longer noise but a broken sensor or plant."""

PLANT_TOPICS = ("measurements", "mv", "mv_applied", "disturbances", "setpoints")
"""The plant's own topics (relative): the RTO's handshake topic must be another."""

PLANT_SPECS = (
    *MODEL_SELECTION_SPECS,
    ParamSpec(
        "mode",
        "string",
        "lockstep",
        "'lockstep' (wait for the controller's answer to each step) or 'free_running'",
        choices=("lockstep", "free_running"),
        read_only=True,
    ),
    ParamSpec(
        "real_time_factor",
        "double",
        1.0,
        "free-running speed: simulated seconds per wall-clock second",
        lower=1e-3,
        upper=1e6,
    ),
    ParamSpec(
        "lockstep_timeout_s",
        "double",
        5.0,
        "wall-clock wait for the controller's answer before the last input is held",
        "s",
        lower=1e-3,
        upper=3600.0,
    ),
    ParamSpec(
        "controller_timeout_s",
        "double",
        5.0,
        "free running: wall-clock time without a move after which /diagnostics reports "
        "the controller quiet (the last input is held); lockstep: 'lockstep_timeout_s'",
        "s",
        lower=1e-3,
        upper=3600.0,
    ),
    ParamSpec(
        "startup_timeout_s",
        "double",
        30.0,
        "wall-clock wait at start for the controller (lockstep) and 'min_subscribers'",
        "s",
        lower=0.0,
        upper=3600.0,
        read_only=True,
    ),
    ParamSpec(
        "min_subscribers",
        "integer",
        0,
        "start only when 'measurements' has this many subscribers (a recorder, a "
        "monitor), or at the startup timeout",
        lower=0,
        upper=100,
        read_only=True,
    ),
    ParamSpec(
        "required_readers",
        "string_array",
        (),
        "nodes (full names, e.g. '/my_recorder') that must subscribe to 'measurements' "
        "before the first step, whoever else does (a monitor started beside a run does not "
        "make the plant start early), or the startup timeout; the scenario runner needs "
        "none: it activates the plant once its recorder reads every topic",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "duration",
        "double",
        50.0,
        "simulated time after which the node exits 0",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "sample_time",
        "double",
        0.0,
        "sample time; 0 takes the model's",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "initial_state",
        "double_array",
        (),
        "initial state, within the states' physical limits; empty: the nominal point",
        read_only=True,
    ),
    ParamSpec(
        "initial_input",
        "double_array",
        (),
        "MVs held until the first move arrives, within their limits; empty: nominal",
        read_only=True,
    ),
    ParamSpec(
        "measurement_noise_std",
        "double_array",
        (),
        "std of additive measurement noise per output, at most "
        f"{NOISE_SCALE_MAX:g} x the output's scale; empty: none",
        "output units",
        lower=0.0,
        upper=NOISE_STD_MAX,
    ),
    ParamSpec(
        "measured_disturbances",
        "string_array",
        (),
        "model disturbances the plant measures: published each step on 'disturbances', "
        "just before the measurement (a controller's feedforward)",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "rto_measurement_topic",
        "string",
        "",
        "lockstep RTO -> MPC -> plant: if set (with rto_ack_topic), each step's measurement "
        "goes here first and the plant waits for the RTO's acknowledgement before it "
        "publishes 'measurements' to the controller (deterministic hierarchy); empty: off",
        read_only=True,
    ),
    ParamSpec(
        "rto_ack_topic",
        "string",
        "",
        "the RTO's acknowledgement topic (rto_node 'ack_topic'); set with rto_measurement_topic",
        read_only=True,
    ),
    ParamSpec(
        "rto_ack_timeout_s",
        "double",
        20.0,
        "wall-clock wait for the RTO's acknowledgement; on a timeout the step goes on to "
        "the controller with a WARN and /diagnostics counts it (rto_ack_timeouts)",
        "s",
        lower=1e-3,
        upper=3600.0,
    ),
    ParamSpec(
        "process_noise_std",
        "double_array",
        (),
        "std of additive state noise per state per step, at most "
        f"{NOISE_SCALE_MAX:g} x the state's scale; empty: none",
        "state units",
        lower=0.0,
        upper=NOISE_STD_MAX,
    ),
    ParamSpec(
        "seed",
        "integer",
        0,
        "seed of the noise generator",
        lower=0,
        upper=2**63 - 1,
        read_only=True,
    ),
    ParamSpec(
        "disturbance_schedule.variables",
        "string_array",
        (),
        "disturbance of each scheduled event",
        read_only=True,
    ),
    ParamSpec(
        "disturbance_schedule.times",
        "double_array",
        (),
        "start of each event",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "disturbance_schedule.kinds",
        "string_array",
        (),
        "'step' or 'ramp' per event; empty: all steps",
        read_only=True,
    ),
    ParamSpec(
        "disturbance_schedule.values",
        "double_array",
        (),
        "value each event moves to",
        read_only=True,
    ),
    ParamSpec(
        "disturbance_schedule.durations",
        "double_array",
        (),
        "ramp duration per event (0 for steps)",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "setpoint_schedule.names",
        "string_array",
        (),
        "the operator's scenario: model outputs (and, on 'targets/schedule', inputs) the "
        "plant publishes targets for; empty: the plant publishes none",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "setpoint_schedule.initial", "double_array", (), "setpoints from t = 0", read_only=True
    ),
    ParamSpec(
        "setpoint_schedule.variables",
        "string_array",
        (),
        "CV of each setpoint step",
        read_only=True,
    ),
    ParamSpec(
        "setpoint_schedule.times",
        "double_array",
        (),
        "time of each setpoint step",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "setpoint_schedule.values", "double_array", (), "new setpoint of each step", read_only=True
    ),
    ParamSpec(
        "setpoint_schedule.topic",
        "string",
        "setpoints",
        "topic of the schedule's targets: 'targets/schedule' (the per-source topic a "
        "controller with target_source 'schedule' reads) or 'setpoints' (the shared topic "
        "of earlier scenarios)",
        choices=("setpoints", "targets/schedule"),
        read_only=True,
    ),
    DIAGNOSTICS_PERIOD_SPEC,
)

PLANT_SCHEMA = Schema("plant_sim_node", PLANT_SPECS)


def model_specs(model: ProcessModel) -> list[ParamSpec]:
    """The model-dependent parameters of plant_sim_node (and of mpc_node's model)."""
    specs = [
        model_parameter_spec(p, f"model constant: {p.description}", read_only=True)
        for p in model.parameters
    ]
    specs += [
        ParamSpec(
            f"disturbances.{v.name}",
            "double",
            v.nominal,
            f"disturbance value (settable at run time): {v.description}",
            v.unit,
            lower=v.lower,
            upper=v.upper,
        )
        for v in model.disturbances
    ]
    return specs


def model_from_config(values: Mapping[str, Any]) -> ProcessModel:
    """Build the model named in ``values`` with its ``model_parameters.*`` overrides."""
    overrides = {
        k[len("model_parameters.") :]: v
        for k, v in values.items()
        if k.startswith("model_parameters.")
    }
    return create_model(
        values["model"],
        overrides,
        values.get("model_module", ""),
        values.get("model_file", ""),
    )


def plant_schema_for(values: Mapping[str, Any]) -> tuple[Schema, dict, ProcessModel]:
    """Validate a plant configuration in two stages (static keys, then model keys).

    Returns the full schema, the complete validated values and the model.
    """
    first = PLANT_SCHEMA.validate(values, allow_prefixes=MODEL_PREFIXES)
    model = model_from_config(first)
    schema = Schema("plant_sim_node", PLANT_SPECS + tuple(model_specs(model)))
    full = schema.validate(values)
    _check_schedule_names(model, full)
    unknown = [n for n in full["measured_disturbances"] if n not in model.disturbance_names]
    if unknown:
        raise ConfigError(
            f"plant_sim_node: 'measured_disturbances' {unknown} are not disturbances of the "
            f"model '{model.name}'; it has {list(model.disturbance_names)}"
        )
    if bool(full["rto_measurement_topic"]) != bool(full["rto_ack_topic"]):
        raise ConfigError(
            "plant_sim_node: 'rto_measurement_topic' and 'rto_ack_topic' go together (the "
            "RTO's input and its acknowledgement, rto_node 'measurement_topic' and "
            "'ack_topic'); set both or neither"
        )
    if full["rto_measurement_topic"] in PLANT_TOPICS:
        raise ConfigError(
            f"plant_sim_node: 'rto_measurement_topic' must not be one of the plant's own "
            f"topics {list(PLANT_TOPICS)} (for example 'rto/measurements')"
        )
    return schema, full, model


def _check_schedule_names(model: ProcessModel, values: Mapping[str, Any]) -> None:
    """The setpoint schedule names only the model's outputs (and inputs on the per-source
    topic, where MV targets are allowed)."""
    names = values["setpoint_schedule.names"]
    allowed = list(model.output_names)
    if values["setpoint_schedule.topic"] == "targets/schedule":
        allowed += list(model.input_names)
    unknown = [n for n in names if n not in allowed]
    if unknown:
        raise ConfigError(
            f"plant_sim_node: 'setpoint_schedule.names' {unknown} are not variables of the "
            f"model '{model.name}'; it has {allowed}"
        )


def _optional(values: Mapping[str, Any], key: str):
    return list(values[key]) if values[key] else None


def simulator_from_config(model: ProcessModel, values: Mapping[str, Any]) -> PlantSimulator:
    """A :class:`PlantSimulator` configured from validated plant_sim_node values."""
    schedule = DisturbanceSchedule.from_arrays(
        values["disturbance_schedule.variables"],
        values["disturbance_schedule.times"],
        values["disturbance_schedule.kinds"],
        values["disturbance_schedule.values"],
        values["disturbance_schedule.durations"],
    )
    d0 = [values[f"disturbances.{n}"] for n in model.disturbance_names]
    _check_initial(model, values)
    for key, group in (("measurement_noise_std", "outputs"), ("process_noise_std", "states")):
        check_noise(model, values[key], group, key)
    try:
        return PlantSimulator(
            model,
            x0=_optional(values, "initial_state"),
            u0=_optional(values, "initial_input"),
            d0=d0,
            measurement_noise_std=_optional(values, "measurement_noise_std"),
            process_noise_std=_optional(values, "process_noise_std"),
            schedule=schedule,
            seed=values["seed"],
            dt=values["sample_time"] or None,
        )
    except ConfigError as exc:
        raise ConfigError(f"plant_sim_node: {exc}") from exc


def _check_initial(model: ProcessModel, values: Mapping[str, Any]) -> None:
    """Initial state and input: one value per variable, within its physical limits."""
    for key, group in (("initial_state", "states"), ("initial_input", "inputs")):
        given = values[key]
        if not given:
            continue
        variables = getattr(model, group)
        if len(given) != len(variables):
            raise ConfigError(
                f"plant_sim_node: '{key}' needs {len(variables)} values "
                f"{[v.name for v in variables]}, got {len(given)}"
            )
        for v, value in zip(variables, given):
            if not v.lower <= value <= v.upper:
                raise ConfigError(
                    f"plant_sim_node: '{key}' of '{v.name}' = {value:g} {v.unit} lies outside "
                    f"its physical limits [{v.lower:g}, {v.upper:g}]"
                )


def check_noise(model: ProcessModel, given, group: str, key: str) -> None:
    """A noise std per variable of ``group``, at most :data:`NOISE_SCALE_MAX` x its scale.

    Raises:
        ConfigError: naming ``key`` and the variable.
    """
    if not given:
        return
    variables = getattr(model, group)
    if len(given) != len(variables):
        raise ConfigError(
            f"'{key}' needs {len(variables)} values {[v.name for v in variables]}, got {len(given)}"
        )
    for v, std in zip(variables, given):
        if std > NOISE_SCALE_MAX * v.scale:
            raise ConfigError(
                f"'{key}' of '{v.name}' = {std:g} {v.unit} exceeds {NOISE_SCALE_MAX:g} x its "
                f"scale ({v.scale:g} {v.unit})"
            )


class SetpointSchedule:
    """The setpoint steps of a scenario, played by the plant in step with its time.

    The plant publishes the setpoints in force at step k just before step k's
    measurement, so a lockstep controller solves step k with them, and never earlier.
    """

    def __init__(self, names, initial, variables, times, values) -> None:
        self.names = tuple(names)
        if len(initial) != len(self.names):
            raise ConfigError(
                "plant_sim_node: 'setpoint_schedule.initial' needs one value per name in "
                f"'setpoint_schedule.names' {list(self.names)}, got {len(initial)}"
            )
        self.initial = [float(v) for v in initial]
        self.events = DisturbanceSchedule.from_arrays(variables, times, [], values, [])
        try:
            self.events.check_names(self.names)
        except ConfigError as exc:
            raise ConfigError(f"plant_sim_node: setpoint_schedule: {exc}") from exc

    @classmethod
    def from_config(cls, values: Mapping[str, Any]) -> SetpointSchedule | None:
        """The schedule of validated plant_sim_node values, or None if it has none."""
        if not values["setpoint_schedule.names"]:
            return None
        return cls(
            *(
                values[f"setpoint_schedule.{k}"]
                for k in ("names", "initial", "variables", "times", "values")
            )
        )

    def at(self, t: float) -> list[float]:
        """Setpoints in force at time ``t`` [model time unit]."""
        return [self.events.value(n, t, v) for n, v in zip(self.names, self.initial)]
