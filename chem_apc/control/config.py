"""The MPC configuration: one typed schema for mpc_node, the controllers and the tests.

Array parameters left empty take the model's values (its bounds, rate limits, nominal
point) or a neutral default (unit weights), so a scenario YAML names only what it tunes.
Structural parameters (``read_only``) fix the problem's size and are set at start;
the others are validated and take effect at the next step.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import Any

import numpy as np

from chem_apc.config.diagnostics import DIAGNOSTICS_PERIOD_SPEC
from chem_apc.config.schema import MODEL_SELECTION_SPECS, ParamSpec, Schema
from chem_apc.control.nlp_backends import NLP_SOLVERS, QP_SOLVERS
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

INF = math.inf
WEIGHT_MAX = 1.0e6
"""Largest tracking, move and MV weight: weights are of scaled variables (unit weights are
neutral), so 1e6 already makes every other term negligible; larger ones only ruin the
QP's conditioning."""
PENALTY_MAX = 1.0e8
"""Largest soft-limit penalty weight (the default 1e4 is already exact for most plants)."""
NOISE_STD_MAX = 1.0e6
"""Largest estimator noise standard deviation [variable units]."""


def _horizons(values: Mapping[str, Any]) -> str | None:
    if values["control_horizon"] > values["prediction_horizon"]:
        return (
            f"'control_horizon' ({values['control_horizon']}) must not exceed "
            f"'prediction_horizon' ({values['prediction_horizon']})"
        )
    return None


def _ordered(lower: str, upper: str):
    def check(values: Mapping[str, Any]) -> str | None:
        lo, hi = values.get(lower, ()), values.get(upper, ())
        if lo and hi and len(lo) == len(hi) and any(a > b for a, b in zip(lo, hi)):
            return f"'{lower}' {list(lo)} must not exceed '{upper}' {list(hi)}"
        return None

    return check


