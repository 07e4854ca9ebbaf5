"""Model parameters as symbols: f_p, h_p, profit_p and constraints_p take the parameter
vector; the 3-argument functions keep the model's values; the generic steady-state solve
agrees with the models' closed forms."""

from __future__ import annotations

import math

import casadi as ca
import numpy as np
import pytest

from chem_apc.errors import ConfigError, SolverError
from chem_apc.models import available_models, create_model
from chem_apc.models.base import Parameter, ProcessModel, Variable


@pytest.mark.parametrize("name", available_models())
def test_parametric_functions_equal_a_model_built_with_those_values(name):
    model = create_model(name)
    x, u, d = model.nominal_state(), model.nominal_input(), model.nominal_disturbance()
    assert np.allclose(
        np.asarray(model.f_p(x, u, d, model.parameter_vector())), np.asarray(model.f(x, u, d))
    )
    if not model.parametric:
        assert "math" in model.parametric_error
        return
    # 10 % away from each value, inwards where 10 % more would leave the declared range
    changed = {
        p.name: model.p[p.name] * (1.1 if p.contains(model.p[p.name] * 1.1) else 0.9)
        for p in model.parameters
        if model.p[p.name]
    }
    other = create_model(name, changed)
    pv = model.parameter_vector(changed)
    pairs = [(model.f_p, other.f), (model.h_p, other.h)]
    if model.profit_p is not None:
        pairs.append((model.profit_p, other.profit))
    for fp, f in pairs:
        a, b = np.asarray(fp(x, u, d, pv), float), np.asarray(f(x, u, d), float)
        assert np.allclose(a, b, rtol=1e-12, equal_nan=True)


def test_cstr_rate_constants_and_limits_are_symbols():
    model = create_model("cstr_rto")
    p = ca.SX.sym("p", model.n_parameters)
    x, u, d = model.symbols
    rhs = model.f_p(x, u, d, p)
    for name in ("A1", "E1", "A2", "E2", "V"):
        assert ca.depends_on(rhs, p[model.parameter_names.index(name)])
    _, lo, _ = model.constraints_p(x, u, d, p)
    assert ca.depends_on(lo, p[model.parameter_names.index("min_conversion")])
    profit = model.profit_p(x, u, d, p)
    assert ca.depends_on(profit, p[model.parameter_names.index("feed_price")])


def test_math_on_a_parameter_is_detected_not_silently_nan():
    class Bad(ProcessModel):
        name = "test_bad_math"
        states = (Variable("c", "-", 0.0, 10.0, 1.0),)
        inputs = (Variable("F", "-", 0.1, 2.0, 1.0),)
        outputs = states
        parameters = (Parameter("k", 2.0, "1/h"),)

        def dynamics(self, x, u, d):
            import math

            return [u["F"] * (1.0 - x["c"]) - math.log(self.p["k"]) * x["c"]]

    model = Bad()
    assert not model.parametric and "ca.log" in model.parametric_error
    assert float(model.f([1.0], [1.0], [])) == pytest.approx(-np.log(2.0))


def test_set_parameters_rebuilds_the_value_bound_functions_only():
    model = create_model("cstr_rto")
    fp = model.f_p
    before = float(model.profit(model.nominal_state(), model.nominal_input(), [1000.0, 298.0]))
    model.set_parameters(feed_price=60.0)
    after = float(model.profit(model.nominal_state(), model.nominal_input(), [1000.0, 298.0]))
    assert model.f_p is fp and after < before
    with pytest.raises(ConfigError, match="no parameter"):
        model.set_parameters(feed_prize=1.0)


@pytest.mark.parametrize(("name", "u"), [("cstr_rto", [360.0, 2.0]), ("cstr_rto", [380.0, 4.5])])
def test_generic_steady_state_matches_closed_form(name, u):
    model = create_model(name)
    d = model.nominal_disturbance()
    assert model.solve_steady_state(u, d) == pytest.approx(model.steady_state(u, d), rel=1e-8)
    k = {"A1": 0.5 * model.p["A1"]}
    other = create_model(name, k)
    assert model.solve_steady_state(u, d, k) == pytest.approx(other.steady_state(u, d), rel=1e-8)


