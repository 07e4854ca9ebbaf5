"""Modifier adaptation under structural mismatch with an active output constraint.

The plant is the three-reaction Williams-Otto reactor, the RTO's model the classic
two-reaction approximation (test/unit/williams_otto.py, both written as a user writes a
plant). The limits are put the documented way, ``extra_limits``, on mass fractions that
are both states and outputs: ``X_G <= 0.08`` (active at the plant's optimum) and
``X_A <= 0.10`` (active at the model's optimum, not at the plant's). The plant's optimum is
computed independently: SciPy's SLSQP over the plant's balances written again in numpy
(fsolve for the steady state), checked against a dense grid.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import minimize
from williams_otto import (
    WilliamsOttoModel,
    WilliamsOttoPlant,
    plant_profit_numpy,
    plant_steady_state_numpy,
)

from chem_apc.errors import ConfigError
from chem_apc.models.cstr_rto import CSTRRTO
from chem_apc.optimization import EconomicOptimizer, ModifierAdaptation

LIMITS = {"X_G": (0.0, 0.08), "X_A": (0.0, 0.10)}
X_A, X_G = 0, 4  # positions in the plant's numpy state (A, B, C, E, G, P)
SCALE = 1.0  # the mass fractions' scale (range 0..1)


@pytest.fixture(scope="module")
def plant_optimum():
    """(u, profit) of the plant's constrained optimum: SLSQP on the numpy plant."""
    guess = {"x": None}

    def steady(u):
        guess["x"] = plant_steady_state_numpy(u, guess["x"])
        return guess["x"]

    def constraints(u):
        x = steady(u)
        return np.array([LIMITS["X_G"][1] - x[X_G], LIMITS["X_A"][1] - x[X_A]])

    best = None
    for start in ([4.0, 80.0], [5.5, 90.0], [3.5, 95.0]):
        res = minimize(
            lambda u: -plant_profit_numpy(u, steady(u)),
            start,
            method="SLSQP",
            bounds=[(3.0, 6.0), (70.0, 100.0)],
            constraints=[{"type": "ineq", "fun": constraints}],
            options={"ftol": 1e-12, "maxiter": 300},
        )
        assert res.success, res.message
        if best is None or res.fun < best.fun:
            best = res
    return best.x, -best.fun


def test_the_independent_plant_optimum_is_set_by_the_output_limit(plant_optimum):
    u, profit = plant_optimum
    x = plant_steady_state_numpy(u)
    assert x[X_G] == pytest.approx(0.08, abs=1e-8) and x[X_A] < 0.10 - 1e-3
    # a dense grid over the feasible set finds nothing better (to its resolution)
    best = -np.inf
    for fb in np.linspace(4.6, 5.4, 81):
        x = None
        for T in np.linspace(82.0, 87.0, 101):
            x = plant_steady_state_numpy([fb, T], x)
            if x[X_G] <= 0.08 and x[X_A] <= 0.10:
                best = max(best, plant_profit_numpy([fb, T], x))
    assert profit >= best - 1e-9 and profit - best < 5e-4 * profit  # grid: 0.01 kg/s, 0.05 K
    # and the package's optimiser on the plant itself agrees
    res = EconomicOptimizer(WilliamsOttoPlant(), extra_limits=LIMITS).optimize()
    assert res.ok and res.profit == pytest.approx(profit, rel=1e-7)
    np.testing.assert_allclose(res.u, u, rtol=1e-4)


class Plant:
    """The plant at steady state, measured as the model's constraint vector."""

    def __init__(self, model):
        self.truth = WilliamsOttoPlant()
        self.order = [self.truth.output_names.index(n) for n in model.output_names]
        self.x = None
        self.evaluations = 0

    def __call__(self, u):
        self.evaluations += 1
        u = np.asarray(u, float)
        self.x = self.truth.solve_steady_state(u, x_guess=self.x)
        y = self.truth.evaluate_outputs(self.x, u, np.zeros(0))[self.order]
        return float(self.truth.profit(self.x, u, np.zeros(0))), y


