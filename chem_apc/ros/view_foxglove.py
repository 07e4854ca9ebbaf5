"""The live topics of the view's units on a Foxglove WebSocket server (foxglove-sdk).

apc_view_node with ``foxglove_port`` non-zero starts ``foxglove.start_server`` on its
``host`` and relays, per unit ``<ns>``, the topics ``measurements``, ``mv``,
``mv_applied``, ``mpc/prediction``, ``targets/operator``, ``setpoints``,
``rto/economics``, plus ``/diagnostics`` and ``/clock``: each as a channel with the ROS 2
message definition (``ros2msg`` schema, from the rosbags typestore the bags use) and the
messages as the CDR bytes DDS delivered (``cdr`` encoding, raw subscriptions: nothing is
decoded or re-encoded), stamped with the node's clock (sim time under ``use_sim_time``).
Foxglove (desktop or web app) opens it with *Open connection* -> *Foxglove WebSocket*,
``ws://127.0.0.1:<port>``. The server is read only: no client publishing, no services.
"""

from __future__ import annotations

from typing import Any

import foxglove
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rosbags.typesys import Stores, get_typestore
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos

UNIT_TOPICS = (
    ("measurements", qos.MEASUREMENTS),
    ("mv", qos.MOVES),
    ("mv_applied", qos.MEASUREMENTS),
    ("mpc/prediction", qos.PREDICTION),
    ("targets/operator", qos.SETPOINTS),
    ("setpoints", qos.SETPOINTS),
    ("rto/economics", qos.SETPOINTS),
)
ARRAY = "std_msgs/msg/Float64MultiArray"


def _schema(msgtype: str) -> foxglove.Schema:
    text, _ = get_typestore(Stores.ROS2_JAZZY).generate_msgdef(msgtype, ros_version=2)
    return foxglove.Schema(name=msgtype, encoding="ros2msg", data=text.encode())


class FoxgloveRelay:
    """Raw subscriptions of ``node`` relayed to a Foxglove WebSocket server."""

    def __init__(self, node: Node, namespaces: list[str], host: str, port: int) -> None:
        self.node = node
        self.context = foxglove.Context()
        self.server = foxglove.start_server(
            name="chem_apc", host=host, port=port, context=self.context
        )
        self.channels: dict[str, Any] = {}
        schemas = {
            t: _schema(t)
            for t in (ARRAY, "diagnostic_msgs/msg/DiagnosticArray", "rosgraph_msgs/msg/Clock")
        }
        for ns in namespaces:
            for name, profile in UNIT_TOPICS:
                self._relay(f"{ns.rstrip('/')}/{name}", Float64MultiArray, schemas[ARRAY], profile)
        self._relay(
            "/diagnostics",
            DiagnosticArray,
            schemas["diagnostic_msgs/msg/DiagnosticArray"],
            qos.DIAGNOSTICS,
        )
        self._relay("/clock", ClockMsg, schemas["rosgraph_msgs/msg/Clock"], qos.CLOCK)
        node.get_logger().info(f"Foxglove WebSocket server on ws://{host}:{self.server.port}")

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _relay(self, topic: str, msgtype: type, schema: foxglove.Schema, profile) -> None:
        channel = foxglove.Channel(
            topic, schema=schema, message_encoding="cdr", context=self.context
        )
        self.channels[topic] = channel

        def forward(raw: bytes, ch=channel) -> None:
            ch.log(bytes(raw), log_time=self.node.get_clock().now().nanoseconds)

        self.node.create_subscription(msgtype, topic, forward, profile, raw=True)

    def close(self) -> None:
        self.server.stop()
