"""The condensed RTI's dense QP (chem_apc/control/rti_condensed_qp.py) against Clarabel, an
interior point the controller never uses, on random QPs shaped like the condensed NMPC's:
moves with a Gauss-Newton Hessian, soft-limit slacks that enter the cost linearly, fixed
variables, rows with none, one or two finite sides, soft rows that bind. Each is solved from a
cold start, from the exact active set (which stage 1 must accept as it is), and from wrong
warm starts."""

from __future__ import annotations

import numpy as np
import pytest
from reference_qp import solve_with_clarabel

from chem_apc.control.rti_condensed_qp import (
    ACTIVE_LOWER,
    ACTIVE_UPPER,
    EQUALITY,
    CondensedQP,
    sense_of,
)

N_RESIDUAL, N_SLACK, N_FIXED, N_ROWS, EPS = 12, 6, 2, 16, 1e-6


def random_qp(seed: int) -> dict:
    rng = np.random.default_rng(seed)
    n = N_RESIDUAL + N_SLACK
    jac = rng.normal(size=(20, N_RESIDUAL)) * rng.uniform(0.1, 3.0, N_RESIDUAL)
    hess = EPS * np.eye(n)
    hess[:N_RESIDUAL, :N_RESIDUAL] += 2 * jac.T @ jac
    q = np.concatenate([rng.normal(scale=4.0, size=N_RESIDUAL), rng.uniform(0.05, 2.0, N_SLACK)])
    lo = np.concatenate([-rng.uniform(0.2, 1.0, N_RESIDUAL), np.zeros(N_SLACK)])
    hi = np.concatenate([rng.uniform(0.2, 1.0, N_RESIDUAL), np.full(N_SLACK, np.inf)])
    fixed = rng.choice(N_RESIDUAL, N_FIXED, replace=False)
    lo[fixed] = hi[fixed] = rng.uniform(-0.1, 0.1, N_FIXED)
    rows = np.zeros((N_ROWS, n))
    rows[:, :N_RESIDUAL] = rng.normal(size=(N_ROWS, N_RESIDUAL))
    row_lo, row_hi = -rng.uniform(0.05, 1.0, N_ROWS), rng.uniform(0.05, 1.0, N_ROWS)
    row_lo[rng.random(N_ROWS) < 0.4] = -np.inf  # one-sided rows
    row_lo[-2:], row_hi[-2:] = -np.inf, np.inf  # rows with no finite side (never binding)
    for i in range(N_SLACK):  # soft rows: a'y - s <= hi
        rows[i, N_RESIDUAL + i] = -1.0
        row_lo[i], row_hi[i] = -np.inf, rng.uniform(0.01, 0.2)
    linear = np.arange(n) >= N_RESIDUAL
    return dict(hess=hess, q=q, box=(lo, hi), rows=rows, lo=row_lo, hi=row_hi, linear=linear)


def reference(qp: dict) -> tuple[np.ndarray, float]:
    """Clarabel's optimum, the fixed variables substituted out first."""
    lo, hi = qp["box"]
    fixed = lo == hi
    free = ~fixed
    h, rows = qp["hess"], qp["rows"]
    y_fixed = lo[fixed]
    q_r = qp["q"][free] + h[np.ix_(free, fixed)] @ y_fixed
    shift = rows[:, fixed] @ y_fixed
    n_free = int(free.sum())
    eye = np.eye(n_free)
    g = np.vstack([eye, -eye, rows[:, free], -rows[:, free]])
    bound = np.concatenate([hi[free], -lo[free], qp["hi"] - shift, -(qp["lo"] - shift)])
    sol = solve_with_clarabel(h[np.ix_(free, free)], q_r, g, bound, tol=1e-11)
    y = np.empty(len(lo))
    y[free], y[fixed] = np.asarray(sol.x), y_fixed
    return y, objective(qp, y)


def objective(qp: dict, y: np.ndarray) -> float:
    return float(0.5 * y @ qp["hess"] @ y + qp["q"] @ y)


def solve(qp: dict, box_sense: np.ndarray, row_sense: np.ndarray, stage_one: bool = False):
    """The QP solved from the warm start (``stage_one``: stage 1's answer alone, None if it
    refuses the guess)."""
    fixed = qp["box"][0] == qp["box"][1]
    box_sense = box_sense.copy()
    box_sense[fixed] = EQUALITY
    problem = CondensedQP(
        qp["hess"], qp["q"], qp["box"], qp["rows"], qp["lo"], qp["hi"], qp["linear"]
    )
    senses = box_sense.astype(np.int32), row_sense.astype(np.int32)
    return problem._working_set_solution(*senses) if stage_one else problem.solve(*senses)


