"""Record rosbag2 bags with rosbags (no ROS needed): MCAP by default, sqlite3 on request.

Every message goes through the ROS 2 Jazzy typestore of rosbags, so the bag carries the
message definitions and RIHS01 hashes that DDS advertises, and the bytes are the typestore's
own serialisation. rclpy leaves CDR padding uninitialised; re-serialising raw bytes makes a
bag a pure function of its content (same messages -> same file bytes).

Timestamps are sim time in integer nanoseconds.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from types import TracebackType
from typing import Any, Self

import numpy as np
import yaml
from rosbags.interfaces import Qos
from rosbags.rosbag2 import StoragePlugin, Writer

from chem_apc.bags.reader import (
    CLOCK,
    DIAGNOSTIC_ARRAY,
    DIGEST_KEY,
    FLOAT64_MULTI_ARRAY,
    BagError,
    message_digest_term,
    typestore,
)
from chem_apc.bags.spill import SpilledRecords, spill_chunk_indexes
from chem_apc.errors import ConfigError

STORAGES = {"mcap": StoragePlugin.MCAP, "sqlite3": StoragePlugin.SQLITE3}
BAG_VERSION = 9
ROS_DISTRO = "jazzy"
"""Written as ``ros_distro`` in metadata.yaml (rosbags itself writes 'rosbags')."""
RUN_STATUS_KINDS = (
    "complete",
    "cut short",
    "failed",
    "foreign publisher",
    "lost messages",
    "control failed",
    "recovered",
)
"""How a bag's ``chem_apc.run_status`` (``RUN_STATUS_KEY``) begins: the scenario runner's
verdict (its exit code in words: 0 complete, 128+n and 4 cut short, 1 failed, 6 foreign
publisher, 3 lost messages, 5 control failed) or ``chem_apc_bag recover``'s mark."""
MAX_KEPT_ERRORS = 1000
CUSTOM_DATA_SIDE_FILE = "chem_apc_custom_data.yaml"
"""The custom_data entries of a bag still open (removed once metadata.yaml has them)."""
"""Error texts kept by a writer; ``skipped`` still counts every skipped message."""


