"""The linear MPC's QP is exact: checked against an independent interior-point solver.

For random instances of four plants -- the chapter's column, the Wood-Berry column (2x2,
dead times of 1 to 7 min, strong interaction), an ill-conditioned LV column (gain
condition number about 140, dead times) and a 3-MV/2-CV plant -- the step's problem is
rebuilt here from its definition: predictions by simulating the plant's own A, B, C from
the controller's state estimate, the inputs (not moves) as variables, slacks for the soft
limits, and solved by Clarabel (an interior-point solver the controller does not use).
The controller's first move must agree to 1e-4 of the MV's range and its reported
objective (the plan's true cost, soft-limit penalty included) to 1e-6 relative, with and
without binding soft limits, and also when OSQP cannot finish and DAQP takes over. Every
instance must solve (the steady-state target's own QP included), and that target's cost
(CV error plus soft-limit penalty at the plant's own steady state) must not exceed
Clarabel's minimum of the same problem by more than 1e-6 relative.
The binding-soft-limit scenario of ``benchmarks/bench_linear_mpc.py`` runs with default
settings without a fallback, and meets the soft limit at every step where a linear
program (HiGHS) says it can be met.
"""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest
from reference_qp import solve_with_clarabel
from scipy.optimize import linprog

from chem_apc.control.config import resolve_settings
from chem_apc.control.exact_qp import QPInstance
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.control.result import SolveStatus
from chem_apc.control.targets import SOFT_QUADRATIC
from chem_apc.models.base import LinearStateSpaceModel, Variable
from chem_apc.models.registry import create_model

MOVE_TOL = 1e-4  # of the MV's range
OBJECTIVE_TOL = 1e-6  # relative


# ---------------------------------------------------------------------- plants
def dead_time_plant(name, gains, taus, delays, u_range, y_range, rate) -> LinearStateSpaceModel:
    """A ``ny x nu`` plant of first-order lags with dead times (1-min sample, ZOH).

    Element (i, j) has its own lag state fed by a chain of ``delays[i][j]`` shift states
    of input j; output i is the sum of its lags.
    """
    gains, taus = np.asarray(gains, float), np.asarray(taus, float)
    ny, nu = gains.shape
    blocks = []  # (j, i, chain length)
    for i in range(ny):
        for j in range(nu):
            blocks.append((i, j, int(delays[i][j])))
    nx = sum(1 + d for _, _, d in blocks)
    a, b, c = np.zeros((nx, nx)), np.zeros((nx, nu)), np.zeros((ny, nx))
    k = 0
    for i, j, d in blocks:
        pole = np.exp(-1.0 / taus[i, j])
        for s in range(d):  # shift chain k .. k + d - 1
            if s == 0:
                b[k, j] = 1.0
            else:
                a[k + s, k + s - 1] = 1.0
        lag = k + d
        a[lag, lag] = pole
        if d:
            a[lag, lag - 1] = (1.0 - pole) * gains[i, j]
        else:
            b[lag, j] = (1.0 - pole) * gains[i, j]
        c[i, lag] = 1.0
        k = lag + 1
    attrs = {
        "name": name,
        "description": f"{ny}x{nu} lags with dead times (test plant)",
        "states": tuple(Variable(f"x{n}", "-") for n in range(nx)),
        "inputs": tuple(
            Variable(f"u{j}", "-", -u_range, u_range, 0.0, rate_limit=rate) for j in range(nu)
        ),
        "outputs": tuple(Variable(f"y{i}", "-", -y_range, y_range) for i in range(ny)),
        "disturbances": (),
        "time_unit": "min",
        "seconds_per_time_unit": 60.0,
        "sample_time": 1.0,
        "A": a.tolist(),
        "B": b.tolist(),
        "C": c.tolist(),
    }
    return type(name.title().replace("_", ""), (LinearStateSpaceModel,), attrs)()