def check(qp: dict, res, y_ref: np.ndarray, f_ref: float) -> None:
    assert res.status == "optimal", (res.status, res.stage)
    assert np.max(np.abs(res.y - y_ref)) < 1e-5, (res.stage, np.max(np.abs(res.y - y_ref)))
    f = objective(qp, res.y)
    assert abs(f - f_ref) <= 1e-7 * (1.0 + abs(f_ref)), (res.stage, f, f_ref)
    lo, hi = qp["box"]
    assert np.all(res.y >= lo - 1e-9) and np.all(res.y <= hi + 1e-9)
    ay = qp["rows"] @ res.y
    assert np.all(ay >= qp["lo"] - 1e-9) and np.all(ay <= qp["hi"] + 1e-9)


@pytest.mark.parametrize("seed", range(12))
def test_condensed_qp_equals_clarabel_cold_warm_and_wrongly_warm(seed):
    qp = random_qp(seed)
    y_ref, f_ref = reference(qp)
    n, m = len(qp["q"]), len(qp["lo"])
    cold = solve(qp, np.zeros(n), np.zeros(m))
    check(qp, cold, y_ref, f_ref)

    exact = solve(qp, sense_of(cold.lam_box), sense_of(cold.lam_rows))
    check(qp, exact, y_ref, f_ref)
    # stage 1 certifies the exact active set as it is (whatever the number of its rows)
    certified = solve(qp, sense_of(cold.lam_box), sense_of(cold.lam_rows), stage_one=True)
    assert certified is not None
    check(qp, certified, y_ref, f_ref)

    rng = np.random.default_rng(100 + seed)
    wrong = solve(qp, rng.choice([0, 1, 3], n), rng.choice([0, 1, 3], m))
    check(qp, wrong, y_ref, f_ref)

    # the exact active set but one interior variable marked at a bound: a wrong sign
    interior = np.flatnonzero(sense_of(cold.lam_box) == 0)[:4]
    for j, side in zip(interior, (ACTIVE_UPPER, ACTIVE_LOWER) * 2):
        box_sense = sense_of(cold.lam_box)
        box_sense[j] = side
        check(qp, solve(qp, box_sense, sense_of(cold.lam_rows)), y_ref, f_ref)


def test_the_random_qps_bind_rows_and_soft_limits():
    """The instances exercise what stage 1 must certify: active rows (so the Schur
    complement path runs) and slacks above zero (soft limits that cannot be met)."""
    active_rows = binding_slacks = 0
    for seed in range(12):
        qp = random_qp(seed)
        y, _ = reference(qp)
        ay = qp["rows"] @ y
        active_rows += int(np.sum(np.isclose(ay, qp["hi"], atol=1e-7)))
        binding_slacks += int(np.sum(y[N_RESIDUAL:] > 1e-6))
    assert active_rows >= 12 and binding_slacks >= 3, (active_rows, binding_slacks)


def test_stage_one_refuses_a_feasible_guess_whose_multiplier_has_the_wrong_sign():
    """A separable QP (diagonal Hessian, box, rows ``y0 <= 0.5`` and ``y3 >= -0.9``) where
    a wrong guess stays feasible, so only the multipliers' signs can tell: an interior
    variable marked at either bound, an active bound marked on the other side, either row
    marked active. Each is refused at stage 1 and the exact optimum found by DAQP."""
    h = np.arange(1.0, 7.0)
    q = np.array([-0.2, 3.0, -4.0, 0.5, -0.1, 8.0]) * h  # y* = clip(-q/h, -1, 1)
    y_star = np.clip(-q / h, -1.0, 1.0)
    qp = dict(
        hess=np.diag(h),
        q=q,
        box=(-np.ones(6), np.ones(6)),
        rows=np.eye(6)[[0, 3]],
        lo=np.array([-np.inf, -0.9]),
        hi=np.array([0.5, np.inf]),
        linear=np.zeros(6, bool),
    )
    exact = np.where(y_star >= 1.0, ACTIVE_UPPER, np.where(y_star <= -1.0, ACTIVE_LOWER, 0))
    res = solve(qp, exact, np.zeros(2))
    assert res.stage == "warm active set" and np.allclose(res.y, y_star, atol=1e-12)
    guesses = []
    for j in range(6):
        for side in (ACTIVE_UPPER, ACTIVE_LOWER):
            if exact[j] != side:
                guess = exact.copy()
                guess[j] = side
                guesses.append((guess, np.zeros(2)))
    guesses += [(exact, np.array([ACTIVE_UPPER, 0])), (exact, np.array([0, ACTIVE_LOWER]))]
    for box_sense, row_sense in guesses:
        assert solve(qp, box_sense, row_sense, stage_one=True) is None, (box_sense, row_sense)
        res = solve(qp, box_sense, row_sense)
        assert res.stage != "warm active set", (box_sense, row_sense)
        assert res.status == "optimal" and np.allclose(res.y, y_star, atol=1e-9)