def test_generic_steady_state_discrete_and_the_three_cstr_states():
    rc = create_model("reactor_column")
    d = rc.nominal_disturbance()
    u = np.array([1.0, 0.2])
    assert rc.solve_steady_state(u, d) == pytest.approx(rc.steady_state(u, d), rel=1e-9)
    nl = create_model("nonlinear_cstr")  # three steady states; the guess picks one
    u, d = nl.nominal_input(), nl.nominal_disturbance()
    temps = sorted(
        nl.solve_steady_state(u, d, x_guess=[c, t])[1]
        for c, t in ((9.9, 300.0), (5.0, 360.0), (0.5, 420.0))
    )
    assert temps[0] == pytest.approx(301.0, abs=1.5)
    assert temps[1] == pytest.approx(360.0, abs=0.5)
    assert temps[2] == pytest.approx(416.0, abs=1.5)
    for t in temps:
        x = nl.solve_steady_state(u, d, x_guess=[5.0, t])
        assert np.abs(nl.evaluate_rhs(x, u, d)).max() < 1e-8
    with pytest.raises(SolverError, match="no steady state"):
        create_model("cstr_rto").solve_steady_state([380.0, 5.0], [1e9, 298.0])


def test_jacket_model_has_the_steady_states_and_optimum_of_cstr_rto():
    """cstr_rto_jacket (T a state heated by Q) against cstr_rto's closed form (T an MV)."""
    from chem_apc.optimization import EconomicOptimizer

    jacket, base = create_model("cstr_rto_jacket"), create_model("cstr_rto")
    d = base.nominal_disturbance()
    for T, F in ((350.0, 2.0), (380.0, 3.8)):
        q = F * 1000.0 * 4.18 * (T - 298.0) / 3600.0  # the duty that holds T
        x = jacket.solve_steady_state([q, F], d)
        assert x[3] == pytest.approx(T, abs=1e-8)
        assert x[:3] == pytest.approx(base.steady_state([T, F], d), rel=1e-8)
        y_j = jacket.evaluate_outputs(x, [q, F], d)
        y_b = base.evaluate_outputs(x[:3], [T, F], d)
        assert y_j[:5] == pytest.approx(y_b, rel=1e-9)  # heating_power = Q at steady state
    a, b = EconomicOptimizer(jacket).optimize(), EconomicOptimizer(base).optimize()
    assert a.ok and a.profit == pytest.approx(b.profit, rel=1e-6)  # T <= 380 to 1e-8 of 380
    assert a.x[3] == pytest.approx(b.u[0], abs=1e-4) and a.u[1] == pytest.approx(b.u[1], rel=1e-6)


SIGN_FREE = {
    ("cstr_rto", "byproduct_price"),  # a by-product may cost its disposal
    ("cstr_rto_jacket", "byproduct_price"),
    ("nonlinear_cstr", "dH"),  # exothermic < 0, endothermic > 0
    ("multiproduct", "reaction_heat"),
    ("reactor_column", "yield_slope"),
}
"""The constants whose sign the model leaves open (every other one is bounded below)."""


@pytest.mark.parametrize("name", sorted(available_models()))
def test_every_model_constant_declares_a_range(name):
    model = create_model(name)
    for p in model.parameters:
        if (name, p.name) in SIGN_FREE:
            assert not math.isfinite(p.lower), p
        else:
            assert math.isfinite(p.lower), f"{name}.{p.name} declares no lower bound"
        assert p.contains(p.value)


@pytest.mark.parametrize(
    "model, overrides, needle",
    [
        ("cstr_rto", {"V": -1.0}, "'V' = -1.0 is outside its declared range (0, inf) m3"),
        ("cstr_rto", {"A1": 0.0}, "'A1' = 0.0 is outside its declared range (0, inf) 1/h"),
        ("cstr_rto", {"product_price": -1.0}, "(0, inf) $/kg"),
        ("cstr_rto", {"min_conversion": 1.2}, "[0, 1]"),
        ("nonlinear_cstr", {"k0": 0.0}, "(0, inf) 1/min"),
        ("cstr_rto", {"R": float("nan")}, "'R' must be finite"),
    ],
)
def test_a_constant_outside_its_range_is_refused_with_name_and_range(model, overrides, needle):
    with pytest.raises(ConfigError) as info:
        create_model(model, overrides)
    assert needle in str(info.value) and "model_parameters." in str(info.value)
    good = create_model(model)
    with pytest.raises(ConfigError, match="declared range|finite"):
        good.set_parameters(**overrides)  # at run time too (the RTO's prices)


def test_a_disposal_cost_is_a_negative_value_the_model_declares():
    model = create_model("cstr_rto", {"byproduct_price": -20.0})
    assert model.p["byproduct_price"] == -20.0
    model.set_parameters(byproduct_price=-30.0)
    assert model.p["byproduct_price"] == -30.0


def test_a_model_whose_own_value_leaves_its_range_is_refused_at_declaration():
    with pytest.raises(ConfigError, match="the model's own value"):
        Parameter("V", -1.0, "m3", "volume", lower=0.0, lower_open=True)
