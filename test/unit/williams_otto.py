"""The Williams-Otto reactor, written as a user writes a plant: a three-reaction plant and
the classic two-reaction model of it (structural plant-model mismatch), for the tests of
modifier adaptation.

Plant (Williams and Otto, 1960; the form of Marchetti, Chachuat and Bonvin, 2009), a CSTR
of holdup W = 2105 kg fed with A (F_A = 1.8275 kg/s) and B (F_B), at temperature T_R::

    A + B -> C        k1 = 1.6599e6  exp(-6666.7 / (T_R + 273.15))   [1/s]
    B + C -> P + E    k2 = 7.2117e8  exp(-8333.3 / (T_R + 273.15))
    C + P -> G        k3 = 2.6745e12 exp(-11111  / (T_R + 273.15))

Model (the two-reaction approximation, C not represented)::

    A + 2 B -> P + E  k1 = 1.655e8  exp(-8077.6 / (T_R + 273.15))
    A + B + P -> G    k2 = 2.611e13 exp(-12438  / (T_R + 273.15))

The mass fractions X_A ... X_G are both states and outputs. Profit [$/s]:
1143.38 X_P F + 25.92 X_E F - 76.23 F_A - 114.34 F_B with F = F_A + F_B.
"""

from __future__ import annotations

import math

import numpy as np

from chem_apc.models.base import Parameter, ProcessModel, Variable

W, FA = 2105.0, 1.8275
PLANT_KINETICS = ((1.6599e6, 6666.7), (7.2117e8, 8333.3), (2.6745e12, 11111.0))
MODEL_KINETICS = ((1.655e8, 8077.6), (2.611e13, 12438.0))
INPUTS = (
    Variable("F_B", "kg/s", 3.0, 6.0, 4.0, "feed of B"),
    Variable("T_R", "degC", 70.0, 100.0, 80.0, "reactor temperature"),
)
PRICES = (
    Parameter("price_P", 1143.38, "$/kg", "value of P"),
    Parameter("price_E", 25.92, "$/kg", "value of E"),
    Parameter("cost_A", 76.23, "$/kg", "cost of A"),
    Parameter("cost_B", 114.34, "$/kg", "cost of B"),
)


def _fractions(names: str, nominal: dict[str, float]) -> tuple[Variable, ...]:
    return tuple(
        Variable(f"X_{n}", "-", 0.0, 1.0, nominal[n], f"mass fraction of {n}") for n in names
    )


def _profit(p, x, u):
    flow = p["F_A"] + u["F_B"]
    return (
        p["price_P"] * x["X_P"] * flow
        + p["price_E"] * x["X_E"] * flow
        - p["cost_A"] * p["F_A"]
        - p["cost_B"] * u["F_B"]
    )


def _rate(p, i: int, T):
    import casadi as ca

    return p[f"eta{i}"] * ca.exp(-p[f"nu{i}"] / (T + 273.15))


class WilliamsOttoPlant(ProcessModel):
    """The three-reaction plant (the truth the RTO never sees)."""

    name = "williams_otto_plant"
    states = _fractions(
        "ABCEGP", {"A": 0.09, "B": 0.39, "C": 0.015, "E": 0.29, "G": 0.1, "P": 0.11}
    )
    outputs = states
    inputs = INPUTS
    disturbances = ()
    parameters = (
        Parameter("W", W, "kg", "holdup"),
        Parameter("F_A", FA, "kg/s", "feed of A"),
        *(Parameter(f"eta{i + 1}", a, "1/s", "") for i, (a, _) in enumerate(PLANT_KINETICS)),
        *(Parameter(f"nu{i + 1}", e, "K", "") for i, (_, e) in enumerate(PLANT_KINETICS)),
        *PRICES,
    )
    time_unit = "s"
    seconds_per_time_unit = 1.0

    def dynamics(self, x, u, d):
        p = self.p
        flow = p["F_A"] + u["F_B"]
        T = u["T_R"]
        r1 = _rate(p, 1, T) * x["X_A"] * x["X_B"]
        r2 = _rate(p, 2, T) * x["X_B"] * x["X_C"]
        r3 = _rate(p, 3, T) * x["X_C"] * x["X_P"]
        w = p["W"]
        return [
            (p["F_A"] - flow * x["X_A"]) / w - r1,
            (u["F_B"] - flow * x["X_B"]) / w - r1 - r2,
            -flow * x["X_C"] / w + 2 * r1 - 2 * r2 - r3,
            -flow * x["X_E"] / w + 2 * r2,
            -flow * x["X_G"] / w + 1.5 * r3,
            -flow * x["X_P"] / w + r2 - 0.5 * r3,
        ]

    def economics(self, x, u, d):
        return _profit(self.p, x, u)


