"""A learned policy as a :class:`~chem_apc.control.interface.Controller`.

Registered as ``learned_policy`` in the controller registry, so ``rl_policy_node`` (or any
controller node, via ``controller_module: chem_apc.learning.controller``) runs it like an
MPC: same ``initialize``/``step`` contract, same result type, and the node base's safety
filter on every move. What it adds to the contract:

* a setpoint outside the range the policy was trained on (the artifact's
  ``setpoint_range``, bounds inclusive), or an observation outside its training range (a
  feature outside the range the network was trained on, see
  :class:`~chem_apc.learning.features.ObservationScaling`), holds ``u_prev`` with status
  ``NOT_SOLVED``, WARN, and says why; after ``max_consecutive_holds`` holds in a row
  (counted in ``consecutive_failures``) the hold is reported at ERROR;
* ``result.timing.step`` and ``diagnostics['inference_ms']`` are the inference time;
* batch policies count time from the last ``initialize`` (or the first step), one
  sample per ``step``: the batch starts when the controller is switched on.

No stable-baselines3 here: the policy is the torch-only artifact of
:mod:`chem_apc.learning.policy`.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from chem_apc.config.schema import MODEL_SELECTION_SPECS, REQUIRED, ParamSpec, Schema
from chem_apc.control.interface import VariableModes, vector
from chem_apc.control.registry import register_controller
from chem_apc.control.result import DiagnosticLevel, MPCResult, SolveStatus, StepTiming
from chem_apc.errors import ConfigError
from chem_apc.learning.policy import LearnedPolicy
from chem_apc.models.base import ProcessModel


@dataclass(frozen=True)
class PolicySettings:
    """Settings of a :class:`PolicyController`.

    Attributes:
        policy: a shipped artifact name ('batch_dqn', 'cstr_ppo') or a ``<stem>`` path.
        sample_time: control interval [model time unit]; must be the policy's.
        max_consecutive_holds: holds in a row (setpoint or observation outside the
            training range, non-finite input) after which a hold is reported at ERROR.
    """

    policy: str
    sample_time: float = 0.0
    max_consecutive_holds: int = 3


class PolicyController:
    """Runs a :class:`LearnedPolicy` under the controller contract."""

    def __init__(self, model: ProcessModel, settings: PolicySettings) -> None:
        try:
            self.policy = LearnedPolicy.load(settings.policy)
        except ConfigError as exc:
            raise ConfigError(f"'policy' {settings.policy!r}: {exc}") from exc
        if self.policy.model.name != model.name:
            raise ConfigError(
                f"policy '{settings.policy}' was trained on model '{self.policy.model.name}', "
                f"not '{model.name}'; set 'model: {self.policy.model.name}'"
            )
        dt = settings.sample_time or self.policy.sample_time
        if not np.isclose(dt, self.policy.sample_time):
            raise ConfigError(
                f"policy '{settings.policy}' acts every {self.policy.sample_time} "
                f"{model.time_unit}; 'sample_time' {dt} does not match"
            )
        self.model, self.settings = model, replace(settings, sample_time=dt)
        features = self.policy.features
        cv = features.options.get("cv")
        self._cv_names: tuple[str, ...] = (str(cv),) if features.kind == "tracking" else ()
        self.modes = VariableModes()
        self.steps = 0
        self.holds = 0
        self._u_last: np.ndarray | None = None

    @property
    def cv_names(self) -> tuple[str, ...]:
        return self._cv_names

    def initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """Restart: the features forget their memory and time starts at 0."""
        self.policy.reset()
        self.steps = 0
        self.holds = 0
        self._u_last = np.asarray(u, float).copy()

    def resume(self, u: np.ndarray) -> None:
        """Take over again after another controller ran (the batch clock runs on): the
        features forget their memory, as at a start, and the hold count restarts."""
        self.policy.reset()
        self.holds = 0
        self._u_last = np.asarray(u, float).copy()

    def tick(self) -> None:
        """One interval passed under another controller (the batch clock counts it)."""
        self.steps += 1

    def _refused(self, u: np.ndarray, message: str) -> MPCResult:
        self.holds += 1
        limit = self.settings.max_consecutive_holds
        level = DiagnosticLevel.WARN
        if self.holds >= limit:
            level = DiagnosticLevel.ERROR
            message += f" ({self.holds} holds in a row, limit {limit} 'max_consecutive_holds')"
        result = MPCResult(SolveStatus.NOT_SOLVED, u.copy(), level, message)
        result.consecutive_failures = self.holds
        return result

    def range_problem(self, y: np.ndarray, setpoints: np.ndarray, u_prev: np.ndarray) -> str:
        """Why the policy would refuse this sample as outside its training range ('' if
        it would not), without changing its memory; the integrated error is taken as it
        would be after :meth:`resume` (0)."""
        sp = float(setpoints[0]) if len(setpoints) else 0.0
        problem = self.policy.setpoint_problem(sp)
        if problem:
            return problem
        t = self.steps * self.settings.sample_time
        raw = self.policy.features.peek(y, u_prev, sp, t)
        bad = self.policy.scaling.out_of_range(raw)
        return f"observation {bad} outside the policy's training range" if bad else ""

    def step(
        self,
        y: np.ndarray,
        setpoints: np.ndarray,
        u_prev: np.ndarray,
        setpoint_trajectory: np.ndarray | None = None,
        *,
        mv_targets: np.ndarray | None = None,
    ) -> MPCResult:
        """One inference (see the module docstring); never raises on numbers."""
        start = time.perf_counter()
        y = vector(y, self.model.ny, "y")
        sp = vector(setpoints, len(self._cv_names), "setpoints")
        u_prev = vector(u_prev, self.model.nu, "u_prev")
        if not np.all(np.isfinite(u_prev)):
            fallback = self._u_last if self._u_last is not None else self.model.nominal_input()
            return self._refused(fallback, "u_prev is not finite; holding the last move")
        if not (np.all(np.isfinite(y)) and np.all(np.isfinite(sp))):
            return self._refused(u_prev, "measurement or setpoint not finite; holding")
        t = self.steps * self.settings.sample_time
        setpoint = float(sp[0]) if sp.size else 0.0
        problem = self.policy.setpoint_problem(setpoint)
        if problem:  # refused before the features integrate an error it was not trained on
            self.steps += 1
            self._u_last = u_prev.copy()
            return self._refused(u_prev, f"{problem}; holding the current move")
        step = self.policy.act(y, u_prev, setpoint, t)
        self.steps += 1
        elapsed = time.perf_counter() - start
        info = {"inference_ms": step.inference_time_s * 1e3, "policy_time": t}
        if step.out_of_range:
            result = self._refused(
                u_prev,
                f"observation {step.out_of_range} outside the policy's training range; "
                "holding the current move",
            )
        else:
            self.holds = 0
            result = MPCResult(SolveStatus.OPTIMAL, step.u, solver_status="inference")
            info["action"] = str(np.round(step.action, 6).tolist())
        result.solve_time_s = step.inference_time_s
        result.timing = StepTiming(optimisation=step.inference_time_s, step=elapsed)
        result.diagnostics.update(info)
        self._u_last = result.u.copy()
        return result

    def update_settings(self, settings: PolicySettings) -> None:
        """Only the same artifact and interval are accepted (the network is structural)."""
        if settings.policy != self.settings.policy or (
            settings.sample_time and not np.isclose(settings.sample_time, self.settings.sample_time)
        ):
            raise ConfigError("'policy' and 'sample_time' are structural: restart the node")
        self.settings = replace(self.settings, max_consecutive_holds=settings.max_consecutive_holds)

    def set_modes(self, modes: VariableModes, u_current: Sequence[float]) -> None:
        """Accept modes (the node's safety filter holds out-of-service MVs)."""
        modes.check(self._cv_names, self.model.input_names)
        self.modes = modes


@register_controller("learned_policy")
def learned_policy(model: ProcessModel, settings) -> PolicyController:
    """Factory: ``settings`` is a :class:`PolicySettings` (or has ``policy``); a ConfigError
    for settings without one (mpc_node's)."""
    if not isinstance(settings, PolicySettings):
        if not hasattr(settings, "policy"):
            raise ConfigError(
                "controller 'learned_policy' needs a 'policy' artifact: run it in "
                "rl_policy_node (parameter 'policy'), not mpc_node"
            )
        settings = PolicySettings(
            str(settings.policy),
            float(getattr(settings, "sample_time", 0)),
            int(getattr(settings, "max_consecutive_holds", 3)),
        )
    return PolicyController(model, settings)


RL_POLICY_SPECS = (
    ParamSpec(
        "policy",
        "string",
        REQUIRED,
        "shipped policy name or artifact path (<stem>)",
        read_only=True,
    ),
    ParamSpec(
        "sample_time",
        "double",
        0.0,
        "control interval; 0 takes the policy's (which it must equal)",
        "model time unit",
        lower=0.0,
        read_only=True,
    ),
    ParamSpec(
        "setpoints",
        "double_array",
        (),
        "CV targets; empty: the CV's nominal value; outside the range the policy was trained "
        "on (its artifact's setpoint_range) the policy holds, or the fallback takes over",
        "output units",
    ),
    ParamSpec(
        "max_consecutive_holds",
        "integer",
        3,
        "holds in a row (setpoint or observation outside the policy's training range) after "
        "which the hold is reported at ERROR",
        "steps",
        lower=1,
        upper=1_000_000,
    ),
    ParamSpec(
        "mv_lower",
        "double_array",
        (),
        "safety-filter MV lower limits; empty: model bounds",
        "input units",
    ),
    ParamSpec(
        "mv_upper",
        "double_array",
        (),
        "safety-filter MV upper limits; empty: model bounds",
        "input units",
    ),
    ParamSpec(
        "mv_rate_limits",
        "double_array",
        (),
        "largest move per interval; empty: model rate limit x interval",
        "input units per interval",
        lower=0.0,
    ),
)
"""rl_policy_node's own parameters (with MODEL_SELECTION_SPECS and CONTROLLER_NODE_SPECS)."""


def rl_policy_schema(with_fallback: bool = False) -> Schema:
    """The full parameter schema of rl_policy_node: with ``with_fallback`` also the
    fallback controller's settings (``fallback.<mpc_node parameter>``)."""
    from chem_apc.control.config import CONTROLLER_NODE_SPECS
    from chem_apc.learning.fallback import FALLBACK_CONTROLLER, fallback_specs

    extra = fallback_specs() if with_fallback else ()
    return Schema(
        "rl_policy_node",
        MODEL_SELECTION_SPECS
        + RL_POLICY_SPECS
        + (FALLBACK_CONTROLLER,)
        + CONTROLLER_NODE_SPECS
        + extra,
    )


def _array(values: dict, key: str, default: np.ndarray) -> np.ndarray:
    given = values.get(key) or ()
    if not given:
        return np.asarray(default, float)
    if len(given) != len(default):
        raise ConfigError(f"'{key}' needs {len(default)} values, got {len(given)}")
    return np.asarray(given, float)


def safety_limits_of(model: ProcessModel, values: dict, dt: float) -> tuple:
    """(lower, upper, rate per interval) of the safety filter from node parameters."""
    lo, hi = model.bounds("inputs")
    rate = np.array([v.rate_limit * dt for v in model.inputs])
    return (
        _array(values, "mv_lower", lo),
        _array(values, "mv_upper", hi),
        _array(values, "mv_rate_limits", rate),
    )


def setpoints_of(model: ProcessModel, controller: PolicyController, values: dict) -> np.ndarray:
    """Initial CV targets: the ``setpoints`` parameter, else the CVs' nominal values."""
    nominal = [model.outputs[model.index("outputs", n)].nominal for n in controller.cv_names]
    return _array(values, "setpoints", np.array(nominal, float))


def create_policy_controller(model: ProcessModel, settings: PolicySettings) -> PolicyController:
    """The ``learned_policy`` controller, built through the controller registry."""
    from chem_apc.control.registry import create_controller

    return create_controller("learned_policy", model, settings)