MPC_SPECS = (
    *MODEL_SELECTION_SPECS,
    ParamSpec(
        "controller",
        "string",
        "linear",
        "registered controller: 'linear' (OSQP QP), 'nonlinear' (CasADi, see nlp_solver) or one "
        "that 'controller_module' registers",
        read_only=True,
    ),
    ParamSpec(
        "controller_module",
        "string",
        "",
        "a user's controller module (.py path or dotted name) that calls "
        "chem_apc.control.register_controller",
        read_only=True,
    ),
    ParamSpec(
        "sample_time",
        "double",
        0.0,
        "control interval; 0 takes the model's",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "prediction_horizon",
        "integer",
        10,
        "prediction horizon Np",
        "steps",
        lower=1,
        upper=500,
        read_only=True,
    ),
    ParamSpec(
        "control_horizon",
        "integer",
        5,
        "control horizon Nc (moves after Nc are held)",
        "steps",
        lower=1,
        upper=500,
        read_only=True,
    ),
    ParamSpec(
        "cv_names",
        "string_array",
        (),
        "controlled outputs; empty: all model outputs",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "estimated_disturbances",
        "string_array",
        (),
        "model disturbances estimated as random walks for offset-free control; "
        "empty: one output-bias disturbance per measured output",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "measured_disturbances",
        "string_array",
        (),
        "model disturbances the plant measures (topic 'disturbances'): taken as "
        "feedforward, not estimated; none of them may be in 'estimated_disturbances'",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "estimator",
        "string",
        "kalman",
        "'kalman' (linear KF / EKF on the augmented model), 'bias' (filtered output bias) "
        "or 'none' (states measured, no offset correction)",
        choices=("kalman", "bias", "none"),
        read_only=True,
    ),
    ParamSpec(
        "process_noise",
        "double_array",
        (),
        "state noise std per state; empty: 1 % of scale",
        "state units",
        lower=0.0,
        upper=NOISE_STD_MAX,
        read_only=True,
    ),
    ParamSpec(
        "disturbance_noise",
        "double_array",
        (),
        "random-walk std per estimated disturbance per step; empty: 1 % of scale",
        lower=0.0,
        upper=NOISE_STD_MAX,
        read_only=True,
    ),
    ParamSpec(
        "measurement_noise",
        "double_array",
        (),
        "measurement noise std per output; empty: 1 % of scale",
        "output units",
        lower=0.0,
        upper=NOISE_STD_MAX,
        read_only=True,
    ),
    ParamSpec(
        "bias_filter",
        "double",
        0.5,
        "filter factor of the 'bias' estimator (1: no filter)",
        lower=0.0,
        upper=1.0,
        read_only=True,
    ),
    ParamSpec("max_iterations", "integer", 4000, "solver iteration limit", lower=1, read_only=True),
    # ---- nonlinear MPC solver (chem_apc.control.nlp_backends)
    ParamSpec(
        "nlp_solver",
        "string",
        "rti_condensed",
        "nonlinear MPC: 'rti_condensed' (the real-time iteration with the states condensed "
        "out, dense QP by DAQP), 'rti' (real-time iteration: one Gauss-Newton SQP step per "
        "sample on the sparse QP, by HPIPM), 'ipopt' (the full NLP to "
        "convergence), 'fatrop', 'sqp' or 'sqp_rti' (CasADi sqpmethod, exact Hessian)",
        choices=NLP_SOLVERS,
        read_only=True,
    ),
    ParamSpec(
        "qp_solver",
        "string",
        "",
        "nonlinear MPC: QP solver of 'rti_condensed' ('daqp' only), 'rti', 'sqp' and "
        "'sqp_rti'; empty: the solver's own ('daqp' for 'rti_condensed', 'hpipm', the "
        "fast choice, for the others)",
        choices=("", *QP_SOLVERS),
        read_only=True,
    ),
    ParamSpec(
        "nlp_solver_options",
        "string",
        "",
        "nonlinear MPC: solver options as a YAML/JSON mapping, e.g. '{tol: 1.0e-8}' "
        "(IPOPT's for 'ipopt', fatrop's, sqpmethod's; for 'rti' the QP solver's and "
        "'hessian_regularization')",
        read_only=True,
    ),
    ParamSpec(
        "integrator_substeps",
        "integer",
        2,
        "nonlinear MPC: RK4 steps per control interval in the prediction",
        lower=1,
        upper=100,
        read_only=True,
    ),
    ParamSpec(
        "compile",
        "bool",
        False,
        "nonlinear MPC 'rti' and 'rti_condensed': compile the QP data with gcc once, cached in "
        "$CHEM_APC_CACHE or ~/.cache/chem_apc",
        read_only=True,
    ),
    ParamSpec(
        "rti_globalisation",
        "string",
        "ipopt",
        "nonlinear MPC 'rti_condensed', 'rti', 'sqp_rti': 'ipopt' solves a cold start, a "
        "restart after a failure, a step whose targets moved (see target_tolerance) or "
        "whose real-time step's KKT residual exceeds its tolerance (rti_residual) to "
        "convergence by IPOPT "
        "before the real-time iterations go on; 'none': the real-time iteration alone",
        choices=("ipopt", "none"),
        read_only=True,
    ),
    ParamSpec(
        "rti_residual_tolerance",
        "double",
        1.0e-3,
        "nonlinear MPC: largest KKT residual after a real-time iteration accepted without "
        "a globalised solve: its shooting gaps, max |x_k+1 - F(x_k, u_k)| of the scaled states",
        "fraction of scale",
        lower=0.0,
    ),
    ParamSpec(
        "rti_residual",
        "string",
        "dual",
        "nonlinear MPC: the KKT residual compared with rti_residual_tolerance: 'gaps' (the "
        "shooting gaps after the real-time step, one function call), 'dual' (the gaps and, "
        "where the first move is held at a limit, against rti_dual_tolerance the reduced "
        "gradient of the Lagrangian at the new iterate with the QP's multipliers, as the "
        "step it asks for: one function call for both; 'rti_condensed' only, the gaps "
        "alone elsewhere) or 'newton' (also the next Newton-type step from it, one more QP "
        "a step)",
        choices=("gaps", "dual", "newton"),
        read_only=True,
    ),
    ParamSpec(
        "rti_dual_tolerance",
        "double",
        1.0e-2,
        "nonlinear MPC, rti_residual 'dual': largest dual residual after a real-time "
        "iteration accepted without a globalised solve (the Lagrangian's reduced gradient "
        "at the new iterate over the Gauss-Newton Hessian's diagonal, per move)",
        "fraction of scale",
        lower=0.0,
    ),
    ParamSpec(
        "qp_max_iterations",
        "integer",
        1000,
        "nonlinear MPC: iteration limit of each QP solve of the real-time iteration and "
        "sqpmethod (DAQP, qpOASES; HPIPM at most 100, OSQP its own 4000)",
        lower=1,
        read_only=True,
    ),
    ParamSpec(
        "target_tolerance",
        "double",
        3.0e-3,
        "nonlinear MPC: solve the steady-state target again only when the estimated "
        "disturbances, bias, setpoints or MV references move by more than this fraction of "
        "their scale; 0: every step. A real-time iteration is globalised when setpoints, "
        "MV targets or measured disturbances move by more than it between steps",
        lower=0.0,
    ),
    ParamSpec(
        "setpoint_preview",
        "bool",
        False,
        "use a known future setpoint trajectory when one is given (the core API only)",
        read_only=True,
    ),
    # ---- tunable
    ParamSpec(
        "setpoints",
        "double_array",
        (),
        "CV targets; empty: the model's nominal outputs",
        "output units",
    ),
    ParamSpec(
        "cv_weights",
        "double_array",
        (),
        "tracking weight per CV (of CV/scale); empty: 1",
        lower=0.0,
        upper=WEIGHT_MAX,
    ),
    ParamSpec(
        "move_weights",
        "double_array",
        (),
        "move-suppression weight per MV (of move/scale), first move included; empty: 0.1",
        lower=0.0,
        upper=WEIGHT_MAX,
    ),
    ParamSpec(
        "mv_weights",
        "double_array",
        (),
        "weight per MV on its distance to the steady-state target; empty: 0",
        lower=0.0,
        upper=WEIGHT_MAX,
    ),
    ParamSpec(
        "mv_lower", "double_array", (), "hard MV lower limits; empty: model bounds", "input units"
    ),
    ParamSpec(
        "mv_upper", "double_array", (), "hard MV upper limits; empty: model bounds", "input units"
    ),
    ParamSpec(
        "mv_rate_limits",
        "double_array",
        (),
        "largest move per control interval; empty: model rate limit x interval",
        "input units per interval",
        lower=0.0,
    ),
    ParamSpec(
        "cv_lower",
        "double_array",
        (),
        "soft CV lower limits; -inf: none; empty: none",
        "output units",
        allow_infinite=True,
    ),
    ParamSpec(
        "cv_upper",
        "double_array",
        (),
        "soft CV upper limits; inf: none; empty: none",
        "output units",
        allow_infinite=True,
    ),
    ParamSpec(
        "soft_limit_weight",
        "double",
        1.0e4,
        "exact-penalty weight on soft CV limit violation (of violation/scale)",
        lower=0.0,
        upper=PENALTY_MAX,
    ),
    ParamSpec(
        "max_consecutive_failures",
        "integer",
        3,
        "failed solves in a row before the safe move is held with ERROR",
        lower=1,
    ),
)

