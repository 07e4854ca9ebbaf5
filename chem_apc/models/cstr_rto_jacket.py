"""The CSTR of section 3.2 with the fast dynamics its regulatory layer acts on.

``cstr_rto`` takes the reactor temperature as a manipulated variable: it assumes a
temperature loop that holds T at its setpoint. This model is the plant under that loop:
T is a state, heated by a duty Q [kW] (the temperature loop's MV, for example steam to a
jacket) against the cold feed:

    dT/dt = F/V (T_feed - T) + 3600 Q / (V rho cp)            [K/h]

with the concentration balances of ``cstr_rto`` at the tank temperature T. The reaction
heat is neglected, as in the chapter's model (its energy cost is the feed heating only).
At steady state Q = F rho cp (T - T_feed) / 3600, the ``heating_power`` of ``cstr_rto``,
so both models have the same steady states and the same outputs (plus T and Q here): an
MPC on ``cstr_rto`` with T as its MV, writing the setpoint of a PID on Q, controls this
plant. Open loop, T settles with the residence time V/F (about 2.6 h); the temperature
loop makes it minutes.
"""

from __future__ import annotations

from chem_apc.models.base import Variable
from chem_apc.models.cstr_rto import CSTRRTO
from chem_apc.models.registry import register_model

_T_NOM, _F_NOM, _T_FEED = 380.0, 3.8, 298.0
_Q_NOM = _F_NOM * 1000.0 * 4.18 * (_T_NOM - _T_FEED) / 3600.0


@register_model
class CSTRRTOJacket(CSTRRTO):
    """``cstr_rto`` with the reactor temperature as a state, heated by a duty Q."""

    name = "cstr_rto_jacket"
    description = "CSTR A -> B, A -> C with heating dynamics: duty Q and feed flow F as inputs"
    states = (
        *CSTRRTO.states,
        Variable("T", "K", 280.0, 420.0, _T_NOM, "reactor temperature"),
    )
    inputs = (
        Variable("Q", "kW", 0.0, 1000.0, _Q_NOM, "heating duty (the temperature loop's MV)"),
        CSTRRTO.inputs[1],
    )
    outputs = (
        *CSTRRTO.outputs,
        Variable("T", "K", 280.0, 420.0, _T_NOM, "reactor temperature (measured)"),
        Variable("Q", "kW", 0.0, 1000.0, _Q_NOM, "heating duty in force"),
    )
    sample_time = 0.025  # h: 1.5 min, the regulatory layer's interval

    def dynamics(self, x, u, d):
        """dC/dt [kg/(m3 h)] and dT/dt [K/h]."""
        p = self.p
        concentrations = super().dynamics(x, {"T": x["T"], "F": u["F"]}, d)
        heat_capacity = p["V"] * p["rho"] * p["cp"]  # kJ/K
        dT = u["F"] / p["V"] * (d["T_feed"] - x["T"]) + 3600.0 * u["Q"] / heat_capacity
        return [*concentrations, dT]

    def measurement(self, x, u, d):
        base = super().measurement(x, {"T": x["T"], "F": u["F"]}, d)
        return [*base[:4], u["Q"], x["T"], u["Q"]]

    def economics(self, x, u, d):
        """Profit rate [$/h], the heating duty Q paid (equal to cstr_rto's at steady state)."""
        p = self.p
        flow = u["F"]
        return (
            p["product_price"] * flow * x["C_B"]
            + p["byproduct_price"] * flow * x["C_C"]
            - p["feed_price"] * flow * d["C_A_in"]
            - p["energy_price"] * u["Q"]
        )

    def steady_state_constraints(self, x, u, d):
        """Conversion as in ``cstr_rto``; T within cstr_rto's MV range 320-380 K."""
        return {
            "conversion": (self.conversion(x, d), self.p["min_conversion"], 1.0),
            "temperature": (x["T"], 320.0, 380.0),
        }

    def steady_state(self, u, d):  # the closed form needs T, which is a state here
        raise NotImplementedError("use solve_steady_state(u, d) on cstr_rto_jacket")
