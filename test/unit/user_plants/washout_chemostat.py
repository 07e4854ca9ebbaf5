"""A user's plant started near a washout boundary: a Monod chemostat whose dilution rate
is close to the largest growth rate, so that little biomass is left.

    dX/dt = (mu(S) - D) X
    dS/dt = D (S_f - S) - mu(S) X / Y,      mu(S) = mu_m S / (K_s + S)

Every effect of D on X is multiplied by X: near washout (X -> 0) the gains vanish.
"""

from chem_apc.models import Parameter, ProcessModel, Variable, register_model


@register_model
class WashoutChemostat(ProcessModel):
    name = "user_washout_chemostat"
    description = "Monod chemostat near washout, biomass by dilution rate"
    states = (
        Variable("X", "g/L", 0.0, 6.0, 4.5, "biomass"),
        Variable("S", "g/L", 0.0, 12.0, 1.0, "substrate"),
    )
    inputs = (Variable("D", "1/h", 0.0, 1.0, 0.4, "dilution rate", rate_limit=0.1),)
    disturbances = ()
    outputs = (states[0],)
    parameters = (
        Parameter("mu_m", 0.8, "1/h", "maximum specific growth rate"),
        Parameter("K_s", 1.0, "g/L", "saturation constant"),
        Parameter("S_f", 10.0, "g/L", "feed substrate"),
        Parameter("Y", 0.5, "g/g", "yield"),
    )
    time_unit = "h"
    seconds_per_time_unit = 3600.0
    sample_time = 0.5

    def dynamics(self, x, u, d):
        p = self.p
        mu = p["mu_m"] * x["S"] / (p["K_s"] + x["S"])
        return [(mu - u["D"]) * x["X"], u["D"] * (p["S_f"] - x["S"]) - mu * x["X"] / p["Y"]]
