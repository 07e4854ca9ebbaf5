"""A learned policy with a fallback controller of the registry for what it was not trained on.

A policy knows the setpoints it was trained on (its artifact's ``setpoint_range``) and the
range of each observation feature. Outside them it must not act. On its own
(:class:`~chem_apc.learning.controller.PolicyController`) it holds the move and, after
``max_consecutive_holds`` holds, reports ERROR. With a fallback (:class:`PolicyWithFallback`),
a controller of the registry on the same model -- the linear or nonlinear MPC with its
own settings, given as mpc_node parameters under ``fallback.`` -- takes over instead:

* at the first sample the policy would refuse as out of range, the fallback is started
  bumplessly (``initialize`` from this measurement and the move in force, the last
  applied one) and its move is used; its status is WARN (the policy is not in charge)
  unless its own is worse;
* while the fallback is in charge, the policy's batch clock runs on; the fallback tracks
  the node's setpoints (for its own further CVs, its ``fallback.setpoints``);
* as soon as the setpoint (and the observation, with the integrated error restarted) is
  back inside the policy's training range, the policy takes over again from the move in
  force, its integrated error restarted as at a start;
* ``diagnostics['in_charge']`` names the controller of every step ('policy' or the
  fallback's name); ``diagnostics['handover']`` says when it changed.

No ROS here: rl_policy_node builds it from its parameters (:func:`build_fallback`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import replace
from typing import Any

import numpy as np

from chem_apc.config.schema import ParamSpec
from chem_apc.control.interface import Controller, VariableModes, vector
from chem_apc.control.result import DiagnosticLevel, MPCResult
from chem_apc.errors import ConfigError
from chem_apc.learning.controller import PolicyController, PolicySettings

PREFIX = "fallback."
FALLBACK_CONTROLLER = ParamSpec(
    "fallback.controller",
    "string",
    "",
    "registered controller ('linear', 'nonlinear' or a user's) run in this node while the "
    "setpoint or the observation is outside the policy's training range; its settings are "
    "mpc_node's parameters under 'fallback.' (fallback.prediction_horizon, ...); empty: "
    "none (the policy holds)",
    read_only=True,
)
NOT_FOR_FALLBACK = ("model", "model_module", "controller", "sample_time", "measured_disturbances")
"""mpc_node parameters a fallback does not take: the model and interval are the policy's,
and rl_policy_node has no feedforward input."""


def fallback_specs() -> tuple[ParamSpec, ...]:
    """mpc_node's controller parameters as ``fallback.<name>``, all read-only."""
    from chem_apc.control.config import MPC_SPECS

    return tuple(
        replace(
            spec,
            name=f"{PREFIX}{spec.name}",
            description=f"fallback controller: {spec.description}",
            read_only=True,
        )
        for spec in MPC_SPECS
        if spec.name not in NOT_FOR_FALLBACK
    )


def fallback_given(values: Mapping[str, Any]) -> dict[str, Any]:
    """The ``fallback.*`` entries of ``values`` without the prefix (``controller`` too)."""
    return {k[len(PREFIX) :]: v for k, v in values.items() if k.startswith(PREFIX)}


def build_fallback(model, values: Mapping[str, Any], policy: PolicyController):
    """The fallback controller named by ``values['fallback.controller']``, or None.

    Raises:
        ConfigError: naming the ``fallback.`` parameter, for a bad or unfitting setting.
    """
    given = fallback_given(values)
    name = given.pop("controller", "")
    if not name:
        return None
    from chem_apc.control import build_controller
    from chem_apc.control.config import resolve_settings

    mpc_values = {
        "model": values["model"],
        "model_module": values.get("model_module", ""),
        "controller": name,
        "sample_time": policy.settings.sample_time,
        **given,
    }
    try:
        settings = resolve_settings(model, mpc_values)
        controller = build_controller(model, settings)
    except ConfigError as exc:
        raise ConfigError(f"'fallback.*' (controller '{name}'): {exc}") from exc
    missing = [cv for cv in policy.cv_names if cv not in controller.cv_names]
    if missing:
        raise ConfigError(
            f"'fallback.cv_names' {list(controller.cv_names)} must include the policy's CVs "
            f"{list(policy.cv_names)}, which the fallback takes over"
        )
    return controller


class PolicyWithFallback:
    """A :class:`PolicyController` and a fallback controller; see the module docstring."""

    def __init__(self, policy: PolicyController, fallback: Controller, name: str) -> None:
        self.policy, self.fallback, self.fallback_name = policy, fallback, name
        self.model = policy.model
        self.in_charge = "policy"
        self.reason = ""
        fb_cvs = tuple(fallback.cv_names)
        self._map = [(fb_cvs.index(cv), i) for i, cv in enumerate(policy.cv_names)]
        self._fb_setpoints = np.array(
            getattr(fallback.settings, "setpoints", np.zeros(len(fb_cvs))), float
        )

    @property
    def settings(self) -> PolicySettings:
        return self.policy.settings

    @property
    def cv_names(self) -> tuple[str, ...]:
        return self.policy.cv_names

    def initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """Restart with the policy in charge (the next step decides again)."""
        self.policy.initialize(y, u)
        self.in_charge, self.reason = "policy", ""

    def _fallback_setpoints(self, sp: np.ndarray) -> np.ndarray:
        out = self._fb_setpoints.copy()
        for j, i in self._map:
            out[j] = sp[i]
        return out

    def step(
        self,
        y: np.ndarray,
        setpoints: np.ndarray,
        u_prev: np.ndarray,
        setpoint_trajectory: np.ndarray | None = None,
        *,
        mv_targets: np.ndarray | None = None,
    ) -> MPCResult:
        """The policy's step while it accepts the sample, else the fallback's."""
        y = vector(y, self.model.ny, "y")
        sp = vector(setpoints, len(self.cv_names), "setpoints")
        u_prev = vector(u_prev, self.model.nu, "u_prev")
        finite = bool(np.isfinite(y).all() and np.isfinite(sp).all() and np.isfinite(u_prev).all())
        problem = self.policy.range_problem(y, sp, u_prev) if finite else ""
        handover = ""
        if self.in_charge == "policy":
            if not problem:
                return self._tagged(self.policy.step(y, sp, u_prev), "")
            self.fallback.initialize(y, u_prev)  # bumpless: from the move in force
            self.in_charge = self.fallback_name
            handover = f"fallback '{self.fallback_name}' takes over"
        elif finite and not problem:
            self.policy.resume(u_prev)
            self.in_charge, self.reason = "policy", ""
            return self._tagged(self.policy.step(y, sp, u_prev), "policy takes over again")
        self.reason = problem or self.reason
        self.policy.tick()
        result = self.fallback.step(y, self._fallback_setpoints(sp), u_prev, mv_targets=mv_targets)
        head = f"fallback '{self.fallback_name}' in charge: {self.reason}"
        result.message = f"{head}; {result.message}" if result.message else head
        result.level = max(result.level, DiagnosticLevel.WARN)
        return self._tagged(result, handover)

    def _tagged(self, result: MPCResult, handover: str) -> MPCResult:
        result.diagnostics["in_charge"] = self.in_charge
        if handover:
            result.diagnostics["handover"] = handover
        return result

    def update_settings(self, settings: PolicySettings) -> None:
        """The policy's tunable settings (the fallback's are structural here)."""
        self.policy.update_settings(settings)

    def set_modes(self, modes: VariableModes, u_current: Sequence[float]) -> None:
        """Both controllers take the modes (the fallback's CVs include the policy's)."""
        self.policy.set_modes(modes, u_current)
        self.fallback.set_modes(modes, np.asarray(u_current, float))
