"""A user's plant whose gain vanishes at zero input: a heater driven through a
power-law element, the temperature rise proportional to the square of the command.

    dT/dt = (k v^2 - T) / tau          T [K above ambient], v [-]

At v = 0 the gain dT/dv is zero: a Gauss-Newton linearisation there sees no effect of
the input at all.
"""

from chem_apc.models import Parameter, ProcessModel, Variable, register_model


@register_model
class SquaredInput(ProcessModel):
    name = "user_squared_input"
    description = "first-order lag driven by the square of the input (one state, one MV)"
    states = (Variable("T", "K", 0.0, 50.0, 2.5, "temperature rise"),)
    inputs = (Variable("v", "-", 0.0, 2.0, 0.5, "command", rate_limit=0.5),)
    disturbances = ()
    outputs = states
    parameters = (
        Parameter("k", 10.0, "K", "gain of v^2"),
        Parameter("tau", 4.0, "min", "time constant"),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0

    def dynamics(self, x, u, d):
        p = self.p
        return [(p["k"] * u["v"] ** 2 - x["T"]) / p["tau"]]
