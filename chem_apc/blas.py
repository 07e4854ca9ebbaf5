"""BLAS threads of this process: one by default for control work.

The controllers' dense algebra is small (matrices of at most a few hundred rows), where
OpenBLAS's worker threads only add latency, and on a busy machine much of it: measured on
the 2-core development machine with two other jobs running, one Cholesky solve of a 40x40
system with 30 right-hand sides took 0.15 ms with one thread and 3 to 16 ms with OpenBLAS's
default two. Every chem_apc node calls :func:`limit_blas_threads` at start; call it in your
own process too (a script that runs a controller in a loop) unless you need threaded BLAS
for something large. It acts on every BLAS library loaded so far (NumPy and SciPy each
bring one), through threadpoolctl.
"""

from __future__ import annotations

import os

from threadpoolctl import threadpool_limits

from chem_apc.errors import ConfigError

BLAS_THREADS_ENV = "CHEM_APC_BLAS_THREADS"
"""Threads per BLAS library for :func:`limit_blas_threads` (default 1; 0 = leave as is)."""

_LIMITS: list = []  # (kept alive: threadpoolctl restores the old limits when collected)


def blas_threads_from_env() -> int:
    """``$CHEM_APC_BLAS_THREADS`` as a count (1 when unset).

    Raises:
        ConfigError: if it is not a whole number >= 0.
    """
    text = os.environ.get(BLAS_THREADS_ENV, "1").strip()
    if not text.isdigit():
        raise ConfigError(
            f"{BLAS_THREADS_ENV}={text!r}: give a whole number of BLAS threads >= 1, or 0 to "
            "leave BLAS as it is"
        )
    return int(text)


def limit_blas_threads(threads: int | None = None) -> int:
    """Limit every loaded BLAS library to ``threads`` threads for the rest of the process
    (default: :func:`blas_threads_from_env`; 0 leaves them as they are). Returns the limit
    applied (0 for none). Libraries loaded later (a solver's own BLAS) keep their default."""
    count = blas_threads_from_env() if threads is None else int(threads)
    if count < 0:
        raise ConfigError(f"BLAS threads must be >= 0, got {count}")
    if count:
        import numpy  # noqa: F401 - load NumPy's and SciPy's BLAS before limiting them
        import scipy.linalg  # noqa: F401

        _LIMITS.append(threadpool_limits(limits=count, user_api="blas"))
    return count
