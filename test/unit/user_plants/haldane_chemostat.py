"""A user's plant with input multiplicity and an unstable branch: a chemostat whose
growth is inhibited by its substrate (Haldane kinetics), the CV its biomass productivity.

    dX/dt = (mu(S) - D) X
    dS/dt = D (S_f - S) - mu(S) X / Y
    mu(S) = mu_m S / (K_s + S + S^2 / K_i)
    P = D X                       (the productivity; X and S are measured too)

At steady state mu(S) = D: each D below the peak of mu has two substrate levels, the
lower one stable and the upper one unstable (mu falls with S there); and P(D) rises then
falls towards washout, so one productivity has two dilution rates.
"""

import casadi as ca

from chem_apc.models import Parameter, ProcessModel, Variable, register_model


@register_model
class HaldaneChemostat(ProcessModel):
    name = "user_haldane_chemostat"
    description = "substrate-inhibited chemostat, productivity by dilution rate"
    states = (
        Variable("X", "g/L", 0.0, 10.0, 3.761, "biomass"),
        Variable("S", "g/L", 0.0, 10.0, 0.477, "substrate"),
    )
    inputs = (Variable("D", "1/h", 0.0, 0.6, 0.3, "dilution rate", rate_limit=0.05),)
    disturbances = ()
    parameters = (
        Parameter("mu_m", 1.0, "1/h", "maximum specific growth rate"),
        Parameter("K_s", 1.0, "g/L", "saturation constant"),
        Parameter("K_i", 2.0, "g/L", "inhibition constant"),
        Parameter("S_f", 8.0, "g/L", "feed substrate"),
        Parameter("Y", 0.5, "g/g", "yield"),
    )
    outputs = (
        *states,  # biomass and substrate are measured on line
        Variable("P", "g/(L h)", 0.0, 2.0, 1.128, "biomass productivity"),
    )
    time_unit = "h"
    seconds_per_time_unit = 3600.0
    sample_time = 0.5

    def growth(self, s):
        p = self.p
        return p["mu_m"] * s / (p["K_s"] + s + s**2 / p["K_i"])

    def dynamics(self, x, u, d):
        p = self.p
        mu = self.growth(ca.fmax(x["S"], 0.0))
        return [(mu - u["D"]) * x["X"], u["D"] * (p["S_f"] - x["S"]) - mu * x["X"] / p["Y"]]

    def measurement(self, x, u, d):
        return [x["X"], x["S"], u["D"] * x["X"]]
