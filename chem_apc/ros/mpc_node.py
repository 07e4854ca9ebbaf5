"""mpc_node: linear (OSQP) or nonlinear (CasADi) MPC of one plant unit.

Subscribes to ``measurements``, ``setpoints`` (latched) and ``mv_applied`` (the plant's
MV readback); publishes ``mv``, ``mpc/prediction`` and ``/diagnostics``. Solves on each
measurement (lockstep) or on a sim-time timer. Refuses NaN, stale or wrongly named data:
it holds the current move and says why. With ``enabled`` false it publishes no moves and
keeps its estimator tracking the plant, so switching on is bumpless.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.time import Time
from std_msgs.msg import Float64MultiArray

from chem_apc.config.schema import Schema
from chem_apc.control import build_controller
from chem_apc.control.config import (
    MPC_NODE_SPECS,
    MPC_SPECS,
    controller_values,
    mpc_node_schema,
    resolve_settings,
)
from chem_apc.control.result import DiagnosticLevel, MPCResult, SolveStatus
from chem_apc.errors import MessageError
from chem_apc.ros import qos
from chem_apc.ros.messages import (
    diagnostic_array,
    diagnostic_status,
    matrix_array,
    named_array,
    parse_named_array,
)
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of
from chem_apc.sim.config import model_from_config


class MPCNode(Node):
    """See the module docstring."""

    def __init__(self) -> None:
        super().__init__("mpc_node")
        given = overrides_of(self)
        first = Schema("mpc_node", MPC_SPECS + MPC_NODE_SPECS).validate(
            given, allow_prefixes=("model_parameters.",)
        )
        self.model = model_from_config(first)
        schema = mpc_node_schema(self.model)
        values = schema.validate(given)
        self.settings = resolve_settings(self.model, controller_values(values))
        self.controller = build_controller(self.model, self.settings)
        self.guard = ParameterGuard(self, schema, values, self._on_change)
        self.setpoints = self.settings.setpoints.copy()
        self.setpoints_received = False
        self.u_current = (
            np.array(values["initial_move"], float)
            if values["initial_move"]
            else self.model.nominal_input()
        )
        self.last_y: np.ndarray | None = None
        self.last_y_time: Time | None = None
        self.notes: list[str] = []
        self.pub_mv = self.create_publisher(Float64MultiArray, "mv", qos.MOVES)
        self.pub_pred = self.create_publisher(Float64MultiArray, "mpc/prediction", qos.PREDICTION)
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.create_subscription(Float64MultiArray, "setpoints", self._on_setpoints, qos.SETPOINTS)
        self.create_subscription(Float64MultiArray, "mv_applied", self._on_readback, qos.MOVES)
        self.create_subscription(
            Float64MultiArray, "measurements", self._on_measurement, qos.MEASUREMENTS
        )
        if values["trigger"] == "timer":
            period = self.settings.sample_time * self.model.seconds_per_time_unit
            self.create_timer(period, self._on_timer)
        self.get_logger().info(
            f"{self.settings.controller} MPC of '{self.model.name}' ready: CVs "
            f"{list(self.settings.cv_names)}, MVs {list(self.model.input_names)}, "
            f"Np={self.settings.prediction_horizon}, Nc={self.settings.control_horizon}"
        )

    # ------------------------------------------------------------------ parameters
    def _on_change(self, changes: dict) -> str | None:
        tunable = controller_values(changes)
        if tunable:
            merged = controller_values({**self.guard.values, **changes})
            new = resolve_settings(self.model, merged)
            self.controller.update_settings(new)
            self.settings = new
            if "setpoints" in changes:
                self.setpoints = new.setpoints.copy()
        return None

    # ------------------------------------------------------------------ inputs
    def _on_setpoints(self, msg: Float64MultiArray) -> None:
        try:
            sp = parse_named_array(msg, self.settings.cv_names, "setpoints")
        except MessageError as exc:
            self._refuse(str(exc))
            return
        if not np.all(np.isfinite(sp)):
            self._refuse(f"setpoints {sp.tolist()} are not finite; keeping {self.setpoints}")
            return
        self.setpoints = sp
        self.setpoints_received = True

    def _on_readback(self, msg: Float64MultiArray) -> None:
        try:
            u = parse_named_array(msg, self.model.input_names, "mv_applied")
        except MessageError as exc:
            self._refuse(str(exc))
            return
        if np.all(np.isfinite(u)):
            self.u_current = u

    def _on_measurement(self, msg: Float64MultiArray) -> None:
        try:
            y = parse_named_array(msg, self.model.output_names, "measurements")
        except MessageError as exc:
            self._hold(f"measurement refused: {exc}", DiagnosticLevel.ERROR)
            return
        if not np.all(np.isfinite(y)):
            bad = [n for n, v in zip(self.model.output_names, y) if not np.isfinite(v)]
            self._hold(
                f"measurement of {bad} is not finite; holding the current move",
                DiagnosticLevel.WARN,
            )
            return
        if self.guard.values["wait_for_setpoints"] and not self.setpoints_received:
            self._hold("waiting for the first message on 'setpoints'", DiagnosticLevel.WARN)
            return
        self.last_y, self.last_y_time = y, self.get_clock().now()
        if self.guard.values["trigger"] == "measurement":
            self._control(y)

    def _on_timer(self) -> None:
        if self.last_y is None:
            self._hold("no measurement received yet", DiagnosticLevel.WARN)
            return
        age_s = (self.get_clock().now() - self.last_y_time).nanoseconds * 1e-9
        limit_s = (
            self.guard.values["stale_after_intervals"]
            * self.settings.sample_time
            * self.model.seconds_per_time_unit
        )
        if age_s > limit_s:
            self._hold(
                f"measurement is stale ({age_s:.3g} s old, limit {limit_s:.3g} s); "
                "holding the current move",
                DiagnosticLevel.WARN,
            )
            return
        self._control(self.last_y)

    # ------------------------------------------------------------------ control
    def _refuse(self, text: str) -> None:
        self.notes.append(text)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    def _hold(self, reason: str, level: DiagnosticLevel) -> None:
        self._refuse(reason)
        result = MPCResult(
            status=SolveStatus.NOT_SOLVED, u=self.u_current.copy(), level=level, message=reason
        )
        self._publish_diagnostics(result)
        if self.guard.values["enabled"]:
            self.pub_mv.publish(named_array(self.model.input_names, result.u))

    def _control(self, y: np.ndarray) -> None:
        if not self.guard.values["enabled"]:
            # Off: keep the estimate on the plant and the previous move on the current MVs,
            # so the first step after switching on predicts from here: bumpless.
            self.controller.initialize(y, self.u_current)
            self._publish_diagnostics(
                MPCResult(status=SolveStatus.NOT_SOLVED, u=self.u_current.copy(), message="off")
            )
            return
        # The first step without initialize() starts its estimate from this measurement.
        try:
            result = self.controller.step(y, self.setpoints, self.u_current)
        except Exception as exc:  # noqa: BLE001 - a controller bug must not stop the unit
            self.get_logger().error(f"controller step raised {exc!r}; holding the move")
            self._hold(f"controller step raised {exc!r}", DiagnosticLevel.ERROR)
            return
        self.u_current = np.asarray(result.u, float).copy()
        # The move goes last: in lockstep the plant advances (and publishes the next
        # /clock) as soon as it has the move, so whatever is published after it would be
        # stamped with the next step's time.
        if result.y_pred.size:
            self.pub_pred.publish(matrix_array(result.y_pred, self.settings.cv_names))
        self._publish_diagnostics(result)
        self.pub_mv.publish(named_array(self.model.input_names, self.u_current))

    def _publish_diagnostics(self, r: MPCResult) -> None:
        message = "; ".join([r.message] + self.notes if r.message else self.notes) or "ok"
        level = max(int(r.level), int(DiagnosticLevel.WARN) if self.notes else 0)
        values = {
            "enabled": self.guard.values["enabled"],
            "status": r.status.value,
            "solver_status": r.solver_status,
            "solve_time_ms": r.solve_time_s * 1e3,
            "iterations": r.iterations,
            "objective": r.objective,
            "consecutive_failures": r.consecutive_failures,
            "active_constraints": ",".join(r.active_constraints),
            "target_reachable": r.target_reachable,
            "soft_violation": r.soft_violation,
            "u": r.u,
            "setpoints": self.setpoints,
            "y_target": r.y_target,
            "u_target": r.u_target,
            "d_hat": r.d_hat,
        }
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: mpc", level, message, self.model.name, values
        )
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))
        self.notes = []


def main(args: list[str] | None = None) -> int:
    return run_node(MPCNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