class BagWriter:
    """A rosbag2 writer for chem_apc topics; use as a context manager.

    ``with BagWriter(path) as bag: bag.add_topic(...); bag.write_raw(...)``. The bag is
    closed (index and metadata.yaml written) on leaving the block, also when an exception
    ends it, so that a recording interrupted by Ctrl-C keeps what it has.

    Attributes:
        counts: messages written per topic.
        skipped: raw messages that could not be deserialised and were not written.
        errors: why they were skipped (the first ``MAX_KEPT_ERRORS``).
    """

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        """Prepare a new bag directory ``path`` (it must not exist yet).

        Raises:
            ConfigError: ``storage`` is not 'mcap' or 'sqlite3'.
            BagError: ``path`` exists already.
        """
        if storage not in STORAGES:
            raise ConfigError(
                f"bag storage {storage!r} is not supported: use one of {sorted(STORAGES)}"
            )
        self.path = Path(path)
        if self.path.exists():
            raise BagError(
                f"{self.path}: a file or directory exists already; a bag is never "
                "overwritten: choose a new path or delete the old bag first"
            )
        self.storage = storage
        self.counts: dict[str, int] = {}
        self.skipped = 0
        self.errors: list[str] = []
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self._digest = 0
        self._spilled: SpilledRecords | None = None
        self._custom: dict[str, str] = {}

    # -- life cycle -------------------------------------------------------------------------

    def open(self) -> Self:
        """Create the bag directory and storage file."""
        if self._writer is not None:
            raise BagError(f"{self.path}: bag is open already")
        if self.path.exists():
            raise BagError(f"{self.path}: exists already; a bag is never overwritten")
        writer = Writer(self.path, version=BAG_VERSION, storage_plugin=STORAGES[self.storage])
        writer.open()
        self._writer = writer
        self._spilled = spill_chunk_indexes(getattr(writer, "storage", None))
        return self

    def close(self) -> None:
        """Write the index and metadata.yaml; calling it again does nothing."""
        writer, self._writer = self._writer, None
        if writer is None:
            return
        writer.set_custom_data(DIGEST_KEY, f"{self._digest:064x}")
        _report_ros_distro(writer)
        try:
            writer.close()
        except BaseException:
            writer.abort()
            raise
        finally:
            if self._spilled is not None:
                self._spilled.close()
                self._spilled = None
        meta = self.path / "metadata.yaml"
        meta.write_text(_with_ros_distro(meta.read_text()))
        (self.path / CUSTOM_DATA_SIDE_FILE).unlink(missing_ok=True)

    def checkpoint(self) -> None:
        """Put what was written so far on disk, so that a process killed later leaves it
        recoverable (``chem_apc_bag recover``): MCAP closes the pending chunk and flushes the
        file; sqlite3 commits the open transaction. The bag stays open."""
        storage = getattr(self._open_writer(), "storage", None)
        conn = getattr(storage, "conn", None)
        if conn is not None:  # rosbags' Sqlite3Writer
            conn.commit()
            return
        chunk, bio = getattr(storage, "chunk", None), getattr(storage, "bio", None)
        if chunk is None or bio is None:  # another storage: nothing to do
            return
        if chunk.bio.tell() and hasattr(storage, "close_chunk"):
            storage.close_chunk()
        bio.flush()

    def __enter__(self) -> Self:
        return self.open()

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    @property
    def is_open(self) -> bool:
        return self._writer is not None

    # -- topics and messages ----------------------------------------------------------------

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        """Register ``topic`` with ROS type ``msgtype`` (e.g. 'std_msgs/msg/Float64MultiArray').

        ``offered_qos``: the QoS profiles its publishers offered (rosbags ``Qos`` tuples),
        written to metadata.yaml in rosbag2's storage-version-9 format, so that
        ``ros2 bag play`` replays a latched topic latched. Adding the same topic with the
        same type again is a no-op. The profiles cannot change later: the MCAP channel record
        carries them and must agree with metadata.yaml.

        Raises:
            BagError: the bag is not open, the topic has another type, or the type is unknown.
        """
        writer = self._open_writer()
        if topic in self._connections:
            known = self._connections[topic].msgtype
            if known != msgtype:
                raise BagError(
                    f"{self.path}: topic {topic!r} is recorded as {known}, "
                    f"cannot add it again as {msgtype}"
                )
            return
        if msgtype not in typestore().fielddefs:
            raise BagError(
                f"{self.path}: message type {msgtype!r} (topic {topic!r}) is not in "
                "the ROS 2 Jazzy typestore; spell it as 'pkg/msg/Name'"
            )
        self._connections[topic] = writer.add_connection(
            topic, msgtype, typestore=typestore(), offered_qos_profiles=list(offered_qos)
        )
        self.counts[topic] = 0

    def set_custom_data(self, key: str, value: str) -> None:
        """A ``custom_data`` entry of metadata.yaml (e.g. how the run ended)."""
        if key == DIGEST_KEY:
            raise BagError(f"{key!r} is the writer's own digest entry")
        self._open_writer().set_custom_data(key, str(value))
        self._custom[key] = str(value)
        # metadata.yaml is written at close: until then a side file keeps the entries, so a
        # killed recording's bag still has them for ``chem_apc_bag recover``
        (self.path / CUSTOM_DATA_SIDE_FILE).write_text(yaml.safe_dump(self._custom))

    def msgtype(self, topic: str) -> str:
        """The ROS type ``topic`` was added with."""
        return self._connection(topic).msgtype

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes | memoryview) -> bool:
        """Write CDR bytes (as from an rclpy raw subscription) at sim time ``timestamp_ns``.

        The bytes are deserialised and serialised again by the typestore, so padding is
        deterministic. Bytes that do not deserialise are counted in ``skipped``, their reason
        is kept in ``errors``, and nothing is written for them.

        Returns:
            True if the message was written.
        """
        connection = self._connection(topic)
        stamp = _check_stamp(timestamp_ns, topic)
        store = typestore()
        try:
            msg = store.deserialize_cdr(bytes(data), connection.msgtype)
            clean = bytes(store.serialize_cdr(msg, connection.msgtype))
        except Exception as exc:  # noqa: BLE001 - any decoding failure means a bad message
            self.skipped += 1
            if len(self.errors) < MAX_KEPT_ERRORS:
                self.errors.append(
                    f"{topic} at {stamp} ns: {len(data)} bytes not a valid "
                    f"{connection.msgtype}: {type(exc).__name__}: {exc}"
                )
            return False
        self._write(topic, stamp, clean)
        return True

    def write_message(self, topic: str, timestamp_ns: int, msg: Any) -> None:
        """Write a rosbags message object (e.g. from :func:`named_array_msg`).

        Raises:
            BagError: the message's type is not the topic's, or it does not serialise.
        """
        connection = self._connection(topic)
        stamp = _check_stamp(timestamp_ns, topic)
        msgtype = getattr(msg, "__msgtype__", None)
        if msgtype != connection.msgtype:
            raise BagError(
                f"{self.path}: topic {topic!r} carries {connection.msgtype}, "
                f"got a {msgtype or type(msg).__name__}"
            )
        try:
            data = bytes(typestore().serialize_cdr(msg, msgtype))
        except Exception as exc:  # report which message and why
            raise BagError(
                f"{self.path}: cannot serialise the {msgtype} for {topic!r} at "
                f"{stamp} ns: {type(exc).__name__}: {exc}; build it with the "
                "helpers of chem_apc.bags.writer (float64 numpy arrays)"
            ) from exc
        self._write(topic, stamp, data)

    def _write(self, topic: str, stamp: int, data: bytes) -> None:
        self._open_writer().write(self._connections[topic], stamp, data)
        self.counts[topic] += 1
        self._digest = (self._digest + message_digest_term(topic, stamp, data)) % (1 << 256)

    def _open_writer(self) -> Writer:
        if self._writer is None:
            raise BagError(f"{self.path}: bag is not open; use 'with BagWriter(...) as bag:'")
        return self._writer

    def _connection(self, topic: str) -> Any:
        self._open_writer()
        try:
            return self._connections[topic]
        except KeyError:
            raise BagError(
                f"{self.path}: topic {topic!r} was not added; call add_topic(topic, msgtype) first"
            ) from None