WOOD_BERRY = dead_time_plant(
    "wood_berry",
    [[12.8, -18.9], [6.6, -19.4]],
    [[16.7, 21.0], [10.9, 14.4]],
    [[1, 3], [7, 3]],
    u_range=1.0,
    y_range=10.0,
    rate=0.2,
)
LV_COLUMN = dead_time_plant(  # Skogestad's LV column, gain condition number 141.7
    "lv_column",
    [[0.878, -0.864], [1.082, -1.096]],
    [[75.0, 75.0], [75.0, 75.0]],
    [[1, 2], [1, 2]],
    u_range=1.0,
    y_range=0.5,
    rate=0.1,
)
THREE_BY_TWO = dead_time_plant(  # more MVs than CVs: mv_weights pick the input mix
    "three_by_two",
    [[1.0, 0.6, -0.4], [0.5, -1.2, 0.8]],
    [[4.0, 8.0, 6.0], [5.0, 3.0, 9.0]],
    [[0, 2, 1], [1, 0, 3]],
    u_range=2.0,
    y_range=4.0,
    rate=0.4,
)
COLUMN = create_model("distillation_column")
PLANTS = {
    "column": (COLUMN, "none"),
    "wood_berry": (WOOD_BERRY, "kalman"),
    "lv_column": (LV_COLUMN, "bias"),
    "three_by_two": (THREE_BY_TWO, "kalman"),
}


def test_test_plants_are_what_they_claim():
    """Steady-state gains and dead times of the built plants, from their matrices."""
    for model, gains, delays in [
        (WOOD_BERRY, [[12.8, -18.9], [6.6, -19.4]], [[1, 3], [7, 3]]),
        (LV_COLUMN, [[0.878, -0.864], [1.082, -1.096]], [[1, 2], [1, 2]]),
    ]:
        m = model.matrices()
        a, b, c = m["A"], m["B"], m["C"]
        gain = c @ np.linalg.solve(np.eye(len(a)) - a, b)
        np.testing.assert_allclose(gain, gains, rtol=1e-12)
        for j in range(2):  # first sample at which output i responds to a step in u_j
            x, first = np.zeros(len(a)), [None, None]
            for k in range(1, 12):
                x = a @ x + b[:, j]
                for i in range(2):
                    if first[i] is None and abs(c[i] @ x) > 0:
                        first[i] = k
            assert first == [delays[0][j] + 1, delays[1][j] + 1]
    assert np.linalg.cond(np.array([[0.878, -0.864], [1.082, -1.096]])) > 140


# ---------------------------------------------------------------------- the reference
def definition(mpc: LinearMPC, res, u_prev: np.ndarray) -> dict:
    """The step's problem from its definition, in scaled inputs ``w = U / su``.

    Predictions simulate the model's own matrices from the controller's estimate (state
    ``x_hat``, output bias ``d_hat`` for the output-disturbance estimators). Returns the
    scaled CV prediction ``y0 + gain @ w``, the hard rows ``rows @ w <= rhs`` and scales.
    """
    model, s = mpc.model, mpc.settings
    m = model.matrices()
    a, b, c = m["A"], m["B"], m["C"][s.cv_index]
    n_p, n_c, nu = s.prediction_horizon, s.control_horizon, model.nu
    bias = res.d_hat if mpc.aug.kind == "output" else np.zeros(model.ny)
    bias = bias[s.cv_index]
    su = np.array([v.scale for v in model.inputs])
    sy = np.array([model.outputs[i].scale for i in s.cv_index])

    def simulate(plan: np.ndarray) -> np.ndarray:
        x, out = res.x_hat.copy(), []
        for k in range(n_p):
            x = a @ x + b @ plan[min(k, n_c - 1)]
            out.append((c @ x + bias) / sy)
        return np.concatenate(out)

    nw = n_c * nu
    y0 = simulate(np.zeros((n_c, nu)))
    gain = np.column_stack(
        [simulate((np.eye(nw)[i] * np.tile(su, n_c)).reshape(n_c, nu)) - y0 for i in range(nw)]
    )
    diff = np.eye(nw) - np.eye(nw, k=-nu)  # moves of the scaled inputs
    first = np.concatenate([u_prev / su, np.zeros(nw - nu)])
    rate = np.tile(s.mv_rate_limits / su, n_c)
    rows = np.vstack([np.eye(nw), -np.eye(nw), diff, -diff])
    rhs = np.concatenate(
        [np.tile(s.mv_upper / su, n_c), -np.tile(s.mv_lower / su, n_c), rate + first, rate - first]
    )
    soft = (np.tile(s.cv_lower / sy, n_p), np.tile(s.cv_upper / sy, n_p))
    return dict(y0=y0, gain=gain, diff=diff, first=first, rows=rows, rhs=rhs, soft=soft, su=su)


