"""Independent checks of the two models written first (nonlinear CSTR, distillation column)
and of the model registry.

The CSTR's balances are written again in plain numpy here and its steady states found by
scanning temperature and bracketing with brentq; the model must agree.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import brentq

from chem_apc.errors import ConfigError
from chem_apc.models import available_models, create_model, model_class
from chem_apc.models.discretize import discrete_linearization

C_IN, T_IN, F, Q = 10.0, 300.0, 0.131, 105.0
V, RHO, CP, DH, K0, EA, R = 1.0, 1000.0, 4.18, -50000.0, 1.0e10, 75000.0, 8.314

CHAPTER_MODELS = {
    "nonlinear_cstr",
    "distillation_column",
    "cstr_rto",
    "multiproduct",
    "batch_reactor",
    "rl_cstr",
    "yield_energy",
    "reactor_column",
}


def _k(T):
    return K0 * np.exp(-EA / (R * T))


def _energy_residual(T: float) -> float:
    """dT/dt [K/min] with C eliminated by its own steady-state balance."""
    c = C_IN * (F / V) / (F / V + _k(T))
    return (F / V) * (T_IN - T) + (-DH) * _k(T) * c / (RHO * CP) + Q / (V * RHO * CP)


def _steady_states() -> list[tuple[float, float]]:
    grid = np.linspace(250.0, 500.0, 5001)
    values = np.array([_energy_residual(t) for t in grid])
    roots = [
        brentq(_energy_residual, grid[i], grid[i + 1], xtol=1e-12)
        for i in range(len(grid) - 1)
        if values[i] * values[i + 1] < 0
    ]
    return [(C_IN * (F / V) / (F / V + _k(t)), t) for t in roots]


@pytest.fixture(scope="module")
def cstr():
    return create_model("nonlinear_cstr")


def test_cstr_has_exactly_three_steady_states_at_the_chapter_point(cstr):
    states = _steady_states()
    assert len(states) == 3
    (c_low, t_low), (c_mid, t_mid), (c_high, t_high) = states
    assert t_low == pytest.approx(301.07, abs=0.05)
    assert t_mid == pytest.approx(360.0, abs=0.05) and c_mid == pytest.approx(5.0, abs=0.01)
    assert t_high == pytest.approx(415.81, abs=0.05)
    assert c_low > c_mid > c_high
    u, d = [F, Q], [C_IN, T_IN]
    for c, t in states:
        rhs = cstr.evaluate_rhs([c, t], u, d)
        assert np.all(np.abs(rhs) < 1e-7), (c, t, rhs)


def test_cstr_rhs_matches_the_numpy_balances_off_steady_state(cstr):
    rng = np.random.default_rng(1)
    for _ in range(20):
        c, t = rng.uniform(0.5, 12.0), rng.uniform(290.0, 430.0)
        f, q = rng.uniform(0.02, 0.2), rng.uniform(-5000.0, 5000.0)
        cin, tin = rng.uniform(8.0, 12.0), rng.uniform(290.0, 310.0)
        rate = _k(t) * c
        expected = [
            f / V * (cin - c) - rate,
            f / V * (tin - t) + (-DH) * rate / (RHO * CP) + q / (V * RHO * CP),
        ]
        assert cstr.evaluate_rhs([c, t], [f, q], [cin, tin]) == pytest.approx(expected, rel=1e-10)


def test_cstr_middle_steady_state_is_open_loop_unstable_and_the_others_stable(cstr):
    u, d = [F, Q], [C_IN, T_IN]
    eig = [np.linalg.eigvals(cstr.linearize([c, t], u, d)["A"]) for c, t in _steady_states()]
    assert np.all(eig[0].real < 0)
    assert np.max(eig[1].real) > 0.1
    assert np.all(eig[2].real < 0)


def test_cstr_keeps_the_chapter_constants_and_limits(cstr):
    p = cstr.p
    assert (p["V"], p["rho"], p["cp"], p["dH"], p["k0"], p["Ea"], p["R"]) == (
        V,
        RHO,
        CP,
        DH,
        K0,
        EA,
        R,
    )
    assert tuple(cstr.bounds("inputs")[0]) == (0.02, -5000.0)
    assert tuple(cstr.bounds("inputs")[1]) == (0.20, 5000.0)
    assert cstr.sample_time == 0.5 and cstr.time_unit == "min"


def test_distillation_column_holds_the_chapter_matrices_exactly():
    model = create_model("distillation_column")
    m = model.matrices()
    np.testing.assert_array_equal(m["A"], [[0.85, 0.10], [0.05, 0.90]])
    np.testing.assert_array_equal(m["B"], [[0.5, 0.1], [0.1, 0.4]])
    np.testing.assert_array_equal(m["C"], np.eye(2))
    lin = discrete_linearization(model, [0, 0], [0, 0], [0, 0])
    np.testing.assert_array_equal(lin["A"], m["A"])
    np.testing.assert_array_equal(lin["B"], m["B"])
    x = np.array([1.5, -0.7])
    u = np.array([0.3, -1.2])
    np.testing.assert_allclose(
        model.evaluate_rhs(x, u, [0, 0]), m["A"] @ x + m["B"] @ u, rtol=0, atol=1e-15
    )
    lo, hi = model.bounds("inputs")
    assert list(lo) == [-2.0, -5.0] and list(hi) == [2.0, 5.0]
    assert [v.rate_limit for v in model.inputs] == [0.5, 1.0]


def test_registry_lists_all_eight_chapter_models():
    assert CHAPTER_MODELS <= set(available_models())
    for name in CHAPTER_MODELS:
        assert model_class(name).name == name


def test_parameter_override_changes_the_dynamics():
    base = create_model("nonlinear_cstr")
    bigger = create_model("nonlinear_cstr", {"V": 2.0})
    assert bigger.p["V"] == 2.0 and base.p["V"] == 1.0
    x, u, d = [5.0, 300.0], [0.1, 0.0], [10.0, 300.0]
    # at 300 K the reaction is negligible next to dilution, which halves with V doubled
    assert bigger.evaluate_rhs(x, u, d)[0] == pytest.approx(0.05 * 5.0 - _k(300.0) * 5.0, rel=1e-12)
    assert base.evaluate_rhs(x, u, d)[0] == pytest.approx(0.1 * 5.0 - _k(300.0) * 5.0, rel=1e-12)


def test_unknown_parameter_is_refused_with_the_known_names():
    with pytest.raises(ConfigError, match=r"no parameter\(s\) \['volume'\].*'V'"):
        create_model("nonlinear_cstr", {"volume": 2.0})


def test_non_numeric_parameter_and_unknown_model_are_refused():
    with pytest.raises(ConfigError, match="must be a number"):
        create_model("nonlinear_cstr", {"V": "big"})
    with pytest.raises(ConfigError, match="unknown model 'no_such_plant'"):
        create_model("no_such_plant")
