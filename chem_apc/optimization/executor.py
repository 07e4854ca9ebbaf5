"""One way to run many independent solves: in-process, a local process pool, or Ray.

Sweeps, Pareto references and multi-start checks hand their solves to an
:class:`Executor` and get the results back in the items' order. The default runs in this
process (no server, nothing to start); ``"pool"`` uses a local process pool; ``"ray"``
starts a local Ray instance, and ``"ray:<address>"`` (``ray:auto``,
``ray:ray://head:10001``, ``ray:host:6379``) joins an existing Ray cluster. The task
function and its items must be picklable (module-level functions and plain data): that is
what lets the same study run on a laptop and on a cluster unchanged.

A task that raises stops the map: the exception reaches the caller with a note naming the
executor and the item's position. Work that should survive a failed point (a sweep point
whose solver fails) returns a result with a status instead of raising.

Example::

    with make_executor("pool", workers=4) as ex:
        results = ex.map(solve_point, points, progress="sweep")
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from functools import partial
from typing import Any, TypeVar

from chem_apc.errors import ConfigError

T = TypeVar("T")
R = TypeVar("R")

KINDS = ("inprocess", "pool", "ray", "ray:<address>")


def _bar(total: int, label: str):
    """A tqdm bar (on stderr) when ``label`` is given, else ``None``."""
    if not label:
        return None
    from tqdm import tqdm

    return tqdm(total=total, desc=label, leave=False, dynamic_ncols=True)


def _annotate(exc: BaseException, executor: str, index: int) -> BaseException:
    """Add a note naming the executor and the failed item's position."""
    exc.add_note(f"raised by item {index} of a map on the '{executor}' executor")
    return exc


def chunks(items: Sequence[T], count: int) -> list[list[T]]:
    """Split ``items`` into at most ``count`` contiguous, nearly equal, non-empty chunks.

    Sweeps hand one chunk to each worker and warm-start along it, so neighbouring points
    stay together.
    """
    items = list(items)
    count = max(1, min(int(count), len(items)))
    size, extra = divmod(len(items), count)
    out, start = [], 0
    for i in range(count):
        stop = start + size + (1 if i < extra else 0)
        out.append(items[start:stop])
        start = stop
    return [c for c in out if c]


def chunk_count(executor: Executor, items: int, minimum: int = 10) -> int:
    """How many chunks to cut ``items`` into: at least one per worker, and at least
    ``minimum`` (so a progress bar moves, and the cut, hence every chunk's start point,
    is the same on executors of up to ``minimum`` workers)."""
    return max(1, min(items, max(executor.workers, minimum)))


class Executor:
    """Runs ``fn`` on each item and returns the results in the items' order.

    Attributes:
        name: ``"inprocess"``, ``"pool"`` or ``"ray"``.
        workers: how many tasks can run at once (1 in-process).
    """

    name: str = ""
    workers: int = 1

    def map(self, fn: Callable[[T], R], items: Sequence[T], progress: str = "") -> list[R]:
        """``[fn(item) for item in items]``, possibly in parallel; ``progress`` labels a bar."""
        raise NotImplementedError

    def close(self) -> None:
        """Release workers (a no-op where there are none)."""

    def _gather(
        self,
        completed: Iterable[tuple[int, Callable[[], Any]]],
        total: int,
        progress: str,
        cancel_rest: Callable[[], None] = lambda: None,
    ) -> list[Any]:
        """The results in the items' order, from ``(index, fetch)`` pairs in the order the
        tasks finish; the first failed ``fetch`` cancels the rest and is re-raised with a
        note naming this executor and the item."""
        results: list[Any] = [None] * total
        bar = _bar(total, progress)
        try:
            for index, fetch in completed:
                try:
                    results[index] = fetch()
                except Exception as exc:
                    cancel_rest()
                    _annotate(exc, self.name, index)
                    raise
                if bar is not None:
                    bar.update()
        finally:
            if bar is not None:
                bar.close()
        return results

    def __enter__(self) -> Executor:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"{type(self).__name__}(workers={self.workers})"


class InProcessExecutor(Executor):
    """Runs every task here, one after the other: the embedded default."""

    name = "inprocess"

    def map(self, fn, items, progress=""):
        tasks = ((i, partial(fn, item)) for i, item in enumerate(items))
        return self._gather(tasks, len(items), progress)


