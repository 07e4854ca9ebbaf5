"""A bag recorder node (rosbag2 has no wheels here): raw subscriptions into a rosbags bag.

Stamps are sim time, and do not depend on the order in which the executor hands over
messages that arrived together: each message gets the sim time of the last ``/clock`` the
plant published *before it* (by the DDS source timestamps, one host clock). A measurement
of step k and the controller's answer to it both carry step k's time. A message is
written once a later ``/clock`` has arrived (or at close), in source-time order.
"""

from __future__ import annotations

import bisect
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
MSGTYPES = {
    Float64MultiArray: "std_msgs/msg/Float64MultiArray",
    DiagnosticArray: "diagnostic_msgs/msg/DiagnosticArray",
    ClockMsg: "rosgraph_msgs/msg/Clock",
}


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


class BagRecorder(Node):
    """Records the topics of the given unit namespaces, ``/diagnostics`` and ``/clock``."""

    def __init__(self, bag_path: Path, namespaces: Sequence[str], storage: str = "mcap") -> None:
        super().__init__("scenario_recorder")
        self.writer = BagWriter(bag_path, storage)
        self.writer.open()
        self.clock_source_ns: list[int] = []  # wall time the plant published each /clock
        self.clock_sim_ns: list[int] = []
        self.pending: list[tuple[int, str, bytes]] = []  # (source time, topic, raw)
        self.subscriptions_by_topic: dict = {}
        topics = {"/diagnostics": (DiagnosticArray, qos.DIAGNOSTICS)}
        for ns in namespaces:
            prefix = ns.rstrip("/")
            topics.update({f"{prefix}/{name}": spec for name, spec in UNIT_TOPICS.items()})
        for topic, (msgtype, profile) in topics.items():
            self._subscribe(topic, msgtype, profile, self._queue_for(topic))
        self._subscribe("/clock", ClockMsg, qos.CLOCK, self._on_clock)

    def _subscribe(self, topic: str, msgtype, profile, callback) -> None:
        self.writer.add_topic(topic, MSGTYPES[msgtype])
        sub = self.create_subscription(
            msgtype, topic, callback, qos.for_recording(profile), raw=True
        )
        self.subscriptions_by_topic[topic] = sub

    def matched_publishers(self, topic: str) -> int:
        """How many publishers of ``topic`` the recorder is matched with."""
        return self.subscriptions_by_topic[topic].get_publisher_count()

    def _queue_for(self, topic: str):
        def queue(raw: bytes, info: dict) -> None:
            self.pending.append((int(info["source_timestamp"]), topic, raw))

        return queue

    def _on_clock(self, raw: bytes, info: dict) -> None:
        source = int(info["source_timestamp"])
        try:
            sim = _ns(deserialize_message(raw, ClockMsg).clock)
        except Exception:  # noqa: BLE001 - a bad clock message must not stop recording
            sim = self.clock_sim_ns[-1] if self.clock_sim_ns else 0
        index = bisect.bisect_right(self.clock_source_ns, source)
        self.clock_source_ns.insert(index, source)
        self.clock_sim_ns.insert(index, sim)
        self.pending.append((source, "/clock", raw))
        self._flush(before_ns=self.clock_source_ns[-1])

    def _sim_time_at(self, source_ns: int) -> int:
        i = bisect.bisect_right(self.clock_source_ns, source_ns) - 1
        return self.clock_sim_ns[i] if i >= 0 else 0

    def _flush(self, before_ns: int | None = None) -> None:
        self.pending.sort(key=lambda item: item[0])
        n = len(self.pending)
        if before_ns is not None:
            n = bisect.bisect_left([item[0] for item in self.pending], before_ns)
        for source, topic, raw in self.pending[:n]:
            self.writer.write_raw(topic, self._sim_time_at(source), raw)
        del self.pending[:n]

    def close(self) -> None:
        if self.writer.is_open:
            self._flush()
            self.writer.close()
