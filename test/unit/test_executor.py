"""One executor for many solves: in-process, local process pool and a local Ray instance
started here give the same results, for plain tasks and for whole studies."""

from __future__ import annotations

import math
import sys
import time

import numpy as np
import pytest

from chem_apc.errors import ConfigError
from chem_apc.optimization.executor import (
    InProcessExecutor,
    PoolExecutor,
    RayExecutor,
    chunks,
    make_executor,
)
from chem_apc.studies.exact_front import exact_front
from chem_apc.studies.problem import ModelSpec, ProblemSpec
from chem_apc.studies.sweep import SweepSpec, run_sweep


def slow_square(x: float) -> float:
    """Later items finish first, so the executor must restore the order."""
    time.sleep(0.02 * (5 - x % 5))
    return x * x


def fails_on_three(x: int) -> int:
    if x == 3:
        raise ValueError("item three is bad")
    return x


@pytest.fixture(scope="module")
def executors():
    """In-process, a 2-process pool and a local 2-CPU Ray instance, started once.

    This test module is not importable on Ray's workers (pytest puts test/unit on the
    path of this process only), so its task functions travel by value.
    """
    from ray import cloudpickle

    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    started = [InProcessExecutor(), PoolExecutor(2), RayExecutor("local", 2)]
    yield {e.name: e for e in started}
    for e in started:
        e.close()


def test_chunks_are_contiguous_and_cover_everything():
    items = list(range(11))
    parts = chunks(items, 3)
    assert [len(p) for p in parts] == [4, 4, 3]
    assert [x for p in parts for x in p] == items
    assert chunks(items[:2], 5) == [[0], [1]]
    assert chunks([], 3) == []


def test_make_executor_refuses_an_unknown_kind():
    with pytest.raises(ConfigError, match="'cluster' is not known"):
        make_executor("cluster")
    with pytest.raises(ConfigError, match="workers"):
        PoolExecutor(0)
    assert make_executor(None).name == "inprocess"


def test_results_keep_the_items_order(executors):
    items = list(range(10))
    for ex in executors.values():
        assert ex.map(slow_square, items, progress=f"{ex.name}") == [x * x for x in items]
    assert executors["ray"].workers == 2 and executors["pool"].workers == 2


def test_a_failed_item_is_named(executors):
    for ex in executors.values():
        with pytest.raises(ValueError, match="item three is bad") as info:
            ex.map(fails_on_three, list(range(6)))
        assert f"item 3 of a map on the '{ex.name}' executor" in "".join(info.value.__notes__)


def test_the_same_sweep_gives_the_same_table_on_every_executor(executors):
    spec = SweepSpec(ModelSpec.of("cstr_rto"), "feed_price", tuple(np.linspace(40, 70, 13)))
    tables = {name: run_sweep(spec, ex).rows for name, ex in executors.items()}
    reference = tables["inprocess"]
    for name, rows in tables.items():
        assert len(rows) == len(reference)
        for a, b in zip(rows, reference):
            assert a["status"] == b["status"] == "optimal", name
            assert a["active"] == b["active"], name
            for key in ("profit", "T", "F", "C_A", "conversion"):
                assert math.isclose(a[key], b[key], rel_tol=1e-7, abs_tol=1e-7), (name, key)


def test_the_same_exact_front_on_every_executor(executors):
    spec = ProblemSpec(ModelSpec.of("yield_energy"), ("productivity", "operating_cost"))
    fronts = {name: exact_front(spec, 41, ex) for name, ex in executors.items()}
    reference = fronts["inprocess"]
    for name, front in fronts.items():
        assert front.F.shape == reference.F.shape, name
        np.testing.assert_allclose(front.F, reference.F, rtol=1e-7, atol=1e-9, err_msg=name)
        np.testing.assert_allclose(front.U, reference.U, rtol=1e-5, atol=1e-5, err_msg=name)
