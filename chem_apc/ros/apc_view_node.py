"""apc_view_node: the operator's live view in a browser, bridged to the nodes' public surface.

``ros2 run chem_apc apc_view_node --ros-args -p units:="['/cstr']" -p use_sim_time:=true``
serves the page of :mod:`chem_apc.view` on ``http://127.0.0.1:8770/`` and prints its
address with a new token (or reads it from ``token_file``), as Jupyter does.

What it reads, per unit namespace ``<ns>``: the topics ``measurements``, ``mv``,
``mv_applied``, ``mpc/prediction``, ``targets/operator``, ``rto/economics`` and
``/diagnostics`` (the controller's status: the one with ``y_target``; the RTO's); and,
every ``parameter_period_s`` of wall time, the controller node's parameters (its name from
its diagnostics) through its GetParameters service.

What it changes, only with the token: the controller's parameters through its own
SetParameters service (``enabled``, ``cv_out_of_objective``, ``mv_out_of_service``,
``cv_lower`` ... ``mv_upper``), so a refused change answers with the node's reason; and
the operator's setpoints, only when the controller's ``target_source`` is ``operator``:
through ``<ns>/setpoint_node``'s ``setpoints`` parameter when that node publishes
``targets/operator``, else published on ``<ns>/targets/operator`` itself (latched).

``foxglove_port`` (non-zero) also starts a Foxglove WebSocket server
(:mod:`chem_apc.ros.view_foxglove`).
"""

from __future__ import annotations

import math
import sys
import threading
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.clock import Clock, ClockType
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from std_msgs.msg import Float64MultiArray

from chem_apc.config.diagnostics import STATUS_SUFFIX
from chem_apc.errors import ConfigError
from chem_apc.ros import qos
from chem_apc.ros.managed import ManagedNode
from chem_apc.ros.messages import named_array
from chem_apc.ros.node_main import run_node
from chem_apc.ros.params import ParameterGuard, overrides_of
from chem_apc.view.actions import plan
from chem_apc.view.config import VIEW_SCHEMA
from chem_apc.view.server import ActionResult, ViewServer, load_token
from chem_apc.view.state import ModelInfo, UnitView, ViewState

READ_PARAMETERS = (
    "enabled",
    "target_source",
    "cv_names",
    "setpoints",
    "cv_lower",
    "cv_upper",
    "mv_lower",
    "mv_upper",
    "cv_out_of_objective",
    "mv_out_of_service",
    "sample_time",
    "model",
    "model_module",
)
SERIES_TOPICS = ("measurements", "mv", "mv_applied")


def _names(msg: Float64MultiArray) -> list[str] | None:
    """The names of a 1-D named array, or ``None`` when it does not say them right."""
    dims = msg.layout.dim
    if len(dims) != 1 or not dims[0].label:
        return None
    names = dims[0].label.split(",")
    return names if len(names) == len(msg.data) else None


DIAGNOSTIC_ARRAY_TYPE = "diagnostic_msgs/msg/DiagnosticArray"


