"""The base of every controller node: the ROS side of a controller, done once.

A controller node (mpc_node, rl_policy_node, a user's own) is a thin subclass of
:class:`ControllerNode` that says how to build its controller; the base does the rest:

* topics (relative to the node's namespace): subscribes ``measurements``, ``mv_applied``
  (the plant's MV readback), the targets of the one active source and, when the
  controller's settings name ``measured_disturbances``, ``disturbances`` (feedforward,
  :mod:`chem_apc.ros.feedforward`: checked like measurements, passed to ``step`` and
  ``initialize`` as ``disturbances=``; with ``trigger: measurement`` a measurement waits
  for its disturbance message, at most ``DISTURBANCE_WAIT_S`` of wall-clock time);
  publishes ``mv`` and ``/diagnostics`` (one ``DiagnosticStatus`` named
  ``<node>: <diagnostic_name>``);
* named-array parsing: a message whose names differ from the configuration is refused
  with a diagnostic naming both lists; a node never crashes on data it receives;
* plausibility (:mod:`chem_apc.models.plausibility`): a measurement outside the model's
  output limits widened by ``MEASUREMENT_MARGIN`` x scale (a sensor fault reading 1e300)
  is refused like a NaN and never reaches the estimator; an ``mv_applied`` readback
  outside the MV limits (+ ``READBACK_MARGIN``) or not finite is refused with a
  diagnostic and the move in force is kept; targets likewise (CVs as measurements, MV
  targets as readbacks);
* holds: NaN, implausible, stale (timer trigger) or misnamed measurements, a controller
  exception, or waiting for the first targets: the current move is held and the reason
  published;
* a wall-clock watchdog (steady clock, so it runs when the plant's ``/clock`` stops):
  once measurements have arrived, none for ``measurement_timeout_s`` is reported in
  ``/diagnostics`` (ERROR, ``plant_silent_s``) whatever the trigger, and again every
  ``WATCHDOG_PERIOD_S`` until measurements resume;
* notes of one diagnostics message are counted, not repeated
  (:class:`~chem_apc.ros.messages.NoteBook`): a flood of bad messages gives one line
  per distinct note with its count;
* the lifecycle (:class:`~chem_apc.ros.managed.ManagedNode`): configure validates the
  parameters and builds the controller (:meth:`ControllerNode.configure`), activate starts
  publishing moves, deactivate stops them; inactive, the node keeps the controller on the
  plant like ``enabled: false`` does, so activation is bumpless;
* the ``enabled`` switch: off publishes no moves and re-initialises the controller on each
  measurement from the MV readback, so switching on is bumpless;
* the safety filter (:class:`~chem_apc.control.safety.SafetyFilter`): every move, held or
  solved, passes MV bounds, rate limits and out-of-service holds before it is published;
  its interventions go into the result and ``/diagnostics``;
* per-variable modes (``cv_out_of_objective``, ``mv_out_of_service``) and the target
  source (``target_source``), live through the parameter service; the operator's
  services ``~/enable``, ``~/cv/<name>/in_objective``, ``~/mv/<name>/in_service``
  (``std_srvs/SetBool``, :mod:`chem_apc.ros.operator_services`) set the same parameters;
  a ``setpoints`` change is refused, naming the owner, while another source owns the
  targets;
* the parameter guard: every parameter declared from the node's core schema, every
  change validated, a refusal returned with its reason to ``ros2 param set``.

Targets: with ``target_source: setpoints`` the node reads the topic ``setpoints`` (every
CV named, the earlier scenarios' contract); with ``operator``, ``schedule`` or ``rto`` the
latched topic ``targets/<source>`` (QoS ``SETPOINTS``), whose names may be any subset of
the controller's CVs (setpoints; CVs not named keep theirs) and MVs (MV targets; MVs not
named have none; NaN clears one). Only the active source is subscribed, so a restarted
controller receives that source's current targets and no other's.

Writing a controller node::

    class MyPolicyNode(ControllerNode):
        diagnostic_name = "policy"

        def __init__(self) -> None:
            super().__init__("rl_policy_node")   # a managed node, unconfigured

        def configure(self, given: dict) -> ControllerSetup:   # at lifecycle configure
            schema = Schema("rl_policy_node", MY_SPECS + CONTROLLER_NODE_SPECS)
            values = schema.validate(given)
            model = create_model(values["model"])
            policy = MyPolicyController(model, values)   # implements Controller
            lo, hi = model.bounds("inputs")
            rate = [v.rate_limit * model.sample_time for v in model.inputs]
            setpoints = [model.outputs[model.index("outputs", n)].nominal
                         for n in policy.cv_names]
            return ControllerSetup(model, policy, schema, values, model.sample_time,
                                   setpoints, lo, hi, rate)

        # optional: configured() (after the base's set-up: extra publishers, a log line),
        # apply_changes(changes, values), safety_limits(), publish_extra(result),
        # extra_diagnostics(result)

    def main(args=None):
        return run_node(MyPolicyNode, args)

The schema must contain :data:`~chem_apc.control.config.CONTROLLER_NODE_SPECS`.
"""

