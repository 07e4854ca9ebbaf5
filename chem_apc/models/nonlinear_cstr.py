"""Exothermic CSTR of the chapter's nonlinear MPC example (section 3.5).

Irreversible first-order reaction A -> B in a constant-volume, perfectly mixed tank with a
heating/cooling duty Q. Concentration in kmol/m3, temperature in K, time in minutes.

    dC/dt = F/V (C_in - C) - k(T) C
    dT/dt = F/V (T_in - T) + (-dH) k(T) C / (rho cp) + Q / (V rho cp)
    k(T)  = k0 exp(-Ea / (R T))

At C_in = 10, F = 0.131 m3/min and Q = +105 kJ/min the model has three steady states,
near 301 K, at C = 5 kmol/m3 / T = 360 K (open-loop unstable) and near 416 K.
"""

from __future__ import annotations

import casadi as ca

from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model


@register_model
class NonlinearCSTR(ProcessModel):
    name = "nonlinear_cstr"
    description = "Exothermic CSTR, A -> B, concentration and temperature by flow and duty"
    states = (
        Variable("C", "kmol/m3", 0.0, 20.0, 5.0, "reactant concentration in the tank"),
        Variable("T", "K", 250.0, 500.0, 360.0, "tank temperature"),
    )
    inputs = (
        Variable("F", "m3/min", 0.02, 0.20, 0.131, "feed flow", rate_limit=0.2),
        Variable(
            "Q",
            "kJ/min",
            -5000.0,
            5000.0,
            105.0,
            "heating (+) or cooling (-) duty",
            rate_limit=20000.0,
        ),
    )
    disturbances = (
        Variable("C_in", "kmol/m3", 0.0, 30.0, 10.0, "inlet concentration"),
        Variable("T_in", "K", 250.0, 400.0, 300.0, "inlet temperature"),
    )
    outputs = states
    parameters = (
        Parameter("V", 1.0, "m3", "liquid volume", **POSITIVE),
        Parameter("rho", 1000.0, "kg/m3", "density", **POSITIVE),
        Parameter("cp", 4.18, "kJ/(kg K)", "heat capacity", **POSITIVE),
        Parameter("dH", -50000.0, "kJ/kmol", "heat of reaction (negative: exothermic)"),
        Parameter("k0", 1.0e10, "1/min", "pre-exponential factor", **POSITIVE),
        Parameter("Ea", 75000.0, "J/mol", "activation energy", **NONNEGATIVE),
        Parameter("R", 8.314, "J/(mol K)", "gas constant", **POSITIVE),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 0.5

    def rate_constant(self, T):
        """k(T) [1/min]."""
        return self.p["k0"] * ca.exp(-self.p["Ea"] / (self.p["R"] * T))

    def dynamics(self, x, u, d):
        p = self.p
        C, T = x["C"], x["T"]
        F, Q = u["F"], u["Q"]
        rate = self.rate_constant(T) * C
        dilution = F / p["V"]
        dC = dilution * (d["C_in"] - C) - rate
        dT = (
            dilution * (d["T_in"] - T)
            + (-p["dH"]) * rate / (p["rho"] * p["cp"])
            + Q / (p["V"] * p["rho"] * p["cp"])
        )
        return [dC, dT]