class WilliamsOttoModel(ProcessModel):
    """The two-reaction model the RTO optimises (no C, other kinetics)."""

    name = "williams_otto_model"
    states = _fractions("ABEGP", {"A": 0.09, "B": 0.39, "E": 0.29, "G": 0.1, "P": 0.12})
    outputs = states
    inputs = INPUTS
    disturbances = ()
    parameters = (
        Parameter("W", W, "kg", "holdup"),
        Parameter("F_A", FA, "kg/s", "feed of A"),
        *(Parameter(f"eta{i + 1}", a, "1/s", "") for i, (a, _) in enumerate(MODEL_KINETICS)),
        *(Parameter(f"nu{i + 1}", e, "K", "") for i, (_, e) in enumerate(MODEL_KINETICS)),
        *PRICES,
    )
    time_unit = "s"
    seconds_per_time_unit = 1.0

    def dynamics(self, x, u, d):
        p = self.p
        flow = p["F_A"] + u["F_B"]
        T = u["T_R"]
        r1 = _rate(p, 1, T) * x["X_A"] * x["X_B"] ** 2
        r2 = _rate(p, 2, T) * x["X_A"] * x["X_B"] * x["X_P"]
        w = p["W"]
        return [
            (p["F_A"] - flow * x["X_A"]) / w - r1 - r2,
            (u["F_B"] - flow * x["X_B"]) / w - 2 * r1 - r2,
            -flow * x["X_E"] / w + 2 * r1,
            -flow * x["X_G"] / w + 3 * r2,
            -flow * x["X_P"] / w + r1 - r2,
        ]

    def economics(self, x, u, d):
        return _profit(self.p, x, u)


# ------------------------------------------------------------ independent reference
def plant_steady_state_numpy(u, x_guess=None) -> np.ndarray:
    """The plant's steady state by SciPy's ``fsolve`` on the balances written again in
    numpy (independent of the CasADi model above): X_A ... (order A, B, C, E, G, P)."""
    from scipy.optimize import fsolve

    fb, T = float(u[0]), float(u[1])
    k = [a * math.exp(-e / (T + 273.15)) for a, e in PLANT_KINETICS]
    flow = FA + fb

    def balances(xv):
        xa, xb, xc, xe, xg, xp = xv
        r1, r2, r3 = k[0] * xa * xb, k[1] * xb * xc, k[2] * xc * xp
        return [
            FA - flow * xa - W * r1,
            fb - flow * xb - W * (r1 + r2),
            -flow * xc + W * (2 * r1 - 2 * r2 - r3),
            -flow * xe + W * 2 * r2,
            -flow * xg + W * 1.5 * r3,
            -flow * xp + W * (r2 - 0.5 * r3),
        ]

    guess = np.array([0.09, 0.39, 0.015, 0.29, 0.1, 0.11]) if x_guess is None else x_guess
    x, info, _, msg = fsolve(balances, guess, full_output=True, xtol=1e-12)
    if np.max(np.abs(info["fvec"])) > 1e-10:  # kg/s: judged by the balances themselves
        raise RuntimeError(f"plant steady state not found at u={u}: {msg}")
    return np.asarray(x)


def plant_profit_numpy(u, x) -> float:
    """The plant's profit [$/s] at inputs u = (F_B, T_R) and steady state x."""
    flow = FA + float(u[0])
    return 1143.38 * x[5] * flow + 25.92 * x[3] * flow - 76.23 * FA - 114.34 * float(u[0])
