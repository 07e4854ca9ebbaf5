"""Steady-state targets checked against the balances written out again in numpy/scipy."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq, minimize_scalar

from chem_apc.models import create_model
from chem_apc.optimization import SteadyStateTarget

# The CSTR's constants (chem_apc/models/nonlinear_cstr.py), written again on purpose.
V, RHO, CP, DH, K0, EA, RG, T_IN = 1.0, 1000.0, 4.18, -50000.0, 1.0e10, 75000.0, 8.314, 300.0
F_LIM, Q_LIM = (0.02, 0.20), (-5000.0, 5000.0)
SCALE = np.array([20.0, 250.0])  # C, T ranges: the model's Variable.scale
WEIGHTS = np.array([1.0, 78.125])  # = the chapter's raw diag(10, 5) / 4000
SETPOINT = np.array([5.0, 360.0])


def k_rate(T):
    return K0 * np.exp(-EA / (RG * T))


def inputs_for(C, T, c_in):
    """(F, Q) that hold (C, T) at steady state: the two balances solved for the inputs."""
    F = k_rate(T) * C * V / (c_in - C)
    Q = -V * RHO * CP * (F / V * (T_IN - T) + (-DH) * k_rate(T) * C / (RHO * CP))
    return F, Q


def cost(C, T):
    return (
        WEIGHTS[0] * ((C - SETPOINT[0]) / SCALE[0]) ** 2
        + WEIGHTS[1] * ((T - SETPOINT[1]) / SCALE[1]) ** 2
    )


def grid_best(c_in):
    """Best feasible steady state on a dense (C, T) grid."""
    C, T = np.meshgrid(np.linspace(3.0, 9.0, 1201), np.linspace(350.0, 370.0, 801))
    F, Q = inputs_for(C, T, c_in)
    ok = (F >= F_LIM[0]) & (F <= F_LIM[1]) & (Q >= Q_LIM[0]) & (Q <= Q_LIM[1])
    J = np.where(ok, cost(C, T), np.inf)
    i = np.unravel_index(np.argmin(J), J.shape)
    return C[i], T[i]


def boundary_best(c_in, q=Q_LIM[0]):
    """Refined optimum on the active boundary Q = q: C(T) by root-finding, then 1-D search.

    Q(C) at fixed T has two roots; the grid shows the optimum on the high-conversion branch
    (C between 5 and 9 kmol/m3), so the bracket is taken there.
    """

    def c_on_boundary(T):
        return brentq(lambda C: inputs_for(C, T, c_in)[1] - q, 5.0, 9.0, xtol=1e-13)

    res = minimize_scalar(
        lambda T: cost(c_on_boundary(T), T),
        bounds=(355.0, 365.0),
        method="bounded",
        options={"xatol": 1e-10},
    )
    return c_on_boundary(res.x), res.x


@pytest.fixture(scope="module")
def target():
    return SteadyStateTarget(create_model("nonlinear_cstr"))


def solve(target, c_in, q_lim=Q_LIM, **kw):
    return target.solve(
        [c_in, T_IN],
        SETPOINT,
        WEIGHTS,
        [F_LIM[0], q_lim[0]],
        [F_LIM[1], q_lim[1]],
        x_guess=[5.0, 360.0],
        u_guess=[0.13, 0.0],
        **kw,
    )


def test_setpoint_needs_q_outside_the_limit_after_the_disturbance():
    F, Q = inputs_for(5.0, 360.0, 12.0)
    assert Q == pytest.approx(-9285.0, abs=1.0)
    assert F_LIM[0] < F < F_LIM[1]
    assert inputs_for(5.0, 360.0, 10.0)[1] == pytest.approx(104.8, abs=0.1)


def test_reachable_before_not_after_the_disturbance(target):
    before = solve(target, 10.0)
    assert before.success and before.reachable
    np.testing.assert_allclose(before.x, SETPOINT, atol=1e-3)
    np.testing.assert_allclose(before.u, inputs_for(5.0, 360.0, 10.0), rtol=2e-3, atol=0.5)
    after = solve(target, 12.0)
    assert after.success and not after.reachable


def test_best_reachable_matches_grid_and_boundary_search(target):
    grid_c, grid_t = grid_best(12.0)
    ref_c, ref_t = boundary_best(12.0)
    # the dense grid confirms that the optimum lies on Q = -5000 (grid spacing 5e-3, 2.5e-2)
    assert abs(grid_c - ref_c) < 0.02 and abs(grid_t - ref_t) < 0.05
    assert ref_c == pytest.approx(6.29, abs=0.01) and ref_t == pytest.approx(360.1, abs=0.05)
    res = solve(target, 12.0)
    assert res.x[0] == pytest.approx(ref_c, abs=1e-4)
    assert res.x[1] == pytest.approx(ref_t, abs=1e-4)
    assert res.u[1] == pytest.approx(Q_LIM[0], abs=1.0)
    np.testing.assert_allclose(inputs_for(*res.x, 12.0), res.u, rtol=1e-3, atol=1.0)


def test_setpoint_reachable_when_the_duty_limit_is_widened(target):
    res = solve(target, 12.0, q_lim=(-20000.0, 20000.0))
    assert res.reachable
    assert res.u[1] == pytest.approx(inputs_for(5.0, 360.0, 12.0)[1], abs=2.0)


def test_soft_cv_limit_bounds_the_target(target):
    res = solve(target, 10.0, cv_upper=[4.5, np.inf])
    assert res.success and not res.reachable
    assert res.x[0] == pytest.approx(4.5, abs=1e-3)
    assert res.soft_violation < 1e-6


def test_failed_solve_reports_without_raising(target):
    res = solve(target, float("nan"))
    assert not res.success and not res.reachable


def test_discrete_linear_model_target():
    model = create_model("distillation_column")
    tgt = SteadyStateTarget(model)
    d = np.array([0.5, -0.2])
    sp = np.array([1.0, -1.0])
    res = tgt.solve(d, sp, [1.0, 1.0], [-2.0, -5.0], [2.0, 5.0])
    m = model.matrices()
    # x = A x + B u + Bd d  =>  u = B^-1 ((I - A) x - Bd d)
    u_ref = np.linalg.solve(m["B"], (np.eye(2) - m["A"]) @ sp - m["Bd"] @ d)
    assert res.reachable
    np.testing.assert_allclose(res.u, u_ref, atol=1e-4)


def test_model_parameters_are_nlp_parameters_of_the_target():
    """An adapted constant changes the target without a rebuild: the same as a target
    built on a model that has that constant."""
    from chem_apc.models import create_model
    from chem_apc.optimization.steady_state import SteadyStateTarget as Target

    base = create_model("cstr_rto")
    slower = create_model("cstr_rto", {"A1": 0.7 * base.p["A1"]})
    cv = [base.index("outputs", "conversion"), base.index("outputs", "selectivity")]
    args = (base.nominal_disturbance(), [0.85, 0.26], [1.0, 1.0], *base.bounds("inputs"))
    target = Target(base, cv)
    solver = target.solver
    adapted = target.solve(*args, parameters={"A1": 0.7 * base.p["A1"]})
    fresh = Target(slower, cv).solve(*args)
    assert target.solver is solver and adapted.success and fresh.success
    assert adapted.u == pytest.approx(fresh.u, rel=1e-6)
    assert adapted.y == pytest.approx(fresh.y, rel=1e-6)
    nominal = target.solve(*args)
    assert abs(nominal.u[1] - adapted.u[1]) > 0.1


def test_regularisation_picks_the_reference_along_a_valley_of_equal_targets():
    """One CV (conversion) and two MVs: every (T, F) on the 0.85-conversion curve is as
    good; the target must be the one nearest u_ref (the RTO's MV targets), whatever the
    start, not wherever IPOPT happens to stop."""
    from chem_apc.models import create_model

    m = create_model("cstr_rto")
    target = SteadyStateTarget(m, [m.index("outputs", "conversion")])
    lo, hi = m.bounds("inputs")
    for guess in ([379.6, 3.714], [350.0, 2.0]):
        res = target.solve(
            m.nominal_disturbance(), [0.85], [1.0], lo, hi, u_ref=[380.0, 3.8118], u_guess=guess
        )
        assert res.success and res.u == pytest.approx([380.0, 3.8118], abs=0.01)
