"""A user's own plant: a gravity-drained, electrically heated tank.

This file lives outside the package; a scenario YAML points ``model_module`` at it.
Level h [m], temperature T [K]; inflow F [m3/min], heater power P [kW]; inlet
temperature T_in [K].

    dh/dt = (F - c_v sqrt(h)) / A
    dT/dt = F (T_in - T) / (A h) + 60 P / (rho cp A h)
"""

import casadi as ca

from chem_apc.models import POSITIVE, Parameter, ProcessModel, Variable, register_model


@register_model
class HeatedTank(ProcessModel):
    name = "heated_tank"
    description = "gravity-drained heated tank: level and temperature by inflow and power"
    states = (
        Variable("h", "m", 0.05, 3.0, 1.0, "liquid level"),
        Variable("T", "K", 273.0, 373.0, 320.0, "liquid temperature"),
    )
    inputs = (
        Variable("F", "m3/min", 0.0, 0.5, 0.2, "inflow", rate_limit=0.1),
        Variable("P", "kW", 0.0, 800.0, 278.7, "heater power", rate_limit=200.0),
    )
    disturbances = (Variable("T_in", "K", 273.0, 350.0, 300.0, "inlet temperature"),)
    outputs = states
    parameters = (
        Parameter("A", 2.0, "m2", "cross-section", **POSITIVE),
        Parameter("c_v", 0.2, "m2.5/min", "outlet valve coefficient", **POSITIVE),
        Parameter("rho", 1000.0, "kg/m3", "density", **POSITIVE),
        Parameter("cp", 4.18, "kJ/(kg K)", "heat capacity", **POSITIVE),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0

    def dynamics(self, x, u, d):
        p = self.p
        h = ca.fmax(x["h"], 1e-3)
        dh = (u["F"] - p["c_v"] * ca.sqrt(h)) / p["A"]
        dT = u["F"] * (d["T_in"] - x["T"]) / (p["A"] * h) + 60.0 * u["P"] / (
            p["rho"] * p["cp"] * p["A"] * h
        )
        return [dh, dT]
