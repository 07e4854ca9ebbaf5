"""Economic optimiser against independent methods: dense grids over the inputs with the
models' closed-form steady states, and SciPy's SLSQP on the same formulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import minimize

from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.optimization import EconomicOptimizer, EconomicStatus
from chem_apc.optimization.executor import make_executor


def _mesh(*grids) -> np.ndarray:
    """Every combination of the grids' points, one column per point."""
    mesh = np.meshgrid(*grids, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=0)


def _grid_best(profit: np.ndarray, feasible: np.ndarray, points: np.ndarray):
    masked = np.where(feasible, profit, -np.inf)
    i = int(np.argmax(masked))
    return float(masked[i]), points[:, i]


def test_cstr_rto_optimum_matches_dense_grid_and_seed_notes():
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()
    res = EconomicOptimizer(model).optimize()
    assert res.status is EconomicStatus.OPTIMAL and res.solver_status == "Solve_Succeeded"
    U = _mesh(np.linspace(320, 380, 61), np.linspace(0.5, 5.0, 1801))
    T, F = U
    k1 = 1.2e10 * np.exp(-75000.0 / (8.314 * T))  # closed-form steady state, in numpy
    k2 = 3.5e9 * np.exp(-68000.0 / (8.314 * T))
    tau = 10.0 / F
    c_a = 1000.0 / (1 + (k1 + k2) * tau)
    X = np.stack([c_a, k1 * tau * c_a, k2 * tau * c_a])
    D = np.repeat(d[:, None], U.shape[1], axis=1)
    profit = np.asarray(model.profit.map(U.shape[1])(X, U, D)).ravel()
    grid_best, grid_u = _grid_best(profit, 1.0 - c_a / 1000.0 >= 0.85, U)
    # the grid (spacing 0.0025 m3/h) can only be below the true optimum, by little
    assert grid_best <= res.profit + 1e-6
    assert res.profit - grid_best < 0.002 * abs(res.profit)
    assert res.u == pytest.approx([380.0, grid_u[1]], abs=0.003)
    assert res.profit == pytest.approx(36.0e3, rel=0.002)  # SEED_NOTES: about 36.0 k$/h
    assert res.u[1] == pytest.approx(3.81, abs=0.005)
    assert set(res.active) == {"T", "conversion"}
    assert res.constraints["conversion"] == pytest.approx(0.85, abs=1e-7)
    assert res.x == pytest.approx(model.steady_state(res.u, d), rel=1e-7)


def test_multiproduct_optimum_matches_dense_grid():
    model = create_model("multiproduct")
    res = EconomicOptimizer(model, multistart=3).optimize()
    assert res.ok and res.starts == 4
    U = _mesh(np.linspace(40, 100, 13), np.linspace(350, 450, 201), np.linspace(10, 40, 31))
    n = U.shape[1]
    profit = np.asarray(model.profit.map(n)(np.zeros((0, n)), U, np.zeros((0, n)))).ravel()
    grid_best, grid_u = _grid_best(profit, np.ones(n, bool), U)
    assert grid_best <= res.profit + 1e-6
    assert res.profit - grid_best < 1e-3 * res.profit
    assert res.u == pytest.approx(grid_u, abs=0.5)
    assert res.profit == pytest.approx(38.3e3, rel=0.002)  # the model's docstring
    assert {"feed_rate", "pressure"} <= set(res.active)


