"""mpc_node: linear (OSQP), nonlinear (CasADi) or a registered MPC of one plant unit.

A thin :class:`~chem_apc.ros.controller_node.ControllerNode`: it builds the controller
that ``controller`` names from the registry (a user's own through ``controller_module``),
applies tunable settings through ``update_settings``, and publishes ``mpc/prediction``.
Everything else -- topics, holds on NaN, stale or misnamed data, ``enabled``, the safety
filter, per-variable modes, the target source, ``/diagnostics``, the parameter guard --
is the node base's.
"""

from __future__ import annotations

from typing import Any

from std_msgs.msg import Float64MultiArray

from chem_apc.config.schema import Schema
from chem_apc.control import build_controller
from chem_apc.control.config import (
    CONTROLLER_NODE_SPECS,
    MPC_SPECS,
    controller_values,
    mpc_node_schema,
    resolve_settings,
)
from chem_apc.control.result import MPCResult
from chem_apc.ros import qos
from chem_apc.ros.controller_node import ControllerNode, ControllerSetup
from chem_apc.ros.messages import matrix_array
from chem_apc.ros.node_main import run_node
from chem_apc.sim.config import model_from_config


class MPCNode(ControllerNode):
    """See the module docstring."""

    diagnostic_name = "mpc"

    def __init__(self) -> None:
        super().__init__("mpc_node")

    def configured(self) -> None:
        self.pub_pred = self.create_publisher(Float64MultiArray, "mpc/prediction", qos.PREDICTION)
        self.get_logger().info(
            f"{self.settings.controller} MPC of '{self.model.name}' ready: CVs "
            f"{list(self.settings.cv_names)}, MVs {list(self.model.input_names)}, "
            f"Np={self.settings.prediction_horizon}, Nc={self.settings.control_horizon}, "
            f"targets from '{self.guard.values['target_source']}'"
        )

    def configure(self, given: dict[str, Any]) -> ControllerSetup:
        first = Schema("mpc_node", MPC_SPECS + CONTROLLER_NODE_SPECS).validate(
            given, allow_prefixes=("model_parameters.",)
        )
        model = model_from_config(first)
        schema = mpc_node_schema(model)
        values = schema.validate(given)
        self.settings = s = resolve_settings(model, controller_values(values))
        return ControllerSetup(
            model,
            build_controller(model, s),
            schema,
            values,
            s.sample_time,
            s.setpoints.copy(),
            s.mv_lower,
            s.mv_upper,
            s.mv_rate_limits,
        )

    def apply_changes(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        if controller_values(changes):
            new = resolve_settings(self.model, controller_values(values))
            self.controller.update_settings(new)
            self.settings = new
            if "setpoints" in changes:
                self.setpoints = new.setpoints.copy()
        return None

    def safety_limits(self):
        s = self.settings
        return s.mv_lower, s.mv_upper, s.mv_rate_limits

    def publish_extra(self, result: MPCResult) -> None:
        if result.y_pred.size:
            self.pub_pred.publish(matrix_array(result.y_pred, self.settings.cv_names))


def main(args: list[str] | None = None) -> int:
    return run_node(MPCNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
