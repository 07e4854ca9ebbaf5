"""The nonlinear MPC converges from anywhere: the globalised real-time iteration on plants
written as a user writes them (test/unit/user_plants/, loaded through ``model_module``).

On each plant (one state and one rate-limited MV with a large setpoint step; a squared
input started at zero gain; a substrate-inhibited chemostat started on its unstable
branch, with input multiplicity; a chemostat started near washout; the van de Vusse
reactor, series-parallel kinetics, from start-up), with the default solver
(``rti_condensed``, globalised by IPOPT):

- no failed step;
- closed-loop cost (computed from the true plant, scenarios.closed_loop_cost) at most
  1 % above that of IPOPT solved to convergence at every step in the same scenario;
- at the target jump, the first move within 1 % of the MV range of the first move of the
  same NLP solved to convergence from a cold start by an independent IPOPT (tolerance
  1e-10), and likewise at the cold start.

The full sweep over 3 noise seeds is ``python -m benchmarks.bench_nmpc --only-globalised``;
here one seed per plant, and the one-state plants under every NLP backend.
"""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent / "user_plants"))
import scenarios as plants  # noqa: E402

SEED = 1
COST_MARGIN = 0.01
"""The 1 % of the issue, on every plant. The washout chemostat needs the default residual
(``rti_residual: dual``): near washout, at the MV's lower bound, the real-time iteration
keeps the bound two steps longer than IPOPT while its shooting gaps are small; with the
gaps alone it was 0.9 to 2.8 % above over 3 seeds (docs/control.md, "Globalisation")."""


@pytest.fixture(scope="module")
def reference_runs():
    """Each scenario closed loop under IPOPT solved to convergence every step."""
    return {
        name: plants.run(sc, SEED, nlp_solver="ipopt", nlp_solver_options="{tol: 1.0e-10}")
        for name, sc in plants.SCENARIOS.items()
    }


@pytest.mark.parametrize("name", list(plants.SCENARIOS))
def test_default_nmpc_matches_the_converged_nlp_on_user_plants(name, reference_runs):
    sc = plants.SCENARIOS[name]
    run = plants.run(sc, SEED)  # the defaults: rti_condensed, globalised
    ref = reference_runs[name]
    assert plants.failed_steps(ref) == 0
    assert plants.failed_steps(run) == 0, [r.message for r in run["results"] if not r.success]
    mpc = run["mpc"]
    assert mpc.solver.name.startswith("rti_condensed")
    counts = mpc.globaliser.counts
    assert counts.get("cold start") == 1 and counts.get("targets moved", 0) >= 1, counts
    cost, ref_cost = plants.closed_loop_cost(run), plants.closed_loop_cost(ref)
    assert cost <= (1.0 + COST_MARGIN) * ref_cost, (cost, ref_cost)
    span = np.asarray(mpc.settings.mv_upper) - np.asarray(mpc.settings.mv_lower)
    for k in (0, sc.jump):
        best = plants.converged_first_move(mpc, run["problems"][k])
        moved = np.abs(run["u"][k] - best) / span
        assert np.all(moved <= 0.01), (k, run["u"][k], best)
    # the loop does the job: near the setpoint at the end (the mean of the last 5 steps)
    y_end = np.mean(run["y_true"][-5:], axis=0)[mpc.settings.cv_index]
    scale = np.array([run["model"].outputs[i].scale for i in mpc.settings.cv_index])
    assert np.all(np.abs(y_end - sc.setpoints[1]) / scale < 0.03), y_end


def test_without_globalisation_the_real_time_iteration_is_wrong_on_them():
    """The test of the test: the plain real-time iteration (``rti_globalisation: none``)
    fails the criteria on a plant: stuck at the squared input's zero gain."""
    sc = plants.SCENARIOS["squared_input"]
    plain = plants.run(sc, SEED, rti_globalisation="none")
    ref = plants.run(sc, SEED, nlp_solver="ipopt")
    assert plants.closed_loop_cost(plain) > 1.5 * plants.closed_loop_cost(ref)


@pytest.mark.parametrize("backend", ["rti_condensed", "rti", "sqp_rti", "ipopt", "fatrop", "sqp"])
@pytest.mark.parametrize("name", ["level_tank", "squared_input"])
def test_one_state_one_mv_plants_work_under_every_backend(name, backend):
    sc = plants.SCENARIOS[name]
    run = plants.run(sc, SEED, nlp_solver=backend)
    assert plants.failed_steps(run) == 0, [r.message for r in run["results"] if not r.success]
    mpc = run["mpc"]
    y_end = run["y_true"][-1][0]
    assert abs(y_end - sc.setpoints[1][0]) < 0.02 * run["model"].outputs[0].scale, y_end
    h_hi = run["model"].states[0].upper
    assert max(y[0] for y in run["y_true"]) <= h_hi  # the level tank never overflows
    assert mpc.settings.nlp_solver == backend


