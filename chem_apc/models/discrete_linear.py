"""Discrete-time linear models with input dead times, in the units of the plant.

One representation serves hand-written discrete plants (a first-order-plus-dead-time
process) and identified models (:mod:`chem_apc.identification`)::

    x[k+1] = A x[k] + sum_{theta=0..D} B_theta (u[k - theta] - u0) + Bd (d[k] - d0)
    y[k]   = y0 + C x[k]

``u``, ``d`` and ``y`` are the plant's variables in their units (the input, disturbance and
output ``nominal`` values are ``u0``, ``d0``, ``y0``); ``x`` are internal deviation states.
A dead time of ``theta`` samples means that a move at sample k first acts on ``x`` at
sample ``k + theta + 1`` (the zero-order hold's own sample comes on top): ``theta = 0`` is
a process without dead time. The past inputs ``u[k-1] .. u[k-D]`` are kept as
shift-register states, appended after the dynamic states, so the whole model is one
linear time-invariant state space that the simulator, the estimators and both MPCs use
like any other discrete model. Internal states carry no unit and no limits (they are never
checked for plausibility); the shift-register states are named ``<input>_lag<i>``.

A hand-written model gives ``B`` and one dead time per input (``dead_times``, samples);
a model with a dead time per output/input pair gives ``B_taps`` (``B_theta`` for
``theta = 0..D``, each ``nx x nu``) instead.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import ClassVar

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel, Variable


def internal_state(name: str, description: str = "internal state") -> Variable:
    """A state without unit or limits (deviation, nominal 0)."""
    return Variable(name, "", -math.inf, math.inf, 0.0, description)


def taps_from_dead_times(b: np.ndarray, dead_times: Sequence[int]) -> list[np.ndarray]:
    """``B_theta`` matrices: column j of ``b`` placed at its input's dead time."""
    b = np.atleast_2d(np.asarray(b, float))
    delays = [int(t) for t in dead_times] if len(dead_times) else [0] * b.shape[1]
    if len(delays) != b.shape[1] or any(t < 0 for t in delays):
        raise ConfigError(
            f"dead_times must give one non-negative whole number of samples per input "
            f"({b.shape[1]}), got {list(dead_times)}"
        )
    taps = [np.zeros_like(b) for _ in range(max(delays, default=0) + 1)]
    for j, theta in enumerate(delays):
        taps[theta][:, j] = b[:, j]
    return taps


def augmented_matrices(
    a: np.ndarray, taps: Sequence[np.ndarray], c: np.ndarray, bd: np.ndarray
) -> dict[str, np.ndarray]:
    """The dead times as shift-register states: one LTI system ``(A, B, Bd, C)``.

    State order: the ``n`` dynamic states, then for each lag ``1..D`` the ``nu`` inputs of
    that lag (``u[k-1]`` first).
    """
    n, nu = a.shape[0], taps[0].shape[1]
    lags = len(taps) - 1
    size = n + nu * lags
    big_a = np.zeros((size, size))
    big_b = np.zeros((size, nu))
    big_a[:n, :n] = a
    big_b[:n] = taps[0]
    for lag in range(1, lags + 1):
        rows = slice(n + nu * (lag - 1), n + nu * lag)
        big_a[:n, rows] = taps[lag]
        if lag == 1:
            big_b[rows] = np.eye(nu)
        else:
            big_a[rows, n + nu * (lag - 2) : n + nu * (lag - 1)] = np.eye(nu)
    big_c = np.hstack([c, np.zeros((c.shape[0], nu * lags))])
    big_bd = np.vstack([bd, np.zeros((nu * lags, bd.shape[1]))])
    return {"A": big_a, "B": big_b, "Bd": big_bd, "C": big_c}