def reference(mpc: LinearMPC, res, u_prev: np.ndarray) -> tuple[np.ndarray, float]:
    """The step's problem (:func:`definition`) solved by Clarabel; (first move, cost)."""
    s, nu = mpc.settings, mpc.model.nu
    n_p, n_c = s.prediction_horizon, s.control_horizon
    d = definition(mpc, res, u_prev)
    gain, diff, first, su = d["gain"], d["diff"], d["first"], d["su"]
    sy = np.array([mpc.model.outputs[i].scale for i in s.cv_index])
    nw, ns = gain.shape[1], gain.shape[0]
    e = d["y0"] - np.tile(res.y_target / sy, n_p)
    wy = np.tile(s.cv_weights, n_p)
    wm = np.tile(s.move_weights, n_c)
    wu = np.kron(np.r_[np.ones(n_c - 1), n_p - n_c + 1], s.mv_weights)
    target = np.tile(res.u_target / su, n_c)
    rho = s.soft_limit_weight
    hess = np.zeros((nw + ns, nw + ns))
    hess[:nw, :nw] = 2 * (gain.T @ (wy[:, None] * gain) + diff.T @ (wm[:, None] * diff))
    hess[:nw, :nw] += 2 * np.diag(wu)
    hess[nw:, nw:] = 2 * SOFT_QUADRATIC * rho * np.eye(ns)
    grad = np.concatenate(
        [2 * (gain.T @ (wy * e) - diff.T @ (wm * first) - wu * target), np.full(ns, rho)]
    )
    const = e @ (wy * e) + first @ (wm * first) + target @ (wu * target)
    lo, hi = d["soft"]
    zeros = np.zeros((len(d["rows"]), ns))
    g = np.vstack(
        [
            np.hstack([d["rows"], zeros]),
            np.hstack([gain, -np.eye(ns)]),
            np.hstack([-gain, -np.eye(ns)]),
            np.hstack([np.zeros((ns, nw)), -np.eye(ns)]),
        ]
    )
    h = np.concatenate([d["rhs"], hi - d["y0"], d["y0"] - lo, np.zeros(ns)])
    sol = solve_with_clarabel(hess, grad, g, h, 1e-11, max_iter=500)
    w = np.array(sol.x)
    return w[:nu] * su, sol.obj_val + const


def target_cost(mpc: LinearMPC, res, setpoints: np.ndarray) -> tuple[float, float]:
    """The steady-state target problem from its definition, for the step of ``res``:
    ``J(u) = sum w ((y - r) / sy)^2 + rho sum (s + 0.1 s^2)`` at the plant's own steady
    state ``x = (I - A)^-1 B u``, ``y = C x + bias``, ``s`` the scaled soft-limit
    violations, ``u`` within the MV limits (the controller's 1e-6-weighted tie-break towards
    the nominal point is left out: it only picks among equally good targets). Returns J at
    the controller's target and Clarabel's minimum of J."""
    model, s = mpc.model, mpc.settings
    assert mpc.aug.kind in ("output", "none")
    m = model.matrices()
    k = np.linalg.solve(np.eye(model.nx) - m["A"], m["B"])
    bias = (res.d_hat if mpc.aug.kind == "output" else np.zeros(model.ny))[s.cv_index]
    su = np.array([v.scale for v in model.inputs])
    sy = np.array([model.outputs[i].scale for i in s.cv_index])
    gain = m["C"][s.cv_index] @ k * su / sy[:, None]  # scaled CVs per scaled input
    e0 = (bias - setpoints) / sy
    w, rho, ncv, nu = np.asarray(s.cv_weights), s.soft_limit_weight, len(sy), model.nu

    def cost(z: np.ndarray) -> float:
        e = gain @ z + e0
        y = e * sy + setpoints
        over = np.maximum(np.maximum(y - s.cv_upper, s.cv_lower - y) / sy, 0.0)
        return float(e @ (w * e) + rho * (over.sum() + SOFT_QUADRATIC * over @ over))

    hess = np.zeros((nu + ncv, nu + ncv))
    hess[:nu, :nu] = 2 * gain.T @ (w[:, None] * gain)
    hess[nu:, nu:] = 2 * SOFT_QUADRATIC * rho * np.eye(ncv)
    grad = np.concatenate([2 * gain.T @ (w * e0), np.full(ncv, rho)])
    eye_u, eye_s, zero = np.eye(nu), np.eye(ncv), np.zeros((nu, ncv))
    g = np.vstack(
        [
            np.hstack([eye_u, zero]),
            np.hstack([-eye_u, zero]),
            np.hstack([gain, -eye_s]),
            np.hstack([-gain, -eye_s]),
            np.hstack([zero.T, -eye_s]),
        ]
    )
    h = np.concatenate(
        [
            s.mv_upper / su,
            -s.mv_lower / su,
            (s.cv_upper - bias) / sy,
            (bias - s.cv_lower) / sy,
            np.zeros(ncv),
        ]
    )
    sol = solve_with_clarabel(hess, grad, g, h, 1e-11, max_iter=500)
    return cost(res.u_target / su), sol.obj_val + e0 @ (w * e0)


