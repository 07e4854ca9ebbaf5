"""chem_apc.blas: one BLAS thread per library by default, the environment's override, a
clear error for a bad value."""

from __future__ import annotations

import pytest
from threadpoolctl import threadpool_info

from chem_apc.blas import BLAS_THREADS_ENV, blas_threads_from_env, limit_blas_threads
from chem_apc.errors import ConfigError


def _blas_threads() -> set[int]:
    return {info["num_threads"] for info in threadpool_info() if info["user_api"] == "blas"}


def test_limit_sets_every_loaded_blas_to_the_count(monkeypatch):
    monkeypatch.delenv(BLAS_THREADS_ENV, raising=False)
    assert limit_blas_threads() == 1
    assert _blas_threads() == {1}  # NumPy's and SciPy's OpenBLAS alike
    assert len([i for i in threadpool_info() if i["user_api"] == "blas"]) >= 2


def test_zero_leaves_blas_as_it_is(monkeypatch):
    limit_blas_threads(1)
    monkeypatch.setenv(BLAS_THREADS_ENV, "0")
    assert limit_blas_threads() == 0
    assert _blas_threads() == {1}


@pytest.mark.parametrize("text", ["two", "-1", "1.5", ""])
def test_a_bad_value_names_the_variable(monkeypatch, text):
    monkeypatch.setenv(BLAS_THREADS_ENV, text)
    with pytest.raises(ConfigError, match=BLAS_THREADS_ENV):
        blas_threads_from_env()