def _positive_workers(workers: int | None) -> int:
    count = int(os.cpu_count() or 1) if workers is None else int(workers)
    if count < 1:
        raise ConfigError(f"workers must be at least 1, got {workers}")
    return count


class PoolExecutor(Executor):
    """A local process pool of ``workers`` processes (default: the machine's cores).

    The pool is started once and reused by every ``map`` until :meth:`close`, so workers
    keep what they built (a solver per process) between maps.
    """

    name = "pool"

    def __init__(self, workers: int | None = None) -> None:
        self.workers = _positive_workers(workers)
        self._pool = ProcessPoolExecutor(max_workers=self.workers)

    def map(self, fn, items, progress=""):
        futures = {self._pool.submit(fn, item): i for i, item in enumerate(items)}

        def cancel_rest() -> None:
            for future in futures:
                future.cancel()

        done = ((futures[f], f.result) for f in as_completed(futures))
        return self._gather(done, len(futures), progress, cancel_rest)

    def close(self) -> None:
        self._pool.shutdown(wait=True, cancel_futures=True)


def _package_path() -> str:
    """PYTHONPATH for local Ray workers: this process's chem_apc first, then the caller's.

    Workers import task functions by module name; without this a worker could pick up a
    different (installed) copy of chem_apc than the one the driver runs.
    """
    import chem_apc

    root = os.path.dirname(os.path.dirname(os.path.abspath(chem_apc.__file__)))
    rest = os.environ.get("PYTHONPATH", "")
    return os.pathsep.join([root, rest]) if rest else root


class RayExecutor(Executor):
    """Tasks on Ray: a local instance (``address="local"``) or an existing cluster.

    Args:
        address: ``"local"`` starts a Ray instance on this machine with ``workers`` CPUs
            and stops it on :meth:`close` (its workers import this process's chem_apc);
            anything else (``"auto"``,
            ``"ray://head:10001"``, ``"host:6379"``) connects to a running cluster, whose
            size decides the parallelism, and only disconnects on :meth:`close`. Its nodes
            need chem_apc (and a user's model module) installed.
        workers: CPUs of a local instance (default: the machine's cores).

    If Ray is already initialised in this process (by the caller), that session is used
    and left running.
    """

    name = "ray"

    def __init__(self, address: str = "local", workers: int | None = None) -> None:
        import ray

        self._ray = ray
        self.address = address
        self._started_here = not ray.is_initialized()
        if self._started_here:
            kwargs: dict[str, Any] = {
                "include_dashboard": False,
                "log_to_driver": False,
                "configure_logging": False,
            }
            if address == "local":
                kwargs["num_cpus"] = _positive_workers(workers)
                kwargs["runtime_env"] = {"env_vars": {"PYTHONPATH": _package_path()}}
            else:
                kwargs["address"] = address
            try:
                ray.init(**kwargs)
            except ConnectionError as exc:
                raise ConfigError(
                    f"executor 'ray:{address}': no Ray cluster answers at '{address}' "
                    f"({exc}); start one with 'ray start --head' or use 'ray' for a local "
                    "instance"
                ) from exc
        self.workers = max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._remote_cache: dict[Callable, Any] = {}

    def map(self, fn, items, progress=""):
        remote = self._remote_cache.get(fn)
        if remote is None:
            remote = self._remote_cache[fn] = self._ray.remote(fn)
        refs = [remote.remote(item) for item in items]
        pending = list(refs)

        def finished():
            nonlocal pending
            while pending:
                done, pending = self._ray.wait(pending, num_returns=1)
                for ref in done:
                    yield refs.index(ref), partial(self._fetch, ref)

        def cancel_rest() -> None:
            for ref in pending:
                self._ray.cancel(ref)

        return self._gather(finished(), len(refs), progress, cancel_rest)

    def _fetch(self, ref: Any) -> Any:
        """``ray.get(ref)``, a task's own exception raised as itself (Ray wraps it)."""
        try:
            return self._ray.get(ref)
        except Exception as exc:
            cause = getattr(exc, "cause", None)
            if isinstance(cause, Exception):
                raise cause from exc
            raise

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
