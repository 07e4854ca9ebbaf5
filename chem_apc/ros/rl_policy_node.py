"""rl_policy_node: a learned policy (torch-only artifact) driving one plant unit.

A thin :class:`~chem_apc.ros.controller_node.ControllerNode`, like mpc_node: it builds the
``learned_policy`` controller (:mod:`chem_apc.learning.controller`) for the artifact that
``policy`` names and leaves the rest -- topics (``measurements``, ``mv_applied``,
``setpoints``/``targets/<source>`` in, ``mv`` and ``/diagnostics`` out), holds on NaN,
stale or misnamed data, ``enabled``, the safety filter (MV bounds and rate limits),
modes and the parameter guard -- to the base. So it publishes on the same topics as
mpc_node and either can drive the plant of the same scenario YAML.

It adds: a hold when the setpoint leaves the range the policy was trained on (the
artifact's ``setpoint_range``, bounds inclusive) or the observation leaves its training
range, reported at ERROR after ``max_consecutive_holds`` holds in a row; with
``fallback.controller`` (a registered controller with its mpc_node settings under
``fallback.``), that controller runs in this node instead of the hold, bumplessly, until the
setpoint is back in range (:mod:`chem_apc.learning.fallback`; ``in_charge`` in
``/diagnostics``); ``inference_ms`` / ``policy`` in ``/diagnostics`` (with the base's
safety counts). Every unusable artifact (missing, truncated, not JSON, NaN numbers, wrong
shapes) is refused at start with one line naming the file and ``policy``.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from chem_apc.errors import ConfigError
from chem_apc.learning.controller import (
    PolicySettings,
    create_policy_controller,
    rl_policy_schema,
    safety_limits_of,
    setpoints_of,
)
from chem_apc.learning.fallback import PREFIX, PolicyWithFallback, build_fallback
from chem_apc.ros.controller_node import ControllerNode, ControllerSetup
from chem_apc.ros.node_main import run_node
from chem_apc.sim.config import model_from_config


class RLPolicyNode(ControllerNode):
    """See the module docstring."""

    diagnostic_name = "policy"

    def __init__(self) -> None:
        super().__init__("rl_policy_node")

    def configured(self) -> None:
        policy = self._policy_controller().policy
        ranges = ", ".join(
            f"{cv} in [{lo:g}, {hi:g}]" for cv, (lo, hi) in policy.setpoint_range.items()
        )
        fallback = self.guard.values["fallback.controller"]
        self.get_logger().info(
            f"policy '{self.guard.values['policy']}' on '{self.model.name}' ready: CVs "
            f"{list(self.cv_names)}, MVs {list(self.model.input_names)}, "
            f"interval {self.sample_time} {self.model.time_unit}, trained setpoints "
            f"{ranges or 'none'}, fallback {repr(fallback) if fallback else 'none (holds)'}"
        )
        if policy.setpoint_range_source != "artifact":
            self.get_logger().warn(
                "the artifact records no 'setpoint_range' (format 1): the setpoint feature's "
                "range of its observation scaling is taken instead; re-export it"
            )

    def configure(self, given: dict[str, Any]) -> ControllerSetup:
        with_fallback = bool(given.get("fallback.controller"))
        stray = sorted(k for k in given if k.startswith(PREFIX) and k != "fallback.controller")
        if stray and not with_fallback:
            raise ConfigError(
                f"rl_policy_node: {stray} given without 'fallback.controller'; name the "
                "registered controller to fall back on (e.g. 'nonlinear') or drop them"
            )
        schema = rl_policy_schema(with_fallback)
        values = schema.validate(given)
        model = model_from_config(values)
        settings = PolicySettings(
            values["policy"], values["sample_time"], values["max_consecutive_holds"]
        )
        policy = create_policy_controller(model, settings)
        fallback = build_fallback(model, values, policy)
        controller = (
            policy
            if fallback is None
            else PolicyWithFallback(policy, fallback, values["fallback.controller"])
        )
        dt = policy.settings.sample_time
        lo, hi, rate = safety_limits_of(model, values, dt)
        sp = setpoints_of(model, policy, values)
        return ControllerSetup(model, controller, schema, values, dt, sp, lo, hi, rate)

    def _policy_controller(self):
        """The PolicyController (inside the fallback supervisor when there is one)."""
        c = self.controller
        return c.policy if isinstance(c, PolicyWithFallback) else c

    def apply_changes(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        try:
            limits = safety_limits_of(self.model, values, self.sample_time)
            if "setpoints" in changes:
                self.setpoints = setpoints_of(self.model, self.controller, values)
            if "max_consecutive_holds" in changes:
                policy = self._policy_controller()
                new = replace(
                    policy.settings, max_consecutive_holds=values["max_consecutive_holds"]
                )
                self.controller.update_settings(new)
        except ConfigError as exc:
            return str(exc)
        self._limits = limits
        return None

    def safety_limits(self):
        return getattr(self, "_limits", (self.safety.lower, self.safety.upper, self.safety.rate))

    def extra_diagnostics(self, result) -> dict[str, object]:
        handover = result.diagnostics.get("handover")
        if handover:
            self.get_logger().warn(f"{handover}: {result.message}")
        elif (
            result.diagnostics.get("in_charge", "policy") == "policy"
            and result.consecutive_failures == self.guard.values["max_consecutive_holds"]
        ):
            self.get_logger().error(result.message)
        return {"policy": self.guard.values["policy"]}


def main(args: list[str] | None = None) -> int:
    return run_node(RLPolicyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
