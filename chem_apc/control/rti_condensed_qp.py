"""The dense QP of the condensed real-time iteration (:mod:`chem_apc.control.rti_condensed`).

``min 1/2 y'Hy + q'y  s.t.  box_lo <= y <= box_hi,  lo <= A y <= hi``, with variables whose
box is a point held there, solved exactly, fastest first:

1. **the warm active set** (when it has at most ``STAGE_ONE_ROWS`` rows): the constraints
   whose (shifted) previous multipliers are non-zero held as equalities, one KKT solve;
   accepted when every bound and row holds and every multiplier has the right sign (the
   certificate an active-set solver ends with);
2. **limits held**: the variables that enter the cost only linearly (the soft limits'
   slacks: no residual depends on them) held at their lower bound, the rest solved by
   DAQP; accepted when the held bounds' multipliers have the right sign (then zero slacks
   are optimal: the soft limit is met, as the exact penalty promises when it can be);
3. **the whole QP** by DAQP, slacks included.

DAQP (a dual active-set solver) gets only the free variables, and at first only the rows
that were active at the warm start; rows its solution violates are added and it is solved
again, all rows in the last round. Rows left out with zero multipliers and met: the KKT
conditions of the whole QP hold. DAQP's set-up costs ``O(rows n^2)``, so few rows and few
variables is what makes it fast.
"""

from __future__ import annotations

from dataclasses import dataclass

import daqp
import numpy as np
from scipy.linalg.lapack import dposv

from chem_apc.control.exact_qp import DAQP_EXIT_FLAGS

DAQP_SETTINGS = {"primal_tol": 1e-10, "iter_limit": 1000}
"""Constraints met to 1e-10 (scaled units); ample iterations for the dense QP."""
DAQP_INF = 1e30
ACTIVE_UPPER, ACTIVE_LOWER, EQUALITY = 1, 3, 5
"""DAQP's constraint types: active at the upper or the lower bound, equality."""
DAQP_FLAGS = {
    **DAQP_EXIT_FLAGS,
    -98: "non-finite solution",
    -99: "refused the data",
}


def sense_of(lam: np.ndarray) -> np.ndarray:
    """DAQP's warm-start type of each constraint from its multiplier (CasADi's and DAQP's
    sign: positive at the upper bound); multipliers below 1e-9 of the largest count as
    zero (an interior point's never are exactly)."""
    tol = 1e-9 * max(1.0, float(np.abs(lam).max(initial=0.0)))
    return np.where(lam > tol, ACTIVE_UPPER, np.where(lam < -tol, ACTIVE_LOWER, 0)).astype(np.int32)


@dataclass
class QPResult:
    """``status`` ``optimal`` or DAQP's reason; ``y`` and the multipliers of the box and
    of the rows; ``stage`` which of the three settled it."""

    status: str
    y: np.ndarray
    lam_box: np.ndarray
    lam_rows: np.ndarray
    stage: str