DEFAULT_QP_SOLVER = {"rti_condensed": "daqp"}
"""The QP solver an empty ``qp_solver`` means, per ``nlp_solver`` (else ``hpipm``)."""

MPC_SCHEMA = Schema(
    "mpc",
    MPC_SPECS,
    (_horizons, _ordered("mv_lower", "mv_upper"), _ordered("cv_lower", "cv_upper")),
)


@dataclass
class MPCSettings:
    """A validated MPC configuration resolved against a model: every array filled in.

    Units are the model's; rates are per control interval.
    """

    controller: str
    controller_module: str
    sample_time: float
    prediction_horizon: int
    control_horizon: int
    cv_names: tuple[str, ...]
    cv_index: np.ndarray
    estimated_disturbances: tuple[str, ...]
    estimator: str
    process_noise: np.ndarray
    disturbance_noise: np.ndarray
    measurement_noise: np.ndarray
    bias_filter: float
    max_iterations: int
    setpoint_preview: bool
    setpoints: np.ndarray
    cv_weights: np.ndarray
    move_weights: np.ndarray
    mv_weights: np.ndarray
    mv_lower: np.ndarray
    mv_upper: np.ndarray
    mv_rate_limits: np.ndarray
    cv_lower: np.ndarray
    cv_upper: np.ndarray
    soft_limit_weight: float
    max_consecutive_failures: int
    nlp_solver: str = "rti_condensed"
    qp_solver: str = "daqp"
    nlp_solver_options: dict = field(default_factory=dict)
    integrator_substeps: int = 2
    compile: bool = False
    target_tolerance: float = 3.0e-3
    rti_globalisation: str = "ipopt"
    rti_residual_tolerance: float = 1.0e-3
    rti_residual: str = "dual"
    rti_dual_tolerance: float = 1.0e-2
    qp_max_iterations: int = 1000
    measured_disturbances: tuple[str, ...] = ()