def test_modifier_adaptation_reaches_the_plant_optimum_with_an_output_limit(plant_optimum):
    _, best = plant_optimum
    model = WilliamsOttoModel()
    opt = EconomicOptimizer(model, extra_limits=LIMITS)
    unadapted = opt.optimize()
    assert set(unadapted.active) == {"X_A", "X_G"}
    plant = Plant(model)
    ma = ModifierAdaptation(opt)  # default: every limited output takes its modifiers
    assert set(ma.modified) == {"X_A", "X_G"}
    u = model.nominal_input()
    for _ in range(10):  # the package's own forward-difference plant gradients
        res = opt.optimize(modifiers=ma.update(u, plant))
        assert res.ok, res.message
        u = res.u
    profit, y = plant(u)
    assert (best - profit) / abs(best) < 0.005
    for name, (lo, hi) in LIMITS.items():
        value = y[model.output_names.index(name)]
        assert lo - 1e-6 * SCALE <= value <= hi + 1e-6 * SCALE, (name, value)
    # active and margins describe the modified problem that was solved ...
    assert res.active == ("X_G",)
    assert res.margins["X_G"] == pytest.approx(0.0, abs=1e-6)
    assert res.margins["X_A"] == pytest.approx(0.10 - y[model.output_names.index("X_A")], abs=1e-4)
    # ... the unmodified model's own prediction beside them (X_G off by the mismatch)
    mismatch = res.model_constraints["X_G"] - res.constraints["X_G"]
    assert abs(mismatch) > 1e-3
    assert res.model_margins["X_G"] == pytest.approx(res.margins["X_G"] - mismatch, abs=1e-12)
    # ... and the plant's measured margins at the point the modifiers were computed
    assert res.plant_margins["X_G"] == pytest.approx(0.0, abs=1e-5)
    assert res.plant_margins["X_A"] == pytest.approx(res.margins["X_A"], abs=1e-4)
    assert plant.evaluations <= 10 * 3 + 1  # nu + 1 plant steady states per iteration


def test_without_the_output_modifier_the_plant_is_infeasible_or_suboptimal(plant_optimum):
    """The check can fail: constraint modifiers only on X_A leave the X_G limit where the
    model puts it (what a fixed state bound did before), and the plant ends below its
    optimum."""
    _, best = plant_optimum
    model = WilliamsOttoModel()
    opt = EconomicOptimizer(model, extra_limits=LIMITS)
    plant = Plant(model)
    ma = ModifierAdaptation(opt, constraints=["X_A"])
    u = model.nominal_input()
    for _ in range(10):
        u = opt.optimize(modifiers=ma.update(u, plant)).u
    profit, y = plant(u)
    x_g = y[model.output_names.index("X_G")]
    # the model's X_G limit binds where the plant's X_G is 0.073: 4.4 % below the optimum
    assert x_g < 0.08 - 1e-3 and (best - profit) / abs(best) > 0.01


def test_a_limit_on_a_state_that_is_no_output_is_refused_with_how_to_declare_it():
    opt = EconomicOptimizer(CSTRRTO(), extra_limits={"C_B": (0.0, 700.0)})
    assert opt.fixed_state_limits == ("C_B",)
    with pytest.raises(ConfigError, match=r"\['C_B'\].*declare each as an output"):
        ModifierAdaptation(opt)
    opt.set_limits({})
    ma = ModifierAdaptation(opt)
    opt.set_limits({"C_B": (0.0, 700.0)})
    with pytest.raises(ConfigError, match="steady_state_constraints"):
        ma.update(opt.model.nominal_input(), lambda u: (0.0, np.zeros(opt.ng)))


def test_a_plant_response_of_the_wrong_size_is_refused():
    opt = EconomicOptimizer(WilliamsOttoModel(), extra_limits=LIMITS)
    plant = WilliamsOttoPlant()

    def unordered(u):  # the plant's own 6 outputs, not the model's 5
        x = plant.solve_steady_state(u)
        return float(plant.profit(x, u, np.zeros(0))), plant.evaluate_outputs(x, u, np.zeros(0))

    with pytest.raises(ConfigError, match="one per optimizer.constraint_names"):
        ModifierAdaptation(opt).update(opt.model.nominal_input(), unordered)
