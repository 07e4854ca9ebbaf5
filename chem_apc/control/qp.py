"""The QP layer of :mod:`chem_apc.control.linear_mpc`: OSQP problems of one MPC step.

All quantities are scaled deviation variables (every MV divided by its scale, every CV by
its scale, states by theirs). What is here:

* :class:`Condensed` and :func:`condense`: the condensed CV prediction over the horizon,
  ``Y = Phi z + G1 u_prev + F + G v`` (``v`` the scaled moves, moves after ``Nc`` held);
* :class:`SparseQP`: states, CVs, moves and soft-limit slacks as variables, dynamics as
  equality rows (used when a soft CV limit binds);
* :class:`CondensedQP`: the moves as the only variables, rows the MV limits and rates
  (nearly a box; no soft limits);
* their common base ``_StepQP`` (OSQP set-up once; ``P`` values, ``q``, ``l``, ``u``
  updated in place) and the sparse-assembly helpers ``_csc`` and ``_Entries``.

Which problem is solved when, and what is done with the solution, is the controller's
business (:class:`chem_apc.control.linear_mpc.LinearMPC`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import osqp
import scipy.sparse as sp

from chem_apc.control.config import MPCSettings
from chem_apc.control.targets import SOFT_QUADRATIC
from chem_apc.estimation.kalman import AugmentedModel

OSQP_OPTIONS = dict(verbose=False, eps_abs=1e-5, eps_rel=1e-5, polishing=False, warm_starting=True)
"""Polishing is off: OSQP 1.1 prints to stdout whenever it finds nothing to polish."""


@dataclass
class Condensed:
    """Prediction of the scaled CVs over ``Np`` steps: ``Y = Phi z + G1 u_prev + F + G v``.

    ``z`` is the augmented deviation state, ``u_prev`` the deviation input held over the
    last interval, ``v`` the scaled moves; rows are ``(k - 1) * ncv + i``.
    """

    phi: np.ndarray
    g1: np.ndarray
    f: np.ndarray
    g: np.ndarray


def condense(
    aug: AugmentedModel, cv: np.ndarray, n_p: int, n_c: int, su: np.ndarray, sy: np.ndarray
) -> Condensed:
    """Build the condensed prediction (moves after ``n_c`` held)."""
    na, nu, ncv = aug.na, aug.nu, len(cv)
    c, b, d = aug.C[cv], aug.B, aug.D[cv]
    powers = [np.eye(na)]
    for _ in range(n_p):
        powers.append(aug.A @ powers[-1])
    phi = np.vstack([c @ powers[k] for k in range(1, n_p + 1)])
    gamma = np.zeros((n_p * ncv, n_c * nu))
    f = np.zeros(n_p * ncv)
    drift = np.zeros(na)
    for k in range(1, n_p + 1):
        rows = slice((k - 1) * ncv, k * ncv)
        drift = aug.A @ drift + aug.offset
        f[rows] = c @ drift
        for j in range(k):
            blk = min(j, n_c - 1)
            gamma[rows, blk * nu : (blk + 1) * nu] += c @ powers[k - 1 - j] @ b
        blk = min(k - 1, n_c - 1)
        gamma[rows, blk * nu : (blk + 1) * nu] += d
    g1 = gamma @ np.tile(np.eye(nu), (n_c, 1))
    cum = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(nu))
    g = gamma @ cum * np.tile(su, n_c)
    inv = 1.0 / np.tile(sy, n_p)
    return Condensed(phi * inv[:, None], g1 * inv[:, None], f * inv, g * inv[:, None])


def _csc(rows, cols, vals, shape: tuple[int, int]) -> tuple[sp.csc_matrix, np.ndarray]:
    """CSC matrix that keeps every listed entry (zeros too), and the list-to-data order.

    ``data = vals[order]`` for new values given in the same list order (OSQP's ``Px``
    update). Entries must be unique.
    """
    rows, cols = np.asarray(rows, int), np.asarray(cols, int)
    order = np.lexsort((rows, cols))
    indptr = np.searchsorted(cols[order], np.arange(shape[1] + 1))
    mat = sp.csc_matrix((np.asarray(vals, float)[order], rows[order], indptr), shape=shape)
    return mat, order


class _Entries:
    """COO triplets, collected block by block."""

    def __init__(self) -> None:
        self.rows: list[np.ndarray] = []
        self.cols: list[np.ndarray] = []
        self.vals: list[np.ndarray] = []

    def block(self, r0: int, c0: int, m: np.ndarray, upper_full: bool = False) -> None:
        """Add block ``m`` at (r0, c0): its nonzeros, or its whole upper triangle."""
        m = np.atleast_2d(m)
        r, c = np.nonzero(np.triu(np.ones_like(m, bool)) if upper_full else m)
        self.rows.append(r + r0)
        self.cols.append(c + c0)
        self.vals.append(m[r, c])

    def diag(self, r0: int, c0: int, v: np.ndarray) -> None:
        v = np.asarray(v, float)
        idx = np.arange(v.size)
        self.rows.append(idx + r0)
        self.cols.append(idx + c0)
        self.vals.append(v)

    def arrays(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return (np.concatenate(self.rows), np.concatenate(self.cols), np.concatenate(self.vals))


class _StepQP:
    """An OSQP problem of one MPC step, built once; ``P`` values, q, l, u updated in place.

    All variables are scaled (MVs by their scale, CVs by theirs). Subclasses define the
    layout (``n``, ``m``, ``p_entries``, ``a_entries``, ``vectors``, ``decode``).
    """

    n: int
    m: int
    free: np.ndarray
    """Free response (inputs held at u_prev) of the scaled CVs at the last ``vectors``."""

    def __init__(
        self,
        aug: AugmentedModel,
        cv: np.ndarray,
        pred: Condensed,
        n_p: int,
        n_c: int,
        sx: np.ndarray,
        su: np.ndarray,
        sy: np.ndarray,
    ) -> None:
        self.aug, self.cv, self.pred, self.n_p, self.n_c = aug, cv, pred, n_p, n_c
        self.sx, self.su, self.sy = sx, su, sy
        self.nx, self.nu, self.ncv = aug.nx, aug.nu, len(cv)
        self.cum = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(self.nu))

    def weights(self, s: MPCSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Tiled CV, MV-target and move weights (the last move counts Np - Nc + 1 times)."""
        counts = np.ones(self.n_c)
        counts[-1] = self.n_p - self.n_c + 1
        return (
            np.tile(np.asarray(s.cv_weights, float), self.n_p),
            np.kron(counts, np.asarray(s.mv_weights, float)),
            np.tile(np.asarray(s.move_weights, float), self.n_c),
        )

    def _cache(self, s: MPCSettings) -> None:
        self.w = self.weights(s)
        self.has_wu = bool(np.any(self.w[1] > 0))
        self.rate = np.tile(np.asarray(s.mv_rate_limits, float) / self.su, self.n_c)
        self.inv_sy = 1.0 / np.tile(self.sy, self.n_p)
        self.gw = 2.0 * self.pred.g.T * self.w[0]

    def setup(self, s: MPCSettings) -> None:
        self._cache(s)
        pr, pc, pv = self.p_entries(s)
        p, self._p_order = _csc(pr, pc, pv, (self.n, self.n))
        a, _ = _csc(*self.a_entries(), (self.m, self.n))
        self.solver = osqp.OSQP()
        self.solver.setup(
            p,
            np.zeros(self.n),
            a,
            np.full(self.m, -np.inf),
            np.full(self.m, np.inf),
            max_iter=int(s.max_iterations),
            **OSQP_OPTIONS,
        )

    def retune(self, s: MPCSettings) -> None:
        """New weights: the values of ``P`` in place (same pattern)."""
        self._cache(s)
        self.solver.update(Px=self.p_entries(s)[2][self._p_order])

    def reset_warm_start(self) -> None:
        self.solver.warm_start(x=np.zeros(self.n), y=np.zeros(self.m))

    def _target_terms(self, s: MPCSettings, u_dev: np.ndarray, u_ref: np.ndarray):
        """Scaled ``a`` (u_prev), per-move MV targets ``b`` and the weights."""
        wy, wu, m = self.w
        b = u_ref / self.su
        b = np.concatenate([b[: self.n_c - 1].ravel(), b[self.n_c - 1 :].mean(axis=0)])
        return u_dev / self.su, b, wy, wu, m