def test_a_failed_step_is_restarted_globalised():
    """A step whose real-time iteration fails (a non-finite Hessian is injected into the
    condensed QP once) is solved by IPOPT in the same step: no failed step."""
    sc = plants.SCENARIOS["level_tank"]
    model, mpc = plants.build(sc)
    y, u = np.array(sc.x0), np.array(sc.u0)
    mpc.initialize(y, u)
    mpc.step(y, plants.setpoint_at(sc, 0), u)
    backend = mpc.solver
    real = backend._step
    calls = []

    def failing(*args):
        calls.append(1)
        return ("QP: injected failure", False) if len(calls) == 1 else real(*args)

    backend._step = failing
    r = mpc.step(y + 0.001, plants.setpoint_at(sc, 0), u)
    assert r.success and r.solver_status.startswith("globalised (restart)"), r.solver_status
    assert mpc.globaliser.counts.get("restart") == 1


def test_residual_tolerance_triggers_a_globalised_solve():
    """A tolerance of zero globalises every step (each real-time step is non-zero); the
    moves are then those of the converged NLP at every step."""
    sc = plants.SCENARIOS["van_de_vusse"]
    run = plants.run(sc, SEED, steps=8, rti_residual_tolerance=0.0)
    counts = run["mpc"].globaliser.counts
    assert counts.get("residual", 0) == 7, counts


def test_moved_limits_and_setpoints_are_globalised_and_the_fast_path_is_not():
    """A changed MV limit (as ``ros2 param set`` applies it) and a setpoint moved by more
    than ``target_tolerance`` of its scale are solved by IPOPT; a setpoint moved by less,
    or settings applied again unchanged (``set_modes`` with the same modes), are not."""
    import dataclasses

    from chem_apc.control.interface import VariableModes

    sc = plants.SCENARIOS["level_tank"]
    model, mpc = plants.build(sc)
    y, u = np.array([1.0]), np.array([0.3])
    mpc.initialize(y, u)
    sp = np.array([1.2])
    scale = model.outputs[0].scale
    moves = {
        "cold start": sp,
        "small move": sp + 0.5 * mpc.settings.target_tolerance * scale,
        "large move": sp + 2.0 * mpc.settings.target_tolerance * scale,
    }
    seen = {}
    for label, target in moves.items():
        seen[label] = mpc.step(y, target, u).solver_status
        y = y + 0.001  # a new sample each step
    mpc.set_modes(VariableModes(), u)  # the same modes: nothing changed
    seen["same modes"] = mpc.step(y, moves["large move"], u).solver_status
    mpc.update_settings(dataclasses.replace(mpc.given_settings, mv_upper=np.array([0.8])))
    seen["new MV limit"] = mpc.step(y + 0.001, moves["large move"], u).solver_status
    assert seen["cold start"].startswith("globalised (cold start)"), seen
    assert seen["large move"].startswith("globalised (targets moved)"), seen
    assert seen["new MV limit"].startswith("globalised (targets moved)"), seen
    assert not seen["small move"].startswith("globalised"), seen
    assert not seen["same modes"].startswith("globalised"), seen


def test_near_washout_the_dual_residual_fires_where_the_gaps_do_not(reference_runs):
    """The default residual (``dual``) globalises the steps near washout where the
    real-time iteration keeps the MV's lower bound too long; with the gaps alone those
    steps pass and the cost is above 1 % of IPOPT's (the test of the test); ``newton``
    (one more QP a step) is within 1 % too."""
    sc = plants.SCENARIOS["washout_chemostat"]
    ref_cost = plants.closed_loop_cost(reference_runs["washout_chemostat"])
    default = plants.run(sc, SEED)
    assert default["mpc"].globaliser.measure == "dual"
    assert default["mpc"].globaliser.counts.get("dual residual", 0) >= 1
    gaps = plants.run(sc, SEED, rti_residual="gaps")
    assert gaps["mpc"].globaliser.counts.get("dual residual", 0) == 0
    assert plants.closed_loop_cost(gaps) > (1.0 + COST_MARGIN) * ref_cost
    newton = plants.run(sc, SEED, rti_residual="newton")
    assert plants.failed_steps(newton) == 0
    assert plants.closed_loop_cost(newton) <= (1.0 + COST_MARGIN) * ref_cost