def _field_names() -> set[str]:
    """Names of the :class:`MPCSettings` fields."""
    return {f.name for f in fields(MPCSettings)}


def _array(values: Mapping[str, Any], key: str, n: int, default: np.ndarray) -> np.ndarray:
    given = values.get(key, ())
    if not given:
        return np.array(default, float)
    if len(given) != n:
        raise ConfigError(f"'{key}' needs {n} values (one per variable), got {len(given)}")
    return np.array(given, float)


def resolve_settings(model: ProcessModel, values: Mapping[str, Any]) -> MPCSettings:
    """Validate ``values`` against :data:`MPC_SCHEMA` and fill the arrays from ``model``.

    Raises:
        ConfigError: naming the parameter, for any bad value.
    """
    v = MPC_SCHEMA.validate(values, allow_prefixes=("model_parameters.",))
    from chem_apc.control.registry import controller_factory

    controller_factory(v["controller"], v["controller_module"])  # ConfigError if unknown
    dt = v["sample_time"] or model.sample_time
    if not model.continuous and not np.isclose(dt, model.sample_time):
        raise ConfigError(
            f"'sample_time' must be {model.sample_time} for the discrete model "
            f"'{model.name}' (or 0 to take it)"
        )
    cv_names = tuple(v["cv_names"]) or model.output_names
    cv_index = np.array([model.index("outputs", n) for n in cv_names], int)
    for n in (*v["estimated_disturbances"], *v["measured_disturbances"]):
        model.index("disturbances", n)
    both = sorted(set(v["estimated_disturbances"]) & set(v["measured_disturbances"]))
    if both:
        raise ConfigError(
            f"{both} are in both 'measured_disturbances' and 'estimated_disturbances'; a "
            "measured disturbance is taken from the plant, not estimated: name it once"
        )
    ncv, nu = len(cv_names), model.nu
    out_vars = [model.outputs[i] for i in cv_index]
    u_lo, u_hi = model.bounds("inputs")
    rate = np.array([iv.rate_limit * dt for iv in model.inputs])
    s = MPCSettings(
        controller=v["controller"],
        controller_module=v["controller_module"],
        sample_time=dt,
        prediction_horizon=v["prediction_horizon"],
        control_horizon=v["control_horizon"],
        cv_names=cv_names,
        cv_index=cv_index,
        estimated_disturbances=tuple(v["estimated_disturbances"]),
        measured_disturbances=tuple(v["measured_disturbances"]),
        estimator=v["estimator"],
        process_noise=_array(v, "process_noise", model.nx, [0.01 * x.scale for x in model.states]),
        disturbance_noise=_array(
            v,
            "disturbance_noise",
            len(v["estimated_disturbances"]) or model.ny,
            [
                0.01 * model.disturbances[model.index("disturbances", n)].scale
                for n in v["estimated_disturbances"]
            ]
            or [0.01 * y.scale for y in model.outputs],
        ),
        measurement_noise=_array(
            v, "measurement_noise", model.ny, [0.01 * y.scale for y in model.outputs]
        ),
        bias_filter=v["bias_filter"],
        max_iterations=v["max_iterations"],
        setpoint_preview=v["setpoint_preview"],
        setpoints=_array(v, "setpoints", ncv, [o.nominal for o in out_vars]),
        cv_weights=_array(v, "cv_weights", ncv, np.ones(ncv)),
        move_weights=_array(v, "move_weights", nu, np.full(nu, 0.1)),
        mv_weights=_array(v, "mv_weights", nu, np.zeros(nu)),
        mv_lower=_array(v, "mv_lower", nu, u_lo),
        mv_upper=_array(v, "mv_upper", nu, u_hi),
        mv_rate_limits=_array(v, "mv_rate_limits", nu, rate),
        cv_lower=_array(v, "cv_lower", ncv, np.full(ncv, -INF)),
        cv_upper=_array(v, "cv_upper", ncv, np.full(ncv, INF)),
        soft_limit_weight=v["soft_limit_weight"],
        max_consecutive_failures=v["max_consecutive_failures"],
        nlp_solver=v["nlp_solver"],
        qp_solver=v["qp_solver"] or DEFAULT_QP_SOLVER.get(v["nlp_solver"], "hpipm"),
        nlp_solver_options=_options_mapping(v["nlp_solver_options"]),
        integrator_substeps=v["integrator_substeps"],
        compile=v["compile"],
        target_tolerance=v["target_tolerance"],
        rti_globalisation=v["rti_globalisation"],
        rti_residual_tolerance=v["rti_residual_tolerance"],
        rti_residual=v["rti_residual"],
        rti_dual_tolerance=v["rti_dual_tolerance"],
        qp_max_iterations=v["qp_max_iterations"],
    )
    _check_physical(model, s)
    return s


