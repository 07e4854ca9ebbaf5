"""Measured disturbances as feedforward in the nonlinear MPC (issue 12, point 7).

The chapter's CSTR held at its open-loop-unstable point (C = 5 kmol/m3, T = 360 K); the
feed temperature T_in steps 300 -> 305 K. The same controller, once with T_in measured
(feedforward; the EKF estimates only C_in) and once with T_in estimated by the EKF
(feedback only), on the same seeded plant. The steady state the feedforward target jumps
to is computed here again from the balances, not taken from the controller.
"""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.control.config import resolve_settings
from chem_apc.control.nmpc import NonlinearMPC
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.estimation.ekf import ExtendedKalmanFilter
from chem_apc.models import create_model
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

NOISE = (0.005, 0.05)  # a tenth of the chapter's noise std of C [kmol/m3] and T [K]
BASE = {
    "model": "nonlinear_cstr",
    "controller": "nonlinear",
    "prediction_horizon": 20,
    "control_horizon": 10,
    "setpoints": [5.0, 360.0],
    "cv_weights": [1.0, 78.125],
    "move_weights": [0.01, 0.25],
    "process_noise": list(NOISE),
    "measurement_noise": list(NOISE),
}
FEEDFORWARD = {
    "measured_disturbances": ["T_in"],
    "estimated_disturbances": ["C_in"],
    "disturbance_noise": [0.05],
}
FEEDBACK = {"estimated_disturbances": ["C_in", "T_in"], "disturbance_noise": [0.05, 1.0]}
OUTPUT_BIAS = {"estimated_disturbances": [], "disturbance_noise": [0.005, 0.05]}
STEP_AT = 10  # sample of the T_in step (dt = 0.5 min: t = 5 min)
STEPS = 70
T_IN_AFTER = 308.0


def duty_and_flow(c_in: float, t_in: float, C: float = 5.0, T: float = 360.0):
    """(F, Q) that hold the CSTR at (C, T), from its two balances (V = 1 m3)."""
    k = 1.0e10 * np.exp(-75000.0 / (8.314 * T))
    F = k * C / (c_in - C)  # 0 = F (C_in - C) - k C
    Q = -4180.0 * F * (t_in - T) - 50000.0 * k * C  # 0 = rho cp F (T_in - T) + (-dH) k C + Q
    return F, Q


@pytest.fixture(scope="module")
def model():
    return create_model("nonlinear_cstr")


def run_loop(model, extra: dict, seed: int = 3) -> dict:
    """Closed loop from the steady state; T_in 300 -> 305 K at sample STEP_AT. The plant's
    measured T_in goes to the controller only when the settings name it."""
    mpc = NonlinearMPC(model, resolve_settings(model, {**BASE, **extra}))
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "T_in", "time": STEP_AT * 0.5, "kind": "step", "value": T_IN_AFTER}]
    )
    F0, Q0 = duty_and_flow(10.0, 300.0)
    sim = PlantSimulator(
        model,
        x0=[5.0, 360.0],
        u0=[F0, Q0],
        measurement_noise_std=NOISE,
        schedule=schedule,
        seed=seed,
    )
    measured = [model.index("disturbances", n) for n in mpc.settings.measured_disturbances]
    u, y = sim.u.copy(), sim.measure()
    mpc.initialize(y, u, disturbances=sim.disturbances()[measured] if measured else None)
    xs, us, results = [], [], []
    for _ in range(STEPS):
        d = sim.disturbances()[measured] if measured else None  # in force over the interval
        result = mpc.step(y, [5.0, 360.0], u, disturbances=d)
        u = result.u
        y = sim.step(u).y
        xs.append(sim.x.copy())
        us.append(u.copy())
        results.append(result)
    return {"x": np.array(xs), "u": np.array(us), "results": results, "mpc": mpc}


@pytest.fixture(scope="module")
def loops(model):
    return {
        "feedforward": run_loop(model, FEEDFORWARD),
        "feedback": run_loop(model, FEEDBACK),
        "output bias": run_loop(model, OUTPUT_BIAS),
    }


def deviation(loop):
    """|T - 360| of the true plant state after each step from the disturbance on [K]."""
    return np.abs(loop["x"][STEP_AT:, 1] - 360.0)


