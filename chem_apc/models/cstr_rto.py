"""CSTR of the chapter's online-optimisation example (section 3.2).

Parallel first-order reactions in a constant-volume, perfectly mixed tank fed with pure A:

    A -> B   (main, k1 = A1 exp(-E1 / (R T)))
    A -> C   (side, k2 = A2 exp(-E2 / (R T)))

The reactor temperature T is held by a regulatory loop, so T and the feed flow F are the
manipulated variables. Mass concentrations in kg/m3, time in hours (the chapter's unit):

    dC_A/dt = F/V (C_A,in - C_A) - (k1 + k2) C_A
    dC_B/dt = -F/V C_B + k1 C_A
    dC_C/dt = -F/V C_C + k2 C_A

At steady state the conversion is the CSTR value X = (k1+k2) tau / (1 + (k1+k2) tau) with
tau = V/F, not the plug-flow 1 - exp(-(k1+k2) tau) the chapter uses, and the selectivity is
k1 / (k1 + k2). With the CSTR formula the conversion constraint X >= 0.85
(:meth:`CSTRRTO.steady_state_constraints`) is active at the optimum: about 36.0 k$/h at
T = 380 K, F = 3.81 m3/h.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import FRACTION, NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model

_R = 8.314
_V = 10.0
_RHO = 1000.0
_A1, _E1, _A2, _E2 = 1.2e10, 75000.0, 3.5e9, 68000.0
_T_NOM, _F_NOM = 380.0, 3.8


def _nominal_steady_state(T: float, F: float, c_in: float) -> tuple[float, float, float]:
    """Closed-form steady state (C_A, C_B, C_C) [kg/m3] with the default parameters."""
    k1 = _A1 * math.exp(-_E1 / (_R * T))
    k2 = _A2 * math.exp(-_E2 / (_R * T))
    tau = _V / F
    c_a = c_in / (1.0 + (k1 + k2) * tau)
    return c_a, k1 * tau * c_a, k2 * tau * c_a


_CA0, _CB0, _CC0 = _nominal_steady_state(_T_NOM, _F_NOM, _RHO)


@register_model
class CSTRRTO(ProcessModel):
    """CSTR with parallel reactions, temperature and flow as MVs; profit in $/h."""

    name = "cstr_rto"
    description = "CSTR A -> B (main), A -> C (side); temperature and feed flow for RTO"
    states = (
        Variable("C_A", "kg/m3", 0.0, 1000.0, _CA0, "reactant A in the tank"),
        Variable("C_B", "kg/m3", 0.0, 1000.0, _CB0, "main product B in the tank"),
        Variable("C_C", "kg/m3", 0.0, 1000.0, _CC0, "by-product C in the tank"),
    )
    inputs = (
        Variable("T", "K", 320.0, 380.0, _T_NOM, "reactor temperature (regulatory setpoint)"),
        Variable("F", "m3/h", 0.5, 5.0, _F_NOM, "feed flow"),
    )
    disturbances = (
        Variable("C_A_in", "kg/m3", 0.0, 1000.0, _RHO, "A in the feed (1000: pure A)"),
        Variable("T_feed", "K", 273.0, 340.0, 298.0, "feed temperature"),
    )
    outputs = (
        Variable("conversion", "-", 0.0, 1.0, 1.0 - _CA0 / _RHO, "1 - C_A / C_A,in"),
        Variable("selectivity", "-", 0.0, 1.0, _CB0 / (_CB0 + _CC0), "C_B / (C_B + C_C)"),
        Variable("product_rate", "kg/h", 0.0, math.inf, _F_NOM * _CB0, "B in the outflow"),
        Variable("byproduct_rate", "kg/h", 0.0, math.inf, _F_NOM * _CC0, "C in the outflow"),
        Variable(
            "heating_power",
            "kW",
            -math.inf,
            math.inf,
            _F_NOM * _RHO * 4.18 * (_T_NOM - 298.0) / 3600.0,
            "feed heating to T",
        ),
    )
    parameters = (
        Parameter("V", _V, "m3", "reactor volume", **POSITIVE),
        Parameter("rho", _RHO, "kg/m3", "density", **POSITIVE),
        Parameter("cp", 4.18, "kJ/(kg K)", "heat capacity", **POSITIVE),
        Parameter("A1", _A1, "1/h", "pre-exponential factor, main reaction", **POSITIVE),
        Parameter("E1", _E1, "J/mol", "activation energy, main reaction", **NONNEGATIVE),
        Parameter("A2", _A2, "1/h", "pre-exponential factor, side reaction", **POSITIVE),
        Parameter("E2", _E2, "J/mol", "activation energy, side reaction", **NONNEGATIVE),
        Parameter("R", _R, "J/(mol K)", "gas constant", **POSITIVE),
        Parameter("product_price", 150.0, "$/kg", "value of B", **POSITIVE),
        Parameter("byproduct_price", 40.0, "$/kg", "value of C (negative: a disposal cost)"),
        Parameter("feed_price", 50.0, "$/kg", "cost of A fed", **NONNEGATIVE),
        Parameter("energy_price", 0.08, "$/kWh", "cost of heating energy", **NONNEGATIVE),
        Parameter(
            "min_conversion", 0.85, "-", "quality requirement X >= min_conversion", **FRACTION
        ),
    )
    time_unit = "h"
    economics_unit = "$/h"
    seconds_per_time_unit = 3600.0
    sample_time = 0.25

    # ----------------------------------------------------------------- kinetics
    def rate_constants(self, T):
        """(k1, k2) [1/h] at temperature T [K]."""
        p = self.p
        k1 = p["A1"] * ca.exp(-p["E1"] / (p["R"] * T))
        k2 = p["A2"] * ca.exp(-p["E2"] / (p["R"] * T))
        return k1, k2

    def steady_state(self, u, d) -> np.ndarray:
        """Closed-form steady state (C_A, C_B, C_C) [kg/m3] for numeric u = (T, F), d."""
        T, F = (float(v) for v in u)
        c_in = float(d[0])
        k1, k2 = (float(k) for k in self.rate_constants(T))
        tau = self.p["V"] / F
        c_a = c_in / (1.0 + (k1 + k2) * tau)
        return np.array([c_a, k1 * tau * c_a, k2 * tau * c_a])

    def dynamics(self, x, u, d):
        """dC/dt [kg/(m3 h)] for C_A, C_B, C_C."""
        k1, k2 = self.rate_constants(u["T"])
        dil = u["F"] / self.p["V"]
        c_a = x["C_A"]
        return [
            dil * (d["C_A_in"] - c_a) - (k1 + k2) * c_a,
            -dil * x["C_B"] + k1 * c_a,
            -dil * x["C_C"] + k2 * c_a,
        ]

    # ----------------------------------------------------------------- outputs
    def heating_power(self, u, d):
        """Power to heat the feed from T_feed to T [kW] (kJ/h / 3600)."""
        p = self.p
        return u["F"] * p["rho"] * p["cp"] * (u["T"] - d["T_feed"]) / 3600.0

    def conversion(self, x, d):
        """Fraction of the fed A that reacted [-] (from the tank state)."""
        return 1.0 - x["C_A"] / ca.fmax(d["C_A_in"], 1e-9)

    def measurement(self, x, u, d):
        produced = x["C_B"] + x["C_C"]
        return [
            self.conversion(x, d),
            x["C_B"] / ca.fmax(produced, 1e-9),
            u["F"] * x["C_B"],
            u["F"] * x["C_C"],
            self.heating_power(u, d),
        ]

    def economics(self, x, u, d):
        """Profit rate [$/h]: B and C sold, A bought, feed heating paid."""
        p = self.p
        flow = u["F"]
        return (
            p["product_price"] * flow * x["C_B"]
            + p["byproduct_price"] * flow * x["C_C"]
            - p["feed_price"] * flow * d["C_A_in"]
            - p["energy_price"] * self.heating_power(u, d)
        )

    def steady_state_constraints(self, x, u, d) -> dict[str, tuple[object, float, float]]:
        """Operating constraints of the RTO problem: ``{name: (expression, lower, upper)}``.

        ``conversion`` [-] must lie in [min_conversion, 1]. The expressions are CasADi
        expressions of the given symbols; they hold at a steady state f(x, u, d) = 0.
        """
        return {"conversion": (self.conversion(x, d), self.p["min_conversion"], 1.0)}
