"""A user's plant with strong curvature: the van de Vusse reactor (series-parallel
kinetics A -> B -> C, 2 A -> D), isothermal, four states, the yield of B by the dilution
rate and the feed concentration of A (rate constants of the order of Engell and Klatt's).

    dC_A/dt = q (C_Af - C_A) - k1 C_A - k3 C_A^2
    dC_B/dt = -q C_B + k1 C_A - k2 C_B
    dC_C/dt = -q C_C + k2 C_B
    dC_D/dt = -q C_D + k3 C_A^2 / 2

C_B against q rises to a maximum and falls: near the maximum the steady-state gain
changes sign (input multiplicity), and the Hessian of the tracking cost is dominated by
the curvature the Gauss-Newton model leaves out.
"""

from chem_apc.models import Parameter, ProcessModel, Variable, register_model


@register_model
class VanDeVusse(ProcessModel):
    name = "user_van_de_vusse"
    description = "isothermal van de Vusse reactor, C_B by dilution rate and feed"
    states = (
        Variable("C_A", "mol/L", 0.0, 10.0, 1.238, "concentration of A"),
        Variable("C_B", "mol/L", 0.0, 2.0, 0.516, "concentration of B"),
        Variable("C_C", "mol/L", 0.0, 10.0, 2.579, "concentration of C"),
        Variable("C_D", "mol/L", 0.0, 10.0, 0.383, "concentration of D"),
    )
    inputs = (
        Variable("q", "1/h", 1.0, 100.0, 20.0, "dilution rate", rate_limit=2000.0),
        Variable("C_Af", "mol/L", 3.0, 7.0, 5.1, "feed concentration of A", rate_limit=100.0),
    )
    disturbances = ()
    outputs = (states[1], states[0])
    parameters = (
        Parameter("k1", 50.0, "1/h"),
        Parameter("k2", 100.0, "1/h"),
        Parameter("k3", 10.0, "L/(mol h)"),
    )
    time_unit = "h"
    seconds_per_time_unit = 3600.0
    sample_time = 0.005

    def dynamics(self, x, u, d):
        p = self.p
        ca_, cb, cc, cd = x["C_A"], x["C_B"], x["C_C"], x["C_D"]
        q = u["q"]
        return [
            q * (u["C_Af"] - ca_) - p["k1"] * ca_ - p["k3"] * ca_**2,
            -q * cb + p["k1"] * ca_ - p["k2"] * cb,
            -q * cc + p["k2"] * cb,
            -q * cd + 0.5 * p["k3"] * ca_**2,
        ]
