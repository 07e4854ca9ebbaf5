"""The fast nonlinear MPC: real-time iteration on the stage-ordered NLP, cached target,
the EKF step in one call, compiled functions; checked against the full NLP solved to
convergence by other solvers, and against the EKF's general implementation.

The closed-loop cost is computed here from the true plant state and the true best
steady state (root-finding on the balances in test_nmpc.best_reachable), not from the
controllers' own objective.
"""

from __future__ import annotations

import dataclasses

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from chem_apc.control.codegen import compiled
from chem_apc.control.config import resolve_settings
from chem_apc.control.nlp_backends import NLPBackendSettings, build_nlp_backend
from chem_apc.control.nmpc import NonlinearMPC, TargetCache
from chem_apc.errors import ConfigError
from chem_apc.estimation.ekf import ExtendedKalmanFilter
from chem_apc.models import create_model
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

NOISE = (0.05, 0.5)
BASE = {
    "model": "nonlinear_cstr",
    "controller": "nonlinear",
    "prediction_horizon": 20,
    "control_horizon": 20,
    "estimated_disturbances": ["C_in"],
    "setpoints": [5.0, 360.0],
    "cv_weights": [1.0, 78.125],
    "move_weights": [0.01, 0.25],
    "process_noise": list(NOISE),
    "measurement_noise": list(NOISE),
    "disturbance_noise": [0.3],
}
STEPS, DIST_STEP = 30, 15  # C_in 10 -> 12 at t = 7.5 min, inside the short run
X_SCALE, U_SCALE = np.array([20.0, 250.0]), np.array([0.18, 1.0e4])


def nmpc(model, s, solver=None, target_tolerance=None):
    if target_tolerance is not None:
        s = dataclasses.replace(s, target_tolerance=target_tolerance)
    return NonlinearMPC(model, s, solver=solver)


@pytest.fixture(scope="module")
def model():
    return create_model("nonlinear_cstr")


def plant(model) -> PlantSimulator:
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "C_in", "time": DIST_STEP * 0.5, "kind": "step", "value": 12.0}]
    )
    return PlantSimulator(
        model,
        x0=[2.0, 350.0],
        u0=[0.1, 0.0],
        measurement_noise_std=NOISE,
        process_noise_std=NOISE,
        schedule=schedule,
        seed=3,
    )


def closed_loop(model, make, steps=STEPS, **extra):
    s = resolve_settings(model, {**BASE, **extra})
    mpc = make(model, s)
    sim = plant(model)
    y, u = sim.measure(), np.array([0.1, 0.0])
    mpc.initialize(y, u)
    out = {"x": [], "u": [], "d": [], "results": []}
    for _ in range(steps):
        r = mpc.step(y, s.setpoints, u)
        u = r.u
        st = sim.step(u)
        y = st.y
        out["x"].append(st.x)
        out["u"].append(u)
        out["d"].append(st.d)
        out["results"].append(r)
    out["mpc"] = mpc
    return out


def best_reachable(c_in: float) -> tuple[float, float]:
    """Best reachable (C, T) for the CV weights at Q = -5000 kJ/min, from the balances
    (root-finding along the active duty limit; as in test_nmpc)."""
    k = lambda T: 1.0e10 * np.exp(-75000.0 / (8.314 * T))  # noqa: E731
    w = BASE["cv_weights"]

    def duty(C, T):
        F = k(T) * C / (c_in - C)
        return -4180.0 * (F * (300.0 - T) + 50000.0 * k(T) * C / 4180.0)

    def c_at(T):
        return brentq(lambda C: duty(C, T) + 5000.0, 5.0, 9.0, xtol=1e-12)

    def cost(T):
        return w[0] * ((c_at(T) - 5.0) / 20) ** 2 + w[1] * ((T - 360) / 250) ** 2

    T = minimize_scalar(cost, bounds=(355.0, 365.0), method="bounded", options={"xatol": 1e-9}).x
    return c_at(T), T


