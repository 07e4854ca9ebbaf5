"""Nonlinear MPC of the chapter's CSTR (section 3.5) in closed loop with the plant simulator.

The controller sees only the noisy measurements; the best reachable steady state after the
inlet-concentration step is computed here again from the balances (root-finding along the
active duty limit), not taken from the controller.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from chem_apc.control.config import resolve_settings
from chem_apc.control.nmpc import NonlinearMPC
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

NOISE = (0.05, 0.5)  # the chapter's noise std of C [kmol/m3] and T [K]
CV_WEIGHTS = [1.0, 78.125]  # of (C/20)^2, (T/250)^2: the chapter's raw diag(10, 5)/4000
MOVE_WEIGHTS = [0.01, 0.25]  # of (dF/0.18)^2, (dQ/1e4)^2
BASE = {
    "model": "nonlinear_cstr",
    "controller": "nonlinear",
    "prediction_horizon": 20,
    "control_horizon": 10,
    "estimated_disturbances": ["C_in"],
    "setpoints": [5.0, 360.0],
    "cv_weights": CV_WEIGHTS,
    "move_weights": MOVE_WEIGHTS,
    "process_noise": list(NOISE),
    "measurement_noise": list(NOISE),
    "disturbance_noise": [0.3],
}
DIST_STEP = 40  # dt = 0.5 min: C_in 10 -> 12 at t = 20 min


def best_reachable(c_in: float) -> tuple[float, float]:
    """Best reachable (C, T) for weights CV_WEIGHTS at Q = -5000 kJ/min, from the balances."""
    k = lambda T: 1.0e10 * np.exp(-75000.0 / (8.314 * T))  # noqa: E731

    def duty(C, T):
        F = k(T) * C / (c_in - C)
        return -4180.0 * (F * (300.0 - T) + 50000.0 * k(T) * C / 4180.0)

    def c_at(T):
        return brentq(lambda C: duty(C, T) + 5000.0, 5.0, 9.0, xtol=1e-12)

    def cost(T):
        return CV_WEIGHTS[0] * ((c_at(T) - 5.0) / 20) ** 2 + CV_WEIGHTS[1] * ((T - 360) / 250) ** 2

    T = minimize_scalar(cost, bounds=(355.0, 365.0), method="bounded", options={"xatol": 1e-9}).x
    return c_at(T), T


@pytest.fixture(scope="module")
def model():
    return create_model("nonlinear_cstr")


def settings(model, **changes):
    return resolve_settings(model, {**BASE, **changes})


def run_loop(model, s, steps, dist_time, meas_std, proc_std, seed):
    """Closed loop from C=2, T=350, u=(0.1, 0); C_in 10 -> 12 at ``dist_time`` [min]."""
    mpc = NonlinearMPC(model, s)
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "C_in", "time": dist_time, "kind": "step", "value": 12.0}]
    )
    sim = PlantSimulator(
        model,
        x0=[2.0, 350.0],
        u0=[0.1, 0.0],
        measurement_noise_std=meas_std,
        process_noise_std=proc_std,
        schedule=schedule,
        seed=seed,
    )
    u = np.array([0.1, 0.0])
    y = sim.measure()
    mpc.initialize(y, u)
    xs, us, results = [sim.x.copy()], [u], []
    for _ in range(steps):
        r = mpc.step(y, s.setpoints, u)
        u = r.u
        step = sim.step(u)
        y = step.y
        xs.append(step.x)
        us.append(u)
        results.append(r)
    return {
        "x": np.array(xs),
        "u": np.array(us),
        "results": results,
        "settings": s,
        "mpc": mpc,
        "d_hat": np.array([r.d_hat[0] for r in results]),
    }


@pytest.fixture(scope="module")
def closed_loop(model):
    """The chapter scenario: 75 min, C_in step at 20 min, the chapter's noise on the state
    (process noise) and the same again on the sensors; seeded."""
    return run_loop(model, settings(model), 150, 20.0, NOISE, NOISE, seed=3)


@pytest.fixture(scope="module")
def quiet_loop(model):
    """Low sensor noise, no process noise, and longer phases (C_in step at 40 min), so that
    the settled values can be checked tightly."""
    s = settings(model, process_noise=[0.01, 0.1], measurement_noise=[0.005, 0.05])
    return run_loop(model, s, 240, 40.0, (0.005, 0.05), None, seed=0)


def test_quiet_loop_reaches_the_unstable_setpoint_then_the_best_reachable(quiet_loop):
    x, d_hat = quiet_loop["x"], quiet_loop["d_hat"]
    pre = x[70:81]  # 35 to 40 min
    assert np.all(np.abs(pre.mean(axis=0) - [5.0, 360.0]) < [0.05, 0.1])
    c_best, t_best = best_reachable(12.0)
    post = x[-40:]  # the last 20 min
    assert np.all(np.abs(post.mean(axis=0) - [c_best, t_best]) < [0.04, 0.1])
    assert abs(d_hat[-40:].mean() - 12.0) < 0.05 and abs(d_hat[60:80].mean() - 10.0) < 0.05
    assert x[:, 1].max() < 362.0
    results = quiet_loop["results"]
    assert all(r.target_reachable for r in results[40:80])
    assert not any(r.target_reachable for r in results[-80:])


def test_reaches_the_unstable_setpoint(closed_loop):
    x = closed_loop["x"]
    assert abs(x[20:41, 1].mean() - 360.0) < 0.5  # T from 10 to 20 min
    assert abs(x[34:41, 0].mean() - 5.0) < 0.4  # C still settling at 17 to 20 min


def test_settles_at_the_best_reachable_steady_state(closed_loop):
    c_best, t_best = best_reachable(12.0)
    assert c_best == pytest.approx(6.29, abs=0.01)
    x = closed_loop["x"][-40:]  # the last 20 minutes
    assert abs(x[:, 0].mean() - c_best) < 0.35  # the setpoint C = 5 is 1.29 away
    assert abs(x[:, 1].mean() - t_best) < 0.6
    late = closed_loop["results"][-40:]
    assert not any(r.target_reachable for r in late)
    assert all(r.level is DiagnosticLevel.WARN for r in late)
    assert np.mean([r.u[1] for r in late]) < -4000.0


def test_no_runaway_and_ekf_finds_the_inlet_concentration(closed_loop):
    assert closed_loop["x"][:, 1].max() < 370.0  # the chapter's controller reached 421-447 K
    d_hat = closed_loop["d_hat"]
    assert abs(d_hat[-40:].mean() - 12.0) < 0.3
    assert abs(d_hat[20:DIST_STEP].mean() - 10.0) < 0.4


def test_hard_limits_and_rates_hold_at_every_step(closed_loop):
    s, u = closed_loop["settings"], closed_loop["u"]
    assert np.all(u >= s.mv_lower - 1e-9) and np.all(u <= s.mv_upper + 1e-9)
    assert np.all(np.abs(np.diff(u, axis=0)) <= s.mv_rate_limits + 1e-7)
    for r in closed_loop["results"]:
        assert r.status is SolveStatus.OPTIMAL, r.message
        assert np.all(r.u_plan >= s.mv_lower - 1e-9) and np.all(r.u_plan <= s.mv_upper + 1e-9)


def test_result_is_filled(closed_loop):
    s, mpc = closed_loop["settings"], closed_loop["mpc"]
    r = closed_loop["results"][-1]
    assert r.u_plan.shape == (s.control_horizon, 2)
    assert r.y_pred.shape == (s.prediction_horizon + 1, 2)
    np.testing.assert_allclose(r.y_pred[0], r.x_hat)  # row 0: the current estimate
    assert r.x_hat.shape == (2,) and r.d_hat.shape == (1,)
    assert r.u_target.shape == (2,) and r.solver_status in (
        "Solve_Succeeded",
        "Solved_To_Acceptable_Level",
    )
    assert r.iterations > 0 and r.solve_time_s > 0 and np.isfinite(r.objective)
    assert r.soft_violation < 1e-6
    names = {n for res in closed_loop["results"] for n in res.active_constraints}
    assert {"Q:upper", "Q:lower"} <= names  # heat-up at +5000, then cooling at -5000
    assert mpc.solver is closed_loop["mpc"].problem.solver


def test_prints_nothing(model, capfd):
    s = settings(model)
    mpc = NonlinearMPC(model, s)
    mpc.initialize(np.array([2.0, 350.0]), np.array([0.1, 0.0]))
    for _ in range(3):
        mpc.step(np.array([2.0, 350.0]), s.setpoints, np.array([0.1, 0.0]))
    out, _ = capfd.readouterr()
    assert out == ""


def test_iteration_limit_falls_back_then_holds(model):
    s = settings(model, max_iterations=1)
    mpc = NonlinearMPC(model, s)
    u0 = np.array([0.1, 0.0])
    mpc.initialize(np.array([2.0, 350.0]), u0)
    got = [mpc.step(np.array([2.0, 350.0]), s.setpoints, u0) for _ in range(4)]
    assert [r.status for r in got] == [SolveStatus.FALLBACK_SHIFTED] * 2 + [
        SolveStatus.FALLBACK_HOLD
    ] * 2
    assert [r.level for r in got] == [DiagnosticLevel.WARN] * 2 + [DiagnosticLevel.ERROR] * 2
    assert [r.consecutive_failures for r in got] == [1, 2, 3, 4]
    assert all(r.solver_status == "Maximum_Iterations_Exceeded" for r in got)
    for r in got:
        np.testing.assert_allclose(r.u, u0)


def test_infeasible_limits_shift_the_previous_plan_then_recover(model):
    s = settings(model)
    mpc = NonlinearMPC(model, s)
    y, u = np.array([5.0, 360.0]), np.array([0.131, 105.0])
    mpc.initialize(y, u)
    good = mpc.step(y, s.setpoints, u)
    assert good.status is SolveStatus.OPTIMAL
    # F must jump above 0.19 while moving at most 0.001 per interval: no feasible plan
    bad = settings(model, mv_lower=[0.19, -5000.0], mv_rate_limits=[0.001, 10000.0])
    mpc.update_settings(bad)
    r = mpc.step(y, s.setpoints, good.u)
    assert r.status is SolveStatus.FALLBACK_SHIFTED and r.level is DiagnosticLevel.WARN
    np.testing.assert_allclose(r.u, np.clip(good.u_plan[1], bad.mv_lower, bad.mv_upper))
    mpc.update_settings(s)
    back = mpc.step(y, s.setpoints, r.u)
    assert back.status is SolveStatus.OPTIMAL and back.consecutive_failures == 0


@pytest.mark.parametrize("bad", ["y", "setpoint"])
def test_bad_input_is_refused_holding_the_move(model, bad):
    s = settings(model)
    mpc = NonlinearMPC(model, s)
    y, u = np.array([5.0, 360.0]), np.array([0.131, 105.0])
    mpc.initialize(y, u)
    with pytest.raises(ConfigError, match="'y' needs 2 values"):  # a wiring error
        mpc.step(np.array([5.0]), s.setpoints, u)
    yy = {"y": np.array([np.nan, 360.0])}.get(bad, y)
    sp = np.array([5.0, np.inf]) if bad == "setpoint" else s.setpoints
    r = mpc.step(yy, sp, u)
    assert r.status is SolveStatus.NOT_SOLVED and r.level is DiagnosticLevel.WARN
    np.testing.assert_allclose(r.u, u)
    assert np.all(np.isfinite(r.x_hat))
    assert mpc.step(y, s.setpoints, u).status is SolveStatus.OPTIMAL


def test_update_settings_changes_weights_without_rebuild(model):
    s = settings(model)
    mpc = NonlinearMPC(model, s)
    solver = mpc.solver
    y, u = np.array([2.0, 350.0]), np.array([0.1, 0.0])
    mpc.initialize(y, u)
    free = mpc.step(y, s.setpoints, u)
    mpc.update_settings(settings(model, move_weights=[0.01, 250.0]))
    mpc.initialize(y, u)
    heavy = mpc.step(y, s.setpoints, u)
    assert mpc.solver is solver
    assert abs(heavy.u[1] - u[1]) < 0.5 * abs(free.u[1] - u[1])
    with pytest.raises(ConfigError, match="structural"):
        mpc.update_settings(settings(model, prediction_horizon=10))


def test_soft_limit_violation_is_reported(model):
    s = settings(model, cv_upper=[20.0, 352.0])  # 8 K below T: not reachable in one step
    mpc = NonlinearMPC(model, s)
    y, u = np.array([5.0, 360.0]), np.array([0.131, 105.0])
    mpc.initialize(y, u)
    r = mpc.step(y, s.setpoints, u)
    assert r.status is SolveStatus.OPTIMAL
    assert "T:upper" in r.active_constraints
    assert r.soft_violation > 0
    assert r.y_target[1] == pytest.approx(352.0, abs=1e-3) and not r.target_reachable


def test_setpoint_preview_moves_before_the_step(model):
    y, u = np.array([5.0, 360.0]), np.array([0.131, 104.8])
    traj = np.tile([5.0, 360.0], (20, 1))
    traj[10:, 1] = 365.0
    moves = {}
    for preview in (False, True):
        s = settings(model, setpoint_preview=preview)
        mpc = NonlinearMPC(model, s)
        mpc.initialize(y, u)
        r = mpc.step(y, s.setpoints, u, setpoint_trajectory=traj)
        moves[preview] = r.u[1] - u[1]
        assert r.status is SolveStatus.OPTIMAL
    assert abs(moves[False]) < 1.0  # at steady state: nothing to do without preview
    assert moves[True] > 100.0  # heats ahead of the step at 5 min


def test_discrete_model_with_output_bias_is_offset_free():
    model = create_model("distillation_column")
    s = resolve_settings(
        model,
        {
            "model": "distillation_column",
            "controller": "nonlinear",
            "setpoints": [1.0, -1.0],
            "measurement_noise": [0.01, 0.01],
        },
    )
    mpc = NonlinearMPC(model, s)
    sim = PlantSimulator(model, d0=[0.3, -0.2], measurement_noise_std=0.01, seed=1)
    u = np.zeros(2)
    y = sim.measure()
    for _ in range(60):
        r = mpc.step(y, s.setpoints, u)
        u = r.u
        y = sim.step(u).y
    np.testing.assert_allclose(sim.x, [1.0, -1.0], atol=0.05)


@pytest.mark.parametrize("estimator", ["none", "bias"])
def test_other_estimators_run(model, estimator):
    s = settings(model, estimator=estimator)
    mpc = NonlinearMPC(model, s)
    y, u = np.array([5.0, 360.0]), np.array([0.131, 104.8])
    r = mpc.step(y, s.setpoints, u)  # no initialize: the first step starts from y
    assert r.status is SolveStatus.OPTIMAL and r.target_reachable
    np.testing.assert_allclose(r.x_hat, y)
    assert abs(r.u[1] - u[1]) < 20.0  # at the steady state: (almost) nothing to do


# ---------------------------------------------------------------------- solver settings
def test_solver_choice_and_options_come_from_the_settings(model):
    default = NonlinearMPC(model, settings(model))
    assert default.solver.name == "rti_condensed/daqp" and default.substeps == 2
    s = settings(
        model, nlp_solver="ipopt", nlp_solver_options="{tol: 1.0e-10}", integrator_substeps=4
    )
    assert s.nlp_solver_options == {"tol": 1.0e-10}
    # an empty qp_solver is each solver's own: rti on the sparse QP gets HPIPM, not DAQP
    assert settings(model).qp_solver == "daqp"
    assert settings(model, nlp_solver="rti").qp_solver == "hpipm"
    assert settings(model, nlp_solver="rti", qp_solver="qpoases").qp_solver == "qpoases"
    mpc = NonlinearMPC(model, s)
    assert mpc.solver.name == "ipopt" and mpc.substeps == 4
    y, u = np.array([5.0, 360.0]), np.array([0.131, 105.0])
    mpc.initialize(y, u)
    r = mpc.step(y, s.setpoints, u)
    assert r.status is SolveStatus.OPTIMAL and r.solver_status == "Solve_Succeeded"


def test_bad_solver_settings_are_refused(model):
    from chem_apc.errors import SolverError

    with pytest.raises(ConfigError, match="nlp_solver_options"):
        settings(model, nlp_solver_options="[1, 2]")
    with pytest.raises(ConfigError, match="nlp_solver"):
        settings(model, nlp_solver="acados")
    with pytest.raises(SolverError, match="No such IPOPT option"):
        NonlinearMPC(model, settings(model, nlp_solver="ipopt", nlp_solver_options="{bad: 1}"))


@pytest.mark.parametrize(
    "nlp_solver, qp_solver", [("rti_condensed", "daqp"), ("rti", "hpipm"), ("ipopt", "daqp")]
)
def test_single_cv_without_soft_state_bounds_builds_and_agrees_across_solvers(
    nlp_solver, qp_solver
):
    # One CV and no soft state limits once failed to build (a 1x0 slack slice).
    from chem_apc.control import controller_from_config
    from chem_apc.models import create_model

    model = create_model("rl_cstr")
    config = {
        "model": "rl_cstr",
        "controller": "nonlinear",
        "nlp_solver": nlp_solver,
        "qp_solver": qp_solver,
        "prediction_horizon": 10,
        "control_horizon": 5,
        "cv_names": ["C"],
        "setpoints": [5.0],
    }
    mpc = controller_from_config(model, config)
    y = model.evaluate_outputs(
        model.nominal_state(), model.nominal_input(), model.nominal_disturbance()
    )
    mpc.initialize(y, model.nominal_input())
    result = mpc.step(y, [5.0], model.nominal_input())
    assert result.success, result.message
    reference = controller_from_config(model, {**config, "nlp_solver": "ipopt"})
    reference.initialize(y, model.nominal_input())
    expected = reference.step(y, [5.0], model.nominal_input())
    scale = model.bounds("inputs")[1] - model.bounds("inputs")[0]
    np.testing.assert_allclose(result.u / scale, expected.u / scale, atol=1e-5)
