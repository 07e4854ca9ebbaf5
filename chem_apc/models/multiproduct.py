"""Multi-product plant of the chapter's economic-optimisation example (section 3.3).

A steady-state model (no states): feed rate, reaction temperature and pressure give the
production of three products and the consumption of steam, power and cooling water.

Yields (fractions of the feed mass). The chapter's base yields are

    a = 0.35 f_T f_P,  b = 0.45 (2 - f_T),  c = 0.20,
    f_T = exp(-0.005 (T - T_ref)^2),  f_P = 1 + 0.02 (P - P_ref),

and it rescales them by 1/total when total = a + b + c exceeds 1 (mass balance), with an
``if``: a kink at total = 1 that gradient solvers trip on. Here every yield is divided by
the smooth maximum

    s = (1 + total + sqrt((total - 1)^2 + eps^2)) / 2  >=  max(1, total),

so the yields still never sum above 1, the model is infinitely differentiable, and it
differs from the chapter's by at most eps/2 in the divisor (0.01 with the default
eps = 0.02; 0.0007 at the optimum, where total = 1.14).

The economic optimum (about 38.3 k$/h) sits at the capacity bound (100 t/h) and the
pressure bound (40 bar), with the temperature at T_ref = 400 K for every product-A price
from 600 to 1000 $/t.
"""

from __future__ import annotations

import math

import casadi as ca

from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model

_PRODUCTS = ("A", "B", "C")


@register_model
class MultiProductPlant(ProcessModel):
    """Steady-state three-product plant with utilities; profit in $/h."""

    name = "multiproduct"
    description = "Steady-state plant: feed, temperature, pressure -> products A, B, C"
    states = ()
    inputs = (
        Variable(
            "feed_rate", "t/h", 40.0, 100.0, 60.0, "feed rate (turndown 0.4 to capacity 100 t/h)"
        ),
        Variable("temperature", "K", 350.0, 450.0, 400.0, "reaction temperature"),
        Variable("pressure", "bar", 10.0, 40.0, 20.0, "reaction pressure"),
    )
    disturbances = ()
    # Output nominals: the outputs at the nominal input (60 t/h, 400 K, 20 bar), rounded.
    outputs = (
        Variable("yield_A", "-", 0.0, 1.0, 0.3465, "mass fraction of feed to A"),
        Variable("yield_B", "-", 0.0, 1.0, 0.4455, "mass fraction of feed to B"),
        Variable("yield_C", "-", 0.0, 1.0, 0.198, "mass fraction of feed to C"),
        Variable("production_A", "t/h", 0.0, math.inf, 20.79, "product A"),
        Variable("production_B", "t/h", 0.0, math.inf, 26.73, "product B"),
        Variable("production_C", "t/h", 0.0, math.inf, 11.88, "product C"),
        Variable("steam", "t/h", -math.inf, math.inf, 7.65, "heating steam"),
        Variable("power", "kW", 0.0, math.inf, 665.0, "compressor + pump + agitator"),
        Variable("cooling_water", "t/h", 0.0, math.inf, 750.0, "for the reaction heat"),
    )
    parameters = (
        Parameter("price_A", 800.0, "$/t", "product A (high value)", **POSITIVE),
        Parameter("price_B", 500.0, "$/t", "product B (intermediate)", **POSITIVE),
        Parameter("price_C", 300.0, "$/t", "product C (commodity)", **POSITIVE),
        Parameter("feed_price", 200.0, "$/t", "feed", **NONNEGATIVE),
        Parameter("steam_price", 25.0, "$/t", "steam", **NONNEGATIVE),
        Parameter("power_price", 0.10, "$/kWh", "electric power", **NONNEGATIVE),
        Parameter("cooling_price", 0.5, "$/t", "cooling water", **NONNEGATIVE),
        Parameter("T_ref", 400.0, "K", "temperature of the best A yield", **POSITIVE),
        Parameter("P_ref", 20.0, "bar", "reference pressure", **POSITIVE),
        Parameter("T_feed", 298.0, "K", "feed temperature", **POSITIVE),
        Parameter(
            "yield_smoothing", 0.02, "-", "eps of the smooth max(1, total yield)", **POSITIVE
        ),
        Parameter("reaction_heat", 500.0, "kW/(t/h)", "heat released per t/h of feed"),
    )
    time_unit = "h"
    economics_unit = "$/h"
    seconds_per_time_unit = 3600.0
    sample_time = 1.0

    def base_yields(self, T, P):
        """The chapter's unnormalised yields (a, b, c) [-]."""
        p = self.p
        f_t = ca.exp(-0.005 * (T - p["T_ref"]) ** 2)
        f_p = 1.0 + 0.02 * (P - p["P_ref"])
        return 0.35 * f_t * f_p, 0.45 * (2.0 - f_t), 0.20 + 0.0 * T

    def yields(self, T, P):
        """Mass-balanced yields (A, B, C) [-]: base yields / smooth max(1, total)."""
        a, b, c = self.base_yields(T, P)
        total = a + b + c
        eps = self.p["yield_smoothing"]
        divisor = 0.5 * (1.0 + total + ca.sqrt((total - 1.0) ** 2 + eps**2))
        return a / divisor, b / divisor, c / divisor

    def utilities(self, u):
        """(steam [t/h], power [kW], cooling water [t/h]), the chapter's correlations.

        Steam: heating load 2.5 feed (T - T_feed), 2000 load units per t of steam.
        Power: compressor 50 (P/20)^0.8 + pump 10 feed + agitator 15 [kW].
        Cooling water: reaction heat removed at 40 kW per t/h of water.
        """
        p = self.p
        feed, T, P = u["feed_rate"], u["temperature"], u["pressure"]
        steam = feed * 2.5 * (T - p["T_feed"]) / 2000.0
        power = 50.0 * (P / 20.0) ** 0.8 + 10.0 * feed + 15.0
        cooling = feed * p["reaction_heat"] / 40.0
        return steam, power, cooling

    def measurement(self, x, u, d):
        ys = self.yields(u["temperature"], u["pressure"])
        production = [u["feed_rate"] * y for y in ys]
        return [*ys, *production, *self.utilities(u)]

    def economics(self, x, u, d):
        """Profit rate [$/h]: products sold, feed and utilities paid."""
        p = self.p
        ys = self.yields(u["temperature"], u["pressure"])
        revenue = u["feed_rate"] * sum(p[f"price_{n}"] * y for n, y in zip(_PRODUCTS, ys))
        steam, power, cooling = self.utilities(u)
        costs = (
            p["feed_price"] * u["feed_rate"]
            + p["steam_price"] * steam
            + p["power_price"] * power
            + p["cooling_price"] * cooling
        )
        return revenue - costs

    def steady_state_constraints(self, x, u, d) -> dict[str, tuple[object, float, float]]:
        """None beyond the input bounds (the chapter has only bounds)."""
        return {}