def test_dual_residual_is_the_reduced_gradient_over_the_curvature():
    """The condensed backend's dual residual against the same quantity computed the long
    way: the Lagrangian's gradient (CasADi, every row) with the equalities' multipliers
    from the QP's stationarity in the variables they define, at a point and multipliers
    of a real step, divided by the QP's Hessian diagonal, over the free moves."""
    import casadi as ca

    sc = plants.SCENARIOS["van_de_vusse"]
    run = plants.run(sc, SEED, steps=6)
    mpc = run["mpc"]
    backend, (p, *bounds) = mpc.solver, mpc.last_problem
    x, lam_x, lam_g = mpc._warm
    primal, dual = backend.kkt_residual(x, p, lam_x, lam_g)
    nlp = mpc.nlp.nlp
    lx, lg = ca.SX.sym("lx", nlp["x"].shape[0]), ca.SX.sym("lg", nlp["g"].shape[0])
    grad = ca.gradient(nlp["f"], nlp["x"]) + ca.jtimes(nlp["g"], nlp["x"], lg, True) + lx
    lagrangian = ca.Function("lagrangian", [nlp["x"], nlp["p"], lx, lg], [grad])
    gval = ca.Function("g", [nlp["x"], nlp["p"]], [nlp["g"]])
    # the equalities' multipliers making the gradient zero in S: C_S' lam_E = -grad_S
    jac = np.asarray(
        ca.Function("j", [nlp["x"], nlp["p"]], [ca.jacobian(nlp["g"], nlp["x"])])(x, p)
    )
    E, S, F = backend._E, backend._S, backend._F[: backend._nl]
    base = np.asarray(
        lagrangian(x, p, lam_x, np.where(np.isin(np.arange(len(lam_g)), E), 0.0, lam_g))
    ).ravel()
    full = np.array(lam_g, float)
    full[E] = np.linalg.solve(jac[np.ix_(E, S)].T, -base[S])
    r = np.asarray(lagrangian(x, p, lam_x, full)).ravel()
    assert np.abs(r[S]).max() < 1e-9
    free = bounds[0][F] < bounds[1][F]
    expected = np.max(np.abs(r[F][free]) * backend.inverse_curvature[free])
    gaps = np.asarray(gval(x, p)).ravel()[E]
    assert np.isclose(primal, np.abs(gaps).max(), rtol=1e-9, atol=1e-14)
    assert np.isclose(dual, expected, rtol=1e-7, atol=1e-14), (dual, expected)


def test_a_non_finite_gap_or_dual_residual_is_too_large():
    """The residuals' largest magnitudes are reduced inside CasADi, whose ``mmax`` skips
    NaN: a NaN in one entry must still make them non-finite, so that the step is
    globalised. The last stage's last state enters only its own gap (the dual residual
    stays finite); a state of the stage before enters the last interval's dynamics too."""
    sc = plants.SCENARIOS["van_de_vusse"]
    run = plants.run(sc, SEED, steps=4)
    mpc = run["mpc"]
    p = mpc.last_problem[0]
    x, lam_x, lam_g = (np.array(a, float) for a in mpc._warm)
    last_state = mpc.problem.w.rows("x", slice(-1, None))[-1]
    assert np.isfinite(mpc.globaliser._gaps(x, p, 0.0)[0][0])
    assert all(np.isfinite(mpc.solver.kkt_residual(x, p, lam_x, lam_g)))
    x[last_state] = np.nan
    assert np.isnan(mpc.globaliser._gaps(x, p, 0.0)[0][0])
    primal, dual = mpc.solver.kkt_residual(x, p, lam_x, lam_g)
    assert np.isnan(primal) and np.isfinite(dual)
    x[mpc.problem.w.rows("x", slice(-2, -1))[0]] = np.nan
    primal, dual = mpc.solver.kkt_residual(x, p, lam_x, lam_g)
    assert np.isnan(primal) and np.isnan(dual)


def test_condensed_qp_with_every_variable_held_and_infinite_rows():
    """The dense QP of a one-MV plant whose move sits at its rate limit: every variable
    held (the box a point). It used to reach LAPACK's dposv with a 0 x 0 matrix and raise
    a shape error; now it is the held point, optimal where the rows hold and refused
    where they do not. Rows with an infinite side and a warm active set on them: no
    NaN warning (the finiteness test is element-wise)."""
    import warnings

    from chem_apc.control.rti_condensed_qp import ACTIVE_UPPER, EQUALITY, CondensedQP

    hess, q = np.eye(2) * 2.0, np.array([1.0, -1.0])
    box = (np.array([0.5, -0.5]), np.array([0.5, -0.5]))
    rows = np.array([[1.0, 1.0], [1.0, -1.0]])
    lo, hi = np.array([-np.inf, -1.0]), np.array([np.inf, 2.0])
    held = np.full(2, EQUALITY, np.int32)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        for rows_sense in (np.zeros(2, np.int32), np.array([ACTIVE_UPPER, 0], np.int32)):
            res = CondensedQP(hess, q, box, rows, lo, hi, np.zeros(2, bool)).solve(held, rows_sense)
            assert res.status == "optimal" and np.array_equal(res.y, box[0]), res
        tight = np.array([-np.inf, 1.5]), np.array([np.inf, 2.0])  # 0.5 + 0.5 = 1 < 1.5
        res = CondensedQP(hess, q, box, rows, *tight, np.zeros(2, bool)).solve(
            held, np.zeros(2, np.int32)
        )
        assert res.status != "optimal"
