"""Discrete-time versions of a continuous model, for controllers and estimators."""

from __future__ import annotations

import casadi as ca
import numpy as np
from scipy.linalg import expm

from chem_apc.models.base import ProcessModel


def rk4_step_function(model: ProcessModel, dt: float, substeps: int = 4) -> ca.Function:
    """``F(x, u, d) -> x(t + dt)`` by ``substeps`` fixed RK4 steps (inputs held).

    For discrete-time models ``dt`` must equal ``model.sample_time`` and ``F`` is ``f``.
    """
    if not model.continuous:
        if not np.isclose(dt, model.sample_time):
            raise ValueError(
                f"model '{model.name}' is discrete with period {model.sample_time}; got dt={dt}"
            )
        return model.f
    x, u, d = model.symbols
    h = dt / substeps
    xk = x
    for _ in range(substeps):
        k1 = model.f(xk, u, d)
        k2 = model.f(xk + h / 2 * k1, u, d)
        k3 = model.f(xk + h / 2 * k2, u, d)
        k4 = model.f(xk + h * k3, u, d)
        xk = xk + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return ca.Function("F_rk4", [x, u, d], [xk], ["x", "u", "d"], ["x_next"])


def discrete_linearization(
    model: ProcessModel, x0, u0, d0, dt: float | None = None
) -> dict[str, np.ndarray]:
    """Zero-order-hold discretisation of the Jacobians at (x0, u0, d0).

    Returns ``A, B, Bd, C, D, Dd`` of the deviation model
    ``dx[k+1] = A dx[k] + B du[k] + Bd dd[k]``, ``dy = C dx + D du + Dd dd``, plus
    ``x0, u0, d0, y0`` and ``f0`` (the residual ``x+ - x0`` of the discrete map at the
    point, zero at a steady state).
    """
    dt = model.sample_time if dt is None else dt
    lin = model.linearize(x0, u0, d0)
    x0 = np.asarray(x0, float)
    u0 = np.asarray(u0, float)
    d0 = np.asarray(d0, float)
    if model.continuous:
        nx, nu, nd = model.nx, model.nu, model.nd
        big = np.zeros((nx + nu + nd, nx + nu + nd))
        big[:nx, :nx] = lin["A"]
        big[:nx, nx : nx + nu] = lin["B"]
        big[:nx, nx + nu :] = lin["Bd"]
        phi = expm(big * dt)
        a, b, bd = phi[:nx, :nx], phi[:nx, nx : nx + nu], phi[:nx, nx + nu :]
        step = rk4_step_function(model, dt, substeps=20)
        f0 = np.asarray(step(x0, u0, d0), float).ravel() - x0
    else:
        a, b, bd = lin["A"], lin["B"], lin["Bd"]
        f0 = model.evaluate_rhs(x0, u0, d0) - x0
    return {
        "A": a,
        "B": b,
        "Bd": bd,
        "C": lin["C"],
        "D": lin["D"],
        "Dd": lin["Dd"],
        "x0": x0,
        "u0": u0,
        "d0": d0,
        "y0": model.evaluate_outputs(x0, u0, d0),
        "f0": f0,
    }
