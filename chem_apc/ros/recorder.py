"""A bag recorder node (rosbag2 has no wheels here): raw subscriptions into a rosbags bag.

What it records: every topic under each unit namespace it is given (``/cstr/...``, found
by discovery, whatever its type, as long as someone publishes it), plus ``/diagnostics``
and ``/clock``. A topic is subscribed with its publishers' reliability and durability (a
latched topic is read latched) and a deep history; the profiles its publishers offered
(those present when its recording starts, one per publisher, as rosbag2 records them) go
into metadata.yaml, so ``ros2 bag play`` replays latched topics latched.

``measurements`` is subscribed last: only once every other topic of the node publishing it
is subscribed. The plant waits for its measurement readers before its first step, so the
recorder is reading all of the plant's topics when step 0 goes out.

Stamps are sim time, and do not depend on the order in which the executor hands over
messages that arrived together: each message gets the sim time of the last ``/clock`` the
plant published *before it* (by the DDS source timestamps, one host clock). A measurement
of step k and the controller's answer to it both carry step k's time. A message is
written once a later ``/clock`` has arrived (or at close), in source-time order, by the
bag's own writer thread (sqlite3 objects must stay in the thread that made them).
"""

from __future__ import annotations

import bisect
import importlib
import itertools
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)
from rosgraph_msgs.msg import Clock as ClockMsg

from chem_apc.bags.kpis import SCENARIO_KEY
from chem_apc.bags.reader import RUN_STATUS_KEY, BagError, typestore
from chem_apc.bags.writer_thread import BagWriterThread
from chem_apc.ros import qos

GLOBAL_TOPICS = ("/diagnostics", "/clock")
DISCOVERY_PERIOD_S = 0.05
MEASUREMENTS_SETTLE_S = 0.2
"""How long the other topics of the measurements' publisher must have been subscribed."""
GRAPH_WATCH_PERIOD_S = 0.25
"""How often a recorder that watches for foreign publishers looks at the graph."""
CLOCK_HISTORY = 1000
"""How many of the latest /clock samples are kept for stamping (messages are written as
soon as a later /clock arrives, so only the last few are ever looked up)."""


RECORDER_NODE = "/scenario_recorder"
"""The recorder's full node name (the plant of a recorded run waits for it: required_readers)."""


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def message_class(msgtype: str):
    """The rclpy message class of 'pkg/msg/Name'."""
    package, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{package}.{kind}"), name)


def _qos_time(duration) -> QosTime:
    sec, nsec = divmod(int(duration.nanoseconds), 1_000_000_000)
    return QosTime(sec=sec, nsec=nsec)