def true_cost(run) -> float:
    """Tracking cost at the true state against the true best steady state, plus moves."""
    best = {10.0: np.array([5.0, 360.0]), 12.0: np.array(best_reachable(12.0))}
    x, u, d = np.array(run["x"]), np.array(run["u"]), np.array(run["d"])
    targets = np.array([best[12.0] if di[0] > 11.0 else best[10.0] for di in d])
    du = np.diff(np.vstack([[0.1, 0.0], u]), axis=0)
    w, wdu = np.array(BASE["cv_weights"]), np.array(BASE["move_weights"])
    return float(np.sum(w * ((x - targets) / X_SCALE) ** 2) + np.sum(wdu * (du / U_SCALE) ** 2))


@pytest.fixture(scope="module")
def full_run(model):
    full = NLPBackendSettings("ipopt", options={"tol": 1e-10})
    return closed_loop(model, lambda m, s: nmpc(m, s, full, target_tolerance=0.0))


@pytest.fixture(scope="module")
def fast_run(model):
    return closed_loop(model, NonlinearMPC)  # the defaults


CONDENSED = NLPBackendSettings("rti_condensed", "daqp", max_iterations=50)


@pytest.fixture(scope="module")
def condensed_run(model):
    return closed_loop(model, lambda m, s: nmpc(m, s, CONDENSED))


def test_fast_mode_within_one_percent_of_the_full_nlp(full_run, fast_run):
    assert all(r.success for r in full_run["results"])
    assert all(r.success for r in fast_run["results"])  # no failed solve
    full, fast = true_cost(full_run), true_cost(fast_run)
    assert abs(fast / full - 1.0) < 0.01, (fast, full)
    # and the loop does the job: at the best reachable steady state after the step
    assert np.array(fast_run["x"])[-5:, 1].mean() == pytest.approx(360.1, abs=1.5)


def test_condensed_rti_within_one_percent_of_the_full_nlp(full_run, fast_run, condensed_run):
    """The condensed RTI (states condensed out, dense QP by DAQP): no failed solve, one
    SQP step a sample, closed-loop cost within 1 % of the full NLP's; and it takes the
    sparse RTI's steps (the same Gauss-Newton QP, solved by HPIPM there): moves within
    1e-3 of the range over the whole run."""
    results = condensed_run["results"]
    assert all(r.success for r in results)
    assert {r.iterations for r in results[1:]} == {1}
    assert condensed_run["mpc"].solver.name == "rti_condensed/daqp"
    full, cond = true_cost(full_run), true_cost(condensed_run)
    assert abs(cond / full - 1.0) < 0.01, (cond, full)
    du = (np.array(condensed_run["u"]) - np.array(fast_run["u"])) / U_SCALE
    assert np.max(np.abs(du)) < 1e-3


def test_condensed_qp_step_equals_hpipms_on_the_sparse_qp(condensed_run):
    """At states of the closed loop, the condensed backend's QP step against the sparse
    QP of the same linearisation solved by HPIPM (an interior point, another algorithm):
    the same step, and multipliers (the equalities' by equality_multipliers) that satisfy
    the sparse QP's stationarity."""
    mpc = condensed_run["mpc"]
    p, lbx, ubx, lbg, ubg = mpc.last_problem
    x, lam_x, lam_g = mpc._warm
    sparse = build_nlp_backend(
        "sparse", {**mpc.nlp.nlp, "residual": mpc.nlp.residual}, NLPBackendSettings("rti")
    )
    for shift in (0.0, 0.02, -0.03):  # the last solution, and perturbed points
        xs = np.clip(x + shift * np.sin(np.arange(x.size)), lbx, ubx)
        a = sparse._step(xs, lam_x, lam_g, p, (lbx, ubx, lbg, ubg))
        b = mpc.solver._step(xs, lam_x, lam_g, p, (lbx, ubx, lbg, ubg))
        assert a[1] and b[1], (a[0], b[0])
        assert np.max(np.abs(a[2] - b[2])) < 1e-5
        h, grad, _, jac = (np.asarray(v.full()) for v in sparse._data(xs, p, lam_g))
        grad = grad.ravel()
        lam_full = mpc.solver.equality_multipliers(xs, p, b[2], b[3], b[4])
        assert np.array_equal(lam_full[mpc.solver._I], b[4][mpc.solver._I])
        stationarity = h @ b[2] + grad + jac.T @ lam_full + b[3]
        # (1e-6 I on the states in the sparse QP, on the free variables here)
        assert np.max(np.abs(stationarity)) < 1e-4 * (1 + np.max(np.abs(grad)))


