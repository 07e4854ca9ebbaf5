"""A bag recorder node (rosbag2 has no wheels here): raw subscriptions into a rosbags bag.

Messages are stamped with the latest ``/clock`` the recorder received (sim time), so a
bag's time axis is the plant's. The plant publishes ``/clock`` before the data of each
step, and the recorder subscribes to ``/clock`` first.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.writer import BagWriter
from chem_apc.ros import qos

UNIT_TOPICS = {
    "measurements": (Float64MultiArray, qos.MEASUREMENTS),
    "mv": (Float64MultiArray, qos.MOVES),
    "mv_applied": (Float64MultiArray, qos.MOVES),
    "setpoints": (Float64MultiArray, qos.SETPOINTS),
    "disturbances": (Float64MultiArray, qos.MEASUREMENTS),
    "mpc/prediction": (Float64MultiArray, qos.PREDICTION),
}
GLOBAL_TOPICS = {"/diagnostics": (DiagnosticArray, qos.DIAGNOSTICS)}
MSGTYPES = {
    Float64MultiArray: "std_msgs/msg/Float64MultiArray",
    DiagnosticArray: "diagnostic_msgs/msg/DiagnosticArray",
    ClockMsg: "rosgraph_msgs/msg/Clock",
}


class BagRecorder(Node):
    """Records the topics of the given unit namespaces, ``/diagnostics`` and ``/clock``."""

    def __init__(self, bag_path: Path, namespaces: Sequence[str], storage: str = "mcap") -> None:
        super().__init__("scenario_recorder")
        self.writer = BagWriter(bag_path, storage)
        self.writer.open()
        self.stamp_ns = 0
        self.subscriptions_by_topic: dict = {}
        self._subscribe("/clock", ClockMsg, qos.CLOCK, self._on_clock)
        topics = dict(GLOBAL_TOPICS)
        for ns in namespaces:
            prefix = ns.rstrip("/")
            topics.update({f"{prefix}/{name}": spec for name, spec in UNIT_TOPICS.items()})
        for topic, (msgtype, profile) in topics.items():
            self._subscribe(topic, msgtype, profile, self._writer_for(topic))

    def _subscribe(self, topic: str, msgtype, profile, callback) -> None:
        self.writer.add_topic(topic, MSGTYPES[msgtype])
        sub = self.create_subscription(msgtype, topic, callback, profile, raw=True)
        self.subscriptions_by_topic[topic] = sub

    def matched_publishers(self, topic: str) -> int:
        """How many publishers of ``topic`` the recorder is matched with."""
        return self.subscriptions_by_topic[topic].get_publisher_count()

    def _on_clock(self, raw: bytes) -> None:
        try:
            msg = deserialize_message(raw, ClockMsg)
            self.stamp_ns = msg.clock.sec * 1_000_000_000 + msg.clock.nanosec
        except Exception:  # noqa: BLE001 - a bad clock message must not stop recording
            pass
        self.writer.write_raw("/clock", self.stamp_ns, raw)

    def _writer_for(self, topic: str):
        def write(raw: bytes) -> None:
            self.writer.write_raw(topic, self.stamp_ns, raw)

        return write

    def close(self) -> None:
        if self.writer.is_open:
            self.writer.close()