def test_feedforward_rejects_the_measured_step_faster(loops):
    iae = {k: 0.5 * deviation(v).sum() for k, v in loops.items()}  # K min
    peak = {k: deviation(v).max() for k, v in loops.items()}
    # seeds 1..5 gave IAE 0.83..1.30 against 2.18..2.61 (T_in estimated) and 21.4..21.6
    # K min (output bias); peaks 0.08..0.13 against 0.55..0.67 and 1.22..1.28 K
    for feedback in ("feedback", "output bias"):
        assert iae["feedforward"] < 0.7 * iae[feedback], iae
        assert peak["feedforward"] < 0.4 * peak[feedback], peak
    for loop in loops.values():
        assert all(r.status is SolveStatus.OPTIMAL for r in loop["results"])


def test_both_are_offset_free_at_the_end(loops):
    """Feedforward and feedback (T_in estimated) settle on both setpoints; the output-bias
    model is slow (an integrating bias on each output): 30 min after the step its T is
    still returning, less than half its peak deviation off."""
    for name in ("feedforward", "feedback"):
        end = loops[name]["x"][-15:]
        assert abs(end[:, 0].mean() - 5.0) < 0.05, name
        assert abs(end[:, 1].mean() - 360.0) < 0.2, name
    slow = loops["output bias"]
    assert abs(slow["x"][-5:, 1].mean() - 360.0) < 0.5 * deviation(slow).max()


def test_the_feedforward_move_comes_at_the_step_sample(loops):
    """At the sample the step is measured, the plant's T has not yet moved: feedback cannot
    know of it, feedforward cuts the duty at once."""
    before = {k: v["u"][STEP_AT - 1, 1] for k, v in loops.items()}
    at = {k: v["u"][STEP_AT, 1] for k, v in loops.items()}
    Q_new, Q_old = duty_and_flow(10.0, T_IN_AFTER)[1], duty_and_flow(10.0, 300.0)[1]
    cut = before["feedforward"] - at["feedforward"]
    assert cut > 0.05 * (Q_old - Q_new)  # the first of the moves towards the new duty
    assert abs(before["feedback"] - at["feedback"]) < 0.25 * cut


def test_the_target_jumps_to_the_balances_steady_state(loops):
    """The target at the step sample is a steady state of the balances at the new T_in,
    checked by hand: the C balance gives the C_in the target assumed, and with it the T
    balance closes at T_in = 308 K (not at 300 K)."""
    results = loops["feedforward"]["results"]
    now, before = results[STEP_AT], results[STEP_AT - 1]
    assert now.target_reachable
    (C, T), (F, Q) = now.y_target, now.u_target
    np.testing.assert_allclose([C, T], [5.0, 360.0], atol=0.01)
    k = 1.0e10 * np.exp(-75000.0 / (8.314 * T))
    c_in = C + k * C / F  # 0 = F (C_in - C) - k C
    assert abs(c_in - 10.0) < 0.3
    heat = lambda t_in: 4180.0 * F * (t_in - T) + 50000.0 * k * C + Q  # noqa: E731
    assert abs(heat(T_IN_AFTER)) < 1e-3 * 4180.0  # closes within 1e-3 K/min
    assert abs(heat(300.0)) > 4180.0 * F * 7.0
    assert before.u_target[1] - Q > 0.8 * 4180.0 * F * (T_IN_AFTER - 300.0)


def test_the_ekf_estimates_only_the_unmeasured_disturbance(loops):
    mpc = loops["feedforward"]["mpc"]
    assert mpc.estimator.dist.names == ("C_in",)
    assert mpc.measured_disturbances[0] == T_IN_AFTER
    d = mpc.disturbance_vector()
    assert d[mpc.model.index("disturbances", "T_in")] == T_IN_AFTER
    p, *_ = mpc.last_problem
    d_block = p[mpc.problem.p.slices["d"]]
    assert d_block[1] == T_IN_AFTER  # the prediction holds the measured value
    assert abs(d_block[0] - 10.0) < 0.3  # C_in: the estimate


