"""rto_node: the economic optimum of one unit, as targets for its controller.

Subscribes to ``measurements`` (every model output) and ``mv_applied`` (the inputs in
force). On each measurement it updates its steady-state detector and, when an execution
is due (every ``period_steps`` measurements, or on steady state), adapts the model (if
configured), optimises, and publishes:

* ``targets/rto``: the rate-limited targets, a named array of model inputs and/or outputs
  (reliable, transient-local depth 1: a controller that starts late gets them at once);
* ``rto/economics`` (latched, as the targets): a named array of ``profit``, ``status``
  (0 optimal, 1 infeasible,
  2 failed), ``held`` (1: previous targets kept), ``steady``, ``executions``,
  ``solve_time_s``, ``iterations`` and ``margin.<name>`` of every limit;
* ``/diagnostics``: status, IPOPT's status, active limits, adapted parameters, reasons.

Every model parameter is ``model_parameters.<name>``; setting a price, a cost or a limit
with ``ros2 param set`` re-optimises at once on the model as last adapted (same NLP); a
bad value is refused with its reason. An infeasible or failed optimisation keeps the
previous targets and says so.

With ``measured_disturbances`` it also subscribes to the plant's ``disturbances`` and
optimises for the measured values (the rest from ``disturbances``); an implausible value
is refused (the last good one kept) with a diagnostic, and a measured change beyond
``disturbance_tolerance`` since the last optimisation re-optimises on that measurement,
before the acknowledgement (so a lockstep plant's controller sees the new targets).

With ``drive_plant`` (a steady-state plant such as ``multiproduct``, no MPC between) it
also publishes the targets on ``mv`` in answer to every measurement: RTO-to-plant, in
lockstep with the plant.
"""

from __future__ import annotations

import numpy as np
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import PERIOD_PARAMETER
from chem_apc.control.result import DiagnosticLevel
from chem_apc.errors import ConfigError, MessageError
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, READBACK_MARGIN, implausible
from chem_apc.optimization.config import (
    MODEL_PREFIX,
    limits_of,
    rto_from_config,
    rto_schema_for,
    settings_of,
)
from chem_apc.optimization.economic import EconomicStatus
from chem_apc.optimization.rto import RTOExecution
from chem_apc.ros import qos
from chem_apc.ros.diagnostics_out import DiagnosticsOut
from chem_apc.ros.disturbance_feed import MeasuredDisturbances
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import (
    diagnostic_status,
    named_array,
    parse_named_array,
    parse_named_subset,
)
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of

STATUS_CODE = {
    EconomicStatus.OPTIMAL: 0.0,
    EconomicStatus.INFEASIBLE: 1.0,
    EconomicStatus.FAILED: 2.0,
}
REOPTIMIZE_ON = ("limit_names", "limit_lower", "limit_upper", "disturbances", "max_target_move")


