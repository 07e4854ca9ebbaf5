"""Batch reactor of the chapter's DQN example (section 3.6).

Consecutive first-order reactions A -> B -> C in a well-mixed batch; B is the product.
Concentrations in mol/L, time in minutes, the jacket-controlled temperature T is the
manipulated variable (320-380 K, at most 2 K per 1-minute step):

    dC_A/dt = -k1 C_A
    dC_B/dt =  k1 C_A - k2 C_B
    dC_C/dt =  k2 C_B,        k_i = A_i exp(-E_i / (R T))   [1/min]

The chapter integrates this with explicit Euler steps of 1 min; here it is a continuous
model and the simulator integrates it accurately.

What the chapter's goal overlooks: since E1 > E2 the ratio k2/k1 = (A2/A1) exp((E1-E2)/(R T))
falls with temperature but stays between 2.43 (380 K) and 3.27 (320 K): B is destroyed faster
than it is made. Along any temperature path dC_B/d(-C_A) = 1 - (k2/k1) C_B/C_A, so no path
beats holding the smallest ratio from the start, and C_B peaks at
C_A0 (k1/k2)^(k2/(k2-k1)) = 2.21 mol/L (380 K, after 26 min). The chapter's bonus for
C_B >= 7.5 mol/L cannot be earned.

CV limit (:attr:`BatchReactor.cv_limits`): the reactor temperature must stay at or below
375 K, 5 K inside the jacket loop's 380 K range (a margin for the product's thermal
stability and for the loop's overshoot). It is a limit on the measured output, not an MV
bound: a controller that may move T up to 380 K has to respect it itself, and the learning
environment penalises and ends an episode that crosses it. With a fixed batch end time the
best path cools first (at 320 K hardly anything reacts), then heats to the limit so that
C_B peaks at the end (see ``chem_apc.learning.oracles``).
"""

from __future__ import annotations

import math
from typing import ClassVar

import casadi as ca

from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model


@register_model
class BatchReactor(ProcessModel):
    """Batch A -> B -> C with temperature as MV (no economics)."""

    name = "batch_reactor"
    description = "Batch reactor A -> B -> C, jacket temperature as MV, product B"
    states = (
        Variable("C_A", "mol/L", 0.0, 10.0, 10.0, "reactant A (initial charge 10)"),
        Variable("C_B", "mol/L", 0.0, 10.0, 0.0, "product B"),
        Variable("C_C", "mol/L", 0.0, 10.0, 0.0, "by-product C"),
    )
    inputs = (
        Variable(
            "T",
            "K",
            320.0,
            380.0,
            340.0,
            "reactor temperature (jacket loop setpoint)",
            rate_limit=2.0,
        ),
    )
    disturbances = ()
    outputs = (
        *states,
        Variable("T_measured", "K", 320.0, 380.0, 340.0, "reactor temperature"),
    )
    parameters = (
        Parameter("A1", 1.0e8, "1/min", "pre-exponential factor, A -> B", **POSITIVE),
        Parameter("E1", 70000.0, "J/mol", "activation energy, A -> B", **NONNEGATIVE),
        Parameter("A2", 5.0e7, "1/min", "pre-exponential factor, B -> C", **POSITIVE),
        Parameter("E2", 65000.0, "J/mol", "activation energy, B -> C", **NONNEGATIVE),
        Parameter("R", 8.314, "J/(mol K)", "gas constant", **POSITIVE),
        Parameter("batch_time", 120.0, "min", "longest batch", **POSITIVE),
    )
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0
    cv_limits: ClassVar[dict[str, tuple[float, float]]] = {"T_measured": (320.0, 375.0)}
    """Operating limits of outputs {name: (lower, upper)} [output unit]."""
    temperature_moves: ClassVar[tuple[float, ...]] = (-2.0, 0.0, 2.0)
    """The discrete jacket moves of the chapter: cool, hold, heat [K per sample]."""

    def rate_constants(self, T):
        """(k1, k2) [1/min] at temperature T [K] (CasADi or float)."""
        p = self.p
        exp = ca.exp if isinstance(T, (ca.SX, ca.MX, ca.DM)) else math.exp
        return p["A1"] * exp(-p["E1"] / (p["R"] * T)), p["A2"] * exp(-p["E2"] / (p["R"] * T))

    def dynamics(self, x, u, d):
        """dC/dt [mol/(L min)] for C_A, C_B, C_C."""
        k1, k2 = self.rate_constants(u["T"])
        r1, r2 = k1 * x["C_A"], k2 * x["C_B"]
        return [-r1, r1 - r2, r2]

    def measurement(self, x, u, d):
        return [x["C_A"], x["C_B"], x["C_C"], u["T"]]

    def peak_product(self, T: float, c_a0: float = 10.0) -> tuple[float, float]:
        """Largest C_B [mol/L] at constant T [K] from pure A, and when [min].

        Closed form of the A -> B -> C batch: t* = ln(k2/k1) / (k2 - k1),
        C_B(t*) = C_A0 (k1/k2)^(k2 / (k2 - k1)). At 380 K this is the best any
        temperature path can reach (see the module docstring).
        """
        k1, k2 = self.rate_constants(float(T))
        if math.isclose(k1, k2, rel_tol=1e-12):
            return c_a0 / math.e, 1.0 / k1
        t_peak = math.log(k2 / k1) / (k2 - k1)
        return c_a0 * (k1 / k2) ** (k2 / (k2 - k1)), t_peak
