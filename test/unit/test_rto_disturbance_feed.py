"""rto_node's measured disturbances (chem_apc.ros.disturbance_feed), and the economic
optimum they lead to, checked against a dense grid of the reactor + column's profit."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.optimization.economic import EconomicOptimizer
from chem_apc.ros.disturbance_feed import DEFAULT_TOLERANCE, MeasuredDisturbances


@pytest.fixture(scope="module")
def model():
    return create_model("reactor_column")


def _feed(model, tolerance=()):
    return MeasuredDisturbances(model, ["feed_rate"], tolerance, model.nominal_disturbance())


def test_measured_values_replace_the_configured_ones(model):
    feed = _feed(model)
    i = model.index("disturbances", "feed_rate")
    assert feed.vector()[i] == 10.0  # nominal until measured
    assert feed.take({"feed_rate": 12.5, "reactor_load": 3.0}) == []
    d = feed.vector()
    assert d[i] == 12.5
    # a disturbance the RTO does not take from the plant stays as configured
    assert d[model.index("disturbances", "reactor_load")] == 0.0


@pytest.mark.parametrize("bad", [float("nan"), float("inf"), 1e300, -40.0])
def test_implausible_values_are_refused_and_the_last_good_one_kept(model, bad):
    feed = _feed(model)
    feed.take({"feed_rate": 11.0})
    problems = feed.take({"feed_rate": bad})
    assert len(problems) == 1 and "refused" in problems[0] and "feed_rate" in problems[0]
    assert feed.vector()[model.index("disturbances", "feed_rate")] == 11.0
    assert feed.refused == 1


def test_a_missing_name_is_reported(model):
    feed = _feed(model)
    problems = feed.take({"reactor_load": 1.0})
    assert problems and "not in the message" in problems[0]


def test_a_change_beyond_the_tolerance_is_due(model):
    feed = _feed(model, tolerance=[0.5])
    feed.take({"feed_rate": 10.0})
    assert feed.moved() == []  # nothing optimised yet: nothing to compare with
    feed.mark_used(feed.vector())
    feed.take({"feed_rate": 10.4})
    assert feed.moved() == []
    feed.take({"feed_rate": 10.6})
    assert feed.moved() == ["feed_rate 10 -> 10.6"]
    feed.mark_used(feed.vector())
    assert feed.moved() == []


def test_default_tolerance_is_a_fraction_of_the_scale(model):
    feed = _feed(model)
    scale = model.disturbances[model.index("disturbances", "feed_rate")].scale
    assert feed.tolerance[0] == pytest.approx(DEFAULT_TOLERANCE * scale)


def test_bad_configuration_is_a_config_error(model):
    with pytest.raises(ConfigError, match="not disturbances"):
        MeasuredDisturbances(model, ["feed"], (), model.nominal_disturbance())
    with pytest.raises(ConfigError, match="one value per measured disturbance"):
        MeasuredDisturbances(model, ["feed_rate"], (1.0, 2.0), model.nominal_disturbance())


def test_the_measured_feed_moves_the_optimum_as_a_dense_grid_says(model):
    """The optimum for a measured feed of 13 t/h, against a dense grid of the model's own
    profit over (T_reactor, reflux_ratio) on the same constraints (purity >= 0.95)."""
    feed = _feed(model)
    feed.take({"feed_rate": 13.0})
    d = feed.vector()
    opt = EconomicOptimizer(model)
    res = opt.optimize(d=d)
    assert res.ok
    T = np.linspace(350.0, 390.0, 401)
    R = np.linspace(2.0, 5.0, 601)
    p = model.p
    gap = p["purity_max"] - p["purity_base"]
    feasible = R[
        p["purity_max"] - gap * np.exp(-p["purity_rate"] * (R - p["reflux_min"])) >= p["min_purity"]
    ]
    best = max(_profit(model, t, r, d) for r in feasible for t in T)
    assert res.profit == pytest.approx(best, rel=2e-4)
    nominal = opt.optimize(d=model.nominal_disturbance())
    assert res.profit != pytest.approx(nominal.profit, rel=1e-3)  # the feed matters


def _profit(model, T: float, R: float, d: np.ndarray) -> float:
    """The chapter's reactor + column profit [$/h], written out here in NumPy."""
    p = model.p
    F = float(d[model.index("disturbances", "feed_rate")])
    yld = p["yield_base"] + p["yield_slope"] * (T - p["T_yield_ref"])
    gap = p["purity_max"] - p["purity_base"]
    purity = p["purity_max"] - gap * np.exp(-p["purity_rate"] * (R - p["reflux_min"]))
    heat, steam, power = 50.0 + 0.5 * (T - 350.0) ** 2, 2.0 + 0.8 * R, 30.0 + 5.0 * R
    return float(
        p["product_price"] * F * yld * purity
        - p["feed_price"] * F
        - p["steam_price"] * steam
        - p["power_price"] * power
        - p["reactor_heat_price"] * heat
    )
