"""The six chapter plants added to the model core, checked against independent methods.

Each plant's chapter formulas are written again here in plain numpy; optima are found by
dense grids and, as a second solver, by IPOPT on the model's own CasADi functions
(steady state f(x, u, d) = 0, or x+ = x for a discrete model, plus the model's
steady-state constraints). Trajectory facts are checked with scipy's solve_ivp.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.models.discretize import discrete_linearization, rk4_step_function

R_GAS = 8.314
NEW_MODELS = (
    "cstr_rto",
    "multiproduct",
    "batch_reactor",
    "rl_cstr",
    "yield_energy",
    "reactor_column",
)


# ============================================================================ helpers
def _eval_map(fn: ca.Function, model, U: np.ndarray, X=None, D=None) -> np.ndarray:
    """Evaluate a model function column-wise: U is (nu, N); returns (n_out, N)."""
    n = U.shape[1]
    X = np.zeros((model.nx, n)) if X is None else X
    D = np.tile(model.nominal_disturbance()[:, None], (1, n)) if D is None else D
    return np.asarray(fn.map(n)(X, U, D), dtype=float)


def _ipopt_steady_optimum(model, d, w0) -> tuple[np.ndarray, np.ndarray, float]:
    """Maximise the model's profit over (x, u) at steady state; (x, u, profit)."""
    xs, us, ds = ca.SX.sym("x", model.nx), ca.SX.sym("u", model.nu), ca.SX.sym("d", model.nd)
    xd = {n: xs[i] for i, n in enumerate(model.state_names)}
    ud = {n: us[i] for i, n in enumerate(model.input_names)}
    dd = {n: ds[i] for i, n in enumerate(model.disturbance_names)}
    rhs = model.f(xs, us, ds)
    g = [rhs - xs if not model.continuous else rhs] if model.nx else []
    lbg, ubg = [0.0] * model.nx, [0.0] * model.nx
    for expr, lo, hi in model.steady_state_constraints(xd, ud, dd).values():
        g.append(expr)
        lbg.append(lo)
        ubg.append(hi)
    profit = model.profit(xs, us, ds)
    scale = max(abs(float(model.profit(w0[: model.nx], w0[model.nx :], d))), 1.0)
    nlp = {"x": ca.vertcat(xs, us), "p": ds, "f": -profit / scale, "g": ca.vertcat(*g)}
    solver = ca.nlpsol(
        "rto",
        "ipopt",
        nlp,
        {"ipopt.print_level": 0, "print_time": 0, "ipopt.tol": 1e-10, "ipopt.sb": "yes"},
    )
    lbx = np.concatenate([model.bounds("states")[0], model.bounds("inputs")[0]])
    ubx = np.concatenate([model.bounds("states")[1], model.bounds("inputs")[1]])
    sol = solver(x0=w0, p=d, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
    assert solver.stats()["success"], solver.stats()["return_status"]
    w = np.asarray(sol["x"], float).ravel()
    return w[: model.nx], w[model.nx :], -float(sol["f"]) * scale


def _argmax(values: np.ndarray) -> tuple[int, ...]:
    return np.unravel_index(np.nanargmax(values), values.shape)


# ============================================================================ all six
@pytest.mark.parametrize("name", NEW_MODELS)
def test_nominal_outputs_agree_with_the_model_at_the_nominal_point(name):
    model = create_model(name)
    x, u, d = model.nominal_state(), model.nominal_input(), model.nominal_disturbance()
    y = model.evaluate_outputs(x, u, d)
    nominal = np.array([v.nominal for v in model.outputs])
    np.testing.assert_allclose(y, nominal, rtol=5e-3, atol=1e-9)
    lo, hi = model.bounds("inputs")
    assert np.all(lo <= u) and np.all(u <= hi)


@pytest.mark.parametrize("name", NEW_MODELS)
def test_unknown_parameter_is_refused(name):
    with pytest.raises(ConfigError, match="no parameter"):
        create_model(name, {"not_a_parameter": 1.0})


# ============================================================================ 3.2 CSTR RTO
def _cstr_numpy(T, F, feed_price=50.0, plug_flow=False):
    """The chapter's 3.2 economics in numpy; (profit [$/h], conversion, selectivity)."""
    k1 = 1.2e10 * np.exp(-75000.0 / (R_GAS * T))
    k2 = 3.5e9 * np.exp(-68000.0 / (R_GAS * T))
    kt = (k1 + k2) * 10.0 / F
    conv = 1.0 - np.exp(-kt) if plug_flow else kt / (1.0 + kt)
    sel = k1 / (k1 + k2)
    mass = F * 1000.0
    heat_kw = mass * 4.18 * (T - 298.0) / 3600.0
    profit = mass * conv * (150.0 * sel + 40.0 * (1.0 - sel)) - feed_price * mass - 0.08 * heat_kw
    return profit, conv, sel


def _cstr_grid_optimum(feed_price=50.0, plug_flow=False):
    T = np.linspace(320.0, 380.0, 241)[:, None]
    F = np.linspace(0.5, 5.0, 9001)[None, :]
    profit, conv, _ = _cstr_numpy(T, F, feed_price, plug_flow)
    profit = np.where(conv >= 0.85, profit, np.nan)
    i = _argmax(profit)
    return float(T[i[0], 0]), float(F[0, i[1]]), float(profit[i])


def test_cstr_rto_steady_state_gives_the_cstr_conversion_not_plug_flow():
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()
    for T, F in [(320.0, 0.5), (350.0, 2.0), (380.0, 5.0), (365.0, 3.3)]:
        x = model.steady_state([T, F], d)
        assert np.max(np.abs(model.evaluate_rhs(x, [T, F], d))) < 1e-8
        y = dict(zip(model.output_names, model.evaluate_outputs(x, [T, F], d)))
        profit, conv, sel = _cstr_numpy(T, F)
        assert y["conversion"] == pytest.approx(conv, rel=1e-10)
        assert y["selectivity"] == pytest.approx(sel, rel=1e-10)
        assert float(model.profit(x, [T, F], d)) == pytest.approx(profit, rel=1e-9)
    # the tank state settles there from an empty tank too
    step = rk4_step_function(model, 0.5, substeps=10)
    x = np.array([0.0, 0.0, 0.0])
    for _ in range(400):
        x = np.asarray(step(x, [350.0, 2.0], d), float).ravel()
    np.testing.assert_allclose(x, model.steady_state([350.0, 2.0], d), rtol=1e-6)


def test_cstr_rto_optimum_is_on_the_conversion_constraint_near_36k():
    t_grid, f_grid, p_grid = _cstr_grid_optimum()
    assert t_grid == 380.0
    assert f_grid == pytest.approx(3.81, abs=0.01)
    assert p_grid == pytest.approx(36.0e3, rel=2e-3)
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()
    u0 = np.array([350.0, 2.0])
    x, u, profit = _ipopt_steady_optimum(model, d, np.concatenate([model.steady_state(u0, d), u0]))
    assert u[0] == pytest.approx(380.0, abs=1e-3)
    assert u[1] == pytest.approx(f_grid, abs=2e-3)
    assert profit == pytest.approx(p_grid, rel=1e-4)
    assert profit >= p_grid - 1.0  # the grid cannot beat the NLP
    conversion = model.evaluate_outputs(x, u, d)[model.index("outputs", "conversion")]
    assert conversion == pytest.approx(0.85, abs=1e-6)


def test_cstr_rto_chapter_plug_flow_corner_is_infeasible_for_a_cstr():
    t_pf, f_pf, p_pf = _cstr_grid_optimum(plug_flow=True)
    assert (t_pf, f_pf) == (380.0, 5.0) and p_pf == pytest.approx(95.0e3, rel=2e-3)
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()
    x = model.steady_state([380.0, 5.0], d)
    conversion = model.evaluate_outputs(x, [380.0, 5.0], d)[0]
    assert conversion < 0.82
    _, _, sel = _cstr_numpy(380.0, 5.0)
    assert sel == pytest.approx(0.272, abs=1e-3)


def test_cstr_rto_feed_price_moves_the_flow():
    assert _cstr_grid_optimum(40.0)[1] == pytest.approx(3.81, abs=0.01)
    t60, f60, p60 = _cstr_grid_optimum(60.0)
    assert t60 == 380.0 and f60 == pytest.approx(1.72, abs=0.01)
    assert _cstr_numpy(t60, f60)[1] > 0.9  # the constraint is no longer active
    model = create_model("cstr_rto", {"feed_price": 60.0})
    d = model.nominal_disturbance()
    u0 = np.array([370.0, 3.0])
    _, u, profit = _ipopt_steady_optimum(model, d, np.concatenate([model.steady_state(u0, d), u0]))
    assert u[1] == pytest.approx(f60, abs=5e-3) and profit == pytest.approx(p60, rel=1e-4)


def test_cstr_rto_energy_cost_is_negligible_next_to_feed_cost():
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()
    u = [380.0, 3.81]
    heat_kw = model.evaluate_outputs(model.steady_state(u, d), u, d)[4]
    assert heat_kw == pytest.approx(3.81 * 1000 * 4.18 * 82 / 3600, rel=1e-9)
    assert 0.08 * heat_kw / (50.0 * 3810.0) < 2e-4


# ============================================================================ 3.3 multi-product
def _multiproduct_numpy(feed, T, P, price_a=800.0):
    """The chapter's 3.3 profit [$/h], with its hard ``if total > 1`` rescaling."""
    tf = np.exp(-0.005 * (T - 400.0) ** 2)
    pf = 1.0 + 0.02 * (P - 20.0)
    a, b, c = 0.35 * tf * pf, 0.45 * (2.0 - tf), 0.20 + 0.0 * tf
    scale = np.maximum(1.0, a + b + c)
    revenue = feed * (price_a * a + 500.0 * b + 300.0 * c) / scale
    steam = feed * 2.5 * (T - 298.0) / 2000.0
    power = 50.0 * (P / 20.0) ** 0.8 + 10.0 * feed + 15.0
    cooling = feed * 500.0 / 40.0
    return revenue - 25.0 * steam - 0.1 * power - 0.5 * cooling - 200.0 * feed


def test_multiproduct_smooth_yields_stay_mass_balanced_and_close_to_the_chapter():
    model = create_model("multiproduct")
    T, P = np.meshgrid(np.linspace(350, 450, 101), np.linspace(10, 40, 61))
    U = np.vstack([np.full(T.size, 70.0), T.ravel(), P.ravel()])
    Y = _eval_map(model.h, model, U)
    total = Y[:3].sum(axis=0)
    assert np.all(total <= 1.0 + 1e-12)
    profit = _eval_map(model.profit, model, U).ravel()
    chapter = _multiproduct_numpy(70.0, T.ravel(), P.ravel())
    assert np.max(np.abs(profit - chapter) / np.abs(chapter)) < 0.02


@pytest.mark.parametrize("price_a", [600.0, 800.0, 1000.0])
def test_multiproduct_optimum_sits_on_capacity_and_pressure_bounds(price_a):
    feed = np.linspace(40, 100, 31)[:, None, None]
    T = np.linspace(350, 450, 501)[None, :, None]
    P = np.linspace(10, 40, 151)[None, None, :]
    profit = _multiproduct_numpy(feed, T, P, price_a)
    i = _argmax(profit)
    assert feed.ravel()[i[0]] == 100.0 and P.ravel()[i[2]] == 40.0
    assert T.ravel()[i[1]] == pytest.approx(400.0, abs=0.3)
    model = create_model("multiproduct", {"price_A": price_a})
    _, u, best = _ipopt_steady_optimum(model, [], np.array([60.0, 380.0, 20.0]))
    assert u[0] == pytest.approx(100.0, abs=1e-4) and u[2] == pytest.approx(40.0, abs=1e-4)
    assert u[1] == pytest.approx(400.0, abs=0.3)
    assert best == pytest.approx(float(profit[i]), rel=2e-3)
    if price_a == 800.0:
        assert best == pytest.approx(38.3e3, rel=2e-3)


# ============================================================================ 3.6 batch
def _batch_k(T):
    return 1.0e8 * np.exp(-70000.0 / (R_GAS * T)), 5.0e7 * np.exp(-65000.0 / (R_GAS * T))


def test_batch_side_reaction_is_2p4_to_3p3_times_faster():
    ratio = [k2 / k1 for k1, k2 in map(_batch_k, np.linspace(320.0, 380.0, 61))]
    assert min(ratio) == pytest.approx(2.434, abs=1e-3)
    assert max(ratio) == pytest.approx(3.275, abs=1e-3)
    assert np.all(np.diff(ratio) < 0)  # hotter is better for B
    model = create_model("batch_reactor")
    for T in (320.0, 351.0, 380.0):
        rhs = model.evaluate_rhs([6.0, 2.0, 1.0], [T], [])
        k1, k2 = _batch_k(T)
        np.testing.assert_allclose(rhs, [-6 * k1, 6 * k1 - 2 * k2, 2 * k2], rtol=1e-12)


def test_batch_best_product_at_constant_temperature_is_about_2p2():
    peaks = {}
    for T in np.linspace(320.0, 380.0, 13):
        k1, k2 = _batch_k(T)
        sol = solve_ivp(
            lambda t, c, k1=k1, k2=k2: [-k1 * c[0], k1 * c[0] - k2 * c[1], k2 * c[1]],
            (0.0, 120.0),
            [10.0, 0.0, 0.0],
            rtol=1e-10,
            atol=1e-12,
            dense_output=True,
        )
        peaks[T] = sol.sol(np.linspace(0.0, 120.0, 2401))[1].max()
    assert max(peaks.values()) == pytest.approx(2.2095, abs=1e-3)
    assert max(peaks, key=peaks.get) == 380.0
    model = create_model("batch_reactor")
    c_b, t_peak = model.peak_product(380.0)
    assert c_b == pytest.approx(peaks[380.0], abs=1e-4)
    assert t_peak == pytest.approx(26.0, abs=0.1)
    assert c_b < 7.5 / 3


def test_batch_optimal_temperature_path_cannot_beat_2p21():
    """Direct multiple shooting, 1-min moves within 320-380 K and 2 K/min, from 340 K."""
    model = create_model("batch_reactor")
    step = rk4_step_function(model, 1.0, substeps=4)
    n = 60
    opti = ca.Opti()
    X = opti.variable(3, n + 1)
    T = opti.variable(1, n)
    opti.subject_to(X[:, 0] == [10.0, 0.0, 0.0])
    opti.subject_to(opti.bounded(320.0, T, 380.0))
    opti.subject_to(opti.bounded(-2.0, T[0] - 340.0, 2.0))
    for k in range(n):
        opti.subject_to(X[:, k + 1] == step(X[:, k], T[k], ca.DM(0, 1)))
        if k:
            opti.subject_to(opti.bounded(-2.0, T[k] - T[k - 1], 2.0))
    opti.minimize(-X[1, n])
    opti.set_initial(T, 360.0)
    opti.set_initial(X, np.tile([[5.0], [2.0], [3.0]], (1, n + 1)))
    opti.solver("ipopt", {"print_time": 0}, {"print_level": 0, "sb": "yes", "tol": 1e-9})
    sol = opti.solve()
    best = float(sol.value(X[1, n]))
    bound = model.peak_product(380.0)[0]
    assert 2.0 < best <= bound + 1e-6
    assert best == pytest.approx(bound, abs=0.05)


# ============================================================================ 3.7 RL CSTR
def _rl_k(T):
    return 1.0e9 * np.exp(-72000.0 / (R_GAS * T))


def test_rl_cstr_three_mol_per_litre_needs_about_373_k():
    t_star = brentq(lambda T: _rl_k(T) - 0.05 * (8.0 / 3.0 - 1.0), 320.0, 380.0, xtol=1e-10)
    assert t_star == pytest.approx(373.1, abs=0.1)
    model = create_model("rl_cstr")
    assert model.min_temperature_for(3.0) == pytest.approx(t_star, abs=1e-6)
    assert abs(model.evaluate_rhs([3.0], [0.05, t_star], [8.0])[0]) < 1e-9
    F, T = np.meshgrid(np.linspace(0.05, 0.15, 101), np.linspace(320.0, 380.0, 601))
    c_ss = 8.0 * F / (F + _rl_k(T))
    assert np.all(c_ss[T < t_star - 1e-6] > 3.0)
    assert np.any(np.abs(c_ss[T > t_star] - 3.0) < 0.01)
    with pytest.raises(ConfigError, match="above the 380.0 K limit"):
        model.min_temperature_for(1.0)


def test_rl_cstr_steady_state_and_limits():
    model = create_model("rl_cstr")
    for F, T in [(0.05, 320.0), (0.1, 350.0), (0.15, 380.0)]:
        c = model.steady_state([F, T], [8.0])
        assert c[0] == pytest.approx(8.0 * F / (F + _rl_k(T)), rel=1e-12)
        assert abs(model.evaluate_rhs(c, [F, T], [8.0])[0]) < 1e-12
    lo, hi = model.bounds("inputs")
    assert list(lo) == [0.05, 320.0] and list(hi) == [0.15, 380.0]
    assert model.inputs[1].rate_limit * model.sample_time == 5.0
    assert (model.p["k0"], model.p["Ea"]) == (1.0e9, 72000.0)


# ============================================================================ 3.8 yield/energy
def _chapter_yield_score(T, P, W):
    return (
        0.5
        + 0.4 / (1.0 + np.exp(-(T - 380.0) / 10.0))
        + 0.2 * np.log(P / 10.0) / np.log(5.0)
        + 0.15 * np.sqrt(W / 50.0)
    )


def _yield_energy_grid():
    axes = [
        np.linspace(350, 420, 36),
        np.linspace(10, 50, 21),
        np.linspace(1, 5, 9),
        np.linspace(50, 200, 31),
    ]
    mesh = np.meshgrid(*axes, indexing="ij")
    return axes, np.vstack([m.ravel() for m in mesh])


def test_yield_energy_yield_saturates_below_one():
    model = create_model("yield_energy")
    axes, U = _yield_energy_grid()
    Y = _eval_map(model.h, model, U)
    score = _chapter_yield_score(U[0], U[1], U[3])
    assert score.max() == pytest.approx(1.393, abs=1e-3)  # the chapter's "yield"
    assert Y[0].max() < 0.99 and Y[0].min() > 0.6
    low = score <= 0.7
    assert np.all(np.abs(Y[0][low] - score[low]) / score[low] < 0.02)
    order = np.argsort(score)
    assert np.all(np.diff(Y[0][order]) >= -1e-12)  # same ranking as the chapter's score
    np.testing.assert_allclose(Y[1], U[2] * Y[0], rtol=1e-12)
    heating = U[2] * 1000.0 * 4.18 * (U[0] - 300.0) / 3600.0
    np.testing.assert_allclose(Y[2], heating + 10.0 * U[2] * (U[1] / 10.0) ** 1.2, rtol=1e-12)


def test_yield_energy_catalyst_optimum_is_interior_once_catalyst_costs():
    axes, U = _yield_energy_grid()
    shape = tuple(len(a) for a in axes)
    for price, interior in [(200.0, True), (0.0, False)]:
        model = create_model("yield_energy", {"catalyst_price": price})
        profit = _eval_map(model.profit, model, U).reshape(shape)
        i = _argmax(profit)
        w_grid = axes[3][i[3]]
        _, u, best = _ipopt_steady_optimum(model, [], model.nominal_input())
        assert best >= profit[i] - 1e-6
        if interior:
            assert 100.0 < w_grid < 150.0
            assert u[3] == pytest.approx(w_grid, abs=5.0)
            assert 60.0 < u[3] < 190.0
        else:
            assert w_grid == 200.0 and u[3] == pytest.approx(200.0, abs=1e-4)


# ============================================================================ 3.9 reactor+column
def _reactor_column_numpy(T, R, chapter=False, feed=10.0):
    """3.9 profit [$/h] and purity: the chapter's, or with smooth purity and heat costed."""
    yld = 0.75 + 0.002 * (T - 370.0)
    if chapter:
        purity = np.minimum(0.99, 0.90 + 0.15 * (1.0 - np.exp(-0.5 * (R - 2.0))))
    else:
        purity = 0.99 - 0.09 * np.exp(-(0.075 / 0.09) * (R - 2.0))
    heat = 50.0 + 0.5 * (T - 350.0) ** 2
    profit = (
        120.0 * feed * yld * purity
        - 50.0 * feed
        - 25.0 * (2.0 + 0.8 * R)
        - 0.1 * (30.0 + 5.0 * R)
        - (0.0 if chapter else 0.1 * heat)
    )
    return profit, purity


def test_reactor_column_keeps_the_chapter_apc_model():
    model = create_model("reactor_column")
    x0, u0, d0 = [373.0, 3.4], [0.2, -0.1], [10.0, 0.0]
    lin = discrete_linearization(model, x0, u0, d0)
    np.testing.assert_array_equal(lin["A"], [[0.90, 0.05], [0.0, 0.85]])
    np.testing.assert_array_equal(lin["B"], [[0.8, 0.0], [0.0, 0.6]])
    x = np.array(model.steady_state(u0, d0))
    np.testing.assert_allclose(model.evaluate_rhs(x, u0, d0), x, atol=1e-12)
    xk = model.nominal_state()
    for _ in range(400):
        xk = model.evaluate_rhs(xk, u0, d0)
    np.testing.assert_allclose(xk, x, atol=1e-9)
    np.testing.assert_allclose(model.steady_input(x, d0), u0, atol=1e-12)
    lo, hi = model.bounds("inputs")
    for corner in ([350.0, 2.0], [390.0, 5.0], [350.0, 5.0], [390.0, 2.0]):
        u = model.steady_input(corner, d0)
        assert np.all(lo <= u) and np.all(u <= hi), (corner, u)


def test_reactor_column_chapter_optimum_is_on_the_bound_and_the_kink():
    T = np.linspace(350.0, 390.0, 801)[:, None]
    R = np.linspace(2.0, 5.0, 3001)[None, :]
    profit, purity = _reactor_column_numpy(T, R, chapter=True)
    i = _argmax(np.where(purity >= 0.95, profit, np.nan))
    assert T[i[0], 0] == 390.0
    assert R[0, i[1]] == pytest.approx(2.0 - 2.0 * math.log(0.4), abs=2e-3)  # 3.833


def test_reactor_column_rto_optimum_is_interior_with_heat_costed():
    T = np.linspace(350.0, 390.0, 4001)[:, None]
    R = np.linspace(2.0, 5.0, 3001)[None, :]
    profit, purity = _reactor_column_numpy(T, R)
    i = _argmax(np.where(purity >= 0.95, profit, np.nan))
    t_grid, r_grid, p_grid = T[i[0], 0], R[0, i[1]], profit[i]
    assert t_grid == pytest.approx(373.1, abs=0.1) and r_grid == pytest.approx(3.44, abs=0.01)
    assert p_grid == pytest.approx(218.6, abs=0.2)
    model = create_model("reactor_column")
    d = model.nominal_disturbance()
    x, u, best = _ipopt_steady_optimum(
        model, d, np.concatenate([model.nominal_state(), model.nominal_input()])
    )
    assert x[0] == pytest.approx(t_grid, abs=0.02) and x[1] == pytest.approx(r_grid, abs=2e-3)
    assert best == pytest.approx(p_grid, abs=1e-3) and best >= p_grid - 1e-9
    assert model.evaluate_outputs(x, u, d)[3] > 0.955  # purity constraint not active


def test_reactor_column_purity_is_smooth_below_its_cap_and_matches_the_chapter_at_r2():
    model = create_model("reactor_column")
    R = np.linspace(2.0, 5.0, 301)
    X = np.vstack([np.full(R.size, 370.0), R])
    Y = _eval_map(model.h, model, np.zeros((2, R.size)), X=X)
    purity = Y[3]
    assert np.all(purity < 0.99) and np.all(np.diff(purity) > 0)
    assert purity[0] == pytest.approx(0.90, abs=1e-12)
    slope = model.linearize([370.0, 2.0], [0, 0], [10.0, 0.0])["C"][3, 1]
    assert slope == pytest.approx(0.075, rel=1e-9)  # the chapter's slope at R = 2
    chapter = _reactor_column_numpy(370.0, R, chapter=True)[1]
    assert np.max(np.abs(purity - chapter)) < 0.021