def test_condensed_rti_reports_bad_data_as_a_failed_solve(condensed_run):
    """Non-finite parameters and crossed bounds: a failed solve with a status that says
    why, never an exception."""
    mpc = condensed_run["mpc"]
    p, lbx, ubx, lbg, ubg = mpc.last_problem
    x, lam_x, lam_g = mpc._warm
    bad_p = np.full_like(p, np.nan)  # (the layout of p is the NLP's business)
    sol = mpc.solver.solve(x, lam_x, lam_g, bad_p, lbx, ubx, lbg, ubg)
    assert not sol.success and sol.status == "non-finite model evaluation"
    rows = mpc.problem.w.rows("u", slice(2, 3))  # an MV limit crossed: no plan exists
    lo, hi = lbx.copy(), ubx.copy()
    lo[rows], hi[rows] = 0.5, 0.4
    sol = mpc.solver.solve(np.clip(x, lo, hi), lam_x, lam_g, p, lo, hi, lbg, ubg)
    assert not sol.success and "DAQP" in sol.status, sol.status
    assert np.isnan(sol.objective)


def test_fast_default_is_the_condensed_rti_with_daqp_and_a_cached_target(fast_run):
    mpc = fast_run["mpc"]
    assert mpc.solver.name == "rti_condensed/daqp"
    assert {r.iterations for r in fast_run["results"][1:]} == {1}  # one SQP step a sample
    # the dual residual is measured (where a move is held at a limit) and never fires
    # here: nothing but the cold start is globalised (docs/control.md, "Globalisation")
    assert mpc.globaliser.measure == "dual"
    assert mpc.globaliser.counts == {"cold start": 1}, mpc.globaliser.counts
    assert mpc.target_cache.solves < STEPS  # not solved every step
    assert mpc.target_cache.solves >= 2  # but again after the disturbance step
    assert mpc.estimator._fused is not None  # the EKF step as one call


@pytest.mark.parametrize(
    "solver",
    [
        NLPBackendSettings("rti", "hpipm", max_iterations=50),
        NLPBackendSettings("rti", "qpoases", max_iterations=50),
        NLPBackendSettings("fatrop"),
        CONDENSED,
    ],
    ids=["rti-hpipm", "rti-qpoases", "fatrop", "rti-condensed"],
)
def test_backends_reach_ipopts_optimum_from_a_cold_start(model, solver):
    """From a cold start the RTI iterates to convergence; fatrop converges: the first
    move equals IPOPT's (a different algorithm) on the same NLP, at a few states (the
    last with the soft limit T <= 358 K binding)."""
    cases = [
        ({}, np.array([2.2, 351.0]), np.array([0.1, 0.0])),
        ({}, np.array([6.0, 365.0]), np.array([0.15, -2000.0])),
        ({"cv_upper": [20.0, 358.0]}, np.array([4.5, 357.0]), np.array([0.12, 1000.0])),
    ]
    for extra, y, u in cases[: 1 if solver.name == "rti" and solver.qp_solver == "qpoases" else 3]:
        s = resolve_settings(model, {**BASE, **extra})
        moves = []
        for backend in (NLPBackendSettings("ipopt", options={"tol": 1e-10}), solver):
            mpc = nmpc(model, s, backend, target_tolerance=0.0)
            mpc.initialize(y, u)
            r = mpc.step(y, s.setpoints, u)
            assert r.success, r.message
            moves.append(r.u)
        assert np.max(np.abs(moves[0] - moves[1]) / U_SCALE) < 1e-4, (extra, y)


