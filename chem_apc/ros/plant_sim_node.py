"""plant_sim_node: a simulated plant behind the same topics as a real one.

Publishes ``measurements`` (named Float64MultiArray), ``mv_applied`` (the MVs in force
after clamping: the readback a real plant's valves give), ``disturbances`` (the model
disturbances the scenario declares ``measured_disturbances``, just before each
measurement), ``/clock`` (sim time) and ``/diagnostics``; subscribes to ``mv``. With a
``setpoint_schedule`` (a scenario's operator steps) it also publishes them latched on
``setpoint_schedule.topic`` (``setpoints``, or ``targets/schedule`` for a controller with
``target_source: schedule``), just before the measurement of the step where they change.
In lockstep mode it publishes step k, waits for the controller's answer (a wall-clock
timeout holds the last input and says so) and then advances, so a closed loop gives the
same result on a slow or a fast machine. With ``rto_measurement_topic`` and
``rto_ack_topic`` (RTO -> MPC -> plant, :mod:`chem_apc.ros.handshake`) each step's
measurement goes to the RTO first; the plant waits (at most ``rto_ack_timeout_s``, wall
clock; a timeout is a WARN and counted as ``rto_ack_timeouts`` in /diagnostics; not at all
while the RTO's reader or writer is gone, a WARN when it goes and when it is back) for
rto_node's acknowledgement, published after its targets, and only then publishes
``measurements``: the controller always solves step k with the targets computed on step
k, so the same hierarchy run gives the same bag twice. Free running, the RTO gets its copy
and nobody waits. In free-running mode it advances at
``real_time_factor`` with the latest input.

What it receives is checked: a move that is not finite or lies outside the MV's limits
widened by ``MEASUREMENT_MARGIN`` x scale (:mod:`chem_apc.models.plausibility`) is refused
and the last valid input held, with a diagnostic; a move slightly outside is clamped to
the limit (a valve's travel), as the readback shows. A controller gone quiet is reported
on the wall clock: in lockstep after ``lockstep_timeout_s`` (the last input held), free
running after ``controller_timeout_s`` without a move (once a first move arrived).
Repeated notes are counted, so a flood of bad messages gives one bounded diagnostics
message.
"""

from __future__ import annotations

import time

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import PERIOD_PARAMETER
from chem_apc.control.result import DiagnosticLevel
from chem_apc.errors import MessageError, SolverError
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, implausible
from chem_apc.ros import qos
from chem_apc.ros.diagnostics_out import DiagnosticsOut
from chem_apc.ros.handshake import RTOHandshake
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import (
    NoteBook,
    diagnostic_status,
    named_array,
    parse_named_array,
)
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of
from chem_apc.sim.config import (
    SetpointSchedule,
    check_noise,
    plant_schema_for,
    simulator_from_config,
)
from chem_apc.sim.simulator import SimStep

POLL_PERIOD_S = 0.002
STARTUP_SETTLE_S = 0.3
FINAL_DELIVERY_TIMEOUT_S = 5.0
EXIT_PLANT_FAILED = 3


