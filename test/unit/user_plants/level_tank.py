"""A user's plant: one gravity-drained tank, one state (the level) and one rate-limited
MV (the inflow valve).

    dh/dt = (F - c_v sqrt(h)) / A        h [m], F [m3/min]

Steady state: F = c_v sqrt(h), so h = 1 m needs 0.3 m3/min and h = 3.5 m 0.561 m3/min.
"""

import casadi as ca

from chem_apc.models import Parameter, ProcessModel, Variable, register_model


@register_model
class LevelTank(ProcessModel):
    name = "user_level_tank"
    description = "gravity-drained tank: level by inflow (one state, one MV)"
    states = (Variable("h", "m", 0.0, 4.0, 1.0, "liquid level"),)
    inputs = (Variable("F", "m3/min", 0.0, 1.0, 0.3, "inflow", rate_limit=0.05),)
    disturbances = ()
    outputs = states
    parameters = (
        Parameter("A", 1.5, "m2", "cross-section"),
        Parameter("c_v", 0.3, "m2.5/min", "outlet valve coefficient"),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0

    def dynamics(self, x, u, d):
        p = self.p
        return [(u["F"] - p["c_v"] * ca.sqrt(ca.fmax(x["h"], 1e-6))) / p["A"]]