def run_status_kind(status: str) -> str:
    """The kind of a run status (one of ``RUN_STATUS_KINDS``), '' when none is recorded,
    'unknown' for a text of another writer."""
    if not status:
        return ""
    return next((k for k in RUN_STATUS_KINDS if status.startswith(k)), "unknown")


def _with_ros_distro(metadata_text: str) -> str:
    return metadata_text.replace("ros_distro: rosbags", f"ros_distro: {ROS_DISTRO}")


class _DistroStorage:
    """Wraps a rosbags storage writer so the metadata copy it embeds (MCAP's 'rosbag2'
    metadata record) names the ROS distro too."""

    def __init__(self, storage: Any) -> None:
        self._storage = storage

    def close(self, version: int, metadata: str) -> None:
        self._storage.close(version, _with_ros_distro(metadata))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._storage, name)


def _report_ros_distro(writer: Writer) -> None:
    if writer.storage is not None:
        writer.storage = _DistroStorage(writer.storage)  # type: ignore[assignment]


def _check_stamp(timestamp_ns: int, topic: str) -> int:
    stamp = int(timestamp_ns)
    if stamp != timestamp_ns or not 0 <= stamp < 2**63:
        raise BagError(
            f"{topic}: timestamp {timestamp_ns!r} must be an integer number of "
            "nanoseconds in [0, 2**63)"
        )
    return stamp


# -- message builders (typestore classes) ----------------------------------------------------


def _cls(msgtype: str) -> Any:
    return typestore().types[msgtype]


def _names_label(names: Sequence[str]) -> str:
    names = [str(n) for n in names]
    bad = [n for n in names if "," in n or n != n.strip() or not n]
    if bad:
        raise BagError(
            f"variable names {bad!r} cannot be joined into a label: names must be "
            "non-empty, without commas or surrounding spaces"
        )
    return ",".join(names)


def _dim(label: str, size: int, stride: int) -> Any:
    return _cls("std_msgs/msg/MultiArrayDimension")(label=label, size=size, stride=stride)


