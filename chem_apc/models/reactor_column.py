"""Reactor + distillation column of the chapter's integrated RTO + APC example (section 3.9).

One model serves both layers:

* Dynamics (the APC layer's model): the chapter's discrete linear model, one APC cycle
  (1 min) per step, written in absolute values around the operating point x_op:

      x[k+1] = x_op + A (x[k] - x_op) + B u[k] + (reactor_load, 0)
      A = [[0.90, 0.05], [0, 0.85]],  B = [[0.8, 0], [0, 0.6]],

  with x = (T_reactor [K], reflux_ratio [-]) and u = the regulatory setpoint offsets the
  APC moves (jacket temperature [K], reflux command [-]) within the chapter's limits
  +-5 and +-0.5. The chapter's A and B act on deviations; being affine, the model has
  the same A and B around every steady state, so a linear MPC uses them exactly.
* Steady state (the RTO layer's model): the outputs and the profit are algebraic in the
  states (the chapter's yield vs reactor temperature, purity vs reflux ratio, utilities).
  The RTO optimises over (x, u) with x[k+1] = x; x_ss = x_op + (I - A)^-1 B u covers the
  whole 350-390 K, 2-5 box.

Changes to the chapter's steady-state model: purity approaches purity_max = 0.99
smoothly, 0.99 - 0.09 exp(-a (R - 2)) with a = 0.075/0.09 matching the chapter's value
and slope at R = 2, instead of min(0.99, 0.9 + 0.15 (1 - exp(-0.5 (R - 2)))) whose kink
is the chapter's optimum; and the reactor heat 50 + 0.5 (T - 350)^2 kW is paid for
(reactor_heat_price, 0.10 $/kWh), which moves the optimum off the 390 K bound to about
373 K, R about 3.44.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import casadi as ca
import numpy as np

from chem_apc.models.base import Parameter, ProcessModel, Variable
from chem_apc.models.parameters import FRACTION, NONNEGATIVE, POSITIVE
from chem_apc.models.registry import register_model

_T_OP, _R_OP = 370.0, 3.5


@register_model
class ReactorColumn(ProcessModel):
    """Reactor temperature and column reflux ratio under APC; RTO economics in $/h."""

    name = "reactor_column"
    description = "Reactor + column: linear APC dynamics, steady-state yield/purity economics"
    continuous = False
    A: ClassVar[Sequence] = ((0.90, 0.05), (0.00, 0.85))
    B: ClassVar[Sequence] = ((0.8, 0.0), (0.0, 0.6))
    states = (
        Variable("T_reactor", "K", 350.0, 390.0, _T_OP, "reactor temperature"),
        Variable("reflux_ratio", "-", 2.0, 5.0, _R_OP, "column reflux ratio"),
    )
    inputs = (
        Variable("jacket_offset", "K", -5.0, 5.0, 0.0, "reactor temperature-loop move"),
        Variable("reflux_offset", "-", -0.5, 0.5, 0.0, "reflux-ratio loop move"),
    )
    disturbances = (
        Variable("feed_rate", "t/h", 5.0, 15.0, 10.0, "feed to the reactor"),
        Variable("reactor_load", "K", -5.0, 5.0, 0.0, "unmeasured heat load, K per cycle"),
    )
    # Output nominals: the outputs at the nominal point, rounded.
    outputs = (
        states[0],
        states[1],
        Variable("yield", "-", 0.0, 1.0, 0.75, "reactor yield"),
        Variable("purity", "-", 0.0, 1.0, 0.964, "product purity"),
        Variable("product_rate", "t/h", 0.0, math.inf, 7.23, "feed * yield * purity"),
        Variable("reactor_heat", "kW", 0.0, math.inf, 250.0, "reactor heating duty"),
        Variable("steam", "t/h", 0.0, math.inf, 4.8, "reboiler steam"),
        Variable("power", "kW", 0.0, math.inf, 47.5, "column power"),
    )
    parameters = (
        Parameter("T_op", _T_OP, "K", "operating point of the linear model", **POSITIVE),
        Parameter("R_op", _R_OP, "-", "operating point of the linear model", **POSITIVE),
        Parameter("yield_base", 0.75, "-", "yield at T_yield_ref", **FRACTION),
        Parameter("yield_slope", 0.002, "1/K", "yield gain per kelvin"),
        Parameter("T_yield_ref", 370.0, "K", "reference temperature of the yield", **POSITIVE),
        Parameter("purity_base", 0.90, "-", "purity at reflux_min", **FRACTION),
        Parameter("purity_max", 0.99, "-", "purity approached at high reflux", **FRACTION),
        Parameter("purity_rate", 0.075 / 0.09, "1", "rate of approach per unit reflux", **POSITIVE),
        Parameter("reflux_min", 2.0, "-", "reflux ratio of purity_base", **POSITIVE),
        Parameter("product_price", 120.0, "$/t", "product", **POSITIVE),
        Parameter("feed_price", 50.0, "$/t", "feed", **NONNEGATIVE),
        Parameter("steam_price", 25.0, "$/t", "steam", **NONNEGATIVE),
        Parameter("power_price", 0.10, "$/kWh", "electric power", **NONNEGATIVE),
        Parameter(
            "reactor_heat_price",
            0.10,
            "$/kWh",
            "reactor heating (not in the chapter)",
            **NONNEGATIVE,
        ),
        Parameter("min_purity", 0.95, "-", "quality requirement purity >= min_purity", **FRACTION),
    )
    time_unit = "min"
    economics_unit = "$/h"
    seconds_per_time_unit = 60.0
    sample_time = 1.0

    # ----------------------------------------------------------------- dynamics
    def matrices(self) -> dict[str, np.ndarray]:
        """The chapter's A and B [per APC cycle]."""
        return {"A": np.array(self.A, dtype=float), "B": np.array(self.B, dtype=float)}

    def _operating_point(self) -> np.ndarray:
        return np.array([self.p["T_op"], self.p["R_op"]])

    def dynamics(self, x, u, d):
        """x[k+1] in absolute units (K, -)."""
        a, b = self.matrices()["A"], self.matrices()["B"]
        x_op = (self.p["T_op"], self.p["R_op"])  # symbols when p is symbolic
        dx = [x["T_reactor"] - x_op[0], x["reflux_ratio"] - x_op[1]]
        uv = [u["jacket_offset"], u["reflux_offset"]]
        nxt = []
        for i in range(2):
            value = x_op[i] + sum(a[i, j] * dx[j] + b[i, j] * uv[j] for j in range(2))
            nxt.append(value)
        nxt[0] = nxt[0] + d["reactor_load"]
        return nxt

    def steady_state(self, u, d) -> np.ndarray:
        """x_ss = x_op + (I - A)^-1 (B u + load) for numeric u, d = (feed_rate, load)."""
        m = self.matrices()
        forcing = m["B"] @ np.asarray(u, float) + np.array([float(d[1]), 0.0])
        return self._operating_point() + np.linalg.solve(np.eye(2) - m["A"], forcing)

    def steady_input(self, x, d) -> np.ndarray:
        """The input u that holds state x [K, -] at steady state (d = (feed_rate, load))."""
        m = self.matrices()
        dx = np.asarray(x, float) - self._operating_point()
        forcing = (np.eye(2) - m["A"]) @ dx - np.array([float(d[1]), 0.0])
        return np.linalg.solve(m["B"], forcing)

    # ----------------------------------------------------------------- steady-state model
    def reactor_yield(self, T):
        """Yield fraction [-], linear in the reactor temperature (the chapter's)."""
        p = self.p
        return p["yield_base"] + p["yield_slope"] * (T - p["T_yield_ref"])

    def purity(self, reflux):
        """Product purity [-]: smooth approach to purity_max with the reflux ratio."""
        p = self.p
        gap = p["purity_max"] - p["purity_base"]
        return p["purity_max"] - gap * ca.exp(-p["purity_rate"] * (reflux - p["reflux_min"]))

    def utilities(self, x):
        """(reactor heat [kW], steam [t/h], power [kW]), the chapter's correlations."""
        T, reflux = x["T_reactor"], x["reflux_ratio"]
        return 50.0 + 0.5 * (T - 350.0) ** 2, 2.0 + 0.8 * reflux, 30.0 + 5.0 * reflux

    def measurement(self, x, u, d):
        y = self.reactor_yield(x["T_reactor"])
        purity = self.purity(x["reflux_ratio"])
        return [
            x["T_reactor"],
            x["reflux_ratio"],
            y,
            purity,
            d["feed_rate"] * y * purity,
            *self.utilities(x),
        ]

    def economics(self, x, u, d):
        """Profit rate [$/h]: product sold; feed, steam, power and reactor heat paid."""
        p = self.p
        product = (
            d["feed_rate"] * self.reactor_yield(x["T_reactor"]) * self.purity(x["reflux_ratio"])
        )
        heat, steam, power = self.utilities(x)
        return (
            p["product_price"] * product
            - p["feed_price"] * d["feed_rate"]
            - p["steam_price"] * steam
            - p["power_price"] * power
            - p["reactor_heat_price"] * heat
        )

    def steady_state_constraints(self, x, u, d) -> dict[str, tuple[object, float, float]]:
        """``{name: (expression, lower, upper)}``: purity in [min_purity, 1]."""
        return {"purity": (self.purity(x["reflux_ratio"]), self.p["min_purity"], 1.0)}