from __future__ import annotations

import time
import traceback
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import PERIOD_PARAMETER
from chem_apc.config.schema import Schema
from chem_apc.control.config import CONTROLLER_NODE_SPECS
from chem_apc.control.interface import Controller, VariableModes, held_values
from chem_apc.control.result import DiagnosticLevel, MPCResult, SolveStatus
from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import ConfigError, MessageError
from chem_apc.models.base import ProcessModel
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, READBACK_MARGIN, implausible
from chem_apc.ros import qos
from chem_apc.ros.controller_targets import ControllerTargets
from chem_apc.ros.diagnostics_out import DiagnosticsOut
from chem_apc.ros.feedforward import DISTURBANCE_WAIT_S, feedforward_input
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import (
    NoteBook,
    diagnostic_status,
    named_array,
    parse_named_array,
)
from chem_apc.ros.operator_services import OperatorServices
from chem_apc.ros.params import ParameterGuard, overrides_of

MODE_PARAMETERS = ("cv_out_of_objective", "mv_out_of_service")
WATCHDOG_PERIOD_S = 0.25
"""Wall-clock period of the silent-plant check [s]."""


@dataclass
class ControllerSetup:
    """What a subclass's :meth:`ControllerNode.configure` returns.

    Attributes:
        model: the process model (MV names, output names, units).
        controller: the controller, built once (any :class:`Controller`).
        schema: the node's full parameter schema, with ``CONTROLLER_NODE_SPECS``.
        values: validated values of every parameter of ``schema``.
        sample_time: control interval [model time unit].
        setpoints: initial CV targets, one per ``controller.cv_names`` [output units].
        mv_lower, mv_upper, mv_rate: limits of the safety filter [input units; per
            interval for the rate].
    """

    model: ProcessModel
    controller: Controller
    schema: Schema
    values: dict[str, Any]
    sample_time: float
    setpoints: Sequence[float]
    mv_lower: Sequence[float]
    mv_upper: Sequence[float]
    mv_rate: Sequence[float]


