"""Rebuild a bag whose recording was killed before it could close (no metadata.yaml).

``chem_apc_bag recover runs/x/bag`` writes ``runs/x/bag-recovered``: a complete bag
(metadata, index, digest) holding every message the storage file kept.

- MCAP: the recorder's writer closes a chunk and flushes the file every
  ``CHECKPOINT_PERIOD_S`` (0.5 s of wall time), so a killed recording keeps everything up
  to its last checkpoint. The file is read as a stream (it has no summary or footer) up to
  the first incomplete record; schemas and channels come from the stream itself.
- sqlite3: the writer commits every checkpoint; an uncommitted transaction is rolled back
  by SQLite when the file is next opened, so what survives is everything up to the last
  commit. Topics come from the ``topics`` table.

The recovered bag's ``custom_data`` ``chem_apc.run_status`` says it was recovered, and
from what; the other entries the recording had set (the scenario, so that the report has
the model, its units and time unit) come from the side file the writer keeps in the bag
directory while the bag is open. A file with no message in it gives an error and no new
bag.
"""

from __future__ import annotations

import itertools
import sqlite3
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import yaml
from mcap.records import Channel, Message, Schema
from mcap.stream_reader import StreamReader
from rosbags.interfaces import (
    Qos,
    QosDurability,
    QosHistory,
    QosLiveliness,
    QosReliability,
    QosTime,
)

from chem_apc.bags.reader import RUN_STATUS_KEY, BagError
from chem_apc.bags.writer import CUSTOM_DATA_SIDE_FILE, DIGEST_KEY, BagWriter


@dataclass
class Recovered:
    """What :func:`recover_bag` rebuilt.

    Attributes:
        path: the new bag.
        source: the storage file read.
        counts: messages per topic in the new bag.
        stopped: why reading stopped early (empty if the file ended cleanly).
    """

    path: Path
    source: Path
    counts: dict[str, int] = field(default_factory=dict)
    stopped: str = ""


def _storage_file(bag: Path) -> Path:
    if bag.is_file():
        return bag
    files = sorted(bag.glob("*.mcap")) + sorted(bag.glob("*.db3"))
    if len(files) != 1:
        raise BagError(
            f"{bag}: expected one .mcap or .db3 storage file in the bag directory, "
            f"found {[f.name for f in files]}; give the storage file itself"
        )
    return files[0]


def _qos_time(value: dict) -> QosTime:
    return QosTime(sec=int(value["sec"]), nsec=int(value["nsec"]))


def qos_from_yaml(text: str) -> list[Qos]:
    """rosbag2 v9 ``offered_qos_profiles`` (a YAML list, as MCAP channels carry it)."""
    try:
        items = yaml.safe_load(text) or []
        return [
            Qos(
                history=QosHistory[str(p["history"]).upper()],
                depth=int(p["depth"]),
                reliability=QosReliability[str(p["reliability"]).upper()],
                durability=QosDurability[str(p["durability"]).upper()],
                deadline=_qos_time(p["deadline"]),
                lifespan=_qos_time(p["lifespan"]),
                liveliness=QosLiveliness[str(p["liveliness"]).upper()],
                liveliness_lease_duration=_qos_time(p["liveliness_lease_duration"]),
                avoid_ros_namespace_conventions=bool(p["avoid_ros_namespace_conventions"]),
            )
            for p in items
        ]
    except (yaml.YAMLError, KeyError, TypeError, ValueError):
        return []  # the profiles are a convenience: never lose messages over them


@dataclass
class _Topic:
    name: str
    msgtype: str
    qos: list[Qos]


def _mcap_messages(source: Path, result: Recovered) -> Iterator[tuple[_Topic, int, bytes]]:
    schemas: dict[int, str] = {}
    channels: dict[int, _Topic] = {}
    with source.open("rb") as stream:
        try:
            for record in StreamReader(stream, validate_crcs=True).records:
                if isinstance(record, Schema):
                    schemas[record.id] = record.name
                elif isinstance(record, Channel):
                    qos_text = record.metadata.get("offered_qos_profiles", "")
                    channels[record.id] = _Topic(
                        record.topic, schemas.get(record.schema_id, "?"), qos_from_yaml(qos_text)
                    )
                elif isinstance(record, Message) and record.channel_id in channels:
                    yield channels[record.channel_id], record.log_time, record.data
        except Exception as exc:  # noqa: BLE001 - a killed writer leaves a partial record
            result.stopped = f"the file ends in an incomplete record ({type(exc).__name__})"


def _sqlite_messages(source: Path, result: Recovered) -> Iterator[tuple[_Topic, int, bytes]]:
    try:
        conn = sqlite3.connect(f"file:{source}?mode=ro", uri=True)
    except sqlite3.Error as exc:
        raise BagError(f"{source}: not an sqlite3 bag ({exc})") from exc
    try:
        topics = {
            row[0]: _Topic(row[1], row[2], qos_from_yaml(row[3]))
            for row in conn.execute(
                "SELECT id, name, type, offered_qos_profiles FROM topics ORDER BY id"
            )
        }
        rows = conn.execute("SELECT topic_id, timestamp, data FROM messages ORDER BY timestamp, id")
        for topic_id, stamp, data in rows:
            if topic_id in topics:
                yield topics[topic_id], int(stamp), bytes(data)
    except sqlite3.Error as exc:
        result.stopped = f"sqlite3 stopped reading: {exc}"
    finally:
        conn.close()


def recover_bag(bag: str | Path, out: str | Path | None = None) -> Recovered:
    """Rebuild the bag ``bag`` (directory or storage file) into ``out``.

    Args:
        bag: the damaged bag directory, or its .mcap / .db3 file.
        out: the new bag directory (default: ``<bag>-recovered``); it must not exist.

    Raises:
        BagError: no storage file, or nothing in it could be read.
    """
    bag = Path(bag)
    source = _storage_file(bag)
    base = bag if bag.is_dir() else bag.parent
    out = Path(out) if out is not None else base.with_name(base.name + "-recovered")
    storage = "sqlite3" if source.suffix == ".db3" else "mcap"
    result = Recovered(path=out, source=source)
    messages = (_sqlite_messages if storage == "sqlite3" else _mcap_messages)(source, result)
    first = next(messages, None)
    if first is None:
        raise BagError(
            f"{source}: no message could be recovered ({result.stopped or 'the file is empty'}); "
            f"nothing written"
        )
    with BagWriter(out, storage) as writer:
        for key, value in _custom_data(source.parent).items():
            writer.set_custom_data(key, value)
        for topic, stamp, data in itertools.chain([first], messages):
            if topic.name not in writer.counts:
                writer.add_topic(topic.name, topic.msgtype, topic.qos)
            writer.write_raw(topic.name, stamp, data)
        status = f"recovered from {source.name}" + (f"; {result.stopped}" if result.stopped else "")
        writer.set_custom_data(RUN_STATUS_KEY, status)
        result.counts = dict(writer.counts)
    return result


def _custom_data(folder: Path) -> dict[str, str]:
    """The entries the killed writer had set (its side file), less status and digest."""
    side = folder / CUSTOM_DATA_SIDE_FILE
    try:
        entries = yaml.safe_load(side.read_text()) if side.is_file() else {}
    except (OSError, yaml.YAMLError):
        return {}
    if not isinstance(entries, dict):
        return {}
    skip = {RUN_STATUS_KEY, DIGEST_KEY}
    return {str(k): str(v) for k, v in entries.items() if k not in skip}
