"""Adaptation under known plant-model mismatch (the plant simulated with other kinetic
constants than the RTO's model): the adapted RTO reaches a point feasible on the plant
within 1 % of the plant's true optimum; the unadapted one does not."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.models.cstr_rto import CSTRRTO
from chem_apc.optimization import EconomicOptimizer
from chem_apc.optimization.adaptation import ModifierAdaptation, ParameterEstimator
from chem_apc.optimization.rto import RealTimeOptimizer, RTOSettings

# The plant's reactions are 30 % slower than the model's: with the model's optimum
# (F = 3.81 m3/h at 380 K) the plant's conversion is 0.80 < 0.85: infeasible.
PLANT = {"A1": 0.7 * 1.2e10, "A2": 0.7 * 3.5e9}


@pytest.fixture(scope="module")
def plant():
    model = CSTRRTO(**PLANT)
    d = model.nominal_disturbance()
    pv = model.parameter_vector()

    def respond(u):
        """The plant's steady state under u: (profit, [constraints, outputs])."""
        x = model.solve_steady_state(u, d)
        g = np.asarray(model.constraints_p(x, u, d, pv)[0], float).ravel()
        return float(model.profit(x, u, d)), np.concatenate([g, model.evaluate_outputs(x, u, d)])

    true = EconomicOptimizer(model).optimize()
    return model, respond, true


def _gap(plant, u):
    _, respond, true = plant
    profit, g = respond(u)
    return (true.profit - profit) / abs(true.profit), g[0]


def test_plant_optimum_is_set_by_the_active_conversion_limit(plant):
    _, _, true = plant
    assert true.ok and set(true.active) == {"T", "conversion"}
    kt = 0.85 / 0.15  # independent: X = k tau / (1 + k tau) = 0.85 at T = 380 K
    k = 0.7 * (1.2e10 * np.exp(-75000 / (8.314 * 380)) + 3.5e9 * np.exp(-68000 / (8.314 * 380)))
    assert true.u[1] == pytest.approx(10.0 * k / kt, rel=1e-6)


def test_unadapted_rto_is_infeasible_on_the_plant(plant):
    res = EconomicOptimizer(CSTRRTO()).optimize()
    _, conversion = _gap(plant, res.u)
    assert conversion < 0.85 - 0.04


def test_two_step_parameter_estimation_converges_in_one_iteration(plant):
    model = CSTRRTO()
    opt = EconomicOptimizer(model)
    est = ParameterEstimator(model, ["A1", "A2"], ["conversion", "selectivity"], [1e-3, 1e-3])
    plant_model = plant[0]
    u = model.nominal_input()
    history = []
    for _ in range(3):
        x = plant_model.solve_steady_state(u)
        y = plant_model.evaluate_outputs(x, u, plant_model.nominal_disturbance())
        e = est.estimate(u, y[[0, 1]])
        assert e.success
        u = opt.optimize(parameters=e.parameters).u
        history.append(_gap(plant, u))
    gap, conversion = history[0]
    assert abs(gap) < 0.01 and conversion >= 0.85 - 1e-6  # iteration 1: there
    assert est.parameters["A1"] == pytest.approx(PLANT["A1"], rel=1e-6)
    assert est.parameters["A2"] == pytest.approx(PLANT["A2"], rel=1e-6)


def test_gradient_modifiers_alone_do_not_move_a_constraint_set_optimum(plant):
    opt = EconomicOptimizer(CSTRRTO())
    ma = ModifierAdaptation(opt, constraints=[], gain=1.0)
    u = opt.model.nominal_input()
    for _ in range(4):
        u = opt.optimize(modifiers=ma.update(u, plant[1])).u
    _, conversion = _gap(plant, u)
    assert conversion < 0.85 - 0.001  # still infeasible on the plant


def test_modifier_adaptation_with_constraint_modifiers_converges(plant):
    opt = EconomicOptimizer(CSTRRTO())
    ma = ModifierAdaptation(opt, constraints=["conversion"], gain=1.0)
    u = opt.model.nominal_input()
    iterations = None
    for k in range(1, 11):
        res = opt.optimize(modifiers=ma.update(u, plant[1]))
        assert res.ok
        u = res.u
        gap, conversion = _gap(plant, u)
        if abs(gap) < 0.01 and conversion >= 0.85 - 1e-4:
            iterations = k
            break
    assert iterations is not None and iterations <= 5


def test_rto_cycle_adapts_at_steady_state_and_a_price_change_uses_the_adapted_model(plant):
    plant_model, respond, true = plant
    model = CSTRRTO()
    settings = RTOSettings(
        target_names=("T", "F"),
        max_move={"F": 2.0},
        trigger="steady_state",
        min_steps_between=10,
        estimated=("A1", "A2"),
        measured=("conversion", "selectivity"),
        sigma=(1e-3, 1e-3),
        ss_noise_floor=(1e-6, 1e-6),
        ss_max_drift=(1e-3, 1e-3),
    )
    rto = RealTimeOptimizer(model, settings)
    u, d = model.nominal_input(), model.nominal_disturbance()
    executions = []
    for _ in range(200):
        x = plant_model.solve_steady_state(u)
        y = plant_model.evaluate_outputs(x, u, d)
        if rto.observe(y):
            ex = rto.execute(y, u, d)
            executions.append(ex)
            u = rto.target_vector()
    assert executions and executions[0].estimation is not None
    gap, conversion = _gap(plant, u)
    assert abs(gap) < 0.01 and conversion >= 0.85 - 1e-6
    first_within = next(
        i
        for i, ex in enumerate(executions, 1)
        if abs(_gap(plant, [ex.targets["T"], ex.targets["F"]])[0]) < 0.01
    )
    assert first_within == 1  # adapted and optimal at the first steady state
    solver = rto.optimizer.solver
    rto.set_parameters({"feed_price": 60.0})
    ex = rto.reoptimize(d)
    assert rto.optimizer.solver is solver and ex.parameters["A1"] == pytest.approx(PLANT["A1"])
    plant_price = EconomicOptimizer(CSTRRTO(feed_price=60.0, **PLANT)).optimize()
    assert ex.optimum_targets["F"] == pytest.approx(plant_price.u[1], rel=1e-6)