def _options_mapping(text: str) -> dict:
    """``nlp_solver_options``: a YAML/JSON mapping (empty: none)."""
    if not text.strip():
        return {}
    import yaml

    try:
        parsed = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ConfigError(f"'nlp_solver_options' is not YAML/JSON: {exc}") from exc
    if not isinstance(parsed, dict):
        raise ConfigError(
            f"'nlp_solver_options' must be a mapping such as '{{tol: 1.0e-8}}', got {text!r}"
        )
    return parsed


def _check_physical(model: ProcessModel, s: MPCSettings) -> None:
    u_lo, u_hi = model.bounds("inputs")
    for i, iv in enumerate(model.inputs):
        if s.mv_lower[i] < u_lo[i] or s.mv_upper[i] > u_hi[i]:
            raise ConfigError(
                f"MV limits of '{iv.name}' [{s.mv_lower[i]:g}, {s.mv_upper[i]:g}] {iv.unit} "
                f"must lie within its physical range [{u_lo[i]:g}, {u_hi[i]:g}]"
            )
        if s.mv_lower[i] > s.mv_upper[i]:
            raise ConfigError(f"'mv_lower' of '{iv.name}' exceeds 'mv_upper'")
        if not s.mv_rate_limits[i] > 0:
            raise ConfigError(f"'mv_rate_limits' of '{iv.name}' must be > 0")
    _check_soft_limits(model, s)


def _check_soft_limits(model: ProcessModel, s: MPCSettings) -> None:
    """A finite soft CV limit lies in its CV's plausible range (a 1e300 would wreck the
    QP's scaling and cost fallback steps); no limit is written inf."""
    from chem_apc.models.plausibility import MEASUREMENT_MARGIN, plausible_range

    for key, limits in (("cv_lower", s.cv_lower), ("cv_upper", s.cv_upper)):
        for j, value in zip(s.cv_index, limits):
            cv = model.outputs[j]
            lo, hi = plausible_range(cv, MEASUREMENT_MARGIN)
            if math.isfinite(value) and not lo <= value <= hi:
                raise ConfigError(
                    f"'{key}' of '{cv.name}' = {value:g} {cv.unit} is outside its plausible "
                    f"range [{lo:g}, {hi:g}]; write {'-' if key == 'cv_lower' else ''}.inf "
                    "for no limit"
                )


def update_settings(
    model: ProcessModel,
    settings: MPCSettings,
    current: Mapping[str, Any],
    changes: Mapping[str, Any],
) -> MPCSettings:
    """A new :class:`MPCSettings` with run-time ``changes`` applied, or ConfigError."""
    reason = MPC_SCHEMA.change_reason(current, changes)
    if reason:
        raise ConfigError(reason)
    merged = dict(current)
    merged.update(changes)
    return resolve_settings(model, merged)


