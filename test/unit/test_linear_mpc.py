"""LinearMPC (OSQP) checked against independent computations: the step's QP rebuilt from
its definition by simulation and solved by Clarabel, the steady-state gain optimised by
SciPy, a linear program for the least soft-limit violation, and closed loops on the
plant simulator (offset, mismatch, hard limits, the chapter's scenario, the unstable CSTR).
"""

from __future__ import annotations

import numpy as np
import pytest
from reference_qp import solve_with_clarabel
from scipy.optimize import linprog, minimize

from chem_apc.control.config import resolve_settings
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.control.targets import SOFT_QUADRATIC
from chem_apc.errors import ConfigError
from chem_apc.models.base import LinearStateSpaceModel
from chem_apc.models.registry import create_model
from chem_apc.sim import PlantSimulator

COLUMN = create_model("distillation_column")
A_COL, B_COL = np.array(COLUMN.A), np.array(COLUMN.B)
CHAPTER_WEIGHTS = {"cv_weights": [16000.0, 12800.0], "move_weights": [16.0, 100.0]}


def column_mpc(**values) -> LinearMPC:
    return LinearMPC(COLUMN, resolve_settings(COLUMN, {"model": "distillation_column", **values}))


def closed_loop(mpc, sim, setpoint, n, u0=None):
    """Run ``n`` steps; returns outputs after each step, applied moves and results."""
    u = np.zeros(mpc.model.nu) if u0 is None else np.asarray(u0, float)
    y = sim.measure()
    mpc.initialize(y, u)
    ys, us, results = [], [], []
    for k in range(n):
        res = mpc.step(y, setpoint(k), u)
        u = res.u
        y = sim.step(u).y
        ys.append(y)
        us.append(u)
        results.append(res)
    return np.array(ys), np.array(us), results


# ---------------------------------------------------------------------- independent QP
def reference_step(mpc: LinearMPC, x: np.ndarray, u_prev: np.ndarray, res):
    """The step's QP from its definition, for a column MPC with estimator 'none'.

    Predictions come from simulating the model's own A, B (not the controller's
    matrices); the variables are the inputs U (not moves); Clarabel (interior point)
    solves it. Returns the input plan and the objective (with constants).
    """
    s, n_p, n_c = mpc.settings, mpc.np_, mpc.nc
    su = np.array([v.scale for v in COLUMN.inputs])
    sy = np.array([v.scale for v in COLUMN.outputs])

    def simulate(plan):
        xk, out = x.copy(), []
        for k in range(n_p):
            xk = A_COL @ xk + B_COL @ plan[min(k, n_c - 1)]
            out.append(xk)
        return np.concatenate(out)

    y_free = simulate(np.zeros((n_c, 2)))
    gain = np.column_stack(
        [simulate(np.eye(2 * n_c)[i].reshape(n_c, 2)) - y_free for i in range(2 * n_c)]
    )
    nw, ns = 2 * n_c, 2 * n_p
    m_s = gain * np.tile(su, n_c) / np.tile(sy, n_p)[:, None]  # scaled U -> scaled y
    f = (y_free - np.tile(res.y_target, n_p)) / np.tile(sy, n_p)
    wy = np.tile(s.cv_weights, n_p)
    diff = np.eye(nw) - np.eye(nw, k=-2)
    a = np.concatenate([u_prev / su, np.zeros(nw - 2)])
    wm = np.tile(s.move_weights, n_c)
    counts = np.concatenate([np.ones(n_c - 1), [n_p - n_c + 1]])
    wu = np.kron(counts, s.mv_weights)
    b = np.tile(res.u_target / su, n_c)
    hess = np.zeros((nw + ns, nw + ns))
    hess[:nw, :nw] = 2 * (m_s.T @ (wy[:, None] * m_s) + diff.T @ (wm[:, None] * diff) + np.diag(wu))
    grad = np.zeros(nw + ns)
    grad[:nw] = 2 * (m_s.T @ (wy * f) - diff.T @ (wm * a) - wu * b)
    rho = s.soft_limit_weight
    hess[nw:, nw:] = 2 * SOFT_QUADRATIC * rho * np.eye(ns)
    grad[nw:] = rho
    const = f @ (wy * f) + a @ (wm * a) + b @ (wu * b)
    eye_u = np.hstack([np.eye(nw), np.zeros((nw, ns))])
    d_u = np.hstack([diff, np.zeros((nw, ns))])
    rate = np.tile(s.mv_rate_limits / su, n_c)
    y0s = y_free / np.tile(sy, n_p)
    y_hi = np.tile(s.cv_upper / sy, n_p) - y0s
    y_lo = y0s - np.tile(s.cv_lower / sy, n_p)
    rows = [
        eye_u,
        -eye_u,
        d_u,
        -d_u,
        np.hstack([m_s, -np.eye(ns)]),
        np.hstack([-m_s, -np.eye(ns)]),
        np.hstack([np.zeros((ns, nw)), -np.eye(ns)]),
    ]
    rhs = [
        np.tile(s.mv_upper / su, n_c),
        -np.tile(s.mv_lower / su, n_c),
        rate + a,
        rate - a,
        y_hi,
        y_lo,
        np.zeros(ns),
    ]
    g, h = np.vstack(rows), np.concatenate(rhs)
    sol = solve_with_clarabel(hess, grad, g, h, 1e-10)
    w = np.array(sol.x)
    return w[:nw].reshape(n_c, 2) * su, sol.obj_val + const