def test_reactor_column_optimum_matches_dense_grid_over_the_states():
    model = create_model("reactor_column")
    d = model.nominal_disturbance()
    res = EconomicOptimizer(model).optimize()
    assert res.ok
    X = _mesh(np.linspace(350, 390, 401), np.linspace(2, 5, 301))
    n = X.shape[1]
    m = model.matrices()  # closed form: the input that holds x, u = B^-1 (I - A)(x - x_op)
    U = np.linalg.solve(m["B"], (np.eye(2) - m["A"]) @ (X - np.array([[370.0], [3.5]])))
    D = np.repeat(d[:, None], n, axis=1)
    profit = np.asarray(model.profit.map(n)(X, U, D)).ravel()
    purity = np.asarray(model.h.map(n)(X, U, D))[model.index("outputs", "purity")]
    lo, hi = model.bounds("inputs")
    ok = np.all((U >= lo[:, None] - 1e-12) & (U <= hi[:, None] + 1e-12), axis=0)
    grid_best, grid_x = _grid_best(profit, ok & (purity >= 0.95), X)
    assert grid_best <= res.profit + 1e-6
    assert res.profit - grid_best < 1e-4 * abs(res.profit)
    assert res.x == pytest.approx(grid_x, abs=0.11)
    assert res.x[0] == pytest.approx(373.1, abs=0.1)  # docstring: about 373 K, R about 3.44
    assert res.x[1] == pytest.approx(3.44, abs=0.01)


def test_second_solver_slsqp_agrees_on_cstr_rto():
    """SciPy SLSQP on the reduced problem (closed-form steady state) as a second solver."""
    model = create_model("cstr_rto")
    d = model.nominal_disturbance()

    def neg_profit(u):
        return -float(model.profit(model.steady_state(u, d), u, d)) / 1e4

    def conversion(u):
        return 1.0 - model.steady_state(u, d)[0] / d[0] - 0.85

    sol = minimize(
        neg_profit,
        [350.0, 2.0],
        method="SLSQP",
        bounds=[(320, 380), (0.5, 5.0)],
        constraints=[{"type": "ineq", "fun": conversion}],
        options={"ftol": 1e-12, "maxiter": 500},
    )
    res = EconomicOptimizer(model).optimize()
    assert sol.success
    assert res.u == pytest.approx(sol.x, rel=1e-5)
    assert res.profit == pytest.approx(-sol.fun * 1e4, rel=1e-6)


def test_price_change_is_a_parameter_not_a_rebuild():
    model = create_model("cstr_rto")
    opt = EconomicOptimizer(model)
    solver = opt.solver
    base = opt.optimize()
    cheaper = opt.optimize(parameters={"feed_price": 60.0})
    assert opt.solver is solver  # the same NLP object
    assert cheaper.ok and cheaper.u[1] < base.u[1] - 1.0
    # the independent check: the same optimum as an optimiser built on a model with that price
    fresh = EconomicOptimizer(create_model("cstr_rto", {"feed_price": 60.0})).optimize()
    assert cheaper.u == pytest.approx(fresh.u, rel=1e-7)
    assert cheaper.profit == pytest.approx(fresh.profit, rel=1e-9)
    # a constraint limit that is a model parameter moves the optimum too
    stricter = opt.optimize(parameters={"min_conversion": 0.9})
    assert stricter.constraints["conversion"] == pytest.approx(0.9, abs=1e-7)


def test_infeasible_and_bad_inputs_have_a_status_and_keep_the_last_optimum():
    model = create_model("cstr_rto")
    opt = EconomicOptimizer(model)
    good = opt.optimize()
    opt.set_limits({"F": (4.9, 5.0)})  # conversion >= 0.85 impossible at these flows
    res = opt.optimize()
    assert res.status is EconomicStatus.INFEASIBLE and "previous targets" in res.message
    assert opt.last_optimal is good
    opt.set_limits({"F": (0.5, 1.0), "conversion": (0.0, 0.5)})  # contradicts 0.85
    assert opt.optimize().status is EconomicStatus.INFEASIBLE
    opt.set_limits({})
    assert opt.optimize().ok
    with pytest.raises(ConfigError, match="finite"):
        opt.optimize(parameters={"feed_price": math.nan})
    with pytest.raises(ConfigError, match="no parameter"):
        opt.optimize(parameters={"feed_prize": 1.0})
    with pytest.raises(ConfigError, match="no such input"):
        opt.set_limits({"flow": (0, 1)})
    with pytest.raises(ConfigError, match="no economics"):
        EconomicOptimizer(create_model("nonlinear_cstr"))


