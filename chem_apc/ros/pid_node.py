"""pid_node: the regulatory layer (section 3.1) between a controller and the plant.

PID loops with back-calculation anti-windup and bumpless transfer
(:mod:`chem_apc.control.pid`), whose setpoints are MVs of the upper controller. Topics,
relative to the node's namespace (``/cstr``), with the plant's under ``plant_prefix``
(``/cstr/plant/...``):

* subscribes ``<plant_prefix>measurements`` and ``<plant_prefix>mv_applied`` (the plant),
  ``mv`` (the upper controller's moves: loop setpoints and pass-through MVs);
* publishes ``<plant_prefix>mv`` (the loops' outputs and the pass-through values) on every
  plant step, and, every ``upper_every`` plant steps, ``measurements`` (``upper_outputs``,
  the upper controller's model outputs) and ``mv_applied`` (each loop setpoint MV as its
  measured value, pass-through MVs as applied) for the upper controller; ``/diagnostics``.

Lockstep through the layers: on a plant step that is an upper step the node relays the
measurement and waits for the upper controller's move (at most ``upper_timeout_s`` of
wall time) before it answers the plant; on the other steps it answers at once. With
``rto_measurement_topic`` and ``rto_ack_topic`` it first gives the RTO the measurement
and waits for its acknowledgement (rto_node's ``ack_topic``, published after its
targets), and only then gives the upper controller the same measurement, so the
controller solves each step with the targets the RTO computed on it. So a plant
in lockstep mode drives the whole stack step by step. Before the first upper move each
loop holds its measurement as setpoint and its output where the plant's readback says
(bumpless start).

Safety, as in the controller nodes' base: an upper move is refused whole (setpoints and
pass-through values kept, a WARN naming the value and its range) when a loop setpoint
lies outside its measured variable's physical limits or a pass-through value outside its
plant input's (:func:`chem_apc.models.plausibility.implausible`); every tuning is ranged
(:func:`chem_apc.control.pid_config.loop_reason`) at start and at ``ros2 param set``; a
retune resets each integrator to the output in force; and every move to the plant passes
the package's safety filter (:class:`chem_apc.control.safety.SafetyFilter`: the loops'
output limits, the plant inputs' physical limits and rate limits), its interventions in
``/diagnostics``.
"""

from __future__ import annotations

import time

import numpy as np
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import PERIOD_PARAMETER
from chem_apc.control.pid import PID, PIDTuning
from chem_apc.control.pid_config import (
    PID_NODE_SCHEMA,
    check_against_model,
    loop_reason,
    tunings,
)
from chem_apc.control.result import DiagnosticLevel
from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import MessageError
from chem_apc.models import create_model
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, READBACK_MARGIN, implausible
from chem_apc.ros import qos
from chem_apc.ros.diagnostics_out import DiagnosticsOut
from chem_apc.ros.handshake import RTOHandshake
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import (
    diagnostic_status,
    named_array,
    parse_named_array,
)
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of

POLL_S = 0.005
SETPOINT_MARGIN = 0.0
"""A loop setpoint is plausible within its measured variable's physical limits exactly:
the loop cannot hold the plant anywhere else."""