class ApcViewNode(ManagedNode):
    """The bridge between the nodes and the page (see the module docstring); configure
    starts the page's server, cleanup closes it."""

    def __init__(self) -> None:
        super().__init__("apc_view_node")

    def configure_node(self) -> None:
        values = VIEW_SCHEMA.validate(overrides_of(self))
        self.guard = ParameterGuard(self, VIEW_SCHEMA, values)
        self.view = ViewState(values["units"], values["history_s"])
        self.wall = Clock(clock_type=ClockType.STEADY_TIME)
        self.param_clients: dict[str, AsyncParameterClient] = {}
        self.operator_pubs: dict[str, Any] = {}
        self.pending: set[str] = set()  # nodes whose GetParameters is on its way
        self.pending_lock = threading.Lock()  # the executor and the page's threads poll
        for ns, unit in self.view.units.items():
            self._subscribe(ns, unit)
        self.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, qos.DIAGNOSTICS)
        self.status_subs: dict[str, Any] = {}  # each node's own <node>/status: every step
        self._find_status_topics()
        self.create_timer(values["parameter_period_s"], self._poll_parameters, clock=self.wall)
        token = load_token(values["token_file"])
        self.server = ViewServer(
            self.view.snapshot, self._act, token, values["host"], values["port"]
        )
        self.server.start()
        self.foxglove = None
        if values["foxglove_port"]:
            from chem_apc.ros.view_foxglove import FoxgloveRelay

            self.foxglove = FoxgloveRelay(
                self, list(self.view.units), values["host"], values["foxglove_port"]
            )
        shown = "" if values["token_file"] else f"?token={token}"
        line = f"operator view of {list(self.view.units)} at {self.server.url}{shown}" + (
            "" if shown else f" (token from {values['token_file']})"
        )
        if self.foxglove is not None:
            line += f" and Foxglove at ws://{values['host']}:{self.foxglove.port}"
        self.get_logger().info(line)
        print(line, flush=True)

    # -- topics ---------------------------------------------------------------------------------
    def _stamp_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _subscribe(self, ns: str, unit: UnitView) -> None:
        for name in SERIES_TOPICS:
            self.create_subscription(
                Float64MultiArray,
                f"{ns}/{name}",
                lambda msg, n=name, u=unit: self._on_series(u, n, msg),
                qos.MEASUREMENTS,
            )
        self.create_subscription(
            Float64MultiArray,
            f"{ns}/mpc/prediction",
            lambda msg, u=unit: self._on_prediction(u, msg),
            qos.PREDICTION,
        )
        self.create_subscription(
            Float64MultiArray,
            f"{ns}/rto/economics",
            lambda msg, u=unit: self._on_economics(u, msg),
            qos.SETPOINTS,
        )

    def _on_series(self, unit: UnitView, topic: str, msg: Float64MultiArray) -> None:
        names = _names(msg)
        if names is not None:
            unit.add_samples(topic, self._stamp_ns(), names, list(msg.data))

    def _on_prediction(self, unit: UnitView, msg: Float64MultiArray) -> None:
        dims = msg.layout.dim
        if len(dims) != 2 or not dims[1].label:
            return
        names = dims[1].label.split(",")
        rows, cols = int(dims[0].size), len(names)
        if rows * cols != len(msg.data):
            return
        data = list(msg.data)
        unit.add_prediction(
            self._stamp_ns(), names, [data[k * cols : (k + 1) * cols] for k in range(rows)]
        )

    def _on_economics(self, unit: UnitView, msg: Float64MultiArray) -> None:
        names = _names(msg)
        if names is not None:
            unit.add_economics(self._stamp_ns(), names, list(msg.data))

    def _on_diag(self, msg: DiagnosticArray, own_topic: bool = False) -> None:
        t_ns = self._stamp_ns()
        for status in msg.status:
            node = status.name.split(":")[0]
            if not own_topic and f"{node}{STATUS_SUFFIX}" in self.status_subs:
                continue  # read from the node's own status topic, every step
            for ns, unit in self.view.units.items():
                if (
                    status.name.startswith(ns + "/")
                    and "/" not in status.name[len(ns) + 1 :].split(":")[0]
                ):
                    values = {kv.key: kv.value for kv in status.values}
                    unit.add_status(
                        t_ns,
                        status.name,
                        int.from_bytes(status.level, "little")
                        if isinstance(status.level, bytes)
                        else int(status.level),
                        status.message,
                        values,
                    )

    # -- parameters -----------------------------------------------------------------------------
    def _client(self, node_name: str) -> AsyncParameterClient:
        with self.pending_lock:
            if node_name not in self.param_clients:
                self.param_clients[node_name] = AsyncParameterClient(self, node_name)
            return self.param_clients[node_name]

    def _find_status_topics(self) -> None:
        """Subscribe to the units' nodes' status topics as they appear: /diagnostics has a
        node's status only at a bounded rate, its status topic every step."""
        for topic, types in self.get_topic_names_and_types():
            if (
                topic.endswith(STATUS_SUFFIX)
                and topic not in self.status_subs
                and DIAGNOSTIC_ARRAY_TYPE in types
                and any(topic.startswith(ns + "/") for ns in self.view.units)
            ):
                self.status_subs[topic] = self.create_subscription(
                    DiagnosticArray,
                    topic,
                    lambda msg: self._on_diag(msg, own_topic=True),
                    qos.MEASUREMENTS,
                )

    def _poll_parameters(self) -> None:
        self._find_status_topics()
        for unit in self.view.units.values():
            node_name = unit.controller_node
            if not node_name:
                continue
            client = self._client(node_name)
            if not client.services_are_ready():
                unit.set_parameters({}, f"{node_name}: parameter services not available yet")
                continue
            with self.pending_lock:
                if node_name in self.pending:
                    continue
                self.pending.add(node_name)
            future = client.get_parameters(list(READ_PARAMETERS))
            future.add_done_callback(lambda f, u=unit, n=node_name: self._got_parameters(u, n, f))

    def _got_parameters(self, unit: UnitView, node_name: str, future) -> None:
        with self.pending_lock:
            self.pending.discard(node_name)
        try:
            answer = future.result()
        except Exception as exc:  # noqa: BLE001 - shown on the page, never fatal
            unit.set_parameters({}, f"{node_name}: GetParameters failed ({exc})")
            return
        values = {
            name: parameter_value_to_python(v)
            for name, v in zip(READ_PARAMETERS, answer.values)
            if v.type != 0
        }
        unit.set_parameters(values)
        if not unit.model.name and values.get("model"):
            self._load_model(unit, values)

    def _load_model(self, unit: UnitView, values: dict) -> None:
        from chem_apc.models.registry import create_model

        try:
            model = create_model(values["model"], None, values.get("model_module", ""))
        except Exception as exc:  # noqa: BLE001 - a model that does not load: names only
            unit.set_parameters({}, f"model {values['model']!r} not loaded here: {exc}")
            return
        with unit.lock:
            unit.model = ModelInfo.of(model)

    def _wait(self, future, what: str) -> tuple[Any, str]:
        done = threading.Event()
        future.add_done_callback(lambda _f: done.set())
        if not done.wait(self.guard.values["service_timeout_s"]):
            return None, f"{what}: no answer within {self.guard.values['service_timeout_s']} s"
        try:
            return future.result(), ""
        except Exception as exc:  # noqa: BLE001
            return None, f"{what}: {type(exc).__name__}: {exc}"

    def _set(self, node_name: str, changes: dict[str, Any]) -> ActionResult:
        client = self._client(node_name)
        if not client.services_are_ready():
            return ActionResult(False, f"{node_name}: its parameter services do not answer")
        params = [Parameter(k, _kind(v), v) for k, v in changes.items()]
        answer, error = self._wait(client.set_parameters(params), f"{node_name} SetParameters")
        if answer is None:
            return ActionResult(False, error)
        for result in answer.results:
            if not result.successful:
                return ActionResult(False, f"{node_name}: {result.reason or 'refused'}")
        return ActionResult(True, "")

    # -- actions --------------------------------------------------------------------------------
    def _act(self, request: dict[str, Any]) -> ActionResult:
        ns = "/" + str(request.get("unit", "")).strip("/")
        unit = self.view.units.get(ns)
        if unit is None:
            return ActionResult(False, f"unknown unit {ns!r}: one of {list(self.view.units)}")
        if not unit.controller_node:
            return ActionResult(False, f"{ns}: no controller seen yet (no /diagnostics status)")
        try:
            todo = plan(unit, request)
        except ValueError as exc:
            return ActionResult(False, str(exc))
        if todo.refusal:
            return ActionResult(False, todo.refusal)
        if todo.parameters:
            done = self._set(unit.controller_node, todo.parameters)
        else:
            done = self._write_targets(unit, todo.targets)
        self._poll_parameters()
        verdict = "done" if done.ok else "refused"
        self.get_logger().info(f"operator: {ns} {todo.summary}: {verdict} {done.message}")
        return ActionResult(
            done.ok, f"{ns} {todo.summary}" + (f": {done.message}" if done.message else "")
        )

    def _write_targets(self, unit: UnitView, targets: dict[str, float]) -> ActionResult:
        ns = unit.namespace
        setpoint_node = f"{ns}/setpoint_node"
        if self._node_exists(setpoint_node):
            client = self._client(setpoint_node)
            answer, error = self._wait(
                client.get_parameters(["names", "setpoints", "topic"]), setpoint_node
            )
            if answer is None:
                return ActionResult(False, error)
            names, current, topic = (parameter_value_to_python(v) for v in answer.values)
            if topic == "targets/operator":
                missing = [n for n in targets if n not in names]
                if missing:
                    return ActionResult(False, f"{setpoint_node} has no target {missing}")
                new = [targets.get(n, v) for n, v in zip(names, current)]
                with unit.lock:
                    unit.operator_source = f"{setpoint_node} -> targets/operator"
                return self._set(setpoint_node, {"setpoints": [float(x) for x in new]})
        pub = self.operator_pubs.get(ns)
        if pub is None:
            pub = self.create_publisher(Float64MultiArray, f"{ns}/targets/operator", qos.SETPOINTS)
            self.operator_pubs[ns] = pub
        pub.publish(named_array(list(targets), list(targets.values())))
        with unit.lock:
            unit.operator_source = "apc_view_node -> targets/operator"
        return ActionResult(True, f"published on {ns}/targets/operator")

    def _node_exists(self, full_name: str) -> bool:
        ns, _, name = full_name.rpartition("/")
        return (name, ns or "/") in self.get_node_names_and_namespaces()

    def release(self) -> None:
        server = getattr(self, "server", None)
        if server is not None:
            server.close()
        if getattr(self, "foxglove", None) is not None:
            self.foxglove.close()


def _kind(value: Any) -> Parameter.Type:
    if isinstance(value, bool):
        return Parameter.Type.BOOL
    if isinstance(value, list) and all(isinstance(x, str) for x in value):
        return Parameter.Type.STRING_ARRAY
    if isinstance(value, list):
        return Parameter.Type.DOUBLE_ARRAY
    if isinstance(value, float) and math.isfinite(value):
        return Parameter.Type.DOUBLE
    raise ConfigError(f"no parameter type for {value!r}")


def main(args: list[str] | None = None) -> int:
    return run_node(ApcViewNode, args if args is not None else sys.argv)


if __name__ == "__main__":
    raise SystemExit(main())