def random_instance(rng, soft: bool) -> tuple[dict, np.ndarray, np.ndarray, np.ndarray]:
    lo = -rng.uniform(0.5, 2.0, 2) * [1.0, 2.5]
    hi = rng.uniform(0.5, 2.0, 2) * [1.0, 2.5]
    n_c = int(rng.integers(1, 6))
    n_p = n_c if rng.random() < 0.2 else int(rng.integers(6, 15))
    values = {
        "estimator": "none",
        "prediction_horizon": n_p,
        "control_horizon": n_c,
        "cv_weights": rng.uniform(10.0, 1000.0, 2).tolist(),
        "move_weights": rng.uniform(0.1, 10.0, 2).tolist(),
        "mv_weights": (rng.uniform(0, 1, 2) * (rng.random() < 0.5)).tolist(),
        "mv_lower": lo.tolist(),
        "mv_upper": hi.tolist(),
        "mv_rate_limits": rng.uniform(0.1, 0.6, 2).tolist(),
    }
    if soft:
        values.update(
            cv_upper=[1.0, 2.0],
            cv_lower=[-2.0, -1.0],
            soft_limit_weight=float(100 * max(values["cv_weights"])),
        )
    u_prev = rng.uniform(lo, hi)
    if rng.random() < 0.5:  # start next to a limit, so it binds
        u_prev[0] = hi[0] - 0.05 if rng.random() < 0.5 else lo[0] + 0.05
    x = rng.uniform(-3, 3, 2)
    setpoints = rng.uniform(-4, 4, 2)
    return values, x, u_prev, setpoints


@pytest.mark.parametrize("soft", [False, True], ids=["condensed", "sparse"])
def test_qp_matches_clarabel_on_random_instances(soft):
    rng = np.random.default_rng(11 if soft else 7)
    at_bound = at_rate = binding = 0
    worst = [0.0, 0.0]
    for _ in range(24):
        values, x, u_prev, setpoints = random_instance(rng, soft)
        mpc = column_mpc(max_iterations=50000, **values)  # accuracy, not speed, is tested
        mpc.initialize(x, u_prev)
        res = mpc.step(x, setpoints, u_prev)
        assert res.status is SolveStatus.OPTIMAL, res.message
        plan, objective = reference_step(mpc, x, u_prev, res)
        s = mpc.settings
        worst = [
            max(worst[0], np.abs((res.u - plan[0]) / [4.0, 10.0]).max()),
            max(worst[1], abs(res.objective - objective) / max(abs(objective), 1e-6)),
        ]
        np.testing.assert_allclose(res.u, plan[0], atol=1e-4 * 4)  # 1e-4 of the scale
        assert res.objective == pytest.approx(objective, rel=5e-4, abs=1e-8)
        violated = np.maximum(res.y_pred[1:] - s.cv_upper, s.cv_lower - res.y_pred[1:])
        binding += soft and bool(np.any(violated > 0))
        at_bound += np.any(np.isclose(plan[0], s.mv_upper) | np.isclose(plan[0], s.mv_lower))
        at_rate += np.any(np.isclose(np.abs(plan[0] - u_prev), s.mv_rate_limits))
    print(f"worst first-move error {worst[0]:.2e} of scale, objective {worst[1]:.2e} rel")
    assert at_bound >= 3 and at_rate >= 3, (at_bound, at_rate)
    assert binding >= 10 or not soft, binding


