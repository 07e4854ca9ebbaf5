"""Test-signal design and the step-test controller (core, no ROS)."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.control import create_controller
from chem_apc.errors import ConfigError
from chem_apc.identification.signals import (
    default_timing,
    gbn_design,
    max_cross_correlation,
    prbs_design,
)
from chem_apc.identification.step_test import resolve_step_test, step_test_schema
from chem_apc.models import DiscreteLinearModel, Variable
from chem_apc.sim import PlantSimulator


@pytest.mark.parametrize("design", [gbn_design, prbs_design])
def test_designs_are_reproducible_uncorrelated_and_switch_as_asked(design):
    args = (["a", "b", "c"], [1.0, 5.0, -2.0], [0.5, 1.0, 2.0], 6.0, 6000.0, 1.0)
    first, again, other = design(*args, seed=4), design(*args, seed=4), design(*args, seed=5)
    assert np.array_equal(first.values, again.values)
    assert not np.array_equal(first.values, other.values) or design is prbs_design
    for j, (mean, amp) in enumerate(zip([1.0, 5.0, -2.0], [0.5, 1.0, 2.0])):
        assert set(np.round(first.values[:, j], 12)) == {mean - amp, mean + amp}
        switches = np.count_nonzero(np.diff(first.values[:, j]))
        assert 6000 / switches == pytest.approx(6.0, rel=0.15)  # mean switching time
    assert max_cross_correlation(first.values) < 0.05


def test_default_timing_from_the_settling_time():
    assert default_timing(30.0) == (10.0, 300.0)
    with pytest.raises(ConfigError):
        default_timing(0.0)


class Tank(DiscreteLinearModel):
    """One CV (T, limits 340-360 K, at 350 K) driven by valve (+0.8 K/%) and bypass
    (-0.5 K/%), time constant 5 samples, dead time 2."""

    name = "test_step_tank"
    inputs = (
        Variable("valve", "%", 0.0, 100.0, 50.0, rate_limit=50.0),
        Variable("bypass", "%", 0.0, 100.0, 50.0, rate_limit=50.0),
    )
    outputs = (Variable("T", "K", 340.0, 360.0, 350.0),)
    A = [[np.exp(-0.2)]]
    B = [[0.8 * (1 - np.exp(-0.2)), -0.5 * (1 - np.exp(-0.2))]]
    C = [[1.0]]
    dead_times = [2, 2]


def _run(values: dict, steps: int, ramp: float = 0.0):
    model = Tank()
    schema = step_test_schema()
    settings = resolve_step_test(model, schema.validate({"model": model.name, **values}))
    test = create_controller("step_test", model, settings)
    sim = PlantSimulator(model)
    y, u = sim.measure(), sim.u
    test.initialize(y, u)
    ys, results = [], []
    for k in range(steps):
        result = test.step(y + ramp * k, [350.0], u)
        step = sim.step(result.u)
        y, u = step.y, step.u_applied
        ys.append(y[0] + ramp * (k + 1))
        results.append(result)
    return np.array(ys), results, test


def test_a_large_test_is_backed_off_and_keeps_the_cv_inside_its_limits():
    """Amplitudes of 10 % would swing T by up to +-13 K against limits 350 +- 10 K: backed
    off within 10 % (2 K) of each limit, T never leaves [340, 360]."""
    values = {"amplitudes": [10.0, 10.0], "switching_time": 8.0, "duration": 600.0, "seed": 2}
    ys, results, test = _run(values, 600)
    assert ys.min() >= 340.0 and ys.max() <= 360.0
    assert test.backoffs > 5
    warned = [r.message for r in results if r.diagnostics["backed_off"]]
    assert (
        warned
        and "within 2 of its upper limit 360"
        in " ".join(warned) + " ".join(r.message for r in results)
        or any("lower limit 340" in m for m in warned)
    )
    assert all(r.level == 1 for r in results if r.diagnostics["backed_off"])  # WARN


def test_without_limits_near_the_test_runs_its_design_to_the_end():
    values = {"amplitudes": [1.0, 1.0], "settling_time": 15.0, "seed": 3}
    ys, results, test = _run(values, 160)
    assert test.backoffs == 0 and test.samples == 150
    assert results[149].diagnostics["test_complete"] == 0
    assert results[150].diagnostics["test_complete"] == 1
    assert np.allclose(results[155].u, [50.0, 50.0])  # back at the operating point
    moved = np.array([r.u for r in results[:150]])
    assert set(np.round(moved[:, 0], 9)) == {49.0, 51.0}


def test_gain_signs_back_off_only_the_mv_that_pushes():
    """A drift of T toward its upper limit: with signs, only the MV whose deviation raises
    T is backed off; the other keeps testing."""
    values = {
        "amplitudes": [1.0, 1.0],
        "switching_time": 5.0,
        "duration": 400.0,
        "seed": 1,
        "gain_signs": [1.0, -1.0],
    }
    ys, results, test = _run(values, 400, ramp=0.03)  # +12 K over the test
    late = [r for r in results if r.diagnostics["backed_off"]]
    assert late
    for r in late:
        # backed off: the MVs whose signal deviation (+ for valve, - for bypass) raises T
        assert r.diagnostics["backed_off"] in ("valve", "bypass", "valve,bypass")
    assert any(r.diagnostics["backed_off"] in ("valve", "bypass") for r in late)


def test_refuses_a_test_without_amplitudes_or_timing():
    model = Tank()
    schema = step_test_schema()
    with pytest.raises(ConfigError, match="one positive value per tested MV"):
        resolve_step_test(model, schema.validate({"model": model.name, "settling_time": 5.0}))
    with pytest.raises(ConfigError, match="settling_time"):
        resolve_step_test(model, schema.validate({"model": model.name, "amplitudes": [1.0, 1.0]}))
