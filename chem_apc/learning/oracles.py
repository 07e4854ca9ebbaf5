"""What the learned policies are measured against.

Batch reactor: the best final product concentration over the *same* discrete move set
(-2, 0, +2 K a minute), MV bounds, CV limit and batch end time, bracketed from both sides:

1. **Relaxed optimal control problem** (upper bound): moves anywhere in [-2, +2] K,
   T in [320 K, CV limit], direct multiple shooting on the model's CasADi right-hand side
   (RK4, 4 substeps a minute), IPOPT. Every discrete path is feasible for it, so no
   discrete policy can beat its optimum.
2. **Rounding** (lower bound, the oracle): the relaxed path rounded to the move lattice
   (at each step the move that brings T closest to the relaxed T, inside the limits),
   then improved by local search (moving one heat/cool move a step earlier or later, and
   flipping single moves, while C_B improves). A feasible discrete path.

The final C_B of discrete paths is computed exactly for the piecewise-constant
temperature: the kinetics are linear in the concentrations, so one minute at T is the
matrix exponential of the rate matrix (``scipy.linalg.expm``), independent of the
simulator's CVODES. The gap between (1) and (2) bounds how far the oracle can be from the
true discrete optimum.

CSTR: the package's nonlinear MPC (``chem_apc.control.controller_from_config``, CasADi +
IPOPT, EKF estimating C_in) on the same scenario, disturbances and noise seeds
(see :mod:`chem_apc.learning.evaluate`).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import casadi as ca
import numpy as np
from scipy.linalg import expm

from chem_apc.errors import SolverError
from chem_apc.models.batch_reactor import BatchReactor


@dataclass
class BatchOracle:
    """Best final C_B [mol/L] from one start, and the paths that give it.

    Attributes:
        relaxed_bound: optimum of the relaxed OCP (an upper bound for discrete paths).
        relaxed_exact: the relaxed path's C_B by exact exponentials (its ZOH value).
        discrete_value: C_B of the rounded, improved discrete path (the oracle).
        discrete_moves: that path's move indices (0 cool, 1 hold, 2 heat), one a minute.
        relaxed_temperatures: T after each move of the relaxed path [K].
    """

    relaxed_bound: float
    relaxed_exact: float
    discrete_value: float
    discrete_moves: np.ndarray
    relaxed_temperatures: np.ndarray

    @property
    def rounding_gap(self) -> float:
        """Relative distance of the oracle below the relaxed bound."""
        return 1.0 - self.discrete_value / self.relaxed_bound


class BatchTransitions:
    """Exact one-step maps x[k+1] = Phi(T) x[k] of the batch kinetics."""

    def __init__(self, model: BatchReactor, dt: float) -> None:
        self.model, self.dt = model, dt
        self._cache: dict[float, np.ndarray] = {}

    def phi(self, T: float) -> np.ndarray:
        key = round(float(T), 9)
        if key not in self._cache:
            k1, k2 = self.model.rate_constants(key)
            a = np.array([[-k1, 0.0, 0.0], [k1, -k2, 0.0], [0.0, k2, 0.0]])
            self._cache[key] = expm(a * self.dt)
        return self._cache[key]

    def final_state(self, x0: np.ndarray, temperatures: np.ndarray) -> np.ndarray:
        x = np.asarray(x0, float)
        for phi in [self.phi(T) for T in temperatures]:
            x = phi @ x
        return x


@functools.lru_cache(maxsize=8)
def _relaxed_problem(n: int, t_lo: float, t_hi: float, step: float):
    """The relaxed OCP, built once per size and limits; start (T0, x0) are parameters."""
    model = BatchReactor()
    opti = ca.Opti()
    T, X = opti.variable(n + 1), opti.variable(3, n + 1)
    T0, x0 = opti.parameter(), opti.parameter(3)
    x_sym, u_sym, _ = model.symbols
    rhs = ca.Function("rhs", [x_sym, u_sym], [model.f(x_sym, u_sym, ca.SX(0, 1))])
    h, sub = model.sample_time / 4, 4
    opti.subject_to(X[:, 0] == x0)
    opti.subject_to(T[0] == T0)
    for k in range(n):
        x = X[:, k]
        for _ in range(sub):
            k1 = rhs(x, T[k + 1])
            k2 = rhs(x + h / 2 * k1, T[k + 1])
            k3 = rhs(x + h / 2 * k2, T[k + 1])
            k4 = rhs(x + h * k3, T[k + 1])
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        opti.subject_to(X[:, k + 1] == x)
        opti.subject_to(opti.bounded(-step, T[k + 1] - T[k], step))
        opti.subject_to(opti.bounded(t_lo, T[k + 1], t_hi))
    opti.minimize(-X[1, n])
    opti.solver("ipopt", {"print_time": False}, {"print_level": 0, "tol": 1e-10})
    return opti, T, X, T0, x0


def _relaxed_ocp(model: BatchReactor, n: int, T0: float, t_hi: float, x0: np.ndarray):
    step = max(abs(m) for m in model.temperature_moves)
    opti, T, X, p_T0, p_x0 = _relaxed_problem(n, model.inputs[0].lower, t_hi, step)
    opti.set_value(p_T0, T0)
    opti.set_value(p_x0, x0)
    opti.set_initial(T, T0)
    opti.set_initial(X, np.repeat(np.asarray(x0, float)[:, None], n + 1, axis=1))
    try:
        sol = opti.solve()
    except RuntimeError as exc:
        raise SolverError(f"batch relaxed OCP failed from T0={T0}: {exc}") from exc
    return float(sol.value(X[1, n])), np.asarray(sol.value(T), float)[1:]


def _round_to_lattice(relaxed: np.ndarray, T0: float, moves: np.ndarray, lo, hi) -> np.ndarray:
    out, T = [], T0
    for target in relaxed:
        options = [(abs(T + m - target), i) for i, m in enumerate(moves) if lo <= T + m <= hi]
        _, best = min(options)
        out.append(best)
        T += moves[best]
    return np.array(out, int)


def _temperatures(seq: np.ndarray, T0: float, moves: np.ndarray) -> np.ndarray:
    return T0 + np.cumsum(moves[seq])


def _improve(seq, T0, moves, lo, hi, value_of) -> tuple[np.ndarray, float]:
    """Local search: shift a move one step or change one move, while C_B improves."""
    best, best_value = seq.copy(), value_of(seq)
    improved = True
    while improved:
        improved = False
        candidates = []
        for k in range(len(best) - 1):
            if best[k] != best[k + 1]:
                c = best.copy()
                c[k], c[k + 1] = best[k + 1], best[k]
                candidates.append(c)
        for k in range(len(best)):
            for m in range(len(moves)):
                if m != best[k]:
                    c = best.copy()
                    c[k] = m
                    candidates.append(c)
        for c in candidates:
            temps = _temperatures(c, T0, moves)
            if temps.min() < lo or temps.max() > hi:
                continue
            v = value_of(c)
            if v > best_value + 1e-12:
                best, best_value, improved = c, v, True
    return best, best_value


def batch_oracle(T0: float, c_a0: float = 10.0, batch_end_time: float | None = None) -> BatchOracle:
    """The bracketed best final C_B from (T0 [K], C_A0 [mol/L]) under the CV limit."""
    model = BatchReactor()
    end = batch_end_time or model.p["batch_time"]
    n = int(round(end / model.sample_time))
    x0 = np.array([c_a0, 0.0, 0.0])
    lo, hi = model.inputs[0].lower, model.cv_limits["T_measured"][1]
    bound, relaxed_T = _relaxed_ocp(model, n, T0, hi, x0)
    exact = BatchTransitions(model, model.sample_time)
    moves = np.array(model.temperature_moves, float)

    def value_of(seq):
        return float(exact.final_state(x0, _temperatures(seq, T0, moves))[1])

    seq = _round_to_lattice(relaxed_T, T0, moves, lo, hi)
    seq, value = _improve(seq, T0, moves, lo, hi, value_of)
    relaxed_exact = float(exact.final_state(x0, relaxed_T)[1])
    return BatchOracle(bound, relaxed_exact, value, seq, relaxed_T)