@pytest.mark.parametrize("solver", [None, CONDENSED], ids=["default", "rti-condensed"])
def test_binding_soft_limit_no_fallback_and_the_limit_met_when_it_can_be(model, solver):
    """T <= 358 K while the setpoint asks 360 K: every step solves, and at the end (a
    plan meeting the limit exists: the same NLP with the limit hard is feasible) the
    plan meets it."""
    run = closed_loop(model, lambda m, s: nmpc(m, s, solver), steps=25, cv_upper=[20.0, 358.0])
    assert all(r.success for r in run["results"])
    mpc, last = run["mpc"], run["results"][-1]
    p, lbx, ubx, lbg, ubg = mpc.last_problem
    hard = build_nlp_backend("hard", dict(mpc.nlp.nlp), NLPBackendSettings("ipopt"))
    ubx = ubx.copy()
    ubx[mpc.problem.w.rows("s")] = ubx[mpc.problem.w.rows("sigma")] = 0.0
    w0 = np.clip(mpc._warm[0], lbx, ubx)
    assert hard.solve(w0, 0 * w0, np.zeros(len(lbg)), p, lbx, ubx, lbg, ubg).success
    assert last.soft_violation <= 1e-4
    assert np.all(last.y_pred[1:, 1] <= 358.0 + 1e-4 * 250.0)


def test_ekf_step_in_one_call_gives_predict_then_update(model):
    s = resolve_settings(model, BASE)
    fused, general = (ExtendedKalmanFilter.from_settings(model, s) for _ in range(2))
    sim = plant(model)
    y = sim.measure()
    fused.initialize(y)
    general.initialize(y)
    rng = np.random.default_rng(0)
    for k in range(40):
        u = np.array([0.02 + 0.18 * rng.random(), -5000.0 + 1.0e4 * rng.random()])
        y = sim.step(u).y
        if k == 20:
            y = np.array([np.nan, y[1]])  # a missing entry: the general path skips it
        ib = fused.step(y, u)
        general.predict(u)
        ia = general.update(y, u)
        np.testing.assert_allclose(fused.z, general.z, rtol=1e-10, atol=1e-12)
        np.testing.assert_allclose(fused.P, general.P, rtol=1e-9, atol=1e-14)
        np.testing.assert_allclose(ib, ia, rtol=1e-9, atol=1e-12)


def test_target_cache_keeps_within_tolerance_and_resolves_beyond():
    cache = TargetCache(1e-3)

    class Ok:
        success = True

    first = Ok()
    cache.store(np.array([1.0, 2.0]), ("a",), first)
    assert cache.lookup(np.array([1.0005, 2.0]), ("a",)) is first
    assert cache.lookup(np.array([1.002, 2.0]), ("a",)) is None  # beyond the tolerance
    assert cache.lookup(np.array([1.0, 2.0]), ("b",)) is None  # other settings
    failed = Ok()
    failed.success = False
    cache.store(np.array([5.0, 5.0]), ("a",), failed)
    assert cache.lookup(np.array([5.0, 5.0]), ("a",)) is None  # a failed target is not kept


def test_target_solved_again_when_the_setpoint_moves(model):
    s = resolve_settings(model, BASE)
    mpc = NonlinearMPC(model, s)
    y, u = np.array([5.0, 360.0]), np.array([0.13, 0.0])
    mpc.initialize(y, u)
    mpc.step(y, s.setpoints, u)
    n = mpc.target_cache.solves
    mpc.step(y, s.setpoints + np.array([1e-4, 0.0]), u)  # 5e-6 of the scale: kept
    assert mpc.target_cache.solves == n
    mpc.step(y, s.setpoints + np.array([0.5, 0.0]), u)  # 2.5 % of the scale: solved
    assert mpc.target_cache.solves == n + 1