class DiscreteLinearModel(ProcessModel):
    """A discrete linear plant with input dead times (see the module docstring).

    Class attributes beside :class:`ProcessModel`'s: ``A`` (nx x nx), ``B`` (nx x nu) with
    ``dead_times`` (samples, one per input; empty: none), or ``B_taps`` instead of both,
    ``C`` (ny x nx), ``Bd`` (nx x nd, only with disturbances). ``states`` may name the
    ``nx`` dynamic states; by default they are ``x1 .. x<nx>``. ``sample_time`` is the
    period of the model [time_unit].
    """

    continuous: ClassVar[bool] = False
    A: ClassVar[Sequence] = ()
    B: ClassVar[Sequence] = ()
    B_taps: ClassVar[Sequence] = ()
    C: ClassVar[Sequence] = ()
    Bd: ClassVar[Sequence] = ()
    dead_times: ClassVar[Sequence[int]] = ()
    dynamic_states: ClassVar[tuple[Variable, ...]] = ()

    def __init_subclass__(cls, **kwargs) -> None:
        super().__init_subclass__(**kwargs)
        if not len(cls.A) or not cls.inputs:
            return
        a = np.atleast_2d(np.asarray(cls.A, float))
        given = cls.__dict__.get("states") or cls.dynamic_states
        if not given or len(given) != a.shape[0]:
            given = tuple(internal_state(f"x{i + 1}") for i in range(a.shape[0]))
        cls.dynamic_states = tuple(given)
        lags = len(cls._taps()) - 1
        registers = tuple(
            internal_state(f"{v.name}_lag{lag}", f"{v.name} {lag} sample(s) ago, deviation")
            for lag in range(1, lags + 1)
            for v in cls.inputs
        )
        cls.states = cls.dynamic_states + registers

    @classmethod
    def _taps(cls) -> list[np.ndarray]:
        n, nu = np.atleast_2d(np.asarray(cls.A, float)).shape[0], len(cls.inputs)
        if len(cls.B_taps):
            taps = [np.asarray(t, float).reshape(n, nu) for t in cls.B_taps]
        else:
            b = np.asarray(cls.B, float).reshape(n, nu)
            taps = taps_from_dead_times(b, cls.dead_times)
        return taps

    def matrices(self) -> dict[str, np.ndarray]:
        """The augmented ``A, B, Bd, C`` (dead times as states), deviation form."""
        a = np.atleast_2d(np.asarray(self.A, float))
        n = a.shape[0]
        if a.shape != (n, n):
            raise ConfigError(f"model '{self.name}': A must be square, got shape {a.shape}")
        c = np.asarray(self.C, float).reshape(self.ny, n)
        bd = np.asarray(self.Bd, float).reshape(n, self.nd) if self.nd else np.zeros((n, 0))
        return augmented_matrices(a, self._taps(), c, bd)

    def dead_time_matrix(self) -> np.ndarray:
        """Dead time per output/input pair [samples]: the first tap that reaches y_i."""
        a = np.atleast_2d(np.asarray(self.A, float))
        c = np.asarray(self.C, float).reshape(self.ny, a.shape[0])
        taps = self._taps()
        powers = [np.eye(a.shape[0])]
        for _ in range(a.shape[0]):
            powers.append(a @ powers[-1])
        out = np.full((self.ny, self.nu), np.nan)
        for i in range(self.ny):
            for j in range(self.nu):
                for theta, tap in enumerate(taps):
                    reach = [abs(c[i] @ p @ tap[:, j]) for p in powers]
                    if max(reach) > 1e-12:
                        out[i, j] = theta
                        break
        return out

    def _vectors(self, x, u, d):
        xv = ca.vertcat(*[x[n] for n in self.state_names])
        du = ca.vertcat(*[u[n] for n in self.input_names]) - ca.DM(self.nominal_input())
        dd = (
            ca.vertcat(*[d[n] for n in self.disturbance_names]) - ca.DM(self.nominal_disturbance())
            if self.nd
            else None
        )
        return xv, du, dd

    def dynamics(self, x, u, d):
        m = self.matrices()
        xv, du, dd = self._vectors(x, u, d)
        nxt = ca.mtimes(ca.DM(m["A"]), xv) + ca.mtimes(ca.DM(m["B"]), du)
        if dd is not None:
            nxt = nxt + ca.mtimes(ca.DM(m["Bd"]), dd)
        return [nxt[i] for i in range(self.nx)]

    def measurement(self, x, u, d):
        m = self.matrices()
        xv, _, _ = self._vectors(x, u, d)
        y0 = ca.DM([v.nominal for v in self.outputs])
        y = y0 + ca.mtimes(ca.DM(m["C"]), xv)
        return [y[i] for i in range(self.ny)]

    def step_response(self, samples: int) -> np.ndarray:
        """Unit step responses ``[samples + 1, ny, nu]`` (sample 0: before the step)."""
        m = self.matrices()
        out = np.zeros((samples + 1, self.ny, self.nu))
        x = np.zeros((self.nx, self.nu))
        for k in range(1, samples + 1):
            x = m["A"] @ x + m["B"]
            out[k] = m["C"] @ x
        return out

    def steady_state_gain(self) -> np.ndarray:
        """``C (I - A)^-1 B`` [output unit / input unit] (the model must have no integrator)."""
        m = self.matrices()
        return m["C"] @ np.linalg.solve(np.eye(self.nx) - m["A"], m["B"])