# ---------------------------------------------------------------------- hard and soft limits
def test_hard_limits_hold_in_closed_loop_with_noise():
    lo, hi, rate = np.array([-1.0, -3.0]), np.array([1.0, 3.0]), np.array([0.2, 0.5])
    mpc = column_mpc(
        mv_lower=lo.tolist(), mv_upper=hi.tolist(), mv_rate_limits=rate.tolist(), **CHAPTER_WEIGHTS
    )
    sim = PlantSimulator(COLUMN, process_noise_std=0.1, seed=3)
    steps = np.random.default_rng(4).uniform(-8, 8, (15, 2))
    u0 = np.array([0.9, -2.9])
    _, us, results = closed_loop(mpc, sim, lambda k: steps[k // 10], 150, u0=u0)
    moves = np.diff(np.vstack([u0, us]), axis=0)
    assert np.all(us >= lo) and np.all(us <= hi)
    assert np.all(np.abs(moves) <= rate * (1 + 1e-12))  # the move is projected
    assert any("reflux_flow:rate" in r.active_constraints for r in results)
    assert any(
        "reflux_ratio:upper" in r.active_constraints or "reflux_ratio:lower" in r.active_constraints
        for r in results
    )
    for r in results:
        assert np.all(np.abs(np.diff(r.u_plan, axis=0)) <= rate + 1e-12)


def test_mv_outside_tightened_limits_returns_at_rate_limit():
    # the upper limit is 1.0 but the MV stands at 1.9: the plan must come down at the rate
    # limit (0.2 per move), neither faster nor slower, and the QP must stay feasible
    mpc = column_mpc(mv_upper=[1.0, 5.0], mv_rate_limits=[0.2, 1.0])
    u = np.array([1.9, 0.0])
    mpc.initialize(np.zeros(2), u)
    for k in range(6):
        res = mpc.step(np.zeros(2), np.zeros(2), u)
        assert res.status is SolveStatus.OPTIMAL
        assert abs(res.u[0] - u[0]) <= 0.2 * (1 + 1e-12)
        if k < 4:
            assert res.u[0] == pytest.approx(1.9 - 0.2 * (k + 1), abs=1e-12)
        else:
            assert res.u[0] <= 1.0
        u = res.u


def test_soft_limit_met_when_reachable():
    free = column_mpc(estimator="none", **CHAPTER_WEIGHTS)
    ys_free, _, _ = closed_loop(free, PlantSimulator(COLUMN), lambda k: np.array([1.0, 0.0]), 40)
    assert ys_free[:, 0].max() > 1.01  # this tuning overshoots
    limited = column_mpc(estimator="none", cv_upper=[1.0, 20.0], **CHAPTER_WEIGHTS)
    ys, _, results = closed_loop(
        limited, PlantSimulator(COLUMN), lambda k: np.array([1.0, 0.0]), 40
    )
    # within the solver tolerance (2e-5 of the 40 K scale), against 0.018 K unlimited
    assert ys[:, 0].max() <= 1.0 + 2e-5 * 40.0
    assert abs(ys[-1, 0] - 1.0) < 1e-6
    assert all(r.soft_violation < 2e-5 for r in results)


def test_soft_limit_violation_is_minimal_when_forced():
    # T_top starts at 3 K, limit 1 K, setpoint 2 K beyond it: the rate limits force a
    # violation for some steps, and the setpoint pulls the other way.
    rate = np.array([0.1, 0.2])
    mpc = column_mpc(
        estimator="none",
        cv_upper=[1.0, 20.0],
        cv_weights=[100.0, 100.0],
        mv_rate_limits=rate.tolist(),
        max_iterations=20000,
    )
    x = np.array([3.0, 0.0])
    u_prev = np.zeros(2)
    mpc.initialize(x, u_prev)
    res = mpc.step(x, np.array([2.0, 0.0]), u_prev)
    assert res.status is SolveStatus.OPTIMAL
    assert not res.target_reachable and res.y_target[0] == pytest.approx(1.0, abs=1e-6)
    violation = np.maximum(res.y_pred[1:, 0] - 1.0, 0.0)
    assert violation.sum() > 0.1 and "T_top:soft_upper" in res.active_constraints
    # least total violation over plans within the hard limits (linear program)
    n_p, n_c = mpc.np_, mpc.nc
    resp = []
    for i in range(2 * n_c):
        plan = np.eye(2 * n_c)[i].reshape(n_c, 2)
        xk, top = np.zeros(2), []
        for k in range(n_p):
            xk = A_COL @ xk + B_COL @ plan[min(k, n_c - 1)]
            top.append(xk[0])
        resp.append(top)
    gain = np.array(resp).T
    free = [(np.linalg.matrix_power(A_COL, k + 1) @ x)[0] for k in range(n_p)]
    nw = 2 * n_c
    diff = np.eye(nw) - np.eye(nw, k=-2)
    cost = np.concatenate([np.zeros(nw), np.ones(n_p)])
    a_ub = np.vstack(
        [
            np.hstack([gain, -np.eye(n_p)]),
            np.hstack([diff, np.zeros((nw, n_p))]),
            np.hstack([-diff, np.zeros((nw, n_p))]),
        ]
    )
    b_ub = np.concatenate([1.0 - np.array(free), np.tile(rate, n_c), np.tile(rate, n_c)])
    bounds = [(-2, 2), (-5, 5)] * n_c + [(0, None)] * n_p
    lp = linprog(cost, A_ub=a_ub, b_ub=b_ub, bounds=bounds, method="highs")
    assert lp.status == 0
    assert violation.sum() == pytest.approx(lp.fun, rel=1e-3)
    assert violation[0] == pytest.approx(lp.x[nw], abs=1e-5)


# ---------------------------------------------------------------------- offset-free
@pytest.mark.parametrize(
    "estimator, disturbances",
    [("kalman", []), ("kalman", ["load_top", "load_bottom"]), ("bias", [])],
)
def test_offset_free_under_unmeasured_load(estimator, disturbances):
    mpc = column_mpc(
        estimator=estimator,
        estimated_disturbances=disturbances,
        process_noise=[0.05, 0.05],
        disturbance_noise=[0.5, 0.5],
        measurement_noise=[0.05, 0.05],
    )
    sim = PlantSimulator(COLUMN)
    sim.set_disturbance("load_top", 0.5)
    target = np.array([-1.0, 0.5])
    ys, _, results = closed_loop(mpc, sim, lambda k: target, 400)
    assert np.abs(ys[-1] - target).max() < 1e-6
    assert all(r.status is SolveStatus.OPTIMAL for r in results)
    if disturbances:  # the estimate is the plant's load
        np.testing.assert_allclose(results[-1].d_hat, [0.5, 0.0], atol=1e-6)


class PerturbedColumn(LinearStateSpaceModel):
    """The column with A and B entries changed by 20 % (the plant, not the model)."""

    name = "perturbed_column_for_tests"
    states, inputs = COLUMN.states, COLUMN.inputs
    disturbances, outputs = COLUMN.disturbances, COLUMN.outputs
    A = (A_COL * [[0.8, 1.2], [1.2, 0.8]]).tolist()
    B = (B_COL * [[1.2, 0.8], [0.8, 1.2]]).tolist()
    C, Bd = COLUMN.C, COLUMN.Bd


@pytest.mark.parametrize("disturbances", [[], ["load_top", "load_bottom"]])
def test_offset_free_under_plant_model_mismatch(disturbances):
    mpc = column_mpc(
        estimated_disturbances=disturbances,
        process_noise=[0.05, 0.05],
        disturbance_noise=[0.5, 0.5],
        measurement_noise=[0.05, 0.05],
    )
    sim = PlantSimulator(PerturbedColumn())
    sim.set_disturbance("load_bottom", -0.3)
    target = np.array([-1.0, 0.5])
    ys, _, _ = closed_loop(mpc, sim, lambda k: target, 500)
    assert np.abs(ys[-1] - target).max() < 1e-6


# ---------------------------------------------------------------------- targets
def test_unreachable_setpoint_settles_at_least_squares_target():
    weights = np.array([1.0, 4.0])
    mpc = column_mpc(cv_weights=weights.tolist())
    setpoint = np.array([15.0, -15.0])
    ys, us, results = closed_loop(mpc, PlantSimulator(COLUMN), lambda k: setpoint, 150)
    gain = np.linalg.solve(np.eye(2) - A_COL, B_COL)  # steady-state gain
    cost = lambda u: np.sum(weights * ((gain @ u - setpoint) / 40.0) ** 2)  # noqa: E731
    best = minimize(
        cost,
        np.zeros(2),
        method="L-BFGS-B",
        bounds=[(-2, 2), (-5, 5)],
        options={"ftol": 1e-15, "gtol": 1e-12},
    )
    y_best = gain @ best.x
    last = results[-1]
    assert not last.target_reachable
    np.testing.assert_allclose(last.y_target, y_best, atol=1e-4)
    np.testing.assert_allclose(last.u_target, best.x, atol=1e-4)
    np.testing.assert_allclose(ys[-1], y_best, atol=1e-4)
    assert (
        "reflux_ratio:upper" in last.active_constraints
        or "reflux_flow:lower" in last.active_constraints
    )


def test_reachable_target_is_exact():
    mpc = column_mpc()
    mpc.initialize(np.zeros(2), np.zeros(2))
    res = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), np.zeros(2))
    gain = np.linalg.solve(np.eye(2) - A_COL, B_COL)
    assert res.target_reachable
    np.testing.assert_allclose(res.u_target, np.linalg.solve(gain, [-1.5, 1.0]), atol=1e-12)
    np.testing.assert_allclose(res.y_target, [-1.5, 1.0], atol=1e-12)


