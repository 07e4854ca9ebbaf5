"""Reactor of the chapter's multi-objective example, yield vs energy (section 3.8).

A steady-state model (no states) of four decisions: temperature T, pressure P, flow F and
catalyst charge W. The chapter's yield score

    g = 0.5 + 0.4 f_T + 0.2 f_P + 0.15 f_W,
    f_T = 1 / (1 + exp(-(T - 380) / 10)),  f_P = ln(P/10) / ln 5,  f_W = sqrt(W / 50),

is used as a fraction directly there and reaches 1.39 at the upper corner. Here the yield
fraction is a smooth saturation of the score,

    y = g / (1 + g^n)^(1/n)   (n = saturation_sharpness = 6),

which is below 1 for every g, increasing, within 1.5 % of g for g <= 0.67 (the lowest
score in the box) and 0.98 at the upper corner. Productivity F y [m3/h]; energy is the
chapter's feed heating F rho cp (T - 300) / 3600 plus compression 10 F (P/10)^1.2 [kW].

Catalyst is not free here: ``catalyst_price`` [$/kg] amortised over ``catalyst_life`` [h]
enters the operating cost and the profit.

Declared objectives (:attr:`objectives`), for Pareto studies and an RTO that picks one by
name: productivity [m3/h] and yield fraction [-] to maximise, energy [kW] and operating
cost [$/h] to minimise. Energy alone does not depend on W, so on a
productivity-energy front W stays at its 200 kg bound; on a productivity-cost front, or in
the profit, it is a real trade-off (profit optimum near 124 kg with the defaults).
"""

from __future__ import annotations

import math

import casadi as ca

from chem_apc.models.base import Objective, Parameter, ProcessModel, Variable
from chem_apc.models.parameters import NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model


@register_model
class YieldEnergyReactor(ProcessModel):
    """Steady-state reactor: productivity, energy and cost of T, P, F and catalyst."""

    name = "yield_energy"
    description = "Steady-state reactor for yield-energy trade-offs: T, P, F, catalyst"
    states = ()
    inputs = (
        Variable("T", "K", 350.0, 420.0, 385.0, "reaction temperature"),
        Variable("P", "bar", 10.0, 50.0, 30.0, "reaction pressure"),
        Variable("F", "m3/h", 1.0, 5.0, 3.0, "feed flow"),
        Variable("catalyst", "kg", 50.0, 200.0, 125.0, "catalyst charge"),
    )
    disturbances = ()
    # Output nominals: the outputs at the nominal input, rounded.
    outputs = (
        Variable("yield_fraction", "-", 0.0, 1.0, 0.935, "product per feed (saturating)"),
        Variable("productivity", "m3/h", 0.0, math.inf, 2.80, "F * yield_fraction"),
        Variable("energy", "kW", 0.0, math.inf, 408.2, "heating + compression"),
        Variable("heating_power", "kW", 0.0, math.inf, 296.1, "feed heating from T_base"),
        Variable("compression_power", "kW", 0.0, math.inf, 112.1, "compressor"),
        Variable("operating_cost", "$/h", 0.0, math.inf, 45.16, "energy + catalyst"),
    )
    parameters = (
        Parameter("T_mid", 380.0, "K", "midpoint of the temperature sigmoid", **POSITIVE),
        Parameter("T_width", 10.0, "K", "width of the temperature sigmoid", **POSITIVE),
        Parameter("P_low", 10.0, "bar", "pressure of zero pressure effect", **POSITIVE),
        Parameter("P_span", 5.0, "-", "pressure ratio of full pressure effect", **POSITIVE),
        Parameter("catalyst_ref", 50.0, "kg", "catalyst charge of f_W = 1", **POSITIVE),
        Parameter("saturation_sharpness", 6.0, "-", "n of y = g / (1 + g^n)^(1/n)", **POSITIVE),
        Parameter("rho", 1000.0, "kg/m3", "feed density", **POSITIVE),
        Parameter("cp", 4.18, "kJ/(kg K)", "feed heat capacity", **POSITIVE),
        Parameter("T_base", 300.0, "K", "feed temperature", **POSITIVE),
        Parameter("energy_price", 0.08, "$/kWh", "energy (as in section 3.2)", **NONNEGATIVE),
        Parameter("product_value", 100.0, "$/m3", "value of the product", **POSITIVE),
        Parameter("catalyst_price", 200.0, "$/kg", "catalyst purchase price", **NONNEGATIVE),
        Parameter("catalyst_life", 2000.0, "h", "operating hours a charge lasts", **POSITIVE),
    )
    objectives = (
        Objective("productivity", "m3/h", "max", "product flow F * yield_fraction"),
        Objective("yield_fraction", "-", "max", "product per feed (saturating)"),
        Objective("energy", "kW", "min", "feed heating + compression power"),
        Objective("operating_cost", "$/h", "min", "energy bought + amortised catalyst"),
    )
    time_unit = "h"
    economics_unit = "$/h"
    seconds_per_time_unit = 3600.0
    sample_time = 1.0

    def yield_score(self, u):
        """The chapter's unbounded yield score g [-]."""
        p = self.p
        f_t = 1.0 / (1.0 + ca.exp(-(u["T"] - p["T_mid"]) / p["T_width"]))
        f_p = ca.log(u["P"] / p["P_low"]) / ca.log(p["P_span"])
        f_w = ca.sqrt(u["catalyst"] / p["catalyst_ref"])
        return 0.5 + 0.4 * f_t + 0.2 * f_p + 0.15 * f_w

    def yield_fraction(self, u):
        """Saturating yield y = g / (1 + g^n)^(1/n) in (0, 1) [-]."""
        g = self.yield_score(u)
        n = self.p["saturation_sharpness"]
        return g / (1.0 + g**n) ** (1.0 / n)

    def powers(self, u):
        """(heating, compression) [kW]."""
        p = self.p
        heating = u["F"] * p["rho"] * p["cp"] * (u["T"] - p["T_base"]) / 3600.0
        compression = 10.0 * u["F"] * (u["P"] / 10.0) ** 1.2
        return heating, compression

    def catalyst_cost(self, u):
        """Amortised catalyst cost [$/h]."""
        return u["catalyst"] * self.p["catalyst_price"] / self.p["catalyst_life"]

    def operating_cost(self, u):
        """Energy bought plus amortised catalyst [$/h]."""
        heating, compression = self.powers(u)
        return self.p["energy_price"] * (heating + compression) + self.catalyst_cost(u)

    def measurement(self, x, u, d):
        y = self.yield_fraction(u)
        heating, compression = self.powers(u)
        return [y, u["F"] * y, heating + compression, heating, compression, self.operating_cost(u)]

    def objective_expressions(self, x, u, d) -> dict:
        """Productivity [m3/h], yield fraction [-], energy [kW], operating cost [$/h]."""
        y = self.yield_fraction(u)
        heating, compression = self.powers(u)
        return {
            "productivity": u["F"] * y,
            "yield_fraction": y,
            "energy": heating + compression,
            "operating_cost": self.operating_cost(u),
        }

    def economics(self, x, u, d):
        """Profit rate [$/h]: product value less energy and amortised catalyst."""
        return self.p["product_value"] * u["F"] * self.yield_fraction(u) - self.operating_cost(u)

    def steady_state_constraints(self, x, u, d) -> dict[str, tuple[object, float, float]]:
        """None beyond the input bounds."""
        return {}