class CondensedQP:
    """The QP of the module docstring (``linear``: the variables with no quadratic cost
    but the regularisation, candidates for stage 2). A row may have both sides infinite:
    it is never violated and never given to DAQP."""

    STAGE_ONE_ROWS = 3
    """Stage 1 only when at most this many rows are in the warm active set: with more, its
    Schur complement in NumPy cost more than DAQP from the same warm start (on the
    chapter CSTR's QPs: 0.13 against 0.08 ms with 20 rows; with none, 0.05 ms)."""
    MAX_ROUNDS = 4
    """DAQP solves per stage; the last one has every row."""
    VIOLATION_TOL = 1e-9
    """A row left out of DAQP's working set may be violated by at most this."""

    def __init__(self, hess, q, box, rows, lo, hi, linear, settings=None) -> None:
        self.hess, self.q, self.rows = hess, q, rows
        self.box_lo, self.box_hi, self.lo, self.hi = box[0], box[1], lo, hi
        self.linear = linear
        self.settings = dict(DAQP_SETTINGS if settings is None else settings)
        self.iterations = 0
        self.bounded = np.isfinite(lo) | np.isfinite(hi)
        """The rows with a finite side (the others never bind and never go to DAQP)."""
        scale = 1.0 + np.abs(q).max(initial=0.0)
        self.dual_tol = self.VIOLATION_TOL * scale

    # ------------------------------------------------------------------ stages
    def solve(self, box_sense: np.ndarray, row_sense: np.ndarray) -> QPResult:
        """The exact optimum (stages 1-3 of the module docstring)."""
        fixed = box_sense == EQUALITY
        if np.count_nonzero(row_sense) <= self.STAGE_ONE_ROWS:
            guess = self._working_set_solution(box_sense, row_sense)
            if guess is not None:
                return guess
        held = fixed | (self.linear & np.isfinite(self.box_lo))
        if np.any(held & ~fixed):
            res = self._reduced(held, box_sense, row_sense, "limits held")
            if res.status == "optimal" and np.all(res.lam_box[held & ~fixed] <= self.dual_tol):
                return res
        return self._reduced(fixed, box_sense, row_sense, "whole QP")

    def _working_set_solution(self, box_sense, row_sense) -> QPResult | None:
        """Stage 1: the warm active set held as equalities, if that is the optimum.

        The equality-constrained QP in the free variables by one Cholesky factorisation of
        their Hessian block (positive definite: ``eps I`` regularises it), the working rows'
        multipliers from the Schur complement; then the certificate: every bound and row
        met, every multiplier of the right sign."""
        at_box = box_sense != 0
        y = np.where(box_sense == ACTIVE_UPPER, self.box_hi, self.box_lo)
        y[~at_box] = 0.0
        work = row_sense.nonzero()[0]
        c_w = np.where(row_sense[work] == ACTIVE_UPPER, self.hi[work], self.lo[work])
        free = (~at_box).nonzero()[0]
        nf, nw = len(free), len(work)
        # (more active rows than free variables: dependent, not a vertex guess; an
        # element-wise test: a sum of +inf and -inf bounds is NaN and warns)
        if nw > nf or not (np.isfinite(y).all() and np.isfinite(c_w).all()):
            return None
        if nf == 0:  # every variable at a bound (nw is 0 then): y is the candidate
            return self._certified(y, np.zeros(0), at_box, free, work, box_sense, row_sense)
        h_f = self.hess[free]  # rows of the free variables
        rhs = -(h_f @ y + self.q[free])  # (y is zero at the free variables)
        a_w = self.rows[work]
        if nw:
            a_wf = a_w[:, free]
            rhs = np.column_stack([rhs, a_wf.T])
        # (both in Fortran order: otherwise LAPACK's wrapper copies them, and with several
        # right-hand sides the call took seven times as long here)
        chol, sol, info = dposv(np.asfortranarray(h_f[:, free]), np.asfortranarray(rhs), lower=1)
        if info != 0:
            return None
        if nw:  # A H^-1 A' mu = A H^-1 r - (c - A y_fixed)
            schur = a_wf @ sol[:, 1:]
            try:
                mu = np.linalg.solve(schur, a_wf @ sol[:, 0] - (c_w - a_w @ y))
            except np.linalg.LinAlgError:
                return None
            y[free] = sol[:, 0] - sol[:, 1:] @ mu
        else:
            mu = np.zeros(0)
            y[free] = sol
        return self._certified(y, mu, at_box, free, work, box_sense, row_sense)

    def _certified(self, y, mu, at_box, free, work, box_sense, row_sense) -> QPResult | None:
        """The stage-1 candidate ``y`` (working rows' multipliers ``mu``) as the optimum,
        or None if a bound, a row or a multiplier's sign says it is not."""
        tol = self.VIOLATION_TOL
        y_f = y[free]
        if (y_f > self.box_hi[free] + tol).any() or (y_f < self.box_lo[free] - tol).any():
            return None
        if self._violated(y, work).size:  # (the working rows hold by construction)
            return None
        at = at_box.nonzero()[0]
        lam_at = self._bound_multipliers(at, y, work, mu)
        if not (self._signs_hold(box_sense[at], lam_at) and self._signs_hold(row_sense[work], mu)):
            return None
        lam_box, lam_rows = np.zeros(len(self.q)), np.zeros(len(self.lo))
        lam_box[at], lam_rows[work] = lam_at, mu
        return QPResult("optimal", y, lam_box, lam_rows, "warm active set")

    def _bound_multipliers(self, at, y, work, mu) -> np.ndarray:
        """Multipliers of the bounds of the variables ``at`` (held at a bound) from the
        stationarity of the Lagrangian at ``y``, the rows ``work`` having multipliers ``mu``
        (CasADi's and DAQP's sign: positive at an upper bound)."""
        return -(self.hess[at] @ y + self.q[at] + self.rows[work][:, at].T @ mu)

    def _signs_hold(self, sense: np.ndarray, lam: np.ndarray) -> bool:
        """Whether each multiplier has the sign of its side: >= 0 at an upper bound,
        <= 0 at a lower one (to the dual tolerance)."""
        return not (
            ((sense == ACTIVE_UPPER) & (lam < -self.dual_tol)).any()
            or ((sense == ACTIVE_LOWER) & (lam > self.dual_tol)).any()
        )

    def _violated(self, y: np.ndarray, trusted: np.ndarray) -> np.ndarray:
        """Rows not in ``trusted`` that ``y`` violates by more than ``VIOLATION_TOL``."""
        ay = self.rows @ y
        tol = self.VIOLATION_TOL
        bad = (ay - self.hi > tol) | (self.lo - ay > tol)
        bad[trusted] = False
        return np.flatnonzero(bad)

    # ------------------------------------------------------------------ DAQP
    def _reduced(self, held, box_sense, row_sense, stage: str) -> QPResult:
        """The QP with the ``held`` variables at their lower bound, by DAQP on a growing
        working set of rows (rows in DAQP's working set are DAQP's to meet)."""
        free, hold = (~held).nonzero()[0], held.nonzero()[0]
        y = np.zeros(len(self.q))
        y[hold] = self.box_lo[hold]
        h_f = self.hess[free]
        h_ff = np.ascontiguousarray(h_f[:, free])
        q_f = h_f @ y + self.q[free]  # (y is zero at the free variables)
        rows_f = self.rows[:, free]
        shift = self.rows @ y
        lo, hi = _clip(self.lo - shift), _clip(self.hi - shift)
        box = (_clip(self.box_lo[free]), _clip(self.box_hi[free]))
        b_sense = box_sense[free].astype(np.int32)
        b_sense[b_sense == EQUALITY] = 0
        r_sense = row_sense.astype(np.int32)
        nb, m = len(free), len(self.lo)
        if nb == 0:  # nothing left to optimise: y is the only point; feasible or not
            if self._violated(y, np.zeros(0, int)).size:
                zeros = np.zeros(len(self.q))
                return QPResult("infeasible with every variable held", y, zeros, zeros, stage)
            return self._reduced_result(y, np.zeros(0), free, hold, np.zeros(0, int), stage)
        bounded = self.bounded
        in_work = (row_sense != 0) & bounded
        for round_ in range(self.MAX_ROUNDS):
            if round_ == self.MAX_ROUNDS - 1 or 2 * in_work.sum() > bounded.sum():
                in_work |= bounded
            work = in_work.nonzero()[0]
            flag, y_f, lam = self._daqp(
                h_ff, q_f, rows_f[work], box, (lo[work], hi[work]),
                np.concatenate([b_sense, r_sense[work]]),
            )  # fmt: skip
            if flag != 1:
                break
            y[free] = y_f
            violated = self._violated(y, work)
            if not violated.size:
                return self._reduced_result(y, lam, free, hold, work, stage)
            sense = sense_of(lam)
            b_sense, r_sense = sense[:nb], np.zeros(m, np.int32)
            r_sense[work] = sense[nb:]
            in_work[violated] = True
        zeros = np.zeros(len(self.q))
        return QPResult(DAQP_FLAGS.get(flag, f"exit flag {flag}"), y, zeros, zeros, stage)

    def _reduced_result(self, y, lam, free, hold, work, stage: str) -> QPResult:
        """DAQP's optimum with the multipliers of every bound and row (the held bounds'
        from the stationarity of the whole QP's Lagrangian)."""
        nb = len(free)
        lam_rows = np.zeros(len(self.lo))
        lam_rows[work] = lam[nb:]
        lam_box = np.zeros(len(self.q))
        lam_box[free] = lam[:nb]
        lam_box[hold] = self._bound_multipliers(hold, y, work, lam[nb:])
        return QPResult("optimal", y, lam_box, lam_rows, stage)

    def _daqp(self, h, q, a, box, bounds, sense) -> tuple[int, np.ndarray, np.ndarray]:
        a = np.ascontiguousarray(a)
        bl, bu = np.concatenate([box[0], bounds[0]]), np.concatenate([box[1], bounds[1]])
        for attempt in range(2):
            try:
                y, _, flag, info = daqp.solve(h, q, a, bu, bl, sense, **self.settings)
            except (ValueError, RuntimeError):
                return -99, np.zeros(len(q)), np.zeros(len(bl))
            self.iterations += int(info.get("iterations", 0))
            if int(flag) != -6 or attempt:
                break
            sense = np.zeros_like(sense)  # an inconsistent warm active set: start cold
        y = np.asarray(y, float)
        if not np.isfinite(y).all():
            return -98, y, np.zeros(len(bl))
        return int(flag), y, np.asarray(info["lam"], float)


def _clip(v: np.ndarray) -> np.ndarray:
    """``v`` within DAQP's infinity (``np.clip`` costs several times two ufuncs here)."""
    return np.minimum(np.maximum(v, -DAQP_INF), DAQP_INF)