def test_target_is_solved_again_only_when_its_inputs_change():
    """The unreachable (QP-path) target is cached: the same inputs reuse it, a setpoint
    change beyond CACHE_TOL, a new disturbance estimate or new limits solve it again, and
    a cached target equals the one a fresh controller computes."""
    mpc = column_mpc(cv_weights=[1.0, 4.0])
    target, p = mpc.target, np.zeros(mpc.aug.nd)
    assert p.size > 0  # (the default estimator estimates disturbances)
    r, u_ref = np.array([15.0, -15.0]), np.zeros(2)
    first = target.compute(p, r, u_ref)
    assert not first.reachable and target.solves == 1
    assert target.compute(p, r + 1e-12, u_ref) is first and target.solves == 1
    moved = target.compute(p, r + 1e-3, u_ref)
    assert target.solves == 2 and not np.allclose(moved.y, first.y, atol=1e-9, rtol=0)
    assert target.compute(p, r, u_ref) is first and target.solves == 2  # (kept, 2 entries)
    shifted = target.compute(p + 1e-3, r, u_ref)
    assert target.solves == 3 and shifted is not first
    fresh = column_mpc(cv_weights=[1.0, 4.0]).target.compute(p, r, u_ref)
    np.testing.assert_allclose(first.u, fresh.u, atol=1e-12, rtol=0)
    swap = resolve_settings(COLUMN, {"model": "distillation_column", "cv_weights": [4.0, 1.0]})
    mpc.update_settings(swap)
    swapped = target.compute(p, r, u_ref)
    assert target.solves == 4 and not np.allclose(swapped.y, first.y, atol=1e-6, rtol=0)