def _sim_time_msg(seconds: float) -> Time:
    ns = int(round(seconds * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


class PlantSimNode(ManagedNode):
    """The plant simulator as a managed ROS node (see module docstring): configure builds
    the simulator and its topics, activate starts stepping (once its readers are there),
    deactivate pauses it (no step, no message) until it is activated again."""

    def __init__(self) -> None:
        super().__init__("plant_sim_node")

    def configure_node(self) -> None:
        schema, values, self.model = plant_schema_for(overrides_of(self))
        self.sim = simulator_from_config(self.model, values)
        self.guard = ParameterGuard(self, schema, values, self._on_change)
        self.steps_total = int(round(values["duration"] / self.sim.dt))
        self.u_latest = self.sim.u.copy()
        self.awaiting_since: float | None = None
        self.last_step_wall = time.monotonic()
        self.pending_notes = NoteBook()
        self.last_mv_wall: float | None = None
        self.quiet_reported = False
        self.quiet_at = 0.0
        self.level = DiagnosticLevel.OK
        self.started = False
        self.ready_since: float | None = None
        self.created_wall = time.monotonic()
        self.mv_received = 0
        self.timeouts = 0

        self.pub_meas = self.create_publisher(Float64MultiArray, "measurements", qos.MEASUREMENTS)
        self.pub_readback = self.create_publisher(Float64MultiArray, "mv_applied", qos.MOVES)
        self.measured_disturbances = tuple(values["measured_disturbances"])
        self.pub_disturbances = (
            self.create_publisher(Float64MultiArray, "disturbances", qos.MEASUREMENTS)
            if self.measured_disturbances
            else None
        )
        self.setpoint_schedule = SetpointSchedule.from_config(values)
        self.setpoints_sent: list[float] | None = None
        if self.setpoint_schedule is not None:
            self.pub_setpoints = self.create_publisher(
                Float64MultiArray, values["setpoint_schedule.topic"], qos.SETPOINTS
            )
        self.pub_clock = self.create_publisher(ClockMsg, "/clock", qos.CLOCK)
        self.diagnostics_out = DiagnosticsOut(self, lambda: self.guard.values[PERIOD_PARAMETER])
        self.create_subscription(Float64MultiArray, "mv", self._on_mv, qos.MOVES)
        self.rto = (
            RTOHandshake(
                self,
                values["rto_measurement_topic"],
                values["rto_ack_topic"],
                self._rto_released,
                self._rto_presence,
            )
            if values["rto_measurement_topic"]
            else None
        )
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(POLL_PERIOD_S, self._on_poll, clock=steady)
        self.get_logger().info(
            f"plant '{self.model.name}' ready: {values['mode']}, dt={self.sim.dt:g} "
            f"{self.model.time_unit}, {self.steps_total} steps"
        )

    def on_activated(self) -> None:
        now = time.monotonic()
        if not self.started:  # 'startup_timeout_s' counts from activation
            self.created_wall, self.ready_since = now, None
        elif self.awaiting_since is not None:  # paused while waiting: a fresh timeout
            self.awaiting_since = now

    # ------------------------------------------------------------------ parameters
    def _on_change(self, changes: dict) -> str | None:
        for name, value in changes.items():
            if name == "measurement_noise_std":
                check_noise(self.model, value, "outputs", name)
            elif name == "process_noise_std":
                check_noise(self.model, value, "states", name)
        # every change checked before any is applied: a refusal leaves the node as it was
        for name, value in changes.items():
            if name == "measurement_noise_std":
                self.sim.measurement_noise_std = self._noise(value, self.model.ny, name)
            elif name == "process_noise_std":
                self.sim.process_noise_std = self._noise(value, self.model.nx, name)
            elif name.startswith("disturbances."):
                self.sim.set_disturbance(name.split(".", 1)[1], float(value))
                self.pending_notes.add(f"{name} set to {value:g} at t={self.sim.t:g}")
        return None

    @staticmethod
    def _noise(value, n: int, name: str) -> np.ndarray:
        arr = np.asarray(value, float) if len(value) else np.zeros(n)
        if arr.size != n:
            raise ValueError(f"'{name}' needs {n} values (one per variable), got {arr.size}")
        return arr

    # ------------------------------------------------------------------ inputs
    def _on_mv(self, msg: Float64MultiArray) -> None:
        self.trace.mark("mv_in")
        try:
            u = parse_named_array(msg, self.model.input_names, "mv")
        except MessageError as exc:
            self._note(str(exc), DiagnosticLevel.WARN)
            self.get_logger().warn(str(exc), throttle_duration_sec=5.0)
            return
        self.mv_received += 1
        self._mv_arrived()
        problems = implausible(u, self.model.inputs, MEASUREMENT_MARGIN)
        if problems:
            self._note(
                f"implausible input refused ({'; '.join(problems)}); last valid input kept",
                DiagnosticLevel.WARN,
            )
            u = self.u_latest.copy()
        self.u_latest = u
        lockstep = self.guard.values["mode"] == "lockstep"
        if lockstep and self.active and self.awaiting_since is not None:
            self._advance(u)

    def _mv_arrived(self) -> None:
        now = time.monotonic()
        if self.quiet_reported:
            self._note(
                f"moves resumed after {now - (self.last_mv_wall or now):.3g} s",
                DiagnosticLevel.OK,
            )
            self.quiet_reported = False
        self.last_mv_wall = now

    def _check_controller_quiet(self, now: float) -> None:
        """Free running: report (once per timeout) a controller that sends no moves."""
        limit = self.guard.values["controller_timeout_s"]
        since = self.last_mv_wall
        if since is None:  # no controller has spoken yet (an open loop)
            return
        if now - since < limit or (self.quiet_reported and now - self.quiet_at < limit):
            return
        self.quiet_reported, self.quiet_at = True, now
        self._note(
            f"controller quiet: no move for {now - since:.3g} s (wall clock, limit {limit:g} s "
            "'controller_timeout_s'); last input held",
            DiagnosticLevel.WARN,
        )

    def _note(self, text: str, level: DiagnosticLevel) -> None:
        self.pending_notes.add(text)
        self.level = max(self.level, level)

    # ------------------------------------------------------------------ loop
    def _controller_connected(self) -> bool:
        """A node that both subscribes to our measurements and publishes our mv."""
        readers = {
            (i.node_namespace, i.node_name)
            for i in self.get_subscriptions_info_by_topic(self.pub_meas.topic_name)
        }
        writers = {
            (i.node_namespace, i.node_name)
            for i in self.get_publishers_info_by_topic(self.resolve_topic_name("mv"))
        }
        return bool(readers & writers)

    def _ready_to_start(self, lockstep: bool) -> bool:
        wanted = self.guard.values["min_subscribers"]
        publishers = [self.pub_meas]
        if self.setpoint_schedule is not None:
            publishers.append(self.pub_setpoints)
        if self.pub_disturbances is not None:
            publishers.append(self.pub_disturbances)
        if self.rto is not None:
            publishers.append(self.rto.pub)
        enough = all(p.get_subscription_count() >= wanted for p in publishers)
        enough = enough and self._required_readers_present()
        rto_ready = self.rto is None or self.rto.connected()
        return enough and (not lockstep or (self._controller_connected() and rto_ready))

    def _required_readers_present(self) -> bool:
        """Every node named in 'required_readers' subscribes to our measurements."""
        required = self.guard.values["required_readers"]
        if not required:
            return True
        readers = {
            f"{i.node_namespace.rstrip('/')}/{i.node_name}"
            for i in self.get_subscriptions_info_by_topic(self.pub_meas.topic_name)
        }
        return all(name in readers for name in required)

    def _start(self, lockstep: bool) -> None:
        if lockstep and not self._controller_connected():
            self._note(
                "no controller connected at start; running with held inputs", DiagnosticLevel.WARN
            )
        if self.pub_meas.get_subscription_count() < self.guard.values["min_subscribers"]:
            self._note("fewer subscribers than 'min_subscribers' at start", DiagnosticLevel.WARN)
        self.started = True
        self.get_logger().info(f"stepping from t=0 ({self.steps_total} steps)")
        self._publish_step()

    def _on_poll(self) -> None:
        if self.finished or not self.active:
            return
        now = time.monotonic()
        lockstep = self.guard.values["mode"] == "lockstep"
        if not self.started:
            if self._ready_to_start(lockstep):
                # let the matched endpoints finish their handshake before the first sample
                self.ready_since = self.ready_since or now
                if now - self.ready_since >= STARTUP_SETTLE_S:
                    self._start(lockstep)
            elif now - self.created_wall >= self.guard.values["startup_timeout_s"]:
                self._start(lockstep)
            return
        if self.rto is not None and self.rto.waiting:
            self.rto.poll(self.guard.values["rto_ack_timeout_s"], self._rto_timed_out)
            return
        if lockstep:
            if now - self.awaiting_since >= self.guard.values["lockstep_timeout_s"]:
                self.timeouts += 1
                self._note(
                    f"no answer within {self.guard.values['lockstep_timeout_s']:g} s; "
                    "last input held",
                    DiagnosticLevel.WARN,
                )
                self._advance(self.sim.u)
        else:
            self._check_controller_quiet(now)
            period = self.sim.dt * self.model.seconds_per_time_unit
            if now - self.last_step_wall >= period / self.guard.values["real_time_factor"]:
                self._advance(self.u_latest)

    def _advance(self, u: np.ndarray) -> None:
        self.trace.mark("advance")
        self.awaiting_since = None
        self.last_step_wall = time.monotonic()
        try:
            step = self.sim.step(u)
            self.trace.mark("stepped")
        except SolverError as exc:
            self.get_logger().error(str(exc))
            self._note(str(exc), DiagnosticLevel.ERROR)
            self._publish_diagnostics(None)
            self.exit_code = EXIT_PLANT_FAILED
            self.finished = True
            return
        for text in step.messages:
            self._note(text, DiagnosticLevel.WARN)
        self._publish_step(step)

    def _publish_step(self, step: SimStep | None = None) -> None:
        """Step k's messages: clock, setpoints, readback, disturbances, then (with the RTO
        handshake) the RTO's measurement and its answer, then the controller's."""
        t_s = self.sim.t * self.model.seconds_per_time_unit
        self.pub_clock.publish(ClockMsg(clock=_sim_time_msg(t_s)))
        self.trace.mark("clock_out")
        y = step.y if step is not None else self.sim.measure()
        self._publish_setpoints()
        self.pub_readback.publish(named_array(self.model.input_names, self.sim.u))
        self._publish_disturbances()
        self.trace.mark("inputs_out")
        if self.rto is not None:
            lockstep = self.guard.values["mode"] == "lockstep"
            self.rto.send(named_array(self.model.output_names, y), (y, step), wait=lockstep)
            return
        self._publish_to_controller(y, step)

    def _rto_timed_out(self) -> None:
        limit = self.guard.values["rto_ack_timeout_s"]
        text = (
            f"no RTO acknowledgement within {limit:g} s (rto_ack_timeout_s) at step "
            f"{self.sim.k}; the controller gets the step without the RTO's answer"
        )
        self._note(text, DiagnosticLevel.WARN)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    def _rto_presence(self, present: bool) -> None:
        topics = f"{self.rto.pub.topic_name} / {self.rto.sub.topic_name}"
        text = (
            f"the RTO is back ({topics}): steps wait for its acknowledgement again"
            if present
            else f"no RTO on {topics} (its reader or writer is gone): steps go on at full "
            "speed without its acknowledgement until it is back"
        )
        self._note(text, DiagnosticLevel.WARN)
        self.get_logger().warn(text)

    def _rto_released(self, payload: tuple[np.ndarray, SimStep | None], _answered: bool) -> None:
        self._publish_to_controller(*payload)

    def _publish_to_controller(self, y: np.ndarray, step: SimStep | None) -> None:
        self.pub_meas.publish(named_array(self.model.output_names, y))
        self.trace.mark("meas_out")
        self._publish_diagnostics(step)
        self.trace.mark("diag_out")
        if self.sim.k >= self.steps_total:
            self.get_logger().info(f"duration reached after {self.sim.k} steps")
            self._wait_until_delivered()
            self.finished = True
            return
        self.awaiting_since = time.monotonic()

    def _wait_until_delivered(self) -> None:
        """Before exiting, let every reader acknowledge the last step (reliable QoS)."""
        publishers = [self.pub_clock, self.pub_meas, self.pub_readback]
        publishers += self.diagnostics_out.publishers
        if self.pub_disturbances is not None:
            publishers.append(self.pub_disturbances)
        if self.rto is not None:
            publishers.append(self.rto.pub)
        for pub in publishers:
            pub.wait_for_all_acked(Duration(seconds=FINAL_DELIVERY_TIMEOUT_S))

    def _publish_disturbances(self) -> None:
        """The measured disturbances in force over the coming interval (before the
        measurement, so a lockstep controller has them when it answers)."""
        if self.pub_disturbances is None:
            return
        d = self.sim.disturbances()
        values = [d[self.model.index("disturbances", n)] for n in self.measured_disturbances]
        self.pub_disturbances.publish(named_array(self.measured_disturbances, values))

    def _publish_setpoints(self) -> None:
        """The scenario's setpoints, when they change (before this step's measurement)."""
        if self.setpoint_schedule is None:
            return
        current = self.setpoint_schedule.at(self.sim.t)
        if current != self.setpoints_sent:
            self.pub_setpoints.publish(named_array(self.setpoint_schedule.names, current))
            self.setpoints_sent = current

    def _publish_diagnostics(self, step: SimStep | None) -> None:
        message = "; ".join(self.pending_notes.lines()) if self.pending_notes else "running"
        values = {
            "step": self.sim.k,
            "time": self.sim.t,
            "time_unit": self.model.time_unit,
            "mode": self.guard.values["mode"],
            "mv_received": self.mv_received,
            "lockstep_timeouts": self.timeouts,
            "u_applied": self.sim.u,
            "disturbances": self.sim.disturbances(),
        }
        if self.rto is not None:
            values.update(self.rto.diagnostics())
        if step is not None:
            values["clamped"] = ",".join(step.clamped)
            values["input_rejected"] = step.input_rejected
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: plant",
            int(self.level),
            message,
            self.model.name,
            values,
        )
        stamp = _sim_time_msg(self.sim.t * self.model.seconds_per_time_unit)
        self.diagnostics_out.publish(stamp, status, step=step is not None)
        self.pending_notes.clear()
        self.level = DiagnosticLevel.OK


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimNode, args)


if __name__ == "__main__":
    raise SystemExit(main())