def least_violation(mpc: LinearMPC, res, u_prev: np.ndarray) -> float:
    """The least sum of scaled soft-limit violations any plan within the hard MV limits
    can reach (a linear program, HiGHS)."""
    d = definition(mpc, res, u_prev)
    gain, y0, (lo, hi) = d["gain"], d["y0"], d["soft"]
    ns, nw = gain.shape
    eye = np.eye(ns)
    a_ub = np.vstack(
        [
            np.hstack([d["rows"], np.zeros((len(d["rows"]), ns))]),
            np.hstack([gain, -eye]),
            np.hstack([-gain, -eye]),
        ]
    )
    b_ub = np.concatenate([d["rhs"], hi - y0, y0 - lo])
    keep = np.isfinite(b_ub)
    lp = linprog(
        np.r_[np.zeros(nw), np.ones(ns)],
        A_ub=a_ub[keep],
        b_ub=b_ub[keep],
        bounds=[(None, None)] * nw + [(0, None)] * ns,
        method="highs",
    )
    assert lp.status == 0, lp.message
    return float(lp.fun)


# ---------------------------------------------------------------------- random instances
def instance(rng, model, estimator: str, soft: bool):
    """A random step: settings, measurement, previous input, setpoints."""
    nu, ny = model.nu, model.ny
    u_lim = np.array([v.upper for v in model.inputs])
    y_lim = np.array([v.upper for v in model.outputs])
    hi = u_lim * rng.uniform(0.3, 1.0, nu)
    lo = -u_lim * rng.uniform(0.3, 1.0, nu)
    n_c = int(rng.integers(1, 7))
    n_p = int(rng.integers(max(n_c, 6), 21))
    values = {
        "model": model.name,
        "estimator": estimator,
        "prediction_horizon": n_p,
        "control_horizon": n_c,
        "cv_weights": np.exp(rng.uniform(np.log(0.1), np.log(100.0), ny)).tolist(),
        "move_weights": np.exp(rng.uniform(np.log(0.01), np.log(10.0), nu)).tolist(),
        "mv_weights": (rng.uniform(0, 2, nu) * (rng.random() < 0.5)).tolist(),
        "mv_lower": lo.tolist(),
        "mv_upper": hi.tolist(),
        "mv_rate_limits": (u_lim * rng.uniform(0.05, 0.5, nu)).tolist(),
    }
    u_prev = rng.uniform(lo, hi)
    if rng.random() < 0.4:  # next to a limit, so that it binds
        u_prev[0] = hi[0] - 0.02 * u_lim[0]
    y = rng.uniform(-0.3, 0.3, ny) * y_lim
    setpoints = rng.uniform(-0.4, 0.4, ny) * y_lim
    if soft:  # a limit between the CV and its setpoint, or just behind the CV
        # far from every CV and setpoint (|y|, |r| <= 0.4 y_lim) and inside the plausible range
        upper, lower = 1.5 * y_lim, -1.5 * y_lim
        for i in range(ny):
            level = y[i] + rng.uniform(-0.2, 0.8) * (setpoints[i] - y[i])
            if setpoints[i] > y[i]:
                upper[i] = level
            else:
                lower[i] = level
        values.update(cv_upper=upper.tolist(), cv_lower=lower.tolist())
        if rng.random() < 0.5:
            values["soft_limit_weight"] = float(10 ** rng.uniform(1, 4))
    return values, y, u_prev, setpoints


