"""The hard limits of a linear MPC plan: the per-move box, the exact check of a plan
against it, the projection onto it, and the names of the limits a plan touches.

Used by :mod:`chem_apc.control.linear_mpc`; everything here is in model units. A plan is
``Nc x nu`` inputs; its moves are the differences, the first from ``u_prev``. The checks
are exact in floating point: ``plan - hi`` and ``lo - plan`` are formed from the plan
itself (``lo - plan`` as ``(-plan) - (-lo)``, which rounds identically), so a plan that
passes meets its box bit for bit; the rates are checked on the moves.
"""

from __future__ import annotations

import numpy as np

from chem_apc.control.config import MPCSettings

ACTIVE_TOL = 1e-5
"""A constraint is reported active within this fraction of the variable's scale."""


class PlanLimits:
    """The hard MV limits and rates of a plan, and the soft CV limits of its prediction.

    Args:
        settings: the settings in force (MV limits, rates, soft CV limits, CV names).
        input_names: the model's input names.
        n_c: control horizon.
        su, sy: MV and CV scales (model units).
    """

    def __init__(
        self,
        settings: MPCSettings,
        input_names: tuple[str, ...],
        n_c: int,
        su: np.ndarray,
        sy: np.ndarray,
    ) -> None:
        s = settings
        nu = len(su)
        self.n_c, self.sy = n_c, sy
        self.rate = np.asarray(s.mv_rate_limits, float)
        self.reach = np.arange(1, n_c + 1)[:, None] * self.rate
        self.mv_lo, self.mv_hi = np.asarray(s.mv_lower, float), np.asarray(s.mv_upper, float)
        self.cv_lo, self.cv_hi = np.asarray(s.cv_lower, float), np.asarray(s.cv_upper, float)
        self.soft = bool(np.isfinite(self.cv_lo).any() or np.isfinite(self.cv_hi).any())
        self._tol_u = -np.tile(ACTIVE_TOL * su, 3)
        self._far = float(self._tol_u.min())  # (an excess below this: no limit is active)
        self._none_near = np.zeros(3 * nu, bool)
        self._tol_y = -np.tile(ACTIVE_TOL * sy, 2)
        self.names = [f"{n}:{k}" for k in ("upper", "lower", "rate") for n in input_names] + [
            f"{n}:{k}" for k in ("soft_upper", "soft_lower") for n in s.cv_names
        ]
        # flat per-move vectors (move-major, ``Nc * nu``), so that no operation broadcasts
        nv = n_c * nu
        self.nv = nv
        self._bounds = np.empty(4 * nv)  # [hi; -lo; rate; rate] per move
        self._bounds[2 * nv :] = np.tile(self.rate, 2 * n_c)
        self._box_part = self._bounds[: 2 * nv]  # (a view: [hi; -lo])
        self._plan_part = slice(0, 2 * nv)  # (of check's rows: [plan - u_prev; u_prev - plan])
        self._signed_copies = np.vstack(
            [np.tile(np.eye(nu), (n_c, 1)), -np.tile(np.eye(nu), (n_c, 1))]
        )
        """``u_prev`` to ``[u_prev; -u_prev]`` per move (exact: ones, zeros, signs)."""
        self._signed = np.zeros(2 * nv)
        self._reach2 = np.tile(self.reach.ravel(), 2)
        self._limits2 = np.concatenate([np.tile(self.mv_hi, n_c), np.tile(-self.mv_lo, n_c)])

    # ------------------------------------------------------------------ the box
    def box(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Hard MV limits per move (``Nc x nu`` each, lower and upper).

        An MV found outside its limits (limits just tightened, or moved by hand) cannot
        return in one move without breaking its rate limit: the limits are widened to
        what the rate allows, so the plan returns at the rate limit and the QP stays
        feasible.
        """
        reach = self.reach
        return np.minimum(self.mv_lo, u_prev + reach), np.maximum(self.mv_hi, u_prev - reach)

    def bounds(self, u_prev: np.ndarray) -> np.ndarray:
        """The box of :meth:`box` as one flat vector ``[hi; -lo; rate; rate]`` (each
        ``Nc * nu``, move-major; kept until the next call). :attr:`signed` then holds
        ``[u_prev; -u_prev]`` per move."""
        box = self._box_part
        self._signed = signed = self._signed_copies.dot(u_prev)
        # hi = max(mv_hi, u_prev - reach); -lo = max(-mv_lo, -u_prev - reach) (exactly)
        np.subtract(signed, self._reach2, out=box)
        np.maximum(box, self._limits2, out=box)
        return self._bounds

    @property
    def signed(self) -> np.ndarray:
        """``[u_prev; -u_prev]`` per move, of the last :meth:`bounds`."""
        return self._signed

    def box_of(self, bounds: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(lo, hi)`` (``Nc x nu`` each) of :meth:`bounds`' vector."""
        nv = self.nv
        return -bounds[nv : 2 * nv].reshape(self.n_c, -1), bounds[:nv].reshape(self.n_c, -1)

    # ------------------------------------------------------------------ a plan against it
    def check(self, rows: np.ndarray, bounds: np.ndarray) -> tuple[float, np.ndarray | None]:
        """The plan's largest excess over any hard limit (positive: a limit is broken) and
        its gaps, the largest excess over each hard limit (``3 nu``: upper, lower, rate;
        negative where not reached), or None for the gaps when every limit is farther from
        the plan than :data:`ACTIVE_TOL` (none is active).

        ``rows = [plan - u_prev; u_prev - plan; moves; -moves]`` (flat, as :meth:`bounds`),
        to which ``u_prev`` is added in place: ``rows[:Nc*nu]`` is the plan afterwards.
        ``bounds`` from :meth:`bounds` for the same ``u_prev``.
        """
        rows[self._plan_part] += self._signed
        excess = rows - bounds
        largest = float(np.maximum.reduce(excess))  # (NaN stays NaN: no limit passes)
        if largest < self._far:
            return largest, None
        return largest, self._worst(excess)

    def _worst(self, excess: np.ndarray) -> np.ndarray:
        worst = np.maximum.reduce(excess.reshape(4, self.n_c, -1), axis=1)
        np.maximum(worst[2], worst[3], out=worst[2])
        return worst[:3].ravel()

    def plan_gaps(self, plan: np.ndarray, u_prev: np.ndarray, bounds: np.ndarray) -> np.ndarray:
        """The gaps of :meth:`check` of a plan given as inputs (after a projection)."""
        moves = moves_of(plan, u_prev)
        rows = np.concatenate([plan.ravel(), -plan.ravel(), moves.ravel(), -moves.ravel()])
        return self._worst(rows - bounds)

    def project(self, plan: np.ndarray, u_prev: np.ndarray, box) -> np.ndarray:
        """Plan projected, move by move, onto the hard MV limits and rates.

        OSQP meets constraints to its tolerance only; the projection makes the hard
        limits hold exactly (it moves the plan by at most that tolerance).
        """
        lo, hi = box
        plan = np.clip(plan, lo[: len(plan)], hi[: len(plan)])
        if (np.abs(moves_of(plan, u_prev)) <= self.rate).all():
            return plan
        # move by move (each from the last; a few numbers: plain Python floats)
        lows, highs, rate = lo.tolist(), hi.tolist(), self.rate.tolist()
        last, out, end = u_prev.tolist(), [], len(lows) - 1
        for j, row in enumerate(plan.tolist()):
            low, high = lows[min(j, end)], highs[min(j, end)]
            last = [
                min(max(v, max(a, p - r)), min(b, p + r))  # (np.clip's order: the max first)
                for v, a, b, p, r in zip(row, low, high, last, rate)
            ]
            out.append(last)
        return np.array(out)

    # ------------------------------------------------------------------ what it touches
    def active(self, gaps: np.ndarray | None, y_pred: np.ndarray) -> list[str]:
        """Names of the limits that the plan (its ``gaps``; None: none is near,
        :meth:`check`) or the prediction touches."""
        if not self.soft:
            if gaps is None:
                return []
            return [n for n, f in zip(self.names, (gaps >= self._tol_u).tolist()) if f]
        flags = self._none_near if gaps is None else gaps >= self._tol_u
        cv = np.concatenate([y_pred - self.cv_hi, self.cv_lo - y_pred], axis=1)
        flags = np.concatenate([flags, cv.max(axis=0) >= self._tol_y])
        return [n for n, f in zip(self.names, flags.tolist()) if f]

    def violation(self, y_pred: np.ndarray) -> float:
        """Largest predicted soft-limit violation, as a fraction of the CV's scale."""
        if not self.soft:
            return 0.0
        over = np.maximum(y_pred - self.cv_hi, self.cv_lo - y_pred) / self.sy
        return float(max(over.max(initial=0.0), 0.0))


def moves_of(plan: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
    """Moves of a plan (Nc x nu), the first relative to ``u_prev``."""
    moves = plan.copy()
    moves[1:] -= plan[:-1]
    moves[0] -= u_prev
    return moves
