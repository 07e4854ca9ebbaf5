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
    # max_drift 0.1 = 1 sigma: the 30-sample window cannot resolve it (MDD 3.2 sigma), the
    # detector lengthens its window to about 66 samples and is not steady before it
    window = det.update([5.0]).windows[0]
    assert 60 <= window <= 75 and not flags[: window - 1].any()
    assert flags[window + 20 :].mean() > 0.97
    r = []
    det = SteadyStateDetector([1e-12], [1.0], SteadyStateSettings(max_window=100))
    for v in 5.0 + SIGMA * rng.standard_normal(5000):
        r.append(det.update([v]).ratio[0])
    assert np.mean(r[200:]) == pytest.approx(1.0, abs=0.1)  # the statistic's expectation


def test_noise_free_constant_is_steady():
    flags, det = _flags(np.full(N, 5.0))
    window = det.update([5.0]).windows[0]  # the floor's sigma 0.1 sets it
    assert flags[window + 5 :].all()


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


# ------------------------------------------------------------------ stated power
def test_min_detectable_drift_is_the_slope_tests_power():
    """MDD = (t_c + z_power) sigma sqrt(12 / (n (n^2 - 1))) (window - 1); 2.45 sigma at
    |t| > 4 over 30 samples at 50 % power (the issue's figure), more at 90 %."""
    det = SteadyStateDetector([1e-4], [1.0], SteadyStateSettings(power=0.5))
    assert det.min_detectable_drift(1.0, 30)[()] == pytest.approx(2.4469, rel=1e-4)
    det = SteadyStateDetector([1e-4], [1.0])
    z = 1.2815516
    assert det.min_detectable_drift(1.0, 30)[()] == pytest.approx(
        (4 + z) * 29 * np.sqrt(12 / (30 * 899)), rel=1e-6
    )


def test_max_drift_means_what_it_says_the_window_lengthens_under_noise(rng):
    """A drift of 2 max_drift per window under noise that the 30-sample window cannot
    resolve (MDD 3.2 sigma > max_drift = 0.5 sigma): the old test called it steady, the
    lengthened window does not."""
    drift = 0.5 * SIGMA  # per 30-sample window
    signal = 5.0 + 2.0 * drift / 29 * np.arange(1500) + SIGMA * rng.standard_normal(1500)
    flags, det = _flags(signal, drift=drift)
    status = det.update([signal[-1]])
    assert status.windows[0] > 30 and status.min_detectable_drift[0] <= drift
    assert status.noise_sigma[0] == pytest.approx(SIGMA, rel=0.15)
    assert flags[300:].mean() < 0.05
    flat, _ = _flags(5.0 + SIGMA * rng.standard_normal(1500), drift=drift)
    assert flat[400:].mean() > 0.9


def test_noise_too_large_for_max_drift_is_undetermined_never_steady(rng):
    settings = SteadyStateSettings(max_window=100)
    flags, det = _flags(5.0 + SIGMA * rng.standard_normal(300), drift=0.01, **vars(settings))
    status = det.update([5.0])
    assert not flags.any() and status.undetermined[0] and not status.steady
    assert "undetermined" in status.reason and "max_window" in status.reason


@pytest.mark.parametrize("tau", [5, 100])
def test_first_order_responses_false_steady_below_5_percent(tau):
    """Known truth: 1 - exp(-k / tau) plus noise of 0 and 20 % of the step, 10 seeds each
    (the full grid, tau 5..100 and noise 0..20 %: benchmarks/bench_ss_detection.py)."""
    from benchmarks.bench_ss_detection import run_case

    false, delay = run_case(tau, (0.0, 0.2), seeds=10)
    assert false.max() < 0.05
    assert delay.max() <= 2.0


def test_the_rto_forgets_the_steady_history_when_its_targets_move():
    """A detector steady before a step calls the step's first samples steady; the RTO
    resets it when it moves the targets, and not when they stay."""
    from chem_apc.models.cstr_rto import CSTRRTO
    from chem_apc.optimization import RealTimeOptimizer, RTOSettings

    model = CSTRRTO()
    rto = RealTimeOptimizer(model, RTOSettings(target_names=("T", "F"), period_steps=50))
    u, d = np.array([370.0, 3.0]), model.nominal_disturbance()
    y = model.evaluate_outputs(model.solve_steady_state(u, d), u, d)
    for _ in range(40):
        rto.observe(y)
    assert rto.detector.samples == 40
    first = rto.execute(y, u, d)
    assert not first.held and first.targets != {"T": 370.0, "F": 3.0}
    assert rto.detector.samples == 0  # moved: history forgotten
    assert not rto.observe(y) and not rto.steady
    for _ in range(9):
        rto.observe(y)
    again = rto.execute(y, u, d)  # same optimum, same targets: nothing to forget
    assert again.targets == pytest.approx(first.targets, rel=1e-9)
    assert rto.detector.samples == 10
