"""MCAP chunk indexes kept on disk while a bag is being written, not in memory.

An MCAP file ends with a summary that lists one ChunkIndex record per chunk, so rosbags'
MCAP writer keeps every chunk's index (a few hundred bytes) in memory until the bag is
closed. The recorder closes a chunk at each checkpoint (every 0.5 s, so that a killed
recorder leaves at most that much unrecoverable), which grew a day-long recording by
about 170 MiB. :func:`spill_chunk_indexes` gives the writer a list-like that writes each
record to an anonymous temporary file instead and reads them back, one at a time, when
the summary is written: the memory of a long recording stays flat. A killed writer's
temporary file disappears with it; recovery (:mod:`chem_apc.bags.recover`) rebuilds the
index from the data records, not from this file.
"""

from __future__ import annotations

import tempfile
from collections.abc import Iterator
from io import BytesIO
from typing import Any

_LENGTH_BYTES = 4


class SpilledRecords:
    """Append-only records (``BytesIO``) in a temporary file: ``append``, ``len``, and
    iteration in order, which is all the MCAP writer does with its chunk indexes."""

    def __init__(self) -> None:
        self._file = tempfile.TemporaryFile(prefix="chem_apc_mcap_index_")
        self._count = 0

    def append(self, record: BytesIO) -> None:
        data = record.getvalue()
        self._file.seek(0, 2)
        self._file.write(len(data).to_bytes(_LENGTH_BYTES, "little"))
        self._file.write(data)
        self._count += 1

    def __len__(self) -> int:
        return self._count

    def __iter__(self) -> Iterator[BytesIO]:
        self._file.seek(0)
        for _ in range(self._count):
            size = int.from_bytes(self._file.read(_LENGTH_BYTES), "little")
            record = BytesIO()
            record.write(self._file.read(size))  # positioned at its end: tell() == size
            yield record

    def close(self) -> None:
        self._file.close()


def spill_chunk_indexes(storage: Any) -> SpilledRecords | None:
    """Replace the (still empty) chunk-index list of rosbags' MCAP writer ``storage`` by
    a :class:`SpilledRecords`; None for any other storage (sqlite3 keeps no such list)."""
    chunks = getattr(storage, "chunks", None)
    if type(chunks) is not list or chunks or not hasattr(storage, "close_chunk"):
        return None
    spilled = SpilledRecords()
    storage.chunks = spilled
    return spilled
