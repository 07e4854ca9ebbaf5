"""Pareto studies: hypervolume, the exact front against a dense grid, NSGA-II's ratio."""

from __future__ import annotations

import csv

import numpy as np
import pytest
from pymoo.indicators.hv import HV

from chem_apc.errors import ConfigError
from chem_apc.models.base import Objective, ProcessModel, Variable
from chem_apc.models.registry import register_model
from chem_apc.studies.choose import choose_point, knee_index, parse_rule, weighted_index
from chem_apc.studies.hypervolume import (
    hypervolume_2d,
    hypervolume_continuous,
    non_dominated,
    reference_point,
)
from chem_apc.studies.nsga import NSGA2Settings
from chem_apc.studies.pareto import TARGET_RATIO, ParetoSettings, run_pareto, write_pareto
from chem_apc.studies.problem import ModelSpec, ProblemSpec, build_problem

SETTINGS = ParetoSettings(exact_points=201, nsga2=NSGA2Settings(200, 100, 1))


# ------------------------------------------------------------------ hypervolume
def test_hypervolume_of_a_hand_computed_staircase():
    # Three steps against (4, 4): 3*1 + 2*1 + 1*1 = 6; a dominated point, a point beyond
    # the reference and a NaN row add nothing.
    F = np.array([[1, 3], [2, 2], [3, 1], [3, 3], [5, 0.5], [np.nan, 0]], float)
    assert hypervolume_2d(F, [4, 4]) == pytest.approx(6.0, abs=1e-12)
    assert hypervolume_2d(F[:1], [4, 4]) == pytest.approx(3.0)
    assert hypervolume_2d(np.zeros((0, 2)), [1, 1]) == 0.0
    assert hypervolume_2d([[2, 2]], [1, 1]) == 0.0


def test_hypervolume_matches_pymoo_on_random_sets():
    rng = np.random.default_rng(3)
    for _ in range(20):
        F = rng.random((rng.integers(1, 60), 2))
        ref = np.array([1.1, 1.2])
        assert hypervolume_2d(F, ref) == pytest.approx(HV(ref_point=ref)(F), rel=1e-12)


def test_continuous_hypervolume_of_analytic_fronts():
    t = np.linspace(0, 1, 201)
    line = np.column_stack([t, 1 - t])
    assert hypervolume_continuous(line, [1, 1]) == pytest.approx(0.5, abs=1e-12)
    convex = np.column_stack([t, (1 - t) ** 2])  # exact area 1 - 1/3
    hv = hypervolume_continuous(convex, [1, 1])
    assert hv == pytest.approx(2 / 3, abs=2e-5)
    assert hypervolume_2d(convex, [1, 1]) < hv < 2 / 3  # staircase below, chord below


def test_non_dominated_and_reference_point():
    F = np.array([[1, 3], [2, 2], [2, 2], [2.5, 2.5], [3, 1]], float)
    assert non_dominated(F).tolist() == [True, True, False, False, True]
    np.testing.assert_allclose(reference_point(F, 0.1), [3.2, 3.2])


# ------------------------------------------------------------------ choosing a point
def test_knee_and_weights_on_an_l_shaped_front():
    F = np.array([[0.0, 1.0], [0.05, 0.2], [0.1, 0.1], [0.2, 0.05], [1.0, 0.0]])
    assert knee_index(F) == 2
    assert weighted_index(F, [1.0, 0.0]) == 0
    assert weighted_index(F, [0.0, 1.0]) == 4
    with pytest.raises(ConfigError, match="weights"):
        parse_rule({"weights": {"a": 1.0}}, ("a", "b"))
    with pytest.raises(ConfigError, match="pareto.choose"):
        parse_rule("middle", ("a", "b"))