def test_output_limit_from_a_scenario():
    model = create_model("cstr_rto")
    res = EconomicOptimizer(model, extra_limits={"product_rate": (0.0, 500.0)}).optimize()
    assert res.ok and res.y[model.index("outputs", "product_rate")] == pytest.approx(500.0)
    assert "product_rate" in res.active and "product_rate" in res.constraints


def test_multistart_through_a_process_pool_finds_the_same_optimum():
    model = create_model("cstr_rto")
    executor = make_executor("pool", workers=2)
    try:
        res = EconomicOptimizer(model, multistart=3, executor=executor).optimize()
    finally:
        executor.close()
    local = EconomicOptimizer(model).optimize()
    assert res.ok and res.starts == 4 and res.distinct_optima == 1
    assert res.profit == pytest.approx(local.profit, rel=1e-9)


class UserReactor(ProcessModel):
    """A user's plant written in the test (README "Add your own plant"): A -> B in a tank
    of volume V with flow F. Steady state: c_B = c_in k V / (F + k V).
    Profit: price c_B F - feed F - pump F^2 [$/h]."""

    name = "test_user_reactor"
    states = (
        Variable("c_A", "kg/m3", 0.0, 100.0, 5.0),
        Variable("c_B", "kg/m3", 0.0, 100.0, 5.0),
    )
    inputs = (Variable("F", "m3/h", 0.1, 10.0, 1.0),)
    disturbances = (Variable("c_in", "kg/m3", 0.0, 100.0, 10.0),)
    outputs = states
    parameters = (
        Parameter("k", 0.5, "1/h"),
        Parameter("V", 4.0, "m3"),
        Parameter("price", 3.0, "$/kg"),
        Parameter("pump", 0.4, "$ h/m6"),
    )
    time_unit = "h"

    def dynamics(self, x, u, d):
        p = self.p
        dil = u["F"] / p["V"]
        return [
            dil * (d["c_in"] - x["c_A"]) - p["k"] * x["c_A"],
            -dil * x["c_B"] + p["k"] * x["c_A"],
        ]

    def economics(self, x, u, d):
        p = self.p
        return p["price"] * x["c_B"] * u["F"] - p["pump"] * u["F"] ** 2 - 1.0 * u["F"]


def test_users_own_model_gets_the_optimiser_for_free():
    model = UserReactor()
    res = EconomicOptimizer(model).optimize()
    assert res.ok
    k, V, c_in, price, pump = 0.5, 4.0, 10.0, 3.0, 0.4

    def profit(F):
        c_b = c_in * k * V / (F + k * V)
        return price * c_b * F - pump * F**2 - F

    grid = np.linspace(0.1, 10.0, 99001)
    best = grid[np.argmax(profit(grid))]
    assert res.u[0] == pytest.approx(best, abs=2e-4)
    assert res.profit == pytest.approx(profit(best), rel=1e-7)
    assert model.parametric
    again = EconomicOptimizer(model).optimize(parameters={"price": 4.0})
    assert again.u[0] > res.u[0]


def test_yield_energy_optimum_matches_dense_grid_and_slsqp():
    """helper E's model (not parametric yet: its math.log falls back to numeric values)."""
    model = create_model("yield_energy")
    res = EconomicOptimizer(model, multistart=4).optimize()
    assert res.ok and res.distinct_optima == 1
    lo, hi = model.bounds("inputs")
    U = _mesh(*[np.linspace(a, b, 13) for a, b in zip(lo, hi)])
    n = U.shape[1]
    profit = np.asarray(model.profit.map(n)(np.zeros((0, n)), U, np.zeros((0, n)))).ravel()
    grid_best, grid_u = _grid_best(profit, np.ones(n, bool), U)
    assert grid_best <= res.profit + 1e-6
    sol = minimize(
        lambda u: -float(model.profit([], u, [])),
        grid_u,
        method="SLSQP",
        bounds=list(zip(lo, hi)),
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.profit == pytest.approx(-sol.fun, rel=1e-6)
    assert res.u == pytest.approx(sol.x, rel=1e-3)