def test_step_reuses_its_targets_only_while_the_inputs_stay():
    """Steps with the same inputs compute no target; new weights or a new setpoint do."""
    settings = {"estimator": "none", "cv_weights": [1.0, 4.0]}
    mpc = column_mpc(**settings)
    y, u, sp = np.zeros(2), np.zeros(2), np.array([15.0, -15.0])
    mpc.initialize(y, u)
    first = mpc.step(y, sp, u)
    solves = mpc.target.solves
    again = mpc.step(y, sp, u)
    assert mpc.target.solves == solves and np.array_equal(again.u_target, first.u_target)
    swap = {**settings, "model": "distillation_column", "cv_weights": [4.0, 1.0]}
    mpc.update_settings(resolve_settings(COLUMN, swap))
    swapped = mpc.step(y, sp, u)
    assert mpc.target.solves == solves + 1
    assert not np.allclose(swapped.y_target, first.y_target, atol=1e-6, rtol=0)
    mpc.step(y, sp + 0.1, u)
    assert mpc.target.solves == solves + 2


# ---------------------------------------------------------------------- failures
def test_iteration_limit_gives_fallbacks_never_an_exception():
    mpc = column_mpc(max_iterations=1, max_consecutive_failures=3)
    u = np.array([0.3, -0.2])
    mpc.initialize(np.zeros(2), u)
    statuses, levels = [], []
    for k in range(4):
        res = mpc.step(np.array([0.1 * k, 0.0]), np.array([-1.5, 1.0]), u)
        statuses.append(res.status)
        levels.append(res.level)
        assert res.consecutive_failures == k + 1
        np.testing.assert_allclose(res.u, u)  # the initial plan holds u
        assert "maximum iterations" in res.solver_status
    assert statuses == [
        SolveStatus.FALLBACK_SHIFTED,
        SolveStatus.FALLBACK_SHIFTED,
        SolveStatus.FALLBACK_HOLD,
        SolveStatus.FALLBACK_HOLD,
    ]
    assert levels == [
        DiagnosticLevel.WARN,
        DiagnosticLevel.WARN,
        DiagnosticLevel.ERROR,
        DiagnosticLevel.ERROR,
    ]