def test_compiled_function_is_cached_on_disk(tmp_path):
    x = ca.SX.sym("x", 3)
    fn = ca.Function("cg_probe", [x], [ca.sin(x) * ca.sumsqr(x)])
    a = compiled(fn, tmp_path)
    libraries = list(tmp_path.glob("cg_probe_*.so"))
    assert len(libraries) == 1
    stamp = libraries[0].stat().st_mtime_ns
    b = compiled(fn, tmp_path)  # the same process: the loaded one
    assert b is a and libraries[0].stat().st_mtime_ns == stamp
    v = np.array([0.3, -1.2, 2.0])
    np.testing.assert_allclose(np.asarray(a(v)).ravel(), np.asarray(fn(v)).ravel(), rtol=1e-14)


def test_unknown_solver_names_are_config_errors(model):
    s = resolve_settings(model, BASE)
    with pytest.raises(ConfigError, match="nlp_solver 'acados'"):
        NonlinearMPC(model, s, solver=NLPBackendSettings("acados"))
    with pytest.raises(ConfigError, match="qp_solver 'gurobi'"):
        NonlinearMPC(model, s, solver=NLPBackendSettings("rti", "gurobi"))
    with pytest.raises(ConfigError, match="qp_solver 'osqp' is not used by 'rti_condensed'"):
        NonlinearMPC(model, s, solver=NLPBackendSettings("rti_condensed", "osqp"))


def test_condensed_rti_refuses_an_nlp_it_cannot_condense():
    """Equalities that do not each define a later variable (here x0 + x1 = 1, x0 - x1 = 0:
    both rows end at x1) are a ConfigError that names the way out."""
    x = ca.SX.sym("x", 2)
    nlp = {
        "x": x,
        "p": ca.SX.sym("p", 0),
        "f": ca.sumsqr(x),
        "g": ca.vertcat(x[0] + x[1], x[0] - x[1]),
        "residual": x,
        "equality": np.array([True, True]),
    }
    with pytest.raises(ConfigError, match="two equality rows end at the same variable"):
        build_nlp_backend("bad", nlp, CONDENSED)


def test_sqp_target_equals_ipopts_target(model):
    """The SQP-first target against IPOPT on the same NLP (a different algorithm), random
    disturbances and setpoints, soft limits binding at every third instance, warm-started
    from one instance to the next as in a control loop."""
    from chem_apc.control.nmpc_target import SQPSteadyStateTarget
    from chem_apc.optimization import SteadyStateTarget

    ipopt, sqp = SteadyStateTarget(model), SQPSteadyStateTarget(model)
    rng = np.random.default_rng(1)
    scale = np.array([20.0, 250.0, 0.18, 1.0e4])
    for k in range(30):
        d = model.nominal_disturbance()
        d[0] = 10.0 + 2.5 * rng.random()
        sp = np.array([5.0 + 0.3 * rng.normal(), 360.0 + rng.normal()])
        kw = {
            "cv_upper": [np.inf, 359.0 if k % 3 == 0 else np.inf],
            "u_ref": model.nominal_input(),
            "x_guess": [5.0, 360.0] if k == 0 else None,
            "u_guess": [0.13, 0.0] if k == 0 else None,
        }
        args = (d, sp, [1.0, 78.125], [0.02, -5000.0], [0.2, 5000.0])
        a, b = ipopt.solve(*args, **kw), sqp.solve(*args, **kw)
        assert a.success and b.success
        diff = np.concatenate([a.x - b.x, a.u - b.u]) / scale
        assert np.max(np.abs(diff)) < 1e-6
    assert sqp.solver.sqp_solves >= 25  # SQP, not the IPOPT fallback, did the work