def rosbags_qos(profile: QoSProfile) -> Qos:
    """An rclpy QoS profile as rosbags' ``Qos`` (what metadata.yaml's v9 format holds)."""
    return Qos(
        history=QosHistory[profile.history.name],
        depth=int(profile.depth),
        reliability=QosReliability[profile.reliability.name],
        durability=QosDurability[profile.durability.name],
        deadline=_qos_time(profile.deadline),
        lifespan=_qos_time(profile.lifespan),
        liveliness=QosLiveliness[profile.liveliness.name],
        liveliness_lease_duration=_qos_time(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def reader_qos(offered: Sequence[QoSProfile]) -> QoSProfile:
    """A recording reader compatible with every offered profile: best effort if any writer
    is, transient-local only if all are, and a deep history (see ``qos.for_recording``)."""
    best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
    latched = bool(offered) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in offered
    )
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=qos.RECORDING_DEPTH,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


class BagRecorder(Node):
    """Records the topics of the given unit namespaces, ``/diagnostics`` and ``/clock``.

    Attributes:
        received: messages received per topic (what the bag must hold at close).
        notes: topics that could not be recorded, and why.
    """

    def __init__(self, bag_path: Path, namespaces: Sequence[str], storage: str = "mcap") -> None:
        super().__init__(RECORDER_NODE.lstrip("/"))
        self.writer = BagWriterThread(bag_path, storage)
        self.prefixes = tuple(ns.rstrip("/") + "/" for ns in namespaces)
        self.clock_source_ns: list[int] = []  # wall time the plant published each /clock
        self.clock_sim_ns: list[int] = []
        self.pending: list[tuple[int, int, str, bytes]] = []  # (source time, seq, topic, raw)
        self.subscriptions_by_topic: dict = {}
        self.subscribed_at: dict[str, float] = {}
        self.offered: dict[str, list[Qos]] = {}
        self.received: dict[str, int] = {}
        self.notes: list[str] = []
        self._seq = itertools.count()
        self._lock = threading.Lock()  # pending and the flush: executor vs close()
        self._refused: set[str] = set()
        self.deferred: set[str] = set()  # published, wanted, not subscribed yet
        self.taps: dict[str, Callable[[str, bytes], None]] = {}
        """topic -> a function also handed every raw message of it (in the executor)."""
        self.own_nodes: set[tuple[str, str]] | None = None
        self.foreign: dict[str, str] = {}
        """'<ns>/<node>' -> the first recorded topic it published on (when watching)."""
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._steady = steady
        self.create_timer(DISCOVERY_PERIOD_S, self._discover, clock=steady)

    def watch_foreign_publishers(self, own_nodes: set[tuple[str, str]]) -> None:
        """From now on, note every publisher of a recorded topic whose (namespace, node
        name) is not in ``own_nodes`` (the recorder itself is always its own) in
        ``foreign``; the graph is looked at every ``GRAPH_WATCH_PERIOD_S`` and at close."""
        self.own_nodes = set(own_nodes) | {(self.get_namespace(), self.get_name())}
        self.create_timer(GRAPH_WATCH_PERIOD_S, self.check_foreign, clock=self._steady)

    def check_foreign(self) -> None:
        """Look once at the publishers of every recorded topic (see the method above)."""
        if self.own_nodes is None:
            return
        for topic in list(self.subscriptions_by_topic):
            try:
                publishers = self.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - the graph changes under the query at shutdown
                continue
            for info in publishers:
                key = (info.node_namespace, info.node_name)
                if not info.node_namespace.startswith("/"):
                    continue  # '_NODE_NAMESPACE_UNKNOWN_': half discovered, named later
                if key not in self.own_nodes:
                    name = f"{info.node_namespace.rstrip('/')}/{info.node_name}"
                    self.foreign.setdefault(name, topic)

    # -- discovery ---------------------------------------------------------------------------

    def wanted(self, topic: str) -> bool:
        """Whether ``topic`` is one the recorder records."""
        return topic in GLOBAL_TOPICS or topic.startswith(self.prefixes)

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if topic in self.subscriptions_by_topic or topic in self._refused:
                continue
            if not self.wanted(topic):
                continue
            publishers = self.get_publishers_info_by_topic(topic)
            if not publishers:
                continue  # nobody publishes it (yet): nothing to record
            if not self._recordable(topic, types):
                continue
            if topic.endswith("/measurements") and not self._publisher_covered(topic):
                self.deferred.add(topic)
                continue
            self.deferred.discard(topic)
            self._subscribe(topic, types[0], publishers)

    def _recordable(self, topic: str, types: list[str]) -> bool:
        reason = None
        if len(types) != 1:
            reason = f"{topic} has several types {types}; not recorded"
        elif types[0] not in typestore().fielddefs:
            reason = f"{topic}: type {types[0]} is not in the Jazzy typestore; not recorded"
        if reason is not None:
            self._refused.add(topic)
            self.notes.append(reason)
            self.get_logger().warn(reason)
        return reason is None

    def _publisher_covered(self, topic: str) -> bool:
        """Every other wanted topic of the nodes publishing ``topic`` is subscribed, for a
        moment, so the node's first sample of each is recorded."""
        now = time.monotonic()
        for info in self.get_publishers_info_by_topic(topic):
            published = self._published_by(info.node_name, info.node_namespace)
            if published is None:
                return False
            for other in published:
                if other == topic or not self.wanted(other) or other in self._refused:
                    continue
                if other.endswith("/measurements"):
                    continue  # another measurements relay of the same node: no mutual wait
                since = self.subscribed_at.get(other)
                if since is None or now - since < MEASUREMENTS_SETTLE_S:
                    return False
        return True

    def _published_by(self, node_name: str, namespace: str) -> list[str] | None:
        """Topics the node publishes, or None while the graph does not know the node yet."""
        if not namespace.startswith("/"):
            return None
        try:
            published = self.get_publisher_names_and_types_by_node(node_name, namespace)
        except Exception:  # noqa: BLE001 - rcl raises while the node is half discovered
            return None
        return [topic for topic, _ in published] or None

    def _subscribe(self, topic: str, msgtype: str, publishers: list) -> None:
        offered = [i.qos_profile for i in publishers]
        self.offered[topic] = {
            tuple(i.endpoint_gid): rosbags_qos(i.qos_profile) for i in publishers
        }
        self.writer.add_topic(topic, msgtype, list(self.offered[topic].values()))
        self.received[topic] = 0
        callback = self._on_clock if topic == "/clock" else self._queue_for(topic)
        self.subscriptions_by_topic[topic] = self.create_subscription(
            message_class(msgtype), topic, callback, reader_qos(offered), raw=True
        )
        self.subscribed_at[topic] = time.monotonic()

    def matched_publishers(self, topic: str) -> int:
        """How many publishers of ``topic`` the recorder is matched with (0 if unsubscribed)."""
        sub = self.subscriptions_by_topic.get(topic)
        return sub.get_publisher_count() if sub is not None else 0

    def unrecorded_topics(self, node_name: str, namespace: str) -> list[str]:
        """Wanted topics the node publishes that the recorder is not matched with yet
        (matched on the recorder's side: its reader has seen the writer, so the next
        message reaches the bag)."""
        published = self._published_by(node_name, namespace)
        if published is None:
            return [f"{namespace.rstrip('/')}/{node_name} (not discovered yet)"]
        return [
            topic
            for topic in published
            if self.wanted(topic)
            and topic not in self._refused
            and self.matched_publishers(topic) < 1
        ]

    # -- messages ----------------------------------------------------------------------------

    def _queue_for(self, topic: str):
        tap = self.taps.get(topic)

        def queue(raw: bytes, info: dict) -> None:
            with self._lock:
                self.received[topic] += 1
                self.pending.append((int(info["source_timestamp"]), next(self._seq), topic, raw))
            if tap is not None:
                tap(topic, bytes(raw))

        return queue

    def _on_clock(self, raw: bytes, info: dict) -> None:
        with self._lock:
            self._add_clock(raw, info)

    def _add_clock(self, raw: bytes, info: dict) -> None:
        self.received["/clock"] += 1
        source = int(info["source_timestamp"])
        try:
            sim = _ns(deserialize_message(raw, ClockMsg).clock)
        except Exception:  # noqa: BLE001 - a bad clock message must not stop recording
            sim = self.clock_sim_ns[-1] if self.clock_sim_ns else 0
        index = bisect.bisect_right(self.clock_source_ns, source)
        self.clock_source_ns.insert(index, source)
        self.clock_sim_ns.insert(index, sim)
        if len(self.clock_source_ns) > CLOCK_HISTORY:
            # Stamping needs only the clocks around pending messages; without a bound the
            # runner grew by about 2 MiB per 10,000 cycles.
            del self.clock_source_ns[:-CLOCK_HISTORY]
            del self.clock_sim_ns[:-CLOCK_HISTORY]
        self.pending.append((source, next(self._seq), "/clock", raw))
        self._flush(before_ns=self.clock_source_ns[-1])

    def _sim_time_at(self, source_ns: int) -> int:
        i = bisect.bisect_right(self.clock_source_ns, source_ns) - 1
        return self.clock_sim_ns[i] if i >= 0 else 0

    def _flush(self, before_ns: int | None = None) -> None:
        self.pending.sort(key=lambda item: item[:2])
        n = len(self.pending)
        if before_ns is not None:
            n = bisect.bisect_left([item[0] for item in self.pending], before_ns)
        for source, _, topic, raw in self.pending[:n]:
            self.writer.write_raw(topic, self._sim_time_at(source), bytes(raw))
        del self.pending[:n]

    def drain(self, timeout_s: float = 60.0) -> None:
        """Hand everything pending to the writer thread and wait until it has written it
        (or has failed: :meth:`close` reports that), so ``writer.writer.counts`` is final."""
        with self._lock:
            if not self.writer.is_open:
                return
            self._flush()
        done = threading.Event()
        self.writer.submit(done.set)
        deadline = time.monotonic() + timeout_s
        while not done.wait(0.05) and time.monotonic() < deadline:
            if self.writer.error is not None or not self.writer.is_open:
                return

    def close(self, run_status: str = "complete") -> None:
        """Write what is pending and close the bag with its metadata, ``run_status`` in
        its ``custom_data``.

        Raises:
            BagError: recording failed somewhere; the message says why.
        """
        with self._lock:
            if not self.writer.is_open:
                return
            self._flush()
            self.writer.set_custom_data(RUN_STATUS_KEY, run_status)
            self.writer.close()


class Recording:
    """The runner's recorder node, spun in a thread; rclpy installs no signal handlers,
    so a signal to the runner never shuts the recording down under it."""

    def __init__(
        self,
        bag_path: Path,
        namespaces: Sequence[str],
        storage: str,
        scenario_path: Path,
        taps: dict[str, Callable[[str, bytes], None]] | None = None,
    ) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.signals import SignalHandlerOptions

        rclpy.init(args=[], signal_handler_options=SignalHandlerOptions.NO)
        self.path = bag_path
        self.node = BagRecorder(bag_path, namespaces, storage)
        self.node.taps = dict(taps or {})
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.failure: str | None = None
        self._stopped: list[str] | None = None
        self.thread = threading.Thread(target=self._spin, name="recorder", daemon=True)
        self.thread.start()
        # The report finds the model (units, limits, time unit) in the bag's own copy.
        self.node.writer.set_custom_data(SCENARIO_KEY, scenario_path.read_text())

    def _spin(self) -> None:
        try:
            self.executor.spin()
        except Exception as exc:  # noqa: BLE001 - reported by the runner
            self.failure = f"the recorder stopped: {type(exc).__name__}: {exc}"

    def count(self, topic: str) -> int:
        return self.node.received.get(topic, 0)

    def stop(self) -> list[str]:
        """Stop spinning and write everything received; return what went wrong with the
        recording (lost, unwritten or never recorded messages). The bag stays open for
        :meth:`close`, which gives it the run's status."""
        if self._stopped is not None:
            return self._stopped
        problems = [self.failure] if self.failure else []
        self.executor.shutdown(timeout_sec=10.0)
        self.thread.join(timeout=30.0)
        if self.thread.is_alive():
            problems.append("the recorder's executor did not stop within 30 s")
        self.node.check_foreign()
        received = dict(self.node.received)
        self.node.drain()
        problems += [
            f"{t} was published but never recorded (its recording could not start)"
            for t in sorted(self.node.deferred - set(self.node.subscriptions_by_topic))
        ]
        written = self.node.writer.writer.counts
        lost = {t: (n, written.get(t, 0)) for t, n in received.items() if written.get(t, 0) != n}
        problems += [f"{t}: {n} messages received but {w} written" for t, (n, w) in lost.items()]
        if self.node.writer.writer.skipped:
            problems += self.node.writer.writer.errors[:5]
        self._stopped = problems
        return problems

    def close(self, run_status: str) -> list[str]:
        """Stop (see :meth:`stop`) and close the bag with ``run_status`` in its
        ``custom_data``; return what went wrong (``stop``'s findings, unless already
        returned by it, and a failed close)."""
        import rclpy

        problems = [] if self._stopped is not None else self.stop()
        try:
            self.node.close(run_status)
        except BagError as exc:
            problems.append(str(exc))
        self.node.destroy_node()
        rclpy.try_shutdown()
        return problems
