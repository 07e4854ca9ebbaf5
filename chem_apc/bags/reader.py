"""Read rosbag2 bags (MCAP or sqlite3) into numpy series, with rosbags only.

Named ``Float64MultiArray`` topics (1-D, ``dim[0].label`` = names joined by commas) become
:class:`NamedSeries`; 2-D ones (``dim[0]`` steps, ``dim[1]`` names) become lists of
:class:`Prediction`; ``DiagnosticArray`` topics become :class:`DiagnosticRecord` rows;
``/clock`` a one-column series. Times are the bag's sim-time stamps, in seconds.

A message whose names or sizes differ from the first valid message of its topic is left out
and reported in ``BagData.problems``: series never mix variables. A bag that cannot be
decoded (truncated, garbled, files that do not belong together) raises :class:`BagError`.
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from functools import cache
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from rosbags.rosbag2 import Reader
from rosbags.typesys import Stores, get_typestore
from rosbags.typesys.store import Typestore

from chem_apc.config.diagnostics import STATUS_SUFFIX
from chem_apc.errors import ChemApcError

FLOAT64_MULTI_ARRAY = "std_msgs/msg/Float64MultiArray"
CLOCK = "rosgraph_msgs/msg/Clock"
DIAGNOSTIC_ARRAY = "diagnostic_msgs/msg/DiagnosticArray"
DIGEST_KEY = "chem_apc.message_digest"
"""custom_data key: sum mod 2**256 of SHA-256(topic, NUL, stamp, data) over all messages."""
RUN_STATUS_KEY = "chem_apc.run_status"
"""custom_data key: 'complete', or how the run was cut short / that the bag was recovered."""
MAX_PROBLEMS = 1000
"""Problem texts kept per bag; ``BagData.left_out`` still counts every message left out."""
LEVEL_NAMES = ("OK", "WARN", "ERROR", "STALE")


class BagError(ChemApcError, ValueError):
    """A bag is missing, truncated or corrupt, or a bag operation was misused.

    The message names the bag and what is wrong with it.
    """


@cache
def typestore() -> Typestore:
    """The ROS 2 Jazzy typestore of rosbags (built once per process)."""
    return get_typestore(Stores.ROS2_JAZZY)


def message_digest_term(topic: str, timestamp_ns: int, data: bytes) -> int:
    """One message's term of the bag digest; the digest is the sum mod 2**256 of all terms,
    so it does not depend on the order in which storage returns messages."""
    h = hashlib.sha256(topic.encode())
    h.update(b"\0")
    h.update(int(timestamp_ns).to_bytes(8, "little", signed=False))
    h.update(data)
    return int.from_bytes(h.digest(), "big")


class TopicSummary(NamedTuple):
    """A topic of a bag, its ROS type and its message count (from the bag's metadata)."""

    topic: str
    msgtype: str
    count: int


@dataclass(frozen=True, eq=False)
class NamedSeries:
    """Samples of named variables on one topic.

    Attributes:
        t_s: sim time of each sample, s, shape (n,).
        names: variable names, one per column.
        values: shape (n, len(names)), the variables' units.
        t_ns: the exact bag stamps, ns (int64), shape (n,).
    """

    t_s: np.ndarray
    names: tuple[str, ...]
    values: np.ndarray
    t_ns: np.ndarray

    def __len__(self) -> int:
        return len(self.t_s)

    def column(self, name: str) -> np.ndarray:
        """The samples of one variable, shape (n,)."""
        try:
            return self.values[:, self.names.index(name)]
        except ValueError:
            raise BagError(
                f"variable {name!r} is not in this series; it has {list(self.names)}"
            ) from None

    def hold_at(self, t_s: np.ndarray) -> np.ndarray:
        """Zero-order hold: at each time in ``t_s`` (s) the last sample at or before it.

        Rows before the first sample are NaN. Shape (len(t_s), len(names)).
        """
        t_s = np.asarray(t_s, dtype=float)
        idx = np.searchsorted(self.t_s, t_s, side="right") - 1
        out = np.full((len(t_s), len(self.names)), np.nan)
        ok = idx >= 0
        out[ok] = self.values[idx[ok]]
        return out


class DiagnosticRecord(NamedTuple):
    """One DiagnosticStatus: bag time (s), name, level (0..3), message, key values, and
    the topic it came on (``/diagnostics`` or a node's ``<node>/status``)."""

    t_s: float
    name: str
    level: int
    message: str
    values: dict[str, str]
    topic: str = "/diagnostics"


class Prediction(NamedTuple):
    """One 2-D array message: bag time (s), values (steps x variables), column names."""

    t_s: float
    values: np.ndarray
    names: tuple[str, ...]


@dataclass(eq=False)
class BagData:
    """Everything chem_apc reads from one bag.

    Attributes:
        path: the bag as given.
        topics: per topic its type and message count (from the metadata).
        series: named 1-D Float64MultiArray topics.
        predictions: 2-D Float64MultiArray topics.
        diagnostics: all statuses of all DiagnosticArray topics, in time order; a node
            that publishes its statuses on its own ``<node>/status`` topic (every step,
            chem_apc.ros.diagnostics_out) is read from that topic alone, not also from
            the subset it sends to /diagnostics.
        clock: the /clock topic as a series named ('clock',) in s, or None.
        problems: messages left out and why (the first ``MAX_PROBLEMS``).
        left_out: number of messages left out per topic.
        other: message counts of topics of other types (not decoded).
        custom: the bag's ``custom_data`` (``RUN_STATUS_KEY`` says how the run ended).
        offered_qos: per topic, the QoS profiles its publishers offered (rosbags ``Qos``).
    """

    path: Path
    topics: dict[str, TopicSummary]
    series: dict[str, NamedSeries] = field(default_factory=dict)
    predictions: dict[str, list[Prediction]] = field(default_factory=dict)
    diagnostics: list[DiagnosticRecord] = field(default_factory=list)
    clock: NamedSeries | None = None
    problems: list[str] = field(default_factory=list)
    left_out: dict[str, int] = field(default_factory=dict)
    other: dict[str, int] = field(default_factory=dict)
    custom: dict[str, str] = field(default_factory=dict)
    offered_qos: dict[str, list] = field(default_factory=dict)

    @property
    def run_status(self) -> str:
        """How the run ended ('complete', 'cut short by SIGTERM', ...); '' if not recorded."""
        return self.custom.get(RUN_STATUS_KEY, "")

    @property
    def cut_short(self) -> bool:
        """The bag says its run did not complete."""
        return bool(self.run_status) and self.run_status != "complete"

    def __getitem__(self, topic: str) -> NamedSeries:
        try:
            return self.series[topic]
        except KeyError:
            raise BagError(
                f"{self.path}: no named series on topic {topic!r}; the bag has "
                f"{sorted(self.series)}"
            ) from None

    def get(self, topic: str) -> NamedSeries | None:
        return self.series.get(topic)


# -- opening ---------------------------------------------------------------------------------


@contextmanager
def _open_reader(path: Path) -> Iterator[Reader]:
    if not path.exists():
        raise BagError(
            f"{path}: no such bag; give a bag directory (with metadata.yaml) or a .mcap / .db3 file"
        )
    try:
        reader = Reader(path)
        reader.open()
    except Exception as exc:  # rosbags raises many kinds on bad files
        raise BagError(
            f"{path}: cannot open the bag, it is truncated, corrupt or not a "
            f"rosbag2 bag ({type(exc).__name__}: {exc})"
        ) from exc
    try:
        yield reader
    finally:
        with suppress(Exception):
            reader.close()


def _summaries(reader: Reader) -> dict[str, TopicSummary]:
    return {
        name: TopicSummary(name, info.msgtype or "?", int(info.msgcount))
        for name, info in sorted(reader.topics.items())
    }


def topics(path: str | Path) -> list[TopicSummary]:
    """The topics of a bag with their types and message counts, sorted by name.

    Reads the metadata only. Raises BagError if the bag cannot be opened.
    """
    with _open_reader(Path(path)) as reader:
        return list(_summaries(reader).values())


# -- decoding --------------------------------------------------------------------------------


def _parse_names(label: str) -> tuple[str, ...]:
    return tuple(n.strip() for n in label.split(",")) if label else ()


def _decode_array(msg: Any) -> tuple[int, tuple[str, ...], np.ndarray] | str:
    """(ndim, names, values) of a Float64MultiArray, or why it is malformed."""
    dims = msg.layout.dim
    data = np.asarray(msg.data, dtype=np.float64)[int(msg.layout.data_offset) :]
    if len(dims) == 1:
        names = _parse_names(dims[0].label)
        if not dims[0].size == len(names) == data.size:
            return (
                f"layout says {dims[0].size} values named {list(names)} but the message "
                f"has {data.size}"
            )
        return 1, names, data.copy()
    if len(dims) == 2:
        rows, names = int(dims[0].size), _parse_names(dims[1].label)
        cols = int(dims[1].size)
        if cols != len(names) or data.size != rows * cols:
            return (
                f"2-D layout {rows} x {cols} with names {list(names)} does not fit "
                f"{data.size} values"
            )
        return 2, names, data.reshape(rows, cols).copy()
    return f"{len(dims)}-D arrays are not read (1-D named series or 2-D predictions only)"


@dataclass
class _ArrayTopic:
    """Collects one Float64MultiArray topic; the first valid message fixes ndim and names."""

    ndim: int = 0
    names: tuple[str, ...] = ()
    stamps: list[int] = field(default_factory=list)
    rows: list[np.ndarray] = field(default_factory=list)

    def add(self, stamp: int, decoded: tuple[int, tuple[str, ...], np.ndarray]) -> str | None:
        ndim, names, values = decoded
        if not self.stamps:
            self.ndim, self.names = ndim, names
        elif ndim != self.ndim:
            return f"a {ndim}-D array on a topic of {self.ndim}-D arrays"
        elif names != self.names:
            return f"names {list(names)} differ from the topic's {list(self.names)}"
        self.stamps.append(stamp)
        self.rows.append(values)
        return None


class _Collector:
    """Decodes messages in bag order and sorts them by kind."""

    def __init__(self, path: Path) -> None:
        self.data = BagData(path=path, topics={})
        self.arrays: dict[str, _ArrayTopic] = {}
        self.clock: tuple[list[int], list[float]] = ([], [])
        self.counts: dict[str, int] = {}
        self.digest = 0

    def add(self, topic: str, msgtype: str, stamp: int, raw: bytes) -> None:
        raw = bytes(raw)
        self.counts[topic] = self.counts.get(topic, 0) + 1
        self.digest = (self.digest + message_digest_term(topic, stamp, raw)) % (1 << 256)
        if msgtype not in (FLOAT64_MULTI_ARRAY, DIAGNOSTIC_ARRAY, CLOCK):
            self.data.other[topic] = self.data.other.get(topic, 0) + 1
            return
        try:
            msg = typestore().deserialize_cdr(raw, msgtype)
        except Exception as exc:  # a stored message must decode
            raise BagError(
                f"{self.data.path}: message on {topic!r} at {stamp} ns does not "
                f"decode as {msgtype}; the bag is corrupt "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        if msgtype == FLOAT64_MULTI_ARRAY:
            self._add_array(topic, stamp, msg)
        elif msgtype == DIAGNOSTIC_ARRAY:
            self._add_diagnostics(topic, stamp, msg)
        else:
            self.clock[0].append(stamp)
            self.clock[1].append((msg.clock.sec * 1_000_000_000 + msg.clock.nanosec) * 1e-9)

    def _add_array(self, topic: str, stamp: int, msg: Any) -> None:
        decoded = _decode_array(msg)
        reason = (
            decoded
            if isinstance(decoded, str)
            else self.arrays.setdefault(topic, _ArrayTopic()).add(stamp, decoded)
        )
        if reason is not None:
            self._problem(topic, stamp, reason)

    def _add_diagnostics(self, topic: str, stamp: int, msg: Any) -> None:
        for status in msg.status:
            level = status.level
            level = level[0] if isinstance(level, (bytes, bytearray)) else int(level)
            values = {kv.key: kv.value for kv in status.values}
            self.data.diagnostics.append(
                DiagnosticRecord(stamp * 1e-9, status.name, level, status.message, values, topic)
            )

    def _problem(self, topic: str, stamp: int, reason: str) -> None:
        self.data.left_out[topic] = self.data.left_out.get(topic, 0) + 1
        if len(self.data.problems) < MAX_PROBLEMS:
            self.data.problems.append(f"{topic} at t={stamp * 1e-9:.9g} s: left out, {reason}")

    def finish(self, summaries: dict[str, TopicSummary]) -> BagData:
        data = self.data
        data.topics = summaries
        for topic, arr in self.arrays.items():
            t_ns = np.asarray(arr.stamps, dtype=np.int64)
            if arr.ndim == 1:
                values = np.vstack(arr.rows) if arr.names else np.zeros((len(t_ns), 0))
                data.series[topic] = NamedSeries(t_ns * 1e-9, arr.names, values, t_ns)
            else:
                data.predictions[topic] = [
                    Prediction(s * 1e-9, v, arr.names) for s, v in zip(arr.stamps, arr.rows)
                ]
        if self.clock[0]:
            t_ns = np.asarray(self.clock[0], dtype=np.int64)
            data.clock = NamedSeries(
                t_ns * 1e-9, ("clock",), np.asarray(self.clock[1])[:, None], t_ns
            )
        data.diagnostics = _one_copy_each(data.diagnostics)
        return data


def _one_copy_each(records: list[DiagnosticRecord]) -> list[DiagnosticRecord]:
    """The statuses with each node read from one topic: its own ``<node>/status`` where it
    has one (every status it sent), else /diagnostics."""
    on_status = {r.name for r in records if r.topic.endswith(STATUS_SUFFIX)}
    return [r for r in records if r.topic.endswith(STATUS_SUFFIX) or r.name not in on_status]


def _custom_data(path: Path, reader: Reader) -> dict[str, str]:
    """The bag's ``custom_data`` as text; a BagError when it is not a mapping."""
    try:
        custom = getattr(getattr(reader.storage, "metadata", None), "custom", None) or {}
    except Exception as exc:  # rosbags' storage metadata may fail on a bad file
        raise BagError(f"{path}: the bag's custom_data cannot be read ({exc})") from exc
    if not isinstance(custom, Mapping):
        raise BagError(
            f"{path}: custom_data in the bag's metadata must map keys to values, got "
            f"{type(custom).__name__} {custom!r:.80}; the metadata was edited or is corrupt"
        )
    return {str(k): str(v) for k, v in custom.items()}


def _check_integrity(
    path: Path, reader: Reader, summaries: dict[str, TopicSummary], collector: _Collector
) -> None:
    for name, summary in summaries.items():
        got = collector.counts.get(name, 0)
        if got != summary.count:
            raise BagError(
                f"{path}: the metadata lists {summary.count} messages on {name!r} "
                f"but the storage holds {got}; the bag is truncated or its files "
                "do not belong together"
            )
    expected = _custom_data(path, reader).get(DIGEST_KEY)
    if expected is not None and expected != f"{collector.digest:064x}":
        raise BagError(
            f"{path}: message contents do not match the digest recorded in "
            "metadata.yaml; the storage file was changed or is corrupt"
        )


def read_bag(path: str | Path) -> BagData:
    """Read every chem_apc topic of a bag (directory, .mcap or .db3 file).

    Message counts are checked against the metadata, and contents against the digest that
    :class:`~chem_apc.bags.writer.BagWriter` records, when present.

    Raises:
        BagError: the bag is missing, truncated or corrupt (the message says what and where).
    """
    path = Path(path)
    collector = _Collector(path)
    with _open_reader(path) as reader:
        summaries = _summaries(reader)
        try:
            for connection, stamp, raw in reader.messages():
                collector.add(connection.topic, connection.msgtype, stamp, raw)
        except BagError:
            raise
        except Exception as exc:  # rosbags raises many kinds on bad files
            raise BagError(
                f"{path}: reading messages failed, the bag is truncated or corrupt "
                f"({type(exc).__name__}: {exc})"
            ) from exc
        _check_integrity(path, reader, summaries, collector)
        data = collector.finish(summaries)
        data.custom = _custom_data(path, reader)
        for connection in reader.connections:
            profiles = getattr(connection.ext, "offered_qos_profiles", None) or []
            data.offered_qos.setdefault(connection.topic, []).extend(profiles)
    return data