# ------------------------------------------------------------------ the exact front
def _numpy_objectives(U):
    """productivity, yield fraction, energy, operating cost of the 3.8 reactor, by hand."""
    T, P, F, W = U
    g = (
        0.5
        + 0.4 / (1 + np.exp(-(T - 380) / 10))
        + 0.2 * np.log(P / 10) / np.log(5)
        + 0.15 * np.sqrt(W / 50)
    )
    y = g / (1 + g**6) ** (1 / 6)
    energy = F * 1000 * 4.18 * (T - 300) / 3600 + 10 * F * (P / 10) ** 1.2
    cost = 0.08 * energy + W * 200 / 2000
    return {"productivity": F * y, "yield_fraction": y, "energy": energy, "operating_cost": cost}


def _grid(n=(15, 13, 13, 13)):
    axes = [
        np.linspace(350, 420, n[0]),
        np.linspace(10, 50, n[1]),
        np.linspace(1, 5, n[2]),
        np.linspace(50, 200, n[3]),
    ]
    return np.vstack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")])


@pytest.fixture(
    scope="module", params=[("productivity", "operating_cost"), ("yield_fraction", "energy")]
)
def study(request):
    spec = ProblemSpec(ModelSpec.of("yield_energy"), request.param)
    return spec, run_pareto(spec, SETTINGS)


def test_exact_front_is_not_dominated_by_a_dense_grid(study):
    spec, result = study
    problem = build_problem(spec)
    values = _numpy_objectives(_grid())
    G = np.column_stack([s * values[n] for s, n in zip(problem.sign, problem.names)])
    E = result.exact.F
    assert E.shape[0] >= 200 and result.exact.failed == 0
    # The model's own objectives agree with the hand-written ones on the front.
    by_hand = _numpy_objectives(result.exact.U.T)
    for s, n, col in zip(problem.sign, problem.names, E.T):
        np.testing.assert_allclose(s * by_hand[n], col, rtol=1e-9)
    span = E.max(axis=0) - E.min(axis=0)
    tol = 1e-6 * span
    dominated = np.all(G[:, None, :] <= E[None, :, :] - tol, axis=2)
    assert not dominated.any(), "a grid point beats the exact front"
    # ... and the grid's own front comes close to it from below.
    ref = result.reference
    grid_hv = hypervolume_2d(G, ref)
    assert 0.97 * result.exact_hypervolume < grid_hv <= result.exact_hypervolume


def test_exact_front_ends_are_the_single_objective_optima(study):
    spec, result = study
    problem = build_problem(spec)
    values = _numpy_objectives(_grid((29, 25, 17, 16)))
    G = np.column_stack([s * values[n] for s, n in zip(problem.sign, problem.names)])
    E = result.exact.F
    for k in range(2):
        assert E[:, k].min() <= G[:, k].min() + 1e-7 * abs(G[:, k].min())


def test_nsga2_reaches_the_hypervolume_target(study):
    _, result = study
    alone, refined = result.row("NSGA-II (pymoo)"), result.row("NSGA-II + IPOPT refinement")
    print(f"HV ratio NSGA-II {alone.ratio:.4%}, + IPOPT {refined.ratio:.4%}")
    assert alone.ratio >= TARGET_RATIO
    assert refined.ratio >= alone.ratio - 1e-12 and refined.ratio >= TARGET_RATIO
    assert refined.ratio <= 1.0  # a point set cannot beat the continuous exact front


def test_chosen_point_gives_consistent_rto_targets(study):
    spec, result = study
    problem = build_problem(spec)
    c = result.chosen
    u = np.array([c.inputs[n] for n in problem.model.input_names])
    lo, hi = problem.u_lo, problem.u_hi
    assert np.all(u >= lo - 1e-6 * (hi - lo)) and np.all(u <= hi + 1e-6 * (hi - lo))
    by_hand = _numpy_objectives(u[:, None])
    for name, value in c.objectives.items():
        assert by_hand[name][0] == pytest.approx(value, rel=1e-9)
        assert c.outputs[name] == pytest.approx(value, rel=1e-9)
    # The knee lies strictly inside the front, not at one of its ends.
    assert 0 < c.index < result.exact.F.shape[0] - 1


