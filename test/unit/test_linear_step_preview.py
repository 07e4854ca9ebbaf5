"""LinearMPC with a previewed setpoint trajectory and MV weights, step by step, against the
step's QP rebuilt from its definition (per-step targets from the steady-state gain, the
plan simulated with the model's own A, B) and solved by Clarabel.

The controller builds this QP's data by one product of the state and a map of the targets
(:mod:`chem_apc.control.qp`), takes every row's exact target in one product when the
disturbance estimate or the reference changed and from the target's cache otherwise
(:mod:`chem_apc.control.linear_mpc`); both paths run here (the MV targets change on every
other step, which changes the reference).
"""

from __future__ import annotations

import numpy as np
from reference_qp import solve_with_clarabel

from chem_apc.control.config import resolve_settings
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.control.result import SolveStatus
from chem_apc.models.registry import create_model

COLUMN = create_model("distillation_column")
A, B = np.array(COLUMN.A), np.array(COLUMN.B)
GAIN = np.linalg.solve(np.eye(2) - A, B)  # steady state: y = GAIN u (y = x, nominal 0)
SU = np.array([v.scale for v in COLUMN.inputs])
SY = np.array([v.scale for v in COLUMN.outputs])
LEVELS = np.array([[0.0, 0.0], [-1.5, 0.0], [-1.5, 1.0], [-0.5, 0.5], [0.8, -0.6]])
"""Setpoints whose steady-state inputs lie inside the default MV limits."""
VALUES = {
    "model": "distillation_column",
    "estimator": "none",
    "setpoint_preview": True,
    "prediction_horizon": 10,
    "control_horizon": 4,
    "cv_weights": [16000.0, 12800.0],
    "move_weights": [16.0, 100.0],
    "mv_weights": [40.0, 30.0],
}


def reference(mpc: LinearMPC, x: np.ndarray, u_prev: np.ndarray, rows: np.ndarray):
    """First move and optimal cost of the step's QP from its definition (scaled units):
    ``sum_k |(y_k - r_k-1) / sy|^2_Wy + sum_j |du_j / su|^2_Wdu + sum_k |(u_k - u_t,k) /
    su|^2_Wu`` with ``u_t,k = GAIN^-1 r_k`` (row k of the trajectory is the setpoint of
    prediction step k + 1), the MV limits and rates; ``u_k = u_Nc-1`` after ``Nc``."""
    s, n_p, n_c = mpc.settings, mpc.np_, mpc.nc
    nw = 2 * n_c

    def simulate(plan: np.ndarray) -> np.ndarray:
        xk, out = x.copy(), []
        for k in range(n_p):
            xk = A @ xk + B @ plan[min(k, n_c - 1)]
            out.append(xk / SY)
        return np.concatenate(out)

    def held(z: np.ndarray) -> np.ndarray:  # scaled plan -> inputs of every step, model units
        plan = z.reshape(n_c, 2) * SU
        return np.array([plan[min(k, n_c - 1)] for k in range(n_p)])

    free = simulate(np.zeros((n_c, 2)))
    unit = np.eye(nw)
    to_y = np.column_stack([simulate(unit[i].reshape(n_c, 2) * SU) - free for i in range(nw)])
    to_u = np.column_stack([(held(unit[i]) / SU).ravel() for i in range(nw)])
    diff = np.eye(nw) - np.eye(nw, k=-2)
    first = np.concatenate([u_prev / SU, np.zeros(nw - 2)])
    u_t = np.linalg.solve(GAIN, rows.T).T
    wy, wm = np.tile(s.cv_weights, n_p), np.tile(s.move_weights, n_c)
    wu = np.tile(s.mv_weights, n_p)
    # residuals r = R z + r0: CV errors, moves, MV-target errors (each times root weight)
    root = [np.sqrt(w)[:, None] for w in (wy, wm, wu)]
    big_r = np.vstack([root[0] * to_y, root[1] * diff, root[2] * to_u])
    r0 = np.concatenate(
        [
            np.sqrt(wy) * (free - (rows / SY).ravel()),
            -np.sqrt(wm) * first,
            -np.sqrt(wu) * (u_t / SU).ravel(),
        ]
    )
    rate = np.tile(s.mv_rate_limits / SU, n_c)
    g = np.vstack([np.eye(nw), -np.eye(nw), diff, -diff])
    h = np.concatenate(
        [
            np.tile(s.mv_upper / SU, n_c),
            -np.tile(s.mv_lower / SU, n_c),
            rate + first,
            rate - first,
        ]
    )
    sol = solve_with_clarabel(2 * big_r.T @ big_r, 2 * big_r.T @ r0, g, h, 1e-10)
    z = np.array(sol.x)
    return z[:2] * SU, sol.obj_val + r0 @ r0


