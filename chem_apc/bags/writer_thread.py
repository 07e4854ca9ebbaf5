"""One thread that owns a :class:`~chem_apc.bags.writer.BagWriter` and does all its work.

sqlite3 objects may only be used in the thread that created them, and a recorder's
callbacks run in an executor's thread; so the bag is opened, written and closed in one
thread of its own, and every other thread hands it work through a queue. An error in the
writer thread is kept and raised again by :meth:`BagWriterThread.close`, so no message is
lost silently.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from rosbags.interfaces import Qos

from chem_apc.bags.reader import BagError
from chem_apc.bags.writer import BagWriter

_STOP = object()
CHECKPOINT_PERIOD_S = 0.5
"""Wall time between checkpoints: what a killed recorder leaves on disk is at most this old."""


class BagWriterThread:
    """A bag written from one thread; calls return at once and run in submission order.

    Attributes:
        writer: the BagWriter (touch it only through this object while it runs).
    """

    def __init__(self, path: str | Path, storage: str = "mcap") -> None:
        self.writer = BagWriter(path, storage)  # checks storage and path now
        self._queue: queue.Queue[Any] = queue.Queue()
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._run, name="bag-writer", daemon=True)
        self._opened = threading.Event()
        self._thread.start()
        self._opened.wait()
        if self._error is not None:
            raise BagError(f"{path}: the bag could not be created: {self._error}")

    def _run(self) -> None:
        try:
            self.writer.open()
        except BaseException as exc:  # noqa: BLE001 - handed to the caller
            self._error = exc
            self._opened.set()
            return
        self._opened.set()
        last_checkpoint = time.monotonic()
        while True:
            try:
                job = self._queue.get(timeout=CHECKPOINT_PERIOD_S)
            except queue.Empty:
                job = None
            if job is _STOP:
                break
            if self._error is not None:
                continue  # the first error ends the recording; close() reports it
            try:
                if job is not None:
                    job()
                if time.monotonic() - last_checkpoint >= CHECKPOINT_PERIOD_S:
                    self.writer.checkpoint()
                    last_checkpoint = time.monotonic()
            except BaseException as exc:  # noqa: BLE001 - kept for close()
                self._error = exc
        try:
            self.writer.close()
        except BaseException as exc:  # noqa: BLE001
            self._error = self._error or exc

    def submit(self, job: Callable[[], Any]) -> None:
        """Run ``job()`` in the writer thread."""
        self._queue.put(job)

    def add_topic(self, topic: str, msgtype: str, offered_qos: Sequence[Qos] = ()) -> None:
        self.submit(lambda: self.writer.add_topic(topic, msgtype, offered_qos))

    def set_custom_data(self, key: str, value: str) -> None:
        self.submit(lambda: self.writer.set_custom_data(key, value))

    def write_raw(self, topic: str, timestamp_ns: int, data: bytes) -> None:
        self.submit(lambda: self.writer.write_raw(topic, timestamp_ns, data))

    @property
    def is_open(self) -> bool:
        return self._thread.is_alive()

    @property
    def error(self) -> BaseException | None:
        return self._error

    def close(self, timeout_s: float = 60.0) -> None:
        """Write what is queued, close the bag (metadata.yaml), join the thread.

        Raises:
            BagError: a write or the close failed; the message says which and why.
        """
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._thread.join(timeout_s)
            if self._thread.is_alive():
                raise BagError(
                    f"{self.writer.path}: the writer thread did not finish within "
                    f"{timeout_s:g} s; the bag may lack its metadata (see 'chem_apc_bag recover')"
                )
        if self._error is not None:
            raise BagError(
                f"{self.writer.path}: recording failed: {type(self._error).__name__}: {self._error}"
            ) from self._error