def test_front_files_have_both_fronts(study, tmp_path):
    spec, result = study
    paths = write_pareto(result, tmp_path, "front", "test")
    with open(paths["csv"]) as fh:
        rows = list(csv.DictReader(fh))
    methods = {r["method"] for r in rows}
    assert methods == {"exact", "nsga2", "nsga2+ipopt"}
    assert sum(r["method"] == "exact" for r in rows) == result.exact.F.shape[0]
    assert paths["png"].read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    text = paths["md"].read_text()
    assert "Reference point" in text and "NSGA-II + IPOPT refinement" in text
    assert "inputs:" in paths["targets"].read_text()


# ------------------------------------------------------------------ a model with a state
@register_model
class ParetoTestPlant(ProcessModel):
    """x follows a (dx/dt = a - x); output x + b against cost a^2 + 2 b^2, a <= 1.5 b."""

    name = "pareto_test_plant"
    states = (Variable("x", "-", 0.0, 3.0, 1.0),)
    inputs = (Variable("a", "-", 0.0, 2.0, 1.0), Variable("b", "-", 0.0, 2.0, 1.0))
    outputs = (Variable("x_out", "-", 0.0, 3.0, 1.0),)
    objectives = (Objective("output", "-", "max"), Objective("cost", "-", "min"))

    def dynamics(self, x, u, d):
        return [u["a"] - x["x"]]

    def measurement(self, x, u, d):
        return [x["x"]]

    def objective_expressions(self, x, u, d):
        return {"output": x["x"] + u["b"], "cost": u["a"] ** 2 + 2 * u["b"] ** 2}

    def steady_state_constraints(self, x, u, d):
        return {"ratio": (1.5 * u["b"] - u["a"], 0.0, np.inf)}


def _analytic_output(cost):
    """Best x + b for a given cost: a = 1.5 b (ratio active) until a = 2, then a = 2."""
    cost = np.asarray(cost, float)
    inner = 2.5 * np.sqrt(cost / 4.25)
    outer = 2.0 + np.sqrt(np.maximum(cost - 4.0, 0.0) / 2.0)
    return np.where(cost <= 4.0 + 32.0 / 9.0, inner, outer)


def test_front_of_a_model_with_a_state_and_a_constraint():
    spec = ProblemSpec(ModelSpec.of("pareto_test_plant"), ("output", "cost"))
    result = run_pareto(spec, ParetoSettings(exact_points=201, nsga2=NSGA2Settings(100, 60, 2)))
    f = result.problem.natural(result.exact.F.T)
    np.testing.assert_allclose(f[0], _analytic_output(f[1]), atol=1e-6)
    np.testing.assert_allclose(result.exact.X[:, 0], result.exact.U[:, 0], atol=1e-8)  # x = a
    assert f[0].max() == pytest.approx(4.0, abs=1e-6) and f[1].min() == pytest.approx(0, abs=1e-6)
    for key, front in result.fronts.items():
        U = front.U
        assert np.all(1.5 * U[:, 1] - U[:, 0] >= -1e-6), key  # the constraint holds
        g = result.problem.natural(front.F.T)
        assert np.all(g[0] <= _analytic_output(g[1]) + 1e-6), key  # nothing beats the front
    assert result.row("NSGA-II + IPOPT refinement").ratio > 0.98


def test_weights_choose_the_ends_and_a_balance(study):
    spec, result = study
    problem = build_problem(spec)
    a, b = problem.names
    first = choose_point(problem, result.exact, {"weights": {a: 1.0, b: 0.0}})
    second = choose_point(problem, result.exact, {"weights": {a: 0.0, b: 1.0}})
    both = choose_point(problem, result.exact, {"weights": {a: 1.0, b: 1.0}})
    f = problem.natural(result.exact.F.T)
    best = [np.max if o.sense == "max" else np.min for o in problem.objectives]
    assert first.objectives[a] == pytest.approx(best[0](f[0]))
    assert second.objectives[b] == pytest.approx(best[1](f[1]))
    assert 0 < both.index < result.exact.F.shape[0] - 1