class PIDNode(ManagedNode):
    """See the module docstring. Inactive, it relays and moves nothing."""

    def __init__(self) -> None:
        super().__init__("pid_node")

    def configure_node(self) -> None:
        values = PID_NODE_SCHEMA.validate(overrides_of(self))
        self.model = create_model(
            values["model"], None, values["model_module"], values["model_file"]
        )
        check_against_model(self.model, values)
        self.guard = ParameterGuard(self, PID_NODE_SCHEMA, values, self._on_change)
        self.loop_sp = tuple(values["loop_setpoints"])
        self.loop_pv = [self.model.index("outputs", n) for n in values["loop_measurements"]]
        self.loop_u = [self.model.index("inputs", n) for n in values["loop_outputs"]]
        self.passing = tuple(values["pass_through"])
        self.upper_names = self.loop_sp + self.passing
        self.upper_out = [self.model.index("outputs", n) for n in values["upper_outputs"]]
        self.every = int(values["upper_every"])
        dt = self.model.sample_time
        self.loops = [PID(t, dt) for t in tunings(self.model, values)]
        self.sp_variables = [self.model.outputs[i] for i in self.loop_pv]
        self.pass_variables = [
            self.model.inputs[self.model.index("inputs", n)] for n in self.passing
        ]
        self.safety = self._safety_filter([loop.tuning for loop in self.loops])
        self.setpoints: np.ndarray | None = None
        self.pass_values = np.array(
            [self.model.nominal_input()[self.model.index("inputs", n)] for n in self.passing]
        )
        self.u_plant = self.model.nominal_input()
        self.started = False
        self.upper_received = False
        self.step = 0
        self.waiting: tuple[np.ndarray, float] | None = None
        self.upper_order: tuple[str, ...] = self.upper_names
        self.notes: list[str] = []
        prefix = values["plant_prefix"]
        self.pub_plant = self.create_publisher(Float64MultiArray, f"{prefix}mv", qos.MOVES)
        self.pub_meas = self.create_publisher(Float64MultiArray, "measurements", qos.MEASUREMENTS)
        self.pub_applied = self.create_publisher(Float64MultiArray, "mv_applied", qos.MOVES)
        self.diagnostics_out = DiagnosticsOut(self, lambda: self.guard.values[PERIOD_PARAMETER])
        self.create_subscription(Float64MultiArray, "mv", self._on_upper, qos.MOVES)
        self.rto = (
            RTOHandshake(
                self,
                values["rto_measurement_topic"],
                values["rto_ack_topic"],
                self._rto_released,
                self._rto_presence,
            )
            if values["rto_measurement_topic"] and values["rto_ack_topic"]
            else None
        )
        self.create_subscription(
            Float64MultiArray, f"{prefix}mv_applied", self._on_readback, qos.MOVES
        )
        self.create_subscription(
            Float64MultiArray, f"{prefix}measurements", self._on_plant, qos.MEASUREMENTS
        )
        self.create_timer(POLL_S, self._on_poll, clock=self._wall_clock())
        self._set_modes(values["manual"])
        self.get_logger().info(
            f"{len(self.loops)} loop(s) {list(self.loop_sp)} -> {list(values['loop_outputs'])}"
            f" on '{self.model.name}', upper step every {self.every} plant steps"
        )

    @staticmethod
    def _wall_clock():
        from rclpy.clock import Clock, ClockType

        return Clock(clock_type=ClockType.STEADY_TIME)

    def _safety_filter(self, loop_tunings: list[PIDTuning]) -> SafetyFilter:
        """The filter on every move to the plant: each loop output within its loop's
        limits and rate, every input within its physical limits and the model's rate
        limit per plant step."""
        lower, upper = (np.array(b, float) for b in self.model.bounds("inputs"))
        dt = self.model.sample_time
        rate = np.array([v.rate_limit * dt for v in self.model.inputs], float)
        for tuning, j in zip(loop_tunings, self.loop_u):
            lower[j], upper[j] = tuning.u_min, tuning.u_max
            rate[j] = min(rate[j], tuning.rate_limit * dt)
        return SafetyFilter(
            lower, upper, rate, self.model.input_names, *self.model.bounds("inputs")
        )

    # ------------------------------------------------------------------ parameters
    def _on_change(self, changes: dict) -> str | None:
        merged = {**self.guard.values, **changes}
        if any(k in changes for k in ("kp", "ti", "td", "u_min", "u_max", "rate_limit")):
            reason = loop_reason(self.model, merged)
            if reason:
                return reason
            new = tunings(self.model, merged)
            self.safety = self._safety_filter(new)
            for pid, tuning in zip(self.loops, new):
                pid.retune(tuning)  # bumpless, and the integrator reset to the output
        if "manual" in changes:
            self._set_modes(changes["manual"])
        return None

    def _set_modes(self, manual) -> None:
        for name, pid in zip(self.loop_sp, self.loops):
            if name in manual:
                pid.set_manual()
            else:
                pid.set_auto()

    # ------------------------------------------------------------------ inputs
    def _on_readback(self, msg: Float64MultiArray) -> None:
        try:
            u = parse_named_array(msg, self.model.input_names, "plant mv_applied")
        except MessageError as exc:
            self.notes.append(str(exc))
            return
        problems = implausible(u, self.model.inputs, READBACK_MARGIN)
        if problems:
            self.notes.append("plant mv_applied refused: " + "; ".join(problems))
        else:
            self.u_plant = u
            if not self.upper_received:  # bumpless start: pass the plant's values on
                self.pass_values = np.array(
                    [u[self.model.index("inputs", n)] for n in self.passing]
                )
            if not self.started:
                for pid, j in zip(self.loops, self.loop_u):
                    pid.u = pid.integral = float(u[j])

    def _on_upper(self, msg: Float64MultiArray) -> None:
        try:
            values = parse_named_array(msg, self.upper_names, "mv")
        except MessageError as exc:
            self.notes.append(f"upper move refused: {exc}")
            return
        n = len(self.loop_sp)
        problems = implausible(values[:n], self.sp_variables, SETPOINT_MARGIN)
        problems += implausible(values[n:], self.pass_variables, READBACK_MARGIN)
        if problems:
            self.notes.append(
                "upper move refused, setpoints and pass-through values kept: " + "; ".join(problems)
            )
        else:
            self.setpoints, self.pass_values = values[:n].copy(), values[n:].copy()
            self.upper_received = True
            self.upper_order = tuple(msg.layout.dim[0].label.split(","))
        if self.waiting is not None:
            y, _ = self.waiting
            self.waiting = None
            self._answer(y)

    def _on_plant(self, msg: Float64MultiArray) -> None:
        if not self.active:
            return
        try:
            y = parse_named_array(msg, self.model.output_names, "plant measurements")
        except MessageError as exc:
            self.notes.append(str(exc))
            self._diagnostics(DiagnosticLevel.ERROR, "plant measurement refused")
            return
        problems = implausible(y, self.model.outputs, MEASUREMENT_MARGIN)
        if problems:
            # Not answered: the lockstep plant holds its inputs; no loop integrates it.
            self.notes.append("plant measurement refused: " + "; ".join(problems))
            self._diagnostics(DiagnosticLevel.WARN, "plant measurement implausible")
            return
        if not self.started:
            self.started = True
            for pid, j in zip(self.loops, self.loop_u):
                pid.u = float(self.u_plant[j])
        if self.setpoints is None:
            self.setpoints = y[self.loop_pv].copy()  # bumpless: hold where the plant is
        upper_step = self.step % self.every == 0
        self.step += 1
        if upper_step and self.rto is not None:
            self._relay_applied()
            self.rto.send(self._upper_measurement(y), y)
        elif upper_step:
            self._relay(y)
            self.waiting = (y, time.monotonic())
        else:
            self._answer(y)

    def _rto_presence(self, present: bool) -> None:
        text = (
            "the RTO is back: upper steps wait for its acknowledgement again"
            if present
            else "no RTO (its reader or writer is gone): upper steps go on at full speed "
            "without its acknowledgement until it is back"
        )
        self.notes.append(text)
        self.get_logger().warn(text)

    def _rto_released(self, y: np.ndarray, _answered: bool) -> None:
        self.pub_meas.publish(self._upper_measurement(y))  # the RTO's targets went first
        self.waiting = (y, time.monotonic())

    def _on_poll(self) -> None:
        if self.rto is not None and self.rto.waiting:
            self.rto.poll(
                self.guard.values["upper_timeout_s"],
                lambda: self.notes.append("no RTO acknowledgement in time: going on without it"),
            )
            return
        if self.waiting is None:
            return
        y, since = self.waiting
        if time.monotonic() - since > self.guard.values["upper_timeout_s"]:
            self.waiting = None
            self.notes.append("no upper move in time: loops go on with the last setpoints")
            self._answer(y)

    # ------------------------------------------------------------------ outputs
    def _relay(self, y: np.ndarray) -> None:
        # readback first, then the measurement the upper controller answers
        self._relay_applied()
        self.pub_meas.publish(self._upper_measurement(y))

    def _relay_applied(self) -> None:
        """A loop's readback is its setpoint in force (a cascade's SP readback)."""
        applied = dict(zip(self.loop_sp, self.setpoints))
        applied.update(zip(self.passing, self.pass_values))
        order = [n for n in self.upper_order if n in applied]
        self.pub_applied.publish(named_array(order, [applied[n] for n in order]))

    def _upper_measurement(self, y: np.ndarray) -> Float64MultiArray:
        names = self.model.output_names
        return named_array([names[i] for i in self.upper_out], y[self.upper_out])

    def _answer(self, y: np.ndarray) -> None:
        u = self.u_plant.copy()
        outs = []
        for pid, sp, i, j in zip(self.loops, self.setpoints, self.loop_pv, self.loop_u):
            out = pid.step(float(sp), float(y[i]))
            u[j] = out.u
            outs.append(out)
        for name, value in zip(self.passing, self.pass_values):
            u[self.model.index("inputs", name)] = value
        u, report = self.safety.apply(u, self.u_plant)
        for pid, j in zip(self.loops, self.loop_u):
            pid.u = float(u[j])  # the loop tracks what is sent (anti-windup)
        self.notes += report.messages
        self.diag = outs
        self._diagnostics(DiagnosticLevel.OK, "ok")
        self.pub_plant.publish(named_array(self.model.input_names, u))

    def _diagnostics(self, level: DiagnosticLevel, message: str) -> None:
        values: dict[str, object] = {"step": self.step}
        for name, pid, sp in zip(
            self.loop_sp,
            self.loops,
            self.setpoints if self.setpoints is not None else [np.nan] * len(self.loops),
        ):
            values[f"{name}.setpoint"] = float(sp)
            values[f"{name}.output"] = pid.u
            values[f"{name}.mode"] = pid.mode
        outs = getattr(self, "diag", [])
        values["saturated"] = ",".join(n for n, o in zip(self.loop_sp, outs) if o.saturated)
        values.update({f"safety_{k}": v for k, v in self.safety.totals.items()})
        if self.rto is not None:
            values.update(self.rto.diagnostics())
        worst = max(int(level), int(DiagnosticLevel.WARN) if self.notes else 0)
        text = "; ".join([message] + self.notes)
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: pid", worst, text, self.model.name, values
        )
        self.diagnostics_out.publish(self.get_clock().now().to_msg(), status)
        self.notes = []


def main(args: list[str] | None = None) -> int:
    return run_node(PIDNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
