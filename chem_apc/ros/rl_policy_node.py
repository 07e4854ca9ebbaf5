"""rl_policy_node: a learned policy (torch-only artifact) driving one plant unit.

A thin :class:`~chem_apc.ros.controller_node.ControllerNode`, like mpc_node: it builds the
``learned_policy`` controller (:mod:`chem_apc.learning.controller`) for the artifact that
``policy`` names and leaves the rest -- topics (``measurements``, ``mv_applied``,
``setpoints``/``targets/<source>`` in, ``mv`` and ``/diagnostics`` out), holds on NaN,
stale or misnamed data, ``enabled``, the safety filter (MV bounds and rate limits),
modes and the parameter guard -- to the base. So it publishes on the same topics as
mpc_node and either can drive the plant of the same scenario YAML.

It adds: a hold when the observation leaves the policy's training range, and
``inference_ms`` / ``policy`` in ``/diagnostics`` (with the base's safety counts).
"""

from __future__ import annotations

from typing import Any

from chem_apc.errors import ConfigError
from chem_apc.learning.controller import (
    PolicySettings,
    create_policy_controller,
    rl_policy_schema,
    safety_limits_of,
    setpoints_of,
)
from chem_apc.ros.controller_node import ControllerNode, ControllerSetup
from chem_apc.ros.node_main import run_node
from chem_apc.sim.config import model_from_config


class RLPolicyNode(ControllerNode):
    """See the module docstring."""

    diagnostic_name = "policy"

    def __init__(self) -> None:
        super().__init__("rl_policy_node")
        self.get_logger().info(
            f"policy '{self.guard.values['policy']}' on '{self.model.name}' ready: CVs "
            f"{list(self.cv_names)}, MVs {list(self.model.input_names)}, "
            f"interval {self.sample_time} {self.model.time_unit}"
        )

    def configure(self, given: dict[str, Any]) -> ControllerSetup:
        schema = rl_policy_schema()
        values = schema.validate(given)
        model = model_from_config(values)
        controller = create_policy_controller(
            model, PolicySettings(values["policy"], values["sample_time"])
        )
        dt = controller.settings.sample_time
        lo, hi, rate = safety_limits_of(model, values, dt)
        sp = setpoints_of(model, controller, values)
        return ControllerSetup(model, controller, schema, values, dt, sp, lo, hi, rate)

    def apply_changes(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        try:
            limits = safety_limits_of(self.model, values, self.sample_time)
            if "setpoints" in changes:
                self.setpoints = setpoints_of(self.model, self.controller, values)
        except ConfigError as exc:
            return str(exc)
        self._limits = limits
        return None

    def safety_limits(self):
        return getattr(self, "_limits", (self.safety.lower, self.safety.upper, self.safety.rate))

    def extra_diagnostics(self, result) -> dict[str, object]:
        return {"policy": self.guard.values["policy"]}


def main(args: list[str] | None = None) -> int:
    return run_node(RLPolicyNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