class SparseQP(_StepQP):
    """States kept: variables ``xi_k = dx_k / sx`` (k = 1..Np), ``eta_k = dy_k / sy`` (CVs),
    ``w_j = du_j / su`` (j < Nc) and soft-limit slacks ``s_k`` (scaled CV units).

    Rows: dynamics and CV definitions (equalities), MV limits, rates (the first relative
    to ``u_prev``), soft limits on both sides, ``s >= 0``.
    """

    def __init__(self, *args) -> None:
        super().__init__(*args)
        nx, nu, ncv, n_p, n_c = self.nx, self.nu, self.ncv, self.n_p, self.n_c
        self.ie = n_p * nx
        self.iw = self.ie + n_p * ncv
        self.it = self.iw + n_c * nu
        self.n = self.it + n_p * ncv
        ns = n_p * ncv
        self.rows_split = np.cumsum([n_p * nx, ns, n_c * nu, n_c * nu, ns, ns, ns])
        self.m = int(self.rows_split[-1])

    def a_entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nx, nu, ncv, n_p = self.nx, self.nu, self.ncv, self.n_p
        sx, su, sy, aug = self.sx, self.su, self.sy, self.aug
        a_s = aug.A[:nx, :nx] * sx / sx[:, None]
        b_s = aug.B[:nx] * su / sx[:, None]
        c_s = aug.C[self.cv, :nx] * sx / sy[:, None]
        d_s = aug.D[self.cv] * su / sy[:, None]
        e = _Entries()
        r_out, r_bnd, r_rate, r_lo, r_hi, r_s = self.rows_split[:-1]
        for k in range(1, n_p + 1):
            rx, ry = (k - 1) * nx, r_out + (k - 1) * ncv
            wcol = self.iw + min(k - 1, self.n_c - 1) * nu
            e.diag(rx, (k - 1) * nx, np.ones(nx))
            if k > 1:
                e.block(rx, (k - 2) * nx, -a_s)
            e.block(rx, wcol, -b_s)
            e.diag(ry, self.ie + (k - 1) * ncv, np.ones(ncv))
            e.block(ry, (k - 1) * nx, -c_s)
            e.block(ry, wcol, -d_s)
        nw, ns = self.n_c * nu, n_p * ncv
        e.diag(r_bnd, self.iw, np.ones(nw))
        e.diag(r_rate, self.iw, np.ones(nw))
        e.diag(r_rate + nu, self.iw, -np.ones(nw - nu))
        for r0, sign in ((r_lo, 1.0), (r_hi, -1.0)):
            e.diag(r0, self.ie, np.ones(ns))
            e.diag(r0, self.it, np.full(ns, sign))
        e.diag(r_s, self.it, np.ones(ns))
        return e.arrays()

    def p_entries(self, s: MPCSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        nu = self.nu
        wy, wu, m = self.w
        m_next = np.concatenate([m[nu:], np.zeros(nu)])
        e = _Entries()
        e.diag(self.ie, self.ie, 2.0 * wy)
        e.diag(self.iw, self.iw, 2.0 * (m + m_next + wu))
        e.diag(self.iw, self.iw + nu, -2.0 * m[nu:])
        quad = max(2.0 * SOFT_QUADRATIC * float(s.soft_limit_weight), 1e-12)
        e.diag(self.it, self.it, np.full(self.n_p * self.ncv, quad))
        return e.arrays()

    def vectors(
        self,
        s: MPCSettings,
        z: np.ndarray,
        u_dev: np.ndarray,
        y_ref: np.ndarray,
        u_ref: np.ndarray,
        box_dev,
        soft_dev,
    ) -> tuple:
        """``q, l, u`` and the cost constant for the current data (deviations).

        ``y_ref`` (Np x ncv) and ``u_ref`` (Np x nu) are the per-step targets, ``box_dev``
        the MV limits per move (Nc x nu each), ``soft_dev`` the soft CV limits.
        """
        nx, nu, n_p, n_c, aug = self.nx, self.nu, self.n_p, self.n_c, self.aug
        pred = self.pred
        self.free = pred.phi @ z + pred.g1 @ u_dev + pred.f
        p = z[nx:]
        drift = aug.offset[:nx] + aug.A[:nx, nx:] @ p
        dyn = np.tile(drift / self.sx, n_p)
        dyn[:nx] += aug.A[:nx, :nx] @ z[:nx] / self.sx
        out = np.tile(aug.C[self.cv, nx:] @ p / self.sy, n_p)
        eta_ref = (y_ref / self.sy).ravel()
        a, b, wy, wu, m = self._target_terms(s, u_dev, u_ref)
        q_w = -2.0 * wu * b
        q_w[:nu] -= 2.0 * m[:nu] * a
        q_s = np.full(n_p * self.ncv, float(s.soft_limit_weight))
        q = np.concatenate([np.zeros(n_p * nx), -2.0 * wy * eta_ref, q_w, q_s])
        const = eta_ref @ (wy * eta_ref) + b @ (wu * b) + a @ (m[:nu] * a)
        rate = self.rate
        first = np.concatenate([a, np.zeros((n_c - 1) * nu)])
        inf = np.full(n_p * self.ncv, np.inf)
        low = np.concatenate(
            [
                dyn,
                out,
                (box_dev[0] / self.su).ravel(),
                first - rate,
                np.tile(soft_dev[0] / self.sy, n_p),
                -inf,
                0.0 * q_s,
            ]
        )
        up = np.concatenate(
            [
                dyn,
                out,
                (box_dev[1] / self.su).ravel(),
                first + rate,
                inf,
                np.tile(soft_dev[1] / self.sy, n_p),
                inf,
            ]
        )
        return q, low, up, float(const)

    def decode(self, sol: np.ndarray, u_dev: np.ndarray) -> np.ndarray:
        """The deviation input plan (Nc x nu) of a solution."""
        return sol[self.iw : self.it].reshape(self.n_c, self.nu) * self.su


class CondensedQP(_StepQP):
    """States eliminated: variables are the scaled moves ``v_j = (u_j - u_j-1) / su``.

    Used while no CV has a finite soft limit (no slacks): rows are MV limits and rates
    only, nearly a box, which ADMM solves in a few tens of iterations.
    """

    def __init__(self, *args) -> None:
        super().__init__(*args)
        self.n = self.n_c * self.nu
        self.m = 2 * self.n

    def a_entries(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        e = _Entries()
        e.block(0, 0, self.cum)
        e.diag(self.n, 0, np.ones(self.n))
        return e.arrays()

    def p_entries(self, s: MPCSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        wy, wu, m = self.w
        g, cum = self.pred.g, self.cum
        h = g.T @ (wy[:, None] * g) + np.diag(m) + cum.T @ (wu[:, None] * cum)
        e = _Entries()
        e.block(0, 0, 2.0 * h, upper_full=True)
        return e.arrays()

    def vectors(
        self,
        s: MPCSettings,
        z: np.ndarray,
        u_dev: np.ndarray,
        y_ref: np.ndarray,
        u_ref: np.ndarray,
        box_dev,
        soft_dev,
    ) -> tuple:
        """As :meth:`SparseQP.vectors` (``soft_dev`` unused: no finite soft limit)."""
        del soft_dev
        pred = self.pred
        self.free = pred.phi @ z + pred.g1 @ u_dev + pred.f
        free = self.free - y_ref.ravel() * self.inv_sy
        q = self.gw @ free
        const = free @ (self.w[0] * free)
        if self.has_wu:
            a, b, _, wu, _ = self._target_terms(s, u_dev, u_ref)
            hold = np.tile(a, self.n_c) - b
            q += 2.0 * self.cum.T @ (wu * hold)
            const += hold @ (wu * hold)
        low = np.concatenate([((box_dev[0] - u_dev) / self.su).ravel(), -self.rate])
        up = np.concatenate([((box_dev[1] - u_dev) / self.su).ravel(), self.rate])
        return q, low, up, float(const)

    def decode(self, sol: np.ndarray, u_dev: np.ndarray) -> np.ndarray:
        return u_dev + np.cumsum(sol.reshape(self.n_c, self.nu) * self.su, axis=0)
