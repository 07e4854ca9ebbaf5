"""opcua_gateway_node: a real plant's DCS behind the package's plant topics, over OPC UA.

The plant role, as plant_sim_node plays it, so the controller nodes run unchanged:
publishes ``mv_applied`` (the loops' working setpoints), ``disturbances``,
``measurements_quality`` and ``measurements`` once per control interval (the model's
sample time), in that order, plus ``/clock`` from the DCS's simulated time when the tag
map names a ``clock`` tag (every DCS scan; never backwards: after a DCS restart it goes
on from where it was) and ``/diagnostics``; takes ``mv``. The OPC UA side is
:class:`chem_apc.plant_io.client.PlantClient` (subscriptions, confirmed writes,
reconnection); the cycle's decisions are :class:`chem_apc.plant_io.gateway_logic.GatewayLogic`.

Handshakes onto the controller contract: the gateway owns the controller's per-variable
modes and calls its parameter service (``<controller_node>/set_parameters``, what
``ros2 param set`` calls): ``cv_out_of_objective`` = the CVs whose quality is not Good
or whose source timestamp is stale; ``mv_out_of_service`` = the MVs whose loop is not in
cascade or whose readback is not valid; ``enabled`` false when no MV is in service (APC
off or shed on the DCS). A parameter change is sent only when the verdict changes.
``measurements_quality`` is a named array with, per CV, MV and disturbance,
``<name>.status`` (the OPC UA status code), ``<name>.source_time`` [s since the epoch]
and ``<name>.valid``, per MV ``<name>.mode``, and ``apc.status`` and ``connected``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import STATUS_SUFFIX
from chem_apc.control.result import DiagnosticLevel
from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import ConfigError, MessageError
from chem_apc.models.registry import create_model
from chem_apc.plant_io.client import ClientSecurity, PlantClient
from chem_apc.plant_io.gateway_config import GATEWAY_SCHEMA, read_password, resolve_config_path
from chem_apc.plant_io.gateway_logic import CycleView, GatewayLogic
from chem_apc.plant_io.tagmap import load_tag_map
from chem_apc.ros import qos
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import (
    NoteBook,
    diagnostic_array,
    diagnostic_status,
    named_array,
    parse_named_array,
)
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of
from chem_apc.ros.plant_sim_node import _sim_time_msg

POLL_PERIOD_S = 0.005
DISCONNECTED_DIAGNOSTICS_S = 1.0


def _share_config() -> Path | None:
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("chem_apc")) / "config"
    except Exception:  # noqa: BLE001 - not installed: paths only
        return None


class OpcUaGatewayNode(ManagedNode):
    """See the module docstring. Configure connects to the DCS; inactive, the gateway
    publishes nothing and writes no move."""

    def __init__(self) -> None:
        super().__init__("opcua_gateway_node")

    def configure_node(self) -> None:
        values = GATEWAY_SCHEMA.validate(overrides_of(self))
        self.guard = ParameterGuard(self, GATEWAY_SCHEMA, values, self._on_change)
        self.model = create_model(values["model"], None, values["model_module"])
        self.tags = load_tag_map(resolve_config_path(values["tag_map"], _share_config()))
        self.tags.check_against(self.model)
        self.interval_s = self.model.sample_time * self.model.seconds_per_time_unit
        self.logic = GatewayLogic(
            self.model,
            self.tags,
            self._safety(values),
            values["stale_after_cycles"],
            values["failed_writes_to_shed"],
            values["reengage"],
            values["reengage_after_good_cycles"],
        )
        security = ClientSecurity(
            values["security.certificate"],
            values["security.private_key"],
            values["security.server_certificate"],
            values["security.username"],
            read_password(values["security.password_file"]),
            values["allow_insecure_connection"],
        )
        self.client = PlantClient(
            values["endpoint"], self.tags, security, confirm_timeout_s=values["confirm_timeout_s"]
        )
        self.notes = NoteBook()
        self.pub_meas = self.create_publisher(Float64MultiArray, "measurements", qos.MEASUREMENTS)
        self.pub_readback = self.create_publisher(Float64MultiArray, "mv_applied", qos.MOVES)
        self.pub_dist = self.create_publisher(Float64MultiArray, "disturbances", qos.MEASUREMENTS)
        self.pub_quality = self.create_publisher(
            Float64MultiArray, "measurements_quality", qos.MEASUREMENTS
        )
        self.pub_clock = (
            self.create_publisher(ClockMsg, "/clock", qos.CLOCK) if self.tags.clock else None
        )
        self.pub_diag = self.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
        self.create_subscription(Float64MultiArray, "mv", self._on_mv, qos.MOVES)
        target = values["controller_node"]
        self.params = AsyncParameterClient(self, target) if target else None
        self._controller_fqn = f"{self.get_namespace().rstrip('/')}/{target}"
        self._controller_heard = False
        self._controller_missed = values["controller_timeout_cycles"]
        if target:  # its own status topic: a status every step (/diagnostics: fewer)
            self.create_subscription(
                DiagnosticArray,
                f"{self._controller_fqn}{STATUS_SUFFIX}",
                self._on_diagnostics,
                qos.MEASUREMENTS,
            )
        self._modes_sent: tuple | None = None
        self._modes_call = None
        self._clock_offset = 0.0
        self._clock_last_raw: float | None = None
        self._sim_now: float | None = None
        self._next_cycle: float | None = None
        self._wall_t0 = time.monotonic()
        self._last_diag_wall = 0.0
        self.cycles = 0
        self.finished = False
        self.duration_s = float(values["duration"])
        self._written: list[str] = []
        self.sample_age_ms = math.nan
        self.write_latencies_ms: list[float] = []
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(POLL_PERIOD_S, self._on_poll, clock=steady)
        self.client.start()
        self.get_logger().info(
            f"gateway for '{self.model.name}' on {values['endpoint']}: cycle "
            f"{self.interval_s:g} s, {'DCS clock' if self.tags.clock else 'wall clock'}"
        )

    # ------------------------------------------------------------------ set-up
    def _safety(self, values: dict) -> SafetyFilter:
        m = self.model
        lo, hi = m.bounds("inputs")
        rate = [v.rate_limit * m.sample_time for v in m.inputs]
        given = {k: values[k] for k in ("mv_lower", "mv_upper", "mv_rate")}
        for key, default in (("mv_lower", lo), ("mv_upper", hi), ("mv_rate", rate)):
            if given[key] and len(given[key]) != m.nu:
                raise ConfigError(f"'{key}' needs {m.nu} values {list(m.input_names)}")
            given[key] = list(given[key]) or list(default)
        return SafetyFilter(
            given["mv_lower"], given["mv_upper"], given["mv_rate"], m.input_names, lo, hi
        )

    def _on_change(self, changes: dict) -> str | None:
        for name, value in changes.items():
            if name == "reengage":
                self.logic.reengage = value
            elif name == "reengage_after_good_cycles":
                self.logic.reengage_after = int(value)
            elif name == "stale_after_cycles":
                self.logic.quality.stale_after_cycles = int(value)
            elif name == "failed_writes_to_shed":
                self.logic.failed_writes_to_shed = int(value)
            elif name == "confirm_timeout_s":
                self.client.confirm_timeout_s = float(value)
        return None

    def release(self) -> None:
        client = getattr(self, "client", None)
        if client is not None:
            client.stop()

    # ------------------------------------------------------------------ time
    def _now(self, samples: dict) -> float | None:
        """The gateway's time [s]: the DCS clock (made monotonic) or the wall clock."""
        if not self.tags.clock:
            return time.monotonic() - self._wall_t0
        s = samples.get("clock")
        if s is None or not math.isfinite(s.value):
            return self._sim_now
        raw = s.value
        if self._clock_last_raw is not None and raw < self._clock_last_raw:
            self._clock_offset = (self._sim_now or 0.0) - raw  # the DCS restarted
            self.notes.add(f"DCS clock went back to {raw:g} s (restart?); /clock goes on")
        self._clock_last_raw = raw
        return raw + self._clock_offset

    def _on_poll(self) -> None:
        if not self.active:
            return
        samples = self.client.latest()
        connected = self.client.connected
        for note in self.client.notes():
            self.notes.add(note)
        now = self._now(samples) if connected else self._sim_now
        if now is not None and now != self._sim_now:
            self._sim_now = now
            if self.pub_clock is not None:
                self.pub_clock.publish(ClockMsg(clock=_sim_time_msg(now)))
        self._drain_outcomes()
        if self.duration_s > 0 and now is not None and now >= self.duration_s:
            self.get_logger().info(f"duration reached at {now:g} s; the DCS sheds on its watchdog")
            self.finished = True
            return
        if connected and samples and now is not None:
            if self._next_cycle is None:
                self._next_cycle = now
            if now >= self._next_cycle:
                self._next_cycle = (math.floor(now / self.interval_s + 1e-9) + 1) * self.interval_s
                self._cycle(samples, connected)
                return
        wall = time.monotonic()
        if not connected and wall - self._last_diag_wall >= DISCONNECTED_DIAGNOSTICS_S:
            self._last_diag_wall = wall
            reason = self.client.last_error or "connecting"
            self.notes.add(f"not connected to the DCS: {reason}")
            view = self.logic.cycle({}, False)
            self._apply_modes(view)
            self._publish_diagnostics(view, DiagnosticLevel.ERROR)

    # ------------------------------------------------------------------ cycle
    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        if any(s.name.startswith(f"{self._controller_fqn}:") for s in msg.status):
            self._controller_heard = True

    def _controller_alive(self) -> bool:
        """The controller was heard within 'controller_timeout_cycles' cycles (always
        alive without a 'controller_node')."""
        if self.params is None:
            return True
        self._controller_missed = 0 if self._controller_heard else self._controller_missed + 1
        self._controller_heard = False
        alive = self._controller_missed < self.guard.values["controller_timeout_cycles"]
        if not alive:
            self.notes.add(
                f"controller {self._controller_fqn} not heard for "
                f"{self._controller_missed} cycles: heartbeat stopped"
            )
        return alive

    def _cycle(self, samples: dict, connected: bool) -> None:
        view = self.logic.cycle(samples, connected, self._controller_alive())
        self.cycles += 1
        if view.heartbeat is not None or view.request_on:
            self.client.submit(view.heartbeat, {}, view.request_on)
        if view.request_on:
            self.notes.add(
                f"APC-on requested after {self.logic.reengage_after} good cycles ('reengage: auto')"
            )
        self._apply_modes(view)
        names = self.model.input_names
        self.pub_readback.publish(named_array(names, view.u))
        self.pub_dist.publish(named_array(self.model.disturbance_names, view.d))
        self.pub_quality.publish(named_array(view.quality_names, view.quality_values))
        received = [
            samples[f"cv:{n}"].received for n in self.model.output_names if f"cv:{n}" in samples
        ]
        self.pub_meas.publish(named_array(self.model.output_names, view.y))
        if received:
            self.sample_age_ms = (time.monotonic() - max(received)) * 1e3
        for note in view.notes:
            self.notes.add(note)
        level = DiagnosticLevel.WARN if (view.notes or self.notes) else DiagnosticLevel.OK
        if view.apc_status != 1 and not self.logic.reengage == "auto":
            level = max(level, DiagnosticLevel.WARN)
        self._publish_diagnostics(view, level)

    def _apply_modes(self, view: CycleView) -> None:
        """Set the controller's modes through its parameter service when they change."""
        wanted = (view.enabled, view.cv_out, view.mv_out)
        if self.params is None or wanted == self._modes_sent:
            return
        if self._modes_call is not None and not self._modes_call.done():
            return
        if not self.params.services_are_ready():
            return
        enabled = Parameter("enabled", value=view.enabled)
        modes = [
            Parameter("cv_out_of_objective", Parameter.Type.STRING_ARRAY, list(view.cv_out)),
        ]
        if view.enabled:
            modes.append(
                Parameter("mv_out_of_service", Parameter.Type.STRING_ARRAY, list(view.mv_out))
            )
        ordered = modes + [enabled] if view.enabled else [enabled] + modes
        self._modes_call = self.params.set_parameters(ordered)
        self._modes_call.add_done_callback(lambda f, w=wanted: self._modes_done(f, w))

    def _modes_done(self, future, wanted: tuple) -> None:
        try:
            results = future.result().results
        except Exception as exc:  # noqa: BLE001 - retried next cycle
            self.notes.add(f"controller parameter service failed: {exc!r}")
            return
        refused = [r.reason for r in results if not r.successful]
        if refused:
            self.notes.add(f"controller refused the modes {wanted}: {'; '.join(refused)}")
            return
        self._modes_sent = wanted
        enabled, cv_out, mv_out = wanted
        self.notes.add(
            f"controller modes set: enabled={enabled}, cv_out_of_objective={list(cv_out)}, "
            f"mv_out_of_service={list(mv_out) if enabled else '(unchanged)'}"
        )

    # ------------------------------------------------------------------ moves
    def _on_mv(self, msg: Float64MultiArray) -> None:
        try:
            u = parse_named_array(msg, self.model.input_names, "mv")
        except MessageError as exc:
            self.notes.add(str(exc))
            return
        if not self.active:
            self.notes.add("move not written: the gateway is inactive (lifecycle)")
            return
        writes, messages = self.logic.setpoints(u)
        view = self.logic.last_view
        for name, value in writes.items():
            start = view.u[self.model.input_names.index(name)]
            self._written.append(f"{name}:{start:.9g}->{value:.9g}")
        for text in messages:
            self.notes.add(f"gateway safety filter: {text}")
        if writes and not self.client.submit(None, writes):
            self.notes.add("move not written: not connected to the DCS")

    def _drain_outcomes(self) -> None:
        outcomes = self.client.outcomes()
        for o in outcomes:
            if o.result == "confirmed":
                self.write_latencies_ms.append(o.latency_s * 1e3)
        for note in self.logic.record(outcomes):
            self.notes.add(note)
            self.get_logger().warn(note, throttle_duration_sec=2.0)

    # ------------------------------------------------------------------ diagnostics
    def _publish_diagnostics(self, view: CycleView, level: DiagnosticLevel) -> None:
        if not self.client.connected:
            level = DiagnosticLevel.ERROR
        lines = self.notes.lines()
        values = {
            "connected": self.client.connected,
            "connections": self.client.connections,
            "cycles": self.cycles,
            "apc_status": self.logic.status_name(view.apc_status),
            "apc_reason": self.client.text("apc:reason"),
            "heartbeat": self.logic.heartbeat,
            "shed_latched": self.logic.shed_latched,
            "cv_valid": ",".join(str(int(v)) for v in view.cv_valid),
            "mv_in_service": ",".join(str(int(v)) for v in view.mv_in_service),
            "enabled": view.enabled,
            "cv_out_of_objective": ",".join(view.cv_out),
            "mv_out_of_service": ",".join(view.mv_out),
            "writes_confirmed": self.logic.counts["confirmed"],
            "writes_refused": self.logic.counts["refused"],
            "writes_unconfirmed": self.logic.counts["unconfirmed"],
            "shed_requests": self.logic.counts["shed_requests"],
            "sample_age_ms": self.sample_age_ms,
            "write_latency_ms": ",".join(f"{v:.3f}" for v in self.write_latencies_ms),
            "sim_time_s": self._sim_now if self._sim_now is not None else math.nan,
            "u": np.asarray(view.u),
            "written": " ".join(self._written),
        }
        self._written = []
        self.write_latencies_ms = []
        status = diagnostic_status(
            f"{self.get_fully_qualified_name()}: gateway",
            int(level),
            "; ".join(lines) or "ok",
            self.model.name,
            values,
        )
        self.pub_diag.publish(diagnostic_array(self.get_clock().now().to_msg(), [status]))
        self.notes.clear()


def main(args=None):
    return run_node(OpcUaGatewayNode, args)