def test_previewed_targets_and_mv_weights_match_clarabel_step_by_step():
    mpc = LinearMPC(COLUMN, resolve_settings(COLUMN, VALUES))
    rng = np.random.default_rng(3)
    order = [0, 1, 2, 3, 4, 2, 0, 3, 1, 4, 2, 0]  # (consecutive levels differ)
    lengths = [12, 1, 2, 3, 12, 4, 1, 1, 12, 2, 5, 12]  # (windows of 1 to 5 distinct rows)
    schedule = LEVELS[order].repeat(lengths, axis=0)
    x, u = np.zeros(2), np.zeros(2)
    mpc.initialize(x, u)
    span = mpc.settings.mv_upper - mpc.settings.mv_lower
    worst, runs_seen = [0.0, 0.0], set()
    for k in range(len(schedule) - mpc.np_):
        rows = schedule[k : k + mpc.np_]
        mv_targets = rng.uniform(-1, 1, 2) if k % 2 else None  # (a new reference: one product)
        res = mpc.step(x, rows[0], u, setpoint_trajectory=rows, mv_targets=mv_targets)
        assert res.status is SolveStatus.OPTIMAL and res.level.name == "OK", res.message
        np.testing.assert_allclose(res.u_target, np.linalg.solve(GAIN, rows[0]), atol=1e-10)
        first, cost = reference(mpc, x, u, rows)
        move_err = np.abs(res.u - first) / span
        cost_err = abs(res.objective - cost) / max(abs(cost), 1e-9)
        worst = [max(worst[0], move_err.max()), max(worst[1], cost_err)]
        assert move_err.max() <= 1e-4, (k, res.u, first)
        assert cost_err <= 1e-6, (k, res.objective, cost)
        runs_seen.add(len({tuple(r) for r in rows.tolist()}))  # (distinct rows)
        u = res.u
        x = A @ x + B @ u + rng.normal(0.0, 0.05, 2)
    print(f"worst first move {worst[0]:.1e} of range, cost {worst[1]:.1e} relative")
    assert max(runs_seen) >= 3 and 1 in runs_seen, runs_seen  # (changes inside the horizon)


def test_exact_rows_equal_each_rows_target_and_refuse_an_unreachable_row():
    """``SteadyStateTarget.exact_rows`` (every row in one product) against the steady-state
    gain, and None when a row's target is outside the MV limits (the target QP's case)."""
    mpc = LinearMPC(COLUMN, resolve_settings(COLUMN, VALUES))
    target, p, u_ref = mpc.target, np.zeros(0), np.zeros(2)
    x, u, y = target.exact_rows(p, LEVELS, u_ref, None)
    np.testing.assert_allclose(u, np.linalg.solve(GAIN, LEVELS.T).T, atol=1e-12)
    np.testing.assert_allclose(y, LEVELS, atol=1e-12)
    np.testing.assert_allclose(x, LEVELS, atol=1e-12)  # (y = x)
    for row in LEVELS:
        single = target.compute(p, row, u_ref)
        assert single.reachable
        np.testing.assert_allclose(single.u, np.linalg.solve(GAIN, row), atol=1e-12)
    far = np.vstack([LEVELS, [15.0, -15.0]])  # (needs inputs far beyond their limits)
    assert target.exact_rows(p, far, u_ref, None) is None


def test_new_limits_are_not_answered_by_targets_kept_under_the_old_ones():
    """The step's targets are kept while their inputs stay (StepTargets); new MV limits
    must not reuse them: with the reflux ratio's upper limit below its steady-state input
    the target is no longer reachable and respects the new limit."""
    mpc = LinearMPC(COLUMN, resolve_settings(COLUMN, VALUES))
    rows = np.tile([-1.5, 1.0], (mpc.np_, 1))
    x, u = np.zeros(2), np.zeros(2)
    mpc.initialize(x, u)
    for _ in range(3):
        first = mpc.step(x, rows[0], u, setpoint_trajectory=rows)
    u_free = np.linalg.solve(GAIN, rows[0])
    np.testing.assert_allclose(first.u_target, u_free, atol=1e-10)
    assert first.target_reachable and u_free[0] < -0.7
    tight = resolve_settings(COLUMN, {**VALUES, "mv_lower": [-0.5, -5.0]})
    mpc.update_settings(tight)
    after = mpc.step(x, rows[0], u, setpoint_trajectory=rows)
    assert after.status is SolveStatus.OPTIMAL, after.message
    assert not after.target_reachable
    assert after.u_target[0] >= -0.5 - 1e-9 and after.u_plan[:, 0].min() >= -0.5
