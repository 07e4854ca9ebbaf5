"""CSTR of the chapter's PPO example (section 3.7).

First-order reaction in a 1 m3 tank whose temperature T a regulatory loop holds: the feed
flow F and T are the manipulated variables, the reactant concentration C the state.
Concentrations in mol/L, time in minutes:

    dC/dt = F/V (C_in - C) - k(T) C,    k(T) = k0 exp(-Ea / (R T))  [1/min]

The chapter's actions are flow 0.05-0.15 m3/min and temperature moves of up to 5 K per
0.5-min step within 320-380 K; here these are the input bounds and a rate limit of
10 K/min, so no action can leave them.

Steady state: C = C_in F / (F + V k(T)). Holding C = 3 mol/L at C_in = 8 needs
V k(T) = F (C_in/C - 1) >= 0.05 * 5/3, which only temperatures above about 373.1 K give
(see :meth:`RLCSTR.min_temperature_for`).

The learning scenario therefore tracks setpoints of 4.5-6.5 mol/L (nominal 5.0: T of about
368 K at F = 0.1 m3/min, inside every limit). CV limit (:attr:`RLCSTR.cv_limits`): the
reactor temperature at or below 375 K (5 K inside the loop's 380 K range), which keeps
every setpoint of that range reachable (5.0 mol/L needs T >= 357.4 K at the lowest flow).
"""

from __future__ import annotations

import math
from typing import ClassVar

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model

_F_NOM, _T_NOM, _C_IN = 0.1, 350.0, 8.0
_K_NOM = 1.0e9 * math.exp(-72000.0 / (8.314 * _T_NOM))
_C_NOM = _C_IN * _F_NOM / (_F_NOM + _K_NOM)


@register_model
class RLCSTR(ProcessModel):
    """CSTR with flow and temperature as MVs (no economics)."""

    name = "rl_cstr"
    description = "CSTR A -> products; feed flow and temperature hold the concentration"
    states = (Variable("C", "mol/L", 0.0, 20.0, _C_NOM, "reactant concentration in the tank"),)
    inputs = (
        Variable("F", "m3/min", 0.05, 0.15, _F_NOM, "feed flow"),
        Variable(
            "T",
            "K",
            320.0,
            380.0,
            _T_NOM,
            "reactor temperature (regulatory setpoint)",
            rate_limit=10.0,
        ),
    )
    disturbances = (Variable("C_in", "mol/L", 0.0, 20.0, _C_IN, "inlet concentration"),)
    outputs = (
        states[0],
        Variable("T_measured", "K", 320.0, 380.0, _T_NOM, "reactor temperature"),
    )
    parameters = (
        Parameter("V", 1.0, "m3", "liquid volume", **POSITIVE),
        Parameter("k0", 1.0e9, "1/min", "pre-exponential factor", **POSITIVE),
        Parameter("Ea", 72000.0, "J/mol", "activation energy", **NONNEGATIVE),
        Parameter("R", 8.314, "J/(mol K)", "gas constant", **POSITIVE),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 0.5
    cv_limits: ClassVar[dict[str, tuple[float, float]]] = {"T_measured": (320.0, 375.0)}
    """Operating limits of outputs {name: (lower, upper)} [output unit]."""

    def rate_constant(self, T):
        """k(T) [1/min] (CasADi or float)."""
        p = self.p
        exp = ca.exp if isinstance(T, (ca.SX, ca.MX, ca.DM)) else math.exp
        return p["k0"] * exp(-p["Ea"] / (p["R"] * T))

    def dynamics(self, x, u, d):
        """dC/dt [mol/(L min)]."""
        C = x["C"]
        return [u["F"] / self.p["V"] * (d["C_in"] - C) - self.rate_constant(u["T"]) * C]

    def measurement(self, x, u, d):
        return [x["C"], u["T"]]

    def steady_state(self, u, d) -> np.ndarray:
        """Steady-state C [mol/L] for numeric u = (F, T), d = (C_in,)."""
        F, T = (float(v) for v in u)
        k = self.rate_constant(T)
        return np.array([float(d[0]) * F / (F + self.p["V"] * k)])

    def min_temperature_for(self, c_target: float, c_in: float = _C_IN) -> float:
        """Lowest T [K] at which c_target [mol/L] is a steady state with F in bounds.

        Needs V k(T) = F (c_in/c_target - 1) with F at its lower bound; raises
        ConfigError when the target is not reachable inside the temperature bounds.
        """
        if not 0.0 < c_target < c_in:
            raise ConfigError(f"c_target must lie in (0, c_in={c_in}); got {c_target}")
        p = self.p
        k_needed = self.inputs[0].lower * (c_in / c_target - 1.0) / p["V"]
        T = -p["Ea"] / (p["R"] * math.log(k_needed / p["k0"]))
        lo, hi = self.inputs[1].lower, self.inputs[1].upper
        if not T <= hi:
            raise ConfigError(
                f"C = {c_target} mol/L needs T >= {T:.1f} K, above the {hi} K limit; "
                "lower the target or raise C_in"
            )
        return max(T, lo)