TARGET_SOURCES = ("setpoints", "operator", "schedule", "rto")
"""Where a controller node takes its targets from: ``setpoints`` (the one shared topic
of earlier scenarios, CVs only, every CV named) or ``targets/<source>``."""

CONTROLLER_NODE_SPECS = (
    ParamSpec(
        "enabled",
        "bool",
        True,
        "operator switch: off publishes no moves; on starts from the current move",
    ),
    ParamSpec(
        "trigger",
        "string",
        "measurement",
        "'measurement' (solve on each measurement: lockstep) or 'timer' (every interval)",
        choices=("measurement", "timer"),
        read_only=True,
    ),
    ParamSpec(
        "stale_after_intervals",
        "double",
        3.0,
        "timer trigger: a measurement older than this many intervals is stale",
        "intervals",
        lower=0.5,
        upper=1.0e6,
    ),
    ParamSpec(
        "measurement_timeout_s",
        "double",
        10.0,
        "wall-clock time without any measurement after which /diagnostics reports the "
        "plant silent (ERROR), whatever the trigger and the state of /clock",
        "s",
        lower=0.1,
        upper=86400.0,
    ),
    ParamSpec(
        "wait_for_setpoints",
        "bool",
        False,
        "hold the current move until the first targets message of the active source "
        "arrives (a restarted controller then never acts on the YAML's targets)",
        read_only=True,
    ),
    ParamSpec(
        "initial_move",
        "double_array",
        (),
        "move assumed before any MV readback arrives, within the MV limits; empty: the "
        "model's nominal inputs",
        "input units",
        read_only=True,
    ),
    ParamSpec(
        "target_source",
        "string",
        "setpoints",
        "the one source of targets: 'setpoints' (topic 'setpoints', every CV), or "
        "'operator', 'schedule', 'rto' (latched topic 'targets/<source>', any CVs and MVs); "
        "switchable at run time: the current targets are kept until the new source's arrive",
        choices=TARGET_SOURCES,
    ),
    ParamSpec(
        "cv_out_of_objective",
        "string_array",
        (),
        "CVs taken out of the objective (setpoint and soft limits ignored); tunable",
    ),
    ParamSpec(
        "mv_out_of_service",
        "string_array",
        (),
        "MVs out of service: held at their value when taken out, the others optimised; tunable",
    ),
    DIAGNOSTICS_PERIOD_SPEC,
)
"""Parameters of every controller node (chem_apc.ros.controller_node.ControllerNode)."""

MPC_NODE_SPECS = CONTROLLER_NODE_SPECS


MPC_DOC_SCHEMA = Schema("mpc_node", MPC_SPECS + MPC_NODE_SPECS, MPC_SCHEMA.cross_checks)
"""mpc_node's parameters for the documentation (the model's constants, one group of
``model_parameters.<name>`` per model, are added by :func:`mpc_node_schema`)."""


def controller_values(values: Mapping[str, Any]) -> dict:
    """The controller's share of mpc_node parameters (node-only ones left out)."""
    return {
        k: v
        for k, v in values.items()
        if k in MPC_SCHEMA.specs or k.startswith("model_parameters.")
    }


def mpc_node_schema(model: ProcessModel) -> Schema:
    """The full schema of mpc_node for ``model`` (controller, node, model constants)."""
    model_consts = tuple(
        ParamSpec(
            f"model_parameters.{p.name}",
            "double",
            p.value,
            f"controller model constant: {p.description}",
            p.unit,
            read_only=True,
        )
        for p in model.parameters
    )
    return Schema("mpc_node", MPC_SPECS + MPC_NODE_SPECS + model_consts, MPC_SCHEMA.cross_checks)


STRUCTURAL_SETTINGS = tuple(
    spec.name for spec in MPC_SPECS if spec.read_only and spec.name in _field_names()
)
"""Settings fixed when a controller is built (problem size, estimator): a controller's
``update_settings`` refuses a change of any of them."""