def check_instances(plant: str, soft: bool, n: int, seed: int, cripple_osqp: bool = False):
    """Solve ``n`` random instances; assert the tolerances; return the stage tally."""
    model, estimator = PLANTS[plant]
    rng = np.random.default_rng(seed)
    stages, worst, worst_target = Counter(), [0.0, 0.0], 0.0
    for _ in range(n):
        values, y, u_prev, setpoints = instance(rng, model, estimator, soft)
        mpc = LinearMPC(model, resolve_settings(model, values))
        mpc.initialize(y, u_prev)
        if cripple_osqp:
            for qp in mpc.qps.values():
                qp.solver.update_settings(max_iter=1)
        y_next = y + rng.normal(0.0, 0.02, model.ny) * np.array([v.scale for v in model.outputs])
        res = mpc.step(y_next if estimator != "none" else y, setpoints, u_prev)
        # every instance: the steady-state target's QP (targets.py) must not fail either
        assert res.status is SolveStatus.OPTIMAL, res.message
        stages[res.solver_status] += 1
        first, cost = reference(mpc, res, u_prev)
        span = mpc.settings.mv_upper - mpc.settings.mv_lower
        move_err = np.abs(res.u - first) / span
        cost_err = abs(res.objective - cost) / max(abs(cost), 1e-9)
        worst = [max(worst[0], move_err.max()), max(worst[1], cost_err)]
        assert move_err.max() <= MOVE_TOL, (res.u, first, res.solver_status)
        assert cost_err <= OBJECTIVE_TOL, (res.objective, cost, res.solver_status)
        # the steady-state target itself (targets.py: exact path or its own QP)
        mine, best = target_cost(mpc, res, setpoints)
        # one-sided: J at a true steady state within the MV limits cannot be below the
        # minimum (where it is, by 1e-12, Clarabel is the less accurate); the 1e-12 floor
        # covers reachable targets, where both are zero to rounding
        excess = (mine - best) / max(abs(best), 1e-9)
        worst_target = max(worst_target, excess)
        assert mine <= best + OBJECTIVE_TOL * abs(best) + 1e-12, (mine, best, res.u_target)
    print(f"{plant} soft={soft}: worst move {worst[0]:.1e} of range, cost {worst[1]:.1e}")
    print(f"  steady-state target: worst excess cost {worst_target:.1e} relative")
    return stages


@pytest.mark.parametrize("plant", list(PLANTS))
def test_qp_matches_clarabel_without_soft_limits(plant):
    stages = check_instances(plant, soft=False, n=12, seed=list(PLANTS).index(plant))
    assert set(stages) <= {"solved (osqp, free QP)", "solved (daqp, free QP)"}, stages
    assert stages["solved (osqp, free QP)"] >= 9, stages  # OSQP is the primary solver


@pytest.mark.parametrize("plant", list(PLANTS))
def test_qp_matches_clarabel_with_binding_soft_limits(plant):
    stages = check_instances(plant, soft=True, n=16, seed=10 + list(PLANTS).index(plant))
    by_stage = Counter(k.split(", ")[1].rstrip(")") for k in stages.elements())
    # limits met by the relaxed plan, met only when imposed, and not meetable: all seen
    assert by_stage["hard QP"] >= 2 and by_stage["slack QP"] >= 2, stages


@pytest.mark.parametrize("plant", ["wood_berry", "lv_column"])
def test_daqp_takes_over_exactly_when_osqp_cannot_finish(plant):
    stages = check_instances(plant, soft=True, n=8, seed=7, cripple_osqp=True)
    assert all("daqp" in k for k in stages), stages


# ---------------------------------------------------------------------- the benchmark scenario
def chapter_setpoints(k: int, n_p: int) -> np.ndarray:
    """The chapter's previewed setpoints at step k (as ``bench_linear_mpc.setpoint_rows``):
    T_top -1.5 K from 10 min, T_bottom +1.0 K from 30 min, held after 50 min."""
    steps = np.minimum(np.arange(k, k + n_p), 49)
    return np.column_stack([np.where(steps >= 10, -1.5, 0.0), np.where(steps >= 30, 1.0, 0.0)])