class RTONode(ManagedNode):
    """See the module docstring. Inactive, it neither optimises nor acknowledges."""

    def __init__(self) -> None:
        super().__init__("rto_node")

    def configure_node(self) -> None:
        schema, values, self.model = rto_schema_for(overrides_of(self))
        self.feed = MeasuredDisturbances(
            self.model,
            values["measured_disturbances"],
            values["disturbance_tolerance"],
            self._disturbances(values["disturbances"]),
        )
        self.rto = rto_from_config(self.model, values)
        self.guard = ParameterGuard(self, schema, values, self._on_change)
        self.y: np.ndarray | None = None
        self.u: np.ndarray | None = None
        self.last: RTOExecution | None = None
        self.notes: list[str] = []
        self.pub_targets = self.create_publisher(Float64MultiArray, "targets/rto", qos.SETPOINTS)
        self.pub_econ = self.create_publisher(Float64MultiArray, "rto/economics", qos.SETPOINTS)
        self.diagnostics_out = DiagnosticsOut(self, lambda: self.guard.values[PERIOD_PARAMETER])
        self.drive_plant = bool(values["drive_plant"])
        if self.drive_plant:
            missing = [n for n in self.model.input_names if n not in self.rto.settings.target_names]
            if missing:
                raise ConfigError(
                    f"drive_plant needs every model input among target_names; missing {missing}"
                )
            self.pub_mv = self.create_publisher(Float64MultiArray, "mv", qos.MOVES)
        self.create_subscription(Float64MultiArray, "mv_applied", self._on_readback, qos.MOVES)
        if self.feed.names:  # before the measurements: what the plant sends first, first
            self.create_subscription(
                Float64MultiArray, "disturbances", self._on_disturbances, qos.MEASUREMENTS
            )
        self.create_subscription(
            Float64MultiArray, values["measurement_topic"], self._on_measurement, qos.MEASUREMENTS
        )
        self.pub_ack = (
            self.create_publisher(Float64MultiArray, values["ack_topic"], qos.MOVES)
            if values["ack_topic"]
            else None
        )
        self.handled = 0
        s = self.rto.settings
        self.get_logger().info(
            f"RTO of '{self.model.name}' ready: targets {list(s.target_names)}, trigger "
            f"{s.trigger} ({s.period_steps if s.trigger == 'period' else 'steady state'}), "
            f"adapting {list(s.estimated) or 'nothing'}"
        )

    def _disturbances(self, given) -> np.ndarray:
        if not given:
            return self.model.nominal_disturbance()
        if len(given) != self.model.nd:
            raise ConfigError(
                f"'disturbances' needs {self.model.nd} values {list(self.model.disturbance_names)}"
            )
        problems = implausible(given, self.model.disturbances, 0.0)
        if problems:
            raise ConfigError(
                "'disturbances' must lie within each disturbance's physical limits: "
                + "; ".join(problems)
            )
        return np.array(given, float)

    # ------------------------------------------------------------------ parameters
    def _on_change(self, changes: dict) -> str | None:
        merged = {**self.guard.values, **changes}
        prices = {
            k[len(MODEL_PREFIX) :]: float(v)
            for k, v in changes.items()
            if k.startswith(MODEL_PREFIX)
        }
        d = self._disturbances(merged["disturbances"])
        limits = limits_of(merged)
        self.rto.optimizer.set_limits(limits)  # raises ConfigError (refused) on a bad name
        self.rto.set_parameters(prices)
        new = settings_of(self.model, merged)
        self.rto.settings.max_move = new.max_move
        self.rto.settings.period_steps = new.period_steps
        self.rto.settings.min_steps_between = new.min_steps_between
        self.rto.settings.trigger = new.trigger
        self.feed.set_base(d)
        if prices or any(k in changes for k in REOPTIMIZE_ON):
            execution = self._reoptimize()
            execution.reason = f"re-optimised after a change of {sorted(changes)}: " + (
                execution.reason
            )
            self._publish(execution)
        return None

    # ------------------------------------------------------------------ inputs
    def _on_readback(self, msg: Float64MultiArray) -> None:
        try:
            u = parse_named_array(msg, self.model.input_names, "mv_applied")
        except MessageError as exc:
            self._note(str(exc))
            return
        problems = implausible(u, self.model.inputs, READBACK_MARGIN)
        if problems:
            self._note("mv_applied refused: " + "; ".join(problems))
        else:
            self.u = u

    def _on_disturbances(self, msg: Float64MultiArray) -> None:
        try:
            values = parse_named_subset(msg, self.model.disturbance_names, "disturbances")
        except MessageError as exc:
            self._note(f"disturbances refused: {exc}")
            self._publish_diagnostics(DiagnosticLevel.WARN, "measured disturbances refused")
            return
        problems = self.feed.take(values)
        for text in problems:
            self._note(text)
        if problems:
            self._publish_diagnostics(DiagnosticLevel.WARN, "measured disturbance refused")

    def _reoptimize(self) -> RTOExecution:
        d = self.feed.vector()
        self.feed.mark_used(d)
        return self.rto.reoptimize(d)

    def _on_measurement(self, msg: Float64MultiArray) -> None:
        if not self.active:
            return
        try:
            y = parse_named_array(msg, self.model.output_names, "measurements")
        except MessageError as exc:
            self._note(f"measurement refused: {exc}")
            self._publish_diagnostics(DiagnosticLevel.ERROR, "measurement refused")
            self._hold_plant()
            self._ack(False)
            return
        problems = implausible(y, self.model.outputs, MEASUREMENT_MARGIN)
        if problems:
            # Never reaches the steady-state detector or the parameter estimator.
            self._note("measurement refused: " + "; ".join(problems))
            self._publish_diagnostics(DiagnosticLevel.WARN, "measurement implausible")
            self._hold_plant()
            self._ack(False)
            return
        self.y = y
        due = self.rto.observe(y)
        moved = self.feed.moved() if self.last is not None else []
        if due:
            self._execute(y)
        elif moved:
            execution = self._reoptimize()
            execution.reason = f"re-optimised on a measured disturbance change {moved}: " + (
                execution.reason
            )
            self._publish(execution)
        if self.drive_plant:
            self._move_plant()
        self._ack(due)

    def _ack(self, executed: bool) -> None:
        """Tell a waiting lockstep layer that this measurement is handled (after the targets)."""
        if self.pub_ack is not None:
            self.pub_ack.publish(named_array(["step", "executed"], [self.handled, float(executed)]))
        self.handled += 1

    def _hold_plant(self) -> None:
        if self.drive_plant:
            self._move_plant()  # a lockstep plant waits for an answer: hold the targets

    def _move_plant(self) -> None:
        """RTO-to-plant: the targets are the plant's inputs, answered on every step."""
        t = self.rto.targets
        u = self.u if self.u is not None else self.model.nominal_input()
        moves = [t.get(n, u[i]) for i, n in enumerate(self.model.input_names)]
        self.pub_mv.publish(named_array(self.model.input_names, moves))

    def _execute(self, y: np.ndarray) -> None:
        u = self.u if self.u is not None else self.model.nominal_input()
        if self.u is None:
            self._note("no mv_applied received yet: the nominal inputs stand for the plant's")
        d = self.feed.vector()
        self.feed.mark_used(d)
        try:
            execution = self.rto.execute(y, u, d)
        except Exception as exc:  # noqa: BLE001 - a solver bug must not stop the unit
            self.get_logger().error(f"RTO execution raised {exc!r}; keeping the targets")
            self._note(f"RTO execution raised {exc!r}; targets kept")
            self._publish_diagnostics(DiagnosticLevel.ERROR, "execution raised")
            return
        self._publish(execution)

    def _note(self, text: str) -> None:
        self.notes.append(text)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    # ------------------------------------------------------------------ outputs
    def _publish(self, ex: RTOExecution) -> None:
        self.last = ex
        res = ex.result
        if ex.targets:
            names = list(ex.targets)
            self.pub_targets.publish(named_array(names, [ex.targets[n] for n in names]))
        econ = {
            "profit": res.profit if res is not None else float("nan"),
            "status": STATUS_CODE[res.status] if res is not None else 2.0,
            "held": float(ex.held),
            "steady": float(self.rto.steady),
            "executions": float(self.rto.executions),
            "solve_time_s": res.solve_time_s if res is not None else 0.0,
            "iterations": float(res.iterations) if res is not None else 0.0,
        }
        if res is not None:
            econ.update({f"margin.{k}": v for k, v in res.margins.items()})
        self.pub_econ.publish(named_array(list(econ), list(econ.values())))
        level = DiagnosticLevel.OK if not ex.held else DiagnosticLevel.WARN
        if ex.held:
            self.get_logger().warn(f"targets kept: {ex.reason}")
        self._publish_diagnostics(level, ex.reason)

    def _publish_diagnostics(self, level: DiagnosticLevel, message: str) -> None:
        ex = self.last
        res = ex.result if ex is not None else None
        values: dict[str, object] = {
            "executions": self.rto.executions,
            "steady": self.rto.steady,
            "steady_reason": getattr(self.rto, "ss_reason", ""),
            **self.rto.ss_diagnostics(),  # undetermined counts as not steady
        }
        if self.feed.names:
            values["measured_disturbances"] = self.feed.describe()
            values["disturbances_refused"] = self.feed.refused
        if ex is not None:
            values.update(
                {
                    "held": ex.held,
                    "targets": ",".join(f"{k}={v:.6g}" for k, v in ex.targets.items()),
                    "optimum_targets": ",".join(
                        f"{k}={v:.6g}" for k, v in ex.optimum_targets.items()
                    ),
                    "rate_limited": ",".join(ex.limited),
                    "parameters": ",".join(f"{k}={v:.6g}" for k, v in ex.parameters.items()),
                }
            )
            if ex.estimation is not None:
                values["estimation_status"] = ex.estimation.status
        if res is not None:
            values.update(
                {
                    "status": res.status.value,
                    "solver_status": res.solver_status,
                    "profit": res.profit,
                    "solve_time_ms": res.solve_time_s * 1e3,
                    "iterations": res.iterations,
                    "active_constraints": ",".join(res.active),
                    "starts": res.starts,
                    "distinct_optima": res.distinct_optima,
                }
            )
        text = "; ".join([message] + self.notes)
        worst = max(int(level), int(DiagnosticLevel.WARN) if self.notes else 0)
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: rto", worst, text, self.model.name, values
        )
        self.diagnostics_out.publish(self.get_clock().now().to_msg(), status)
        self.notes = []


def main(args: list[str] | None = None) -> int:
    return run_node(RTONode, args)


if __name__ == "__main__":
    raise SystemExit(main())
