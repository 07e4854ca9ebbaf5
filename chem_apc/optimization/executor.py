"""One way to run many independent solves: in-process, a local process pool, or Ray.

Sweeps, Pareto references and multi-start checks hand their solves to an
:class:`Executor` and get the results back in order. The default runs in this process
(no server, nothing to start); ``"pool"`` uses a local process pool; ``"ray"`` (or a
``ray://`` / ``host:port`` address) uses an existing Ray cluster, or starts a local Ray
instance when the address is ``"local"``. The task function and its items must be
picklable (module-level functions and plain data): that is what lets the same study run
on a laptop and on a cluster unchanged.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any, Protocol, TypeVar

from chem_apc.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")


class Executor(Protocol):
    """Runs ``fn`` on each item and returns the results in the items' order."""

    name: str

    def map(self, fn: Callable[[T], R], items: Sequence[T], progress: str = "") -> list[R]:
        """``[fn(item) for item in items]``, possibly in parallel; ``progress`` labels a bar."""
        ...

    def close(self) -> None:
        """Release workers (a no-op where there are none)."""
        ...


def _progress(items: Iterable, total: int, label: str):
    if not label:
        return items
    from tqdm import tqdm

    return tqdm(items, total=total, desc=label, leave=False)


class InProcessExecutor:
    """Runs every task here, one after the other: the embedded default."""

    name = "inprocess"

    def map(self, fn, items, progress=""):
        return [fn(item) for item in _progress(items, len(items), progress)]

    def close(self) -> None:
        pass


class PoolExecutor:
    """A local process pool of ``workers`` processes (default: the machine's cores)."""

    name = "pool"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = int(workers or os.cpu_count() or 1)
        self._pool = ProcessPoolExecutor(max_workers=self.workers)

    def map(self, fn, items, progress=""):
        futures = [self._pool.submit(fn, item) for item in items]
        return [f.result() for f in _progress(futures, len(futures), progress)]

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


class RayExecutor:
    """Tasks on a Ray cluster at ``address`` (``"local"`` starts a local instance)."""

    name = "ray"

    def __init__(self, address: str = "local", workers: int | None = None) -> None:
        import ray

        self._ray = ray
        self._started_here = not ray.is_initialized()
        if self._started_here:
            kwargs: dict[str, Any] = {"include_dashboard": False, "log_to_driver": False}
            if address == "local":
                kwargs["num_cpus"] = int(workers or os.cpu_count() or 1)
            else:
                kwargs["address"] = address
            ray.init(**kwargs)
        self._remote_cache: dict[Callable, Any] = {}

    def map(self, fn, items, progress=""):
        remote = self._remote_cache.get(fn)
        if remote is None:
            remote = self._remote_cache[fn] = self._ray.remote(fn)
        refs = [remote.remote(item) for item in items]
        return [self._ray.get(r) for r in _progress(refs, len(refs), progress)]

    def close(self) -> None:
        if self._started_here and self._ray.is_initialized():
            self._ray.shutdown()


def make_executor(spec: str | None = None, workers: int | None = None) -> Executor:
    """The executor a study names.

    Args:
        spec: ``None``/``""``/``"inprocess"``; ``"pool"``; ``"ray"`` or ``"ray:local"``
            (a local Ray instance); ``"ray:<address>"`` (an existing cluster, for example
            ``ray:ray://head:10001`` or ``ray:auto``).
        workers: process count for ``pool`` and local Ray (default: all cores).
    """
    spec = (spec or "inprocess").strip()
    if spec == "inprocess":
        return InProcessExecutor()
    if spec == "pool":
        return PoolExecutor(workers)
    if spec == "ray" or spec.startswith("ray:"):
        address = spec.partition(":")[2] or "local"
        return RayExecutor(address, workers)
    raise ConfigError(
        f"executor '{spec}' is not known; use 'inprocess', 'pool', 'ray' (a local Ray "
        "instance) or 'ray:<cluster address>'"
    )
