"""The CSTR of the online-optimisation scenarios with the plant's own kinetics (A1 x 0.7,
A2 x 0.9 of the model's, as config/cstr_rto_hierarchy.yaml and
config/virtual_dcs_cstr_rto.yaml give the plant): its steady-state profit in closed form and
its optimum found independently of the package (dense grid, refined by a bounded scalar
search)."""

from __future__ import annotations

import numpy as np
from scipy.optimize import minimize_scalar

A1, A2 = 0.7 * 1.2e10, 0.9 * 3.5e9  # the plant's constants [1/h]


def plant_profit(T, F, a1=A1, a2=A2):
    """The plant's steady-state profit [$/h] and conversion at T [K], F [m3/h];
    closed form, numpy-vectorised."""
    k1 = a1 * np.exp(-75000.0 / (8.314 * T))
    k2 = a2 * np.exp(-68000.0 / (8.314 * T))
    tau = 10.0 / F
    c_a = 1000.0 / (1 + (k1 + k2) * tau)
    heat = F * 1000.0 * 4.18 * (T - 298.0) / 3600.0
    profit = 150 * F * k1 * tau * c_a + 40 * F * k2 * tau * c_a - 50 * F * 1000 - 0.08 * heat
    return profit, 1 - c_a / 1000.0


def plant_optimum() -> tuple[float, float]:
    """(F [m3/h], profit [$/h]) of the plant's optimum with conversion >= 0.85; it lies on
    the 380 K temperature bound (asserted)."""
    T, F = np.meshgrid(np.linspace(320, 380, 121), np.linspace(0.5, 5.0, 901), indexing="ij")
    p, x = plant_profit(T, F)
    p = np.where(x >= 0.85, p, -np.inf)
    i = np.unravel_index(np.argmax(p), p.shape)
    assert T[i] == 380.0  # on the temperature bound
    res = minimize_scalar(
        lambda f: -plant_profit(380.0, f)[0] if plant_profit(380.0, f)[1] >= 0.85 else 1e9,
        bounds=(F[i] - 0.01, F[i] + 0.01),
        method="bounded",
        options={"xatol": 1e-9},
    )
    return res.x, -res.fun
