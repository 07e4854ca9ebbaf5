"""Steady-state detection on synthetic signals: steady, ramp, step, noisy, slow drift."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.errors import ConfigError
from chem_apc.optimization.ss_detection import SteadyStateDetector, SteadyStateSettings

N, SIGMA = 300, 0.1


def _flags(signal, floor=SIGMA**2, drift=0.1, **settings):
    det = SteadyStateDetector([floor], [drift], SteadyStateSettings(**settings))
    return np.array([det.update([v]).steady for v in signal]), det


@pytest.fixture
def rng():
    return np.random.default_rng(7)


def test_noisy_constant_is_steady_and_r_is_about_one(rng):
    flags, det = _flags(5.0 + SIGMA * rng.standard_normal(N))
    assert not flags[:29].any()  # not before a full window
    assert flags[60:].mean() > 0.97
    r = []
    det = SteadyStateDetector([1e-12], [1.0])
    for v in 5.0 + SIGMA * rng.standard_normal(5000):
        r.append(det.update([v]).ratio[0])
    assert np.mean(r[200:]) == pytest.approx(1.0, abs=0.1)  # the statistic's expectation


def test_noise_free_constant_is_steady():
    flags, _ = _flags(np.full(N, 5.0))
    assert flags[35:].all()


def test_ramp_is_never_steady(rng):
    flags, _ = _flags(5.0 + 0.02 * np.arange(N) + SIGMA * rng.standard_normal(N))
    assert not flags.any()


def test_step_is_transient_then_steady_again(rng):
    signal = np.where(np.arange(N) < 150, 5.0, 6.0) + SIGMA * rng.standard_normal(N)
    flags, _ = _flags(signal)
    assert flags[120:150].all()
    assert not flags[151:175].any()
    assert flags[260:].all()


def test_slow_drift_under_noise_is_caught_by_the_slope_test(rng):
    """0.002 per sample is 1/50 of the noise per sample: invisible to the ratio test,
    but 0.2 over a 100-sample window, twice max_drift."""
    signal = 5.0 + 0.002 * np.arange(600) + SIGMA * rng.standard_normal(600)
    ratio_only, _ = _flags(signal, window=100, use_slope=False)
    both, _ = _flags(signal, window=100)
    assert ratio_only[150:].mean() > 0.8
    assert both[150:].mean() < 0.05
    flat, _ = _flags(5.0 + SIGMA * rng.standard_normal(600), window=100)
    assert flat[150:].mean() > 0.95


def test_bad_input_and_settings():
    det = SteadyStateDetector([0.01, 0.01], [0.1, 0.1])
    status = det.update([np.nan, 1.0])
    assert not status.steady and "non-finite" in status.reason
    with pytest.raises(ConfigError, match="expected 2"):
        det.update([1.0])
    with pytest.raises(ConfigError, match="r_steady"):
        SteadyStateSettings(r_steady=3.0, r_transient=2.0)
    with pytest.raises(ConfigError, match="lambda1"):
        SteadyStateSettings(lambda1=0.0)
    with pytest.raises(ConfigError, match="> 0"):
        SteadyStateDetector([0.0], [0.1])