class ControllerNode(ControllerTargets, ManagedNode):
    """The ROS side of any :class:`~chem_apc.control.interface.Controller`.

    Subclasses implement :meth:`configure` and may override :meth:`apply_changes`,
    :meth:`safety_limits`, :meth:`publish_extra` and :meth:`extra_diagnostics`.

    Attributes (read by subclasses):
        model, controller, cv_names, sample_time: from the setup.
        setpoints: current CV targets [output units]; mv_targets: per MV, NaN = none.
        u_current: the move in force (MV readback, else the last published move).
        modes: the current :class:`VariableModes`; held: MV name -> hold value.
        safety: the :class:`SafetyFilter`; guard: the :class:`ParameterGuard`.
    """

    diagnostic_name = "controller"
    """Suffix of this node's status name in ``/diagnostics`` (``<fqn>: <name>``)."""

    def configure_node(self) -> None:
        """Lifecycle configure: :meth:`configure`, then the topics, then :meth:`configured`."""
        node_name = self.get_name()
        setup = self.configure(overrides_of(self))
        missing = [s.name for s in CONTROLLER_NODE_SPECS if s.name not in setup.schema.specs]
        if missing:
            raise ConfigError(
                f"{node_name}: the schema lacks the controller-node parameters {missing}"
            )
        self.model, self.controller = setup.model, setup.controller
        self.cv_names = tuple(self.controller.cv_names)
        self.sample_time = float(setup.sample_time)
        values = setup.values
        nu = self.model.nu
        self.setpoints = np.array(setup.setpoints, float)
        problems = self.target_problems(self.setpoints)
        if problems:
            raise ConfigError(f"{node_name}: 'setpoints' implausible: {'; '.join(problems)}")
        self.mv_targets = np.full(nu, np.nan)
        self.u_current = self._initial_move(values["initial_move"])
        self.safety = SafetyFilter(
            setup.mv_lower,
            setup.mv_upper,
            setup.mv_rate,
            self.model.input_names,
            *self.model.bounds("inputs"),
        )
        self.modes = self._modes_of(values)
        self.held: dict[str, float] = {}
        self._raised_logged: set[tuple] = set()  # where a controller step raised, logged
        self._modes_pending = bool(self.modes.cv_out or self.modes.mv_out)
        self.targets_received = False
        self.last_y: np.ndarray | None = None
        self.last_y_time: Time | None = None
        self.notes = NoteBook()
        self.last_y_wall: float | None = None
        self._silent_reported = False
        self.guard = ParameterGuard(self, setup.schema, values, self._on_change)
        self.pub_mv = self.create_publisher(Float64MultiArray, "mv", qos.MOVES)
        self.diagnostics_out = DiagnosticsOut(self, lambda: self.guard.values[PERIOD_PARAMETER])
        self._target_sub = None
        self._subscribe_targets(values["target_source"])
        self.create_subscription(Float64MultiArray, "mv_applied", self._on_readback, qos.MOVES)
        self.feedforward = feedforward_input(self.controller, self.model)
        self._pending: tuple[np.ndarray, float] | None = None  # (y, wall time) waiting
        if self.feedforward is not None:  # before 'measurements', whose reader the plant awaits
            self.create_subscription(
                Float64MultiArray, "disturbances", self._on_disturbances, qos.MEASUREMENTS
            )
        self.create_subscription(
            Float64MultiArray, "measurements", self._on_measurement, qos.MEASUREMENTS
        )
        if values["trigger"] == "timer":
            self.create_timer(self.sample_time * self.model.seconds_per_time_unit, self._on_timer)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(WATCHDOG_PERIOD_S, self._on_watchdog, clock=steady)
        OperatorServices(self, self.cv_names, self.model.input_names)
        self.configured()

    # ------------------------------------------------------------------ for subclasses
    def configured(self) -> None:
        """After the base's set-up at configure: a subclass's extra publishers, its log."""

    def configure(self, given: dict[str, Any]) -> ControllerSetup:
        """Validate the given parameters (params file, ``-p``) and build the controller.

        Raise :class:`ConfigError` naming the parameter for any bad value (the node then
        exits with code 2).
        """
        raise NotImplementedError

    def apply_changes(self, changes: dict[str, Any], values: dict[str, Any]) -> str | None:
        """Apply accepted run-time ``changes`` (``values``: every parameter after them) to
        the controller; return a reason to refuse, or None. The base's own parameters
        (modes, ``target_source``, ``enabled``...) are handled before this is called."""
        return None

    def safety_limits(self) -> tuple[Sequence[float], Sequence[float], Sequence[float]]:
        """(lower, upper, rate) of the safety filter after a change; default: unchanged."""
        return self.safety.lower, self.safety.upper, self.safety.rate

    def publish_extra(self, result: MPCResult) -> None:
        """Publish anything else of a solved step (it goes out before the move)."""

    def extra_diagnostics(self, result: MPCResult) -> dict[str, object]:
        """Further key/values for this node's ``/diagnostics`` status."""
        return {}

    # ------------------------------------------------------------------ set-up helpers
    def _initial_move(self, given: Sequence[float]) -> np.ndarray:
        if not given:
            return self.model.nominal_input()
        if len(given) != self.model.nu:
            raise ConfigError(
                f"'initial_move' needs {self.model.nu} values {list(self.model.input_names)}"
            )
        problems = implausible(given, self.model.inputs, READBACK_MARGIN)
        if problems:
            raise ConfigError(f"'initial_move' outside the MV limits: {'; '.join(problems)}")
        return np.array(given, float)

    def _modes_of(self, values: dict[str, Any]) -> VariableModes:
        modes = VariableModes(
            tuple(values["cv_out_of_objective"]), tuple(values["mv_out_of_service"])
        )
        modes.check(self.cv_names, self.model.input_names)
        return modes

    # ------------------------------------------------------------------ parameters
    def _on_change(self, changes: dict[str, Any]) -> str | None:
        values = {**self.guard.values, **changes}
        if "setpoints" in changes and (owner := self._targets_owner()):
            return owner
        if len(changes.get("setpoints", ())) == len(self.cv_names):
            problems = self.target_problems(changes["setpoints"])
            if problems:
                return f"'setpoints' refused: {'; '.join(problems)}"
        modes = None
        if any(k in changes for k in MODE_PARAMETERS):
            modes = self._modes_of(values)  # ConfigError: refused with its reason
        reason = self.apply_changes(changes, values)
        if reason:
            return reason
        self.safety.update_limits(*self.safety_limits())
        if modes is not None:
            self._set_modes(modes)
        if "target_source" in changes and changes["target_source"] != self._target_source:
            self._subscribe_targets(changes["target_source"])
        return None

    def _set_modes(self, modes: VariableModes) -> None:
        self.controller.set_modes(modes, self.u_current)
        self.held = held_values(modes, list(self.model.input_names), self.u_current, self.held)
        self.modes = modes
        self._modes_pending = False

    # ------------------------------------------------------------------ inputs
    def _on_readback(self, msg: Float64MultiArray) -> None:
        try:
            u = parse_named_array(msg, self.model.input_names, "mv_applied")
        except MessageError as exc:
            self._refuse(str(exc))
            return
        problems = implausible(u, self.model.inputs, READBACK_MARGIN)
        if problems:
            self._refuse(
                f"mv_applied refused ({'; '.join(problems)}); keeping the move in force "
                f"{self.u_current.tolist()}"
            )
            return
        self.u_current = u

    def _on_measurement(self, msg: Float64MultiArray) -> None:
        self.trace.mark("meas_in")
        self._measurement_arrived()
        try:
            y = parse_named_array(msg, self.model.output_names, "measurements")
        except MessageError as exc:
            self._hold(f"measurement refused: {exc}", DiagnosticLevel.ERROR)
            return
        problems = implausible(y, self.model.outputs, MEASUREMENT_MARGIN)
        if problems:
            self._hold(
                f"measurement refused ({'; '.join(problems)}); holding the current move",
                DiagnosticLevel.WARN,
            )
            return
        if self.guard.values["wait_for_setpoints"] and not self.targets_received:
            topic = self._target_topic(self._target_source)
            self._hold(f"waiting for the first message on '{topic}'", DiagnosticLevel.WARN)
            return
        self.last_y, self.last_y_time = y, self.get_clock().now()
        if self.guard.values["trigger"] == "measurement":
            if self.feedforward is not None and self.feedforward.should_wait():
                if self._pending is not None:
                    self._refuse("a measurement replaced one still waiting for 'disturbances'")
                self._pending = (y, time.monotonic())  # its disturbances may still be on the way
                return
            self._control(y)

    def _on_disturbances(self, msg: Float64MultiArray) -> None:
        for note in self.feedforward.receive(msg):
            self._refuse(note)
        if self._pending is not None:
            y, self._pending = self._pending[0], None
            self._control(y)

    def _disturbance_wait_over(self) -> None:
        """Wall clock: a measurement waited too long for its disturbances: step without."""
        limit_s = min(DISTURBANCE_WAIT_S, self.guard.values["measurement_timeout_s"])
        if self._pending is None or time.monotonic() - self._pending[1] <= limit_s:
            return
        y, self._pending = self._pending[0], None
        self.feedforward.time_out()  # no more waiting until one arrives; each step: stale
        self._control(y)

    def _measurement_arrived(self) -> None:
        now = time.monotonic()
        if self._silent_reported:
            silent = now - self.last_y_wall
            self._refuse(f"measurements resumed after {silent:.3g} s of silence")
            self._silent_reported = False
        self.last_y_wall = now

    def _on_watchdog(self) -> None:
        """Wall clock: report a plant that has stopped publishing (or never started)."""
        if self.feedforward is not None:
            self._disturbance_wait_over()
        if self.last_y_wall is None:  # not connected to a plant yet
            return
        limit_s = self.guard.values["measurement_timeout_s"]
        silent_s = time.monotonic() - self.last_y_wall
        if silent_s <= limit_s:
            return
        reason = (
            f"plant silent: no measurement for {silent_s:.3g} s (wall clock, limit {limit_s:g} s "
            "'measurement_timeout_s'); the plant holds the last move"
        )
        self._silent_reported = True
        result = MPCResult(
            status=SolveStatus.NOT_SOLVED,
            u=self.u_current.copy(),
            level=DiagnosticLevel.ERROR,
            message=reason,
        )
        result.diagnostics["plant_silent_s"] = silent_s
        self.get_logger().error(reason, throttle_duration_sec=10.0)
        self._publish_diagnostics(result, step=False)

    def _on_timer(self) -> None:
        if self.last_y is None:
            self._hold("no measurement received yet", DiagnosticLevel.WARN)
            return
        age_s = (self.get_clock().now() - self.last_y_time).nanoseconds * 1e-9
        limit_s = (
            self.guard.values["stale_after_intervals"]
            * self.sample_time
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
        self.notes.add(text)
        self.get_logger().warn(text, throttle_duration_sec=5.0)

    def _hold(self, reason: str, level: DiagnosticLevel, log: bool = True) -> None:
        if log:
            self.get_logger().warn(reason, throttle_duration_sec=5.0)
        result = MPCResult(
            status=SolveStatus.NOT_SOLVED, u=self.u_current.copy(), level=level, message=reason
        )
        self._filter(result)
        self._publish_diagnostics(result)
        if self.guard.values["enabled"] and self.active:
            self.pub_mv.publish(named_array(self.model.input_names, result.u))

    def _filter(self, result: MPCResult) -> None:
        """The safety filter on ``result.u`` (in place), its report into the result."""
        held = {self.model.input_names.index(n): v for n, v in self.held.items()}
        proposed = np.asarray(result.u, float).copy()
        result.u, result.safety = self.safety.apply(proposed, self.u_current, held)
        result.diagnostics.setdefault("u_proposed", proposed)

    def _control(self, y: np.ndarray) -> None:
        if self._modes_pending:  # modes from the YAML: held values from the first readback
            self._set_modes(self.modes)
        if not self.guard.values["enabled"] or not self.active:
            # Off or inactive: keep the estimate on the plant and the previous move on the
            # current MVs, so the first step after switching on predicts from here: bumpless.
            self.controller.initialize(y, self.u_current, **self._disturbances_now())
            message = "off" if self.active else "inactive (lifecycle): no moves published"
            self._publish_diagnostics(
                MPCResult(status=SolveStatus.NOT_SOLVED, u=self.u_current.copy(), message=message)
            )
            return
        self.trace.mark("solve")
        try:
            result = self.controller.step(
                y,
                self.setpoints,
                self.u_current,
                mv_targets=self.mv_targets,
                **self._disturbances_now(),
            )
        except Exception as exc:  # noqa: BLE001 - a controller bug must not stop the unit
            self._step_raised(exc)
            return
        self._filter(result)
        self.u_current = np.asarray(result.u, float).copy()
        self.trace.mark("solved")
        # The move goes last: in lockstep the plant advances (and publishes the next
        # /clock) as soon as it has the move, so whatever is published after it would be
        # stamped with the next step's time.
        self.publish_extra(result)
        self.trace.mark("extra_out")
        self._publish_diagnostics(result)
        self.trace.mark("diag_out")
        self.pub_mv.publish(named_array(self.model.input_names, self.u_current))
        self.trace.mark("mv_out")

    def _step_raised(self, exc: Exception) -> None:
        """An ERROR diagnostic every step; the traceback in the log once per place that
        raised (exception type, file and line; the diagnostics say every step)."""
        reason = f"controller step raised {exc!r}"
        frames = traceback.extract_tb(exc.__traceback__)
        where = (type(exc).__name__, *(frames[-1][:2] if frames else ()))
        if where not in self._raised_logged:
            self._raised_logged.add(where)
            trace = "".join(traceback.format_exception(exc)).rstrip()
            self.get_logger().error(f"{reason}; holding the move (logged once)\n{trace}")
        self._hold(reason, DiagnosticLevel.ERROR, log=False)

    def _disturbances_now(self) -> dict[str, np.ndarray]:
        """``{"disturbances": values}`` for the controller, or {} without feedforward (a
        controller without it is never called with the keyword)."""
        if self.feedforward is None:
            return {}
        values, note = self.feedforward.for_step(
            self.guard.values["trigger"] == "measurement",
            self.guard.values["measurement_timeout_s"],
        )
        if note:
            self._refuse(note)
        return {"disturbances": values}

    def _publish_diagnostics(self, r: MPCResult, step: bool = True) -> None:
        notes = self.notes.lines()
        if r.safety is not None:
            notes += r.safety.messages
        message = "; ".join([r.message] + notes if r.message else notes) or "ok"
        level = max(int(r.level), int(DiagnosticLevel.WARN) if notes else 0)
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: {self.diagnostic_name}",
            level,
            message,
            self.model.name,
            self._diagnostic_values(r),
        )
        self.diagnostics_out.publish(self.get_clock().now().to_msg(), status, step)
        self.notes.clear()

    def _diagnostic_values(self, r: MPCResult) -> dict[str, object]:
        safety = r.safety
        values: dict[str, object] = {
            "enabled": self.guard.values["enabled"],
            "status": r.status.value,
            "solver_status": r.solver_status,
            "solve_time_ms": r.solve_time_s * 1e3,
            **r.timing.as_dict(),
            "iterations": r.iterations,
            "objective": r.objective,
            "consecutive_failures": r.consecutive_failures,
            "active_constraints": ",".join(r.active_constraints),
            "target_reachable": r.target_reachable,
            "soft_violation": r.soft_violation,
            "u": r.u,
            "setpoints": self.setpoints,
            "mv_targets": self.mv_targets,
            "target_source": self._target_source,
            "y_target": r.y_target,
            "u_target": r.u_target,
            "d_hat": r.d_hat,
            **(self.feedforward.diagnostics(self.controller) if self.feedforward else {}),
            "cv_out_of_objective": ",".join(self.modes.cv_out),
            "mv_out_of_service": ",".join(self.modes.mv_out),
            "held": ",".join(f"{n}={v:.6g}" for n, v in self.held.items()),
            "safety_interventions": safety.interventions if safety else 0,
            "safety_bounds": safety.bounds if safety else 0,
            "safety_rate": safety.rate if safety else 0,
            "safety_held": safety.held if safety else 0,
            "safety_bad_input": safety.bad_input if safety else False,
            "safety_returning": safety.returning if safety else 0,
            "safety_total": sum(self.safety.totals.values()),
        }
        values.update(r.diagnostics)
        values.update(self.extra_diagnostics(r))
        return values