@pytest.mark.parametrize("told", [True, False])
def test_the_ekf_predicts_the_measured_step(model, told):
    """Noise-free plant, T_in 300 -> 308 K: an EKF told T_in (previous sample's value over
    the interval) predicts every measurement to the integrator's accuracy; one not told
    is off by about F/V x 8 K x 0.5 min = 0.5 K at the first sample after the step."""
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "T_in", "time": 2.5, "kind": "step", "value": T_IN_AFTER}]
    )
    u = np.array(duty_and_flow(10.0, 300.0))
    sim = PlantSimulator(model, x0=[5.0, 360.0], u0=u, schedule=schedule)
    measured = ["T_in"] if told else []
    ekf = ExtendedKalmanFilter(
        model, 0.5, ["C_in"], [1e-4, 1e-3], [1e-4], [0.05, 0.5], measured_disturbances=measured
    )
    ekf.initialize(sim.measure(), u, d=sim.disturbances())
    worst = 0.0
    for _ in range(12):
        y = sim.step(u).y
        innovation = ekf.step(y, u, sim.disturbances())  # this sample's, in force from now
        worst = max(worst, abs(innovation[1]))
    if told:
        assert worst < 1e-3, worst
        assert ekf.disturbances()[1] == T_IN_AFTER
    else:
        assert worst > 0.3, worst
        assert ekf.disturbances()[1] == 300.0  # not measured: nominal


@pytest.fixture()
def ff_mpc(model):
    mpc = NonlinearMPC(model, resolve_settings(model, {**BASE, **FEEDFORWARD}))
    F0, Q0 = duty_and_flow(10.0, 300.0)
    mpc.initialize([5.0, 360.0], [F0, Q0], disturbances=[300.0])
    return mpc, np.array([F0, Q0])


@pytest.mark.parametrize("bad", [np.nan, np.inf, 1e300, -40.0])
def test_a_bad_disturbance_value_keeps_the_last_good_one(ff_mpc, bad):
    mpc, u = ff_mpc
    mpc.step([5.0, 360.0], [5.0, 360.0], u, disturbances=[303.0])
    result = mpc.step([5.0, 360.0], [5.0, 360.0], u, disturbances=[bad])
    assert result.status is SolveStatus.OPTIMAL
    assert result.level == DiagnosticLevel.WARN
    assert "T_in" in result.message and "last good value" in result.message
    assert mpc.measured_disturbances.tolist() == [303.0]
    assert mpc.last_problem[0][mpc.problem.p.slices["d"]][1] == 303.0
    good = mpc.step([5.0, 360.0], [5.0, 360.0], u, disturbances=[301.0])
    assert good.level == DiagnosticLevel.OK and mpc.measured_disturbances.tolist() == [301.0]


def test_no_new_value_keeps_the_last(ff_mpc):
    mpc, u = ff_mpc
    mpc.step([5.0, 360.0], [5.0, 360.0], u, disturbances=[302.0])
    result = mpc.step([5.0, 360.0], [5.0, 360.0], u)
    assert result.level == DiagnosticLevel.OK
    assert mpc.measured_disturbances.tolist() == [302.0]


def test_wrong_length_is_a_config_error(ff_mpc):
    mpc, u = ff_mpc
    with pytest.raises(ConfigError, match="disturbances"):
        mpc.step([5.0, 360.0], [5.0, 360.0], u, disturbances=[300.0, 10.0])
    with pytest.raises(ConfigError, match="disturbances"):
        mpc.initialize([5.0, 360.0], u, disturbances=[])


def test_a_name_in_both_lists_is_a_config_error(model):
    with pytest.raises(ConfigError, match="both"):
        resolve_settings(
            model, {**BASE, "measured_disturbances": ["T_in"], "estimated_disturbances": ["T_in"]}
        )
    with pytest.raises(ConfigError):
        resolve_settings(model, {**BASE, "measured_disturbances": ["T_feed"]})


def test_the_target_is_solved_again_only_beyond_the_tolerance(ff_mpc):
    mpc, u = ff_mpc
    y, sp = [5.0, 360.0], [5.0, 360.0]
    mpc.step(y, sp, u, disturbances=[300.0])
    solves = mpc.target_cache.solves
    scale = mpc.model.disturbances[1].scale
    small = 300.0 + 0.5 * mpc.settings.target_tolerance * scale
    mpc.step(y, sp, u, disturbances=[small])
    assert mpc.target_cache.solves == solves  # within the tolerance: the kept target
    mpc.step(y, sp, u, disturbances=[300.0 + 3.0 * mpc.settings.target_tolerance * scale])
    assert mpc.target_cache.solves == solves + 1