def _multi_array(dims: list[Any], data: np.ndarray) -> Any:
    layout = _cls("std_msgs/msg/MultiArrayLayout")(dim=dims, data_offset=0)
    return _cls(FLOAT64_MULTI_ARRAY)(
        layout=layout, data=np.ascontiguousarray(data, dtype=np.float64).ravel()
    )


def named_array_msg(names: Sequence[str], values: Sequence[float] | np.ndarray) -> Any:
    """A 1-D named Float64MultiArray: dim[0] label 'a,b,...', size = stride = count."""
    data = np.asarray(values, dtype=np.float64).ravel()
    if len(names) != data.size:
        raise BagError(f"{len(names)} names {list(names)} but {data.size} values")
    n = data.size
    return _multi_array([_dim(_names_label(names), n, n)], data)


def array2d_msg(names: Sequence[str], values: np.ndarray, row_label: str = "steps") -> Any:
    """A 2-D Float64MultiArray (rows x named columns, row-major), e.g. an MPC prediction.

    dim[0]: ``row_label``, size rows, stride rows*cols; dim[1]: names, size = stride = cols.
    """
    matrix = np.asarray(values, dtype=np.float64)
    if matrix.ndim != 2 or matrix.shape[1] != len(names):
        raise BagError(
            f"a 2-D array with {len(names)} columns {list(names)} was expected, "
            f"got shape {matrix.shape}"
        )
    rows, cols = matrix.shape
    dims = [_dim(row_label, rows, rows * cols), _dim(_names_label(names), cols, cols)]
    return _multi_array(dims, matrix)


def time_msg(timestamp_ns: int) -> Any:
    """builtin_interfaces/Time of a sim time in ns."""
    sec, nanosec = divmod(int(timestamp_ns), 1_000_000_000)
    return _cls("builtin_interfaces/msg/Time")(sec=sec, nanosec=nanosec)


def clock_msg(timestamp_ns: int) -> Any:
    """rosgraph_msgs/Clock at sim time ``timestamp_ns``."""
    return _cls(CLOCK)(clock=time_msg(timestamp_ns))


def _value_text(value: object) -> str:
    if isinstance(value, float):
        return repr(value)
    return str(value)


def diagnostic_status_msg(status: Mapping[str, Any]) -> Any:
    """One DiagnosticStatus from a dict.

    Keys: ``name`` (required), ``level`` (0 OK, 1 WARN, 2 ERROR, 3 STALE; default 0),
    ``message``, ``hardware_id``, ``values`` (a mapping; values rendered with ``str``,
    floats with ``repr`` so they read back exactly).
    """
    unknown = set(status) - {"name", "level", "message", "hardware_id", "values"}
    if unknown or "name" not in status:
        raise BagError(
            f"a diagnostic status needs 'name' and may have level, message, "
            f"hardware_id, values; got keys {sorted(status)}"
        )
    level = int(status.get("level", 0))
    if level not in (0, 1, 2, 3):
        raise BagError(
            f"diagnostic level {level} of {status['name']!r} must be 0..3 (OK, WARN, ERROR, STALE)"
        )
    key_value = _cls("diagnostic_msgs/msg/KeyValue")
    values = [
        key_value(key=str(k), value=_value_text(v))
        for k, v in dict(status.get("values", {})).items()
    ]
    return _cls("diagnostic_msgs/msg/DiagnosticStatus")(
        level=level,
        name=str(status["name"]),
        message=str(status.get("message", "")),
        hardware_id=str(status.get("hardware_id", "")),
        values=values,
    )


def diagnostic_array_msg(
    timestamp_ns: int, statuses: Iterable[Mapping[str, Any]], frame_id: str = ""
) -> Any:
    """diagnostic_msgs/DiagnosticArray stamped ``timestamp_ns`` from status dicts."""
    header = _cls("std_msgs/msg/Header")(stamp=time_msg(timestamp_ns), frame_id=frame_id)
    return _cls(DIAGNOSTIC_ARRAY)(
        header=header, status=[diagnostic_status_msg(s) for s in statuses]
    )


def serialize(msg: Any) -> bytes:
    """CDR bytes of a rosbags message object (what a raw subscription would deliver)."""
    return bytes(typestore().serialize_cdr(msg, msg.__msgtype__))