def test_failing_osqp_instance_shifts_the_last_good_plan():
    mpc = column_mpc(**CHAPTER_WEIGHTS)
    u = np.zeros(2)
    mpc.initialize(np.zeros(2), u)
    good = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), u)
    assert good.status is SolveStatus.OPTIMAL
    for qp in mpc.qps.values():
        qp.limit_iterations(1)  # the live OSQP instances now fail
    u = good.u
    res1 = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), u)
    res2 = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), res1.u)
    res3 = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), res2.u)
    assert (res1.status, res2.status, res3.status) == (
        SolveStatus.FALLBACK_SHIFTED,
        SolveStatus.FALLBACK_SHIFTED,
        SolveStatus.FALLBACK_HOLD,
    )
    np.testing.assert_allclose(res1.u, good.u_plan[1])
    np.testing.assert_allclose(res2.u, good.u_plan[2])
    np.testing.assert_allclose(res3.u, res2.u)
    assert res3.level is DiagnosticLevel.ERROR
    for qp in mpc.qps.values():
        qp.limit_iterations(4000)
    assert mpc.step(np.zeros(2), np.array([-1.5, 1.0]), res3.u).status is SolveStatus.OPTIMAL


def test_nan_measurement_and_setpoint_are_not_solved():
    mpc = column_mpc()
    u = np.array([0.2, 0.1])
    mpc.initialize(np.zeros(2), u)
    bad_y = mpc.step(np.array([np.nan, 0.0]), np.zeros(2), u)
    assert bad_y.status is SolveStatus.NOT_SOLVED and "measurement" in bad_y.message
    np.testing.assert_array_equal(bad_y.u, u)
    bad_r = mpc.step(np.zeros(2), np.array([np.inf, 0.0]), u)
    assert bad_r.status is SolveStatus.NOT_SOLVED and "setpoint" in bad_r.message
    assert mpc.step(np.zeros(2), np.zeros(2), u).status is SolveStatus.OPTIMAL
    with pytest.raises(ConfigError, match="needs 2 values"):
        mpc.step(np.zeros(3), np.zeros(2), u)


# ---------------------------------------------------------------------- scenarios
def chapter_setpoint(k: int) -> np.ndarray:
    return np.array([-1.5 if k >= 10 else 0.0, 1.0 if k >= 30 else 0.0])


def test_chapter_scenario_with_process_noise():
    values = dict(
        process_noise=[0.05, 0.05],
        disturbance_noise=[0.01, 0.01],
        measurement_noise=[0.01, 0.01],
        **CHAPTER_WEIGHTS,
    )
    mpc = column_mpc(**values)
    sim = PlantSimulator(COLUMN, process_noise_std=0.05, seed=2024)
    ys, us, results = closed_loop(mpc, sim, chapter_setpoint, 50)
    r = np.array([chapter_setpoint(k + 1) for k in range(50)])
    error = np.abs(ys[-10:] - r[-10:]).mean(axis=0)
    assert np.all(error < 0.1), error  # within twice the noise std (0.05)
    moves = np.abs(np.diff(np.vstack([np.zeros(2), us]), axis=0))
    assert np.all(moves <= [0.5, 1.0])
    assert any("reflux_ratio:rate" in r_.active_constraints for r_ in results)
    quiet, _, _ = closed_loop(column_mpc(**values), PlantSimulator(COLUMN), chapter_setpoint, 50)
    assert np.abs(quiet[-1] - r[-1]).max() < 1e-4  # without noise the error vanishes