def test_binding_soft_limits_with_default_settings_never_fall_back():
    """``bench_linear_mpc``'s soft-limit case (chapter scenario, T_top <= -1.2 K, T_bottom
    <= 0.9 K, default weights: soft_limit_weight 1e4 against CV weights 1): every step is
    an exact, certified optimum, and the soft limits are met at every step where a plan
    within the hard limits can meet them."""
    values = {"estimator": "none", "setpoint_preview": True, "cv_upper": [-1.2, 0.9]}
    mpc = LinearMPC(COLUMN, resolve_settings(COLUMN, {"model": COLUMN.name, **values}))
    a, b = np.array(COLUMN.A), np.array(COLUMN.B)
    rng = np.random.default_rng(0)  # the benchmark's seed
    x, u = np.zeros(2), np.zeros(2)
    mpc.initialize(x, u)
    stages, met, forced = Counter(), 0, 0
    for k in range(50):
        r = chapter_setpoints(k, mpc.np_)
        res = mpc.step(x, r[0], u, setpoint_trajectory=r)
        assert res.status is SolveStatus.OPTIMAL and res.level.name == "OK", res.message
        stages[res.solver_status] += 1
        if least_violation(mpc, res, u) <= 1e-9:
            assert res.soft_violation <= 1e-7, (k, res.soft_violation)
            met += any("soft" in name for name in res.active_constraints)
        else:
            forced += 1
        u = res.u
        x = a @ x + b @ u + rng.standard_normal(2) * 0.05
    print(stages, f"limit met where it could be: {met} binding steps; forced: {forced}")
    assert forced >= 1 and met >= 10, (met, forced)  # both situations were exercised


# ---------------------------------------------------------------------- one QP, two solvers
def box_qp() -> tuple[QPInstance, np.ndarray]:
    """``min |x - c|^2`` over the box ``|x| <= 1``: the solution is ``clip(c, -1, 1)``."""
    qp = QPInstance(2.0 * np.eye(3), np.zeros((0, 3)), max_iter=4000)
    c = np.array([0.5, 2.0, -3.0])
    qp.q[:3] = -2.0 * c
    qp.l[:3], qp.u[:3] = -1.0, 1.0
    return qp, c


def test_certificate_accepts_the_optimum_and_rejects_near_misses():
    qp, c = box_qp()
    sol = qp.solve()
    assert sol.ok and sol.certified and sol.solver == "osqp"
    np.testing.assert_allclose(sol.x, np.clip(c, -1, 1), atol=1e-12)
    x, y = np.append(sol.x, 0.0), sol.y
    assert qp.certify(x, y)
    assert not qp.certify(x + np.array([1e-6, 0, 0, 0]), y)  # off the optimum
    assert not qp.certify(x, -y)  # multipliers of the wrong sign
    qp.solver.update_settings(max_iter=1)
    qp.reset_warm_start()
    rescued = qp.solve()  # OSQP stops after one iteration: DAQP solves the same QP
    assert rescued.ok and rescued.solver == "daqp" and "maximum iterations" in rescued.note
    np.testing.assert_allclose(rescued.x, np.clip(c, -1, 1), atol=1e-10)


def test_osqp_prints_nothing_when_no_constraint_is_active(capfd):
    qp = QPInstance(2.0 * np.eye(2), np.zeros((0, 2)), max_iter=4000)
    qp.q[:2] = [-0.2, 0.4]  # optimum (0.1, -0.2), inside the box
    qp.l[:2], qp.u[:2] = -1.0, 1.0
    sol = qp.solve()
    assert sol.ok and sol.certified
    np.testing.assert_allclose(sol.x, [0.1, -0.2], atol=1e-12)
    assert capfd.readouterr().out == ""


def test_bounds_that_cross_are_a_failed_solve_not_the_old_data_solved_again():
    qp, _ = box_qp()
    assert qp.solve().ok
    qp.l[0], qp.u[0] = 2.0, 1.0  # l > u: both solvers refuse the update
    sol = qp.solve()
    assert not sol.ok
    assert "data rejected" in sol.note and "refused the data" in sol.note, sol.note