def test_cstr_linearisation_stabilises_unstable_point():
    cstr = create_model("nonlinear_cstr")
    settings = resolve_settings(
        cstr,
        {
            "model": "nonlinear_cstr",
            "cv_weights": [10.0, 100.0],
            "estimated_disturbances": ["C_in", "T_in"],
            "process_noise": [0.01, 0.1],
            "measurement_noise": [0.01, 0.1],
            "disturbance_noise": [0.05, 0.5],
        },
    )
    mpc = LinearMPC(cstr, settings)
    assert max(abs(np.linalg.eigvals(mpc.aug.A[:2, :2]))) > 1.0  # open-loop unstable
    start = (5.2, 363.0)
    ys, _, results = closed_loop(
        mpc, PlantSimulator(cstr, x0=start), lambda k: [5.0, 360.0], 120, u0=cstr.nominal_input()
    )
    assert all(r.status is SolveStatus.OPTIMAL for r in results)
    assert np.abs(ys[:, 1] - 360.0).max() < 10.0
    assert abs(ys[-1, 0] - 5.0) < 1e-3 and abs(ys[-1, 1] - 360.0) < 1e-2
    open_loop = PlantSimulator(cstr, x0=start)
    for _ in range(120):
        x = open_loop.step(cstr.nominal_input()).x
    assert abs(x[1] - 360.0) > 40.0  # without control it runs away


# ---------------------------------------------------------------------- API behaviour
def test_update_settings_in_place_and_structural_refused():
    mpc = column_mpc()
    solvers = {k: id(q.solver) for k, q in mpc.qps.items()}
    mpc.initialize(np.zeros(2), np.zeros(2))
    soft = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), np.zeros(2))
    heavy = resolve_settings(COLUMN, {"model": "distillation_column", "move_weights": [50.0, 50.0]})
    mpc.update_settings(heavy)
    mpc.initialize(np.zeros(2), np.zeros(2))
    slow = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), np.zeros(2))
    assert np.abs(slow.u).sum() < np.abs(soft.u).sum()
    limited = resolve_settings(
        COLUMN,
        {
            "model": "distillation_column",
            "cv_upper": [-1.0, 5.0],
            "move_weights": [50.0, 50.0],
            "cv_weights": [100.0, 100.0],
        },
    )
    mpc.update_settings(limited)
    capped = mpc.step(np.zeros(2), np.array([-1.5, 1.0]), np.zeros(2))
    assert capped.status is SolveStatus.OPTIMAL and capped.y_target[0] == pytest.approx(-1.5)
    assert {k: id(q.solver) for k, q in mpc.qps.items()} == solvers
    longer = resolve_settings(COLUMN, {"model": "distillation_column", "prediction_horizon": 12})
    with pytest.raises(ConfigError, match="structural"):
        mpc.update_settings(longer)


def test_setpoint_preview_only_when_enabled():
    future = np.array([[0.0, 0.0]] * 3 + [[-1.5, 0.0]] * 7)
    for preview, moves in [(True, True), (False, False)]:
        mpc = column_mpc(setpoint_preview=preview, estimator="none")
        mpc.initialize(np.zeros(2), np.zeros(2))
        res = mpc.step(np.zeros(2), np.zeros(2), np.zeros(2), setpoint_trajectory=future)
        assert bool(np.abs(res.u).max() > 1e-3) == moves


def test_bumpless_start_holds_the_current_move():
    sim = PlantSimulator(COLUMN, u0=[0.4, -1.0])
    sim.set_disturbance("load_top", 0.2)
    for _ in range(200):
        y = sim.step([0.4, -1.0]).y  # the plant at rest, with a load
    mpc = column_mpc()
    mpc.initialize(y, np.array([0.4, -1.0]))
    res = mpc.step(y, y, np.array([0.4, -1.0]))
    np.testing.assert_allclose(res.u, [0.4, -1.0], atol=1e-6)
    np.testing.assert_allclose(res.y_pred[0], y, atol=1e-9)
