"""One QP, two solvers: OSQP first, DAQP when OSQP's solution is not certified.

:class:`QPInstance` holds ``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` (``A = [I; A_g]``)
in both solvers, built once and updated in place. OSQP's solution is accepted only when
the KKT conditions hold to :data:`KKT_TOL` (:meth:`QPInstance.certify`); otherwise DAQP, a
dual active-set solver (exact, warm-started from its last active set), solves the same
QP. Used by the linear MPC's QP (:mod:`chem_apc.control.qp`); any small dense QP solved
every control step can use it the same way.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

OSQP_OPTIONS = dict(
    verbose=False,
    eps_abs=1e-5,
    eps_rel=1e-5,
    polishing=True,
    warm_starting=True,
    check_termination=10,
)
"""ADMM only has to find the active set; polishing then solves the KKT system of that set.
Termination is checked every 10 iterations (OSQP's default 25): a warm-started step's QP
often meets the tolerances sooner (on ``bench_linear_mpc``'s states: median 20 iterations
instead of 25, every solution still certified). Measured and not taken: 1e-4 for the
linear MPC's first stage halves its ADMM iterations (OSQP's own time 9.6 instead of
12.8 us) but leaves 1 of those 50 solutions uncertified; DAQP then solves it, and that
step (+100 us) raised the step time's p99 by about 30 % for 3 % off its median."""
DAQP_OPTIONS = dict(primal_tol=1e-10)
"""Constraints met to 1e-10 of the scale (the default 1e-6 would cost ``rho * 1e-6``)."""
KKT_TOL = 1e-8
"""Accept a solution when primal and dual residuals and the complementarity gap are at
most this, relative to the problem's scale (variables are scaled, the cost normalised)."""
INF = 1e30
"""OSQP's and DAQP's infinity."""
_OSQP_OK = ("solved", "solved inaccurate")
DAQP_EXIT_FLAGS = {
    1: "optimal",
    2: "soft optimal",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
}
"""DAQP's own exit flags; each caller adds the codes it uses for its own failures."""
_DAQP_FLAGS = {
    **DAQP_EXIT_FLAGS,
    -98: "refused the data",
    -99: "not available (its set-up or update raised)",
}


@dataclass(slots=True)
class QPSolution:
    """The outcome of :meth:`QPInstance.solve`.

    Attributes:
        ok: a solution was found (``x``, ``y`` valid).
        x, y: primal solution and multipliers (OSQP's sign: ``y > 0`` upper bound active).
        solver: ``'osqp'`` or ``'daqp'``.
        certified: the KKT conditions hold (OSQP: checked; DAQP: its optimality).
        iterations: ADMM iterations plus active-set iterations.
        solve_time: seconds in the solvers (updates included).
        osqp_status: OSQP's status of this solve.
        note: what happened, for diagnostics (empty when OSQP's solution was certified);
            the reason when nothing was found.
    """

    ok: bool
    x: np.ndarray
    y: np.ndarray
    solver: str
    certified: bool
    iterations: int
    solve_time: float
    osqp_status: str
    note: str = ""


class QPInstance:
    """``min 1/2 x'Px + q'x  s.t.  l <= A x <= u`` with ``A = [I; A_g]``, built once.

    OSQP and DAQP hold the same problem (DAQP takes the identity rows as simple bounds).
    The caller writes the data into :attr:`q`, :attr:`l`, :attr:`u` in place (infinite
    bounds as ``±INF``) and calls :meth:`solve`. ``P`` may change (:meth:`set_hessian`)
    within the sparsity pattern given at construction.

    OSQP 1.1 prints a line to stdout whenever polishing finds no active constraint; one
    extra variable ``t`` (the last; cost ``t^2 / 2 - t``, bound ``t <= 0``, so ``t = 0``
    and its bound is always active) keeps that from happening without changing the
    solution or the cost. The first ``n`` entries of ``q``, ``l``, ``u`` belong to
    ``x``, entry ``n`` to ``t``, the rest to the rows of ``A_g``.

    Args:
        p: dense symmetric Hessian (``n x n``).
        a_general: the rows after the identity (``m_g x n``), fixed.
        max_iter: iteration limit of each solver.
        pattern: structural nonzeros of ``p`` (default: its nonzeros).
        admm_iter: OSQP's own limit, if lower (default ``max_iter``).
    """

    def __init__(
        self,
        p: np.ndarray,
        a_general: np.ndarray,
        max_iter: int,
        pattern: np.ndarray | None = None,
        admm_iter: int | None = None,
    ) -> None:
        n = p.shape[0]
        self.n, self.nt = n, n + 1
        self.m = self.nt + a_general.shape[0]
        a_g = np.hstack([a_general, np.zeros((len(a_general), 1))])
        self._a = np.vstack([np.eye(self.nt), a_g])
        mask = np.zeros((self.nt, self.nt), bool)
        mask[:n, :n] = (p != 0) if pattern is None else pattern
        mask[n, n] = True
        cols, rows = np.nonzero(np.triu(mask | mask.T).T)  # upper triangle, by column
        self._upper = (rows, cols)
        self._p = self._full(p)
        self.q = np.zeros(self.nt)
        self.q[n] = -1.0
        self.l = np.full(self.m, -INF)
        self.u = np.full(self.m, INF)
        self.u[n] = 0.0
        self.solver = osqp.OSQP()
        p_csc = sp.csc_matrix((self._p[rows, cols], (rows, cols)), shape=(self.nt, self.nt))
        self._px_order = np.lexsort((rows, cols))
        self.solver.setup(
            p_csc,
            self.q,
            sp.csc_matrix(self._a),
            self.l,
            self.u,
            max_iter=int(max_iter if admm_iter is None else admm_iter),
            **OSQP_OPTIONS,
        )
        # The public update()/solve() add ~40 us of Python bookkeeping per call (a
        # derivative cache, a namespace of every info field); this is the same solver.
        self._core = getattr(self.solver, "_solver", None)
        self.daqp = daqp.Model()
        self.daqp.settings = {**DAQP_OPTIONS, "iter_limit": int(max_iter)}
        self._sense = np.zeros(self.m, dtype=np.int32)
        flag = self.daqp.setup(self._p, self.q, a_g, self.u, self.l, self._sense)
        self._daqp_ready = (flag[0] if isinstance(flag, tuple) else flag) >= 0

    def _full(self, p: np.ndarray) -> np.ndarray:
        full = np.zeros((self.nt, self.nt))
        full[: self.n, : self.n] = p
        full[self.n, self.n] = 1.0
        return full

    # ------------------------------------------------------------------ data
    def set_hessian(self, p: np.ndarray) -> None:
        """New values of ``P`` (dense, within the pattern)."""
        self._p = self._full(p)
        self.solver.update(Px=self._p[self._upper][self._px_order])
        if self._daqp_ready:
            self.daqp.update(H=self._p)

    def share_q(self, q: np.ndarray) -> None:
        """Take ``q`` (C-contiguous floats, ``n + 1`` entries) as :attr:`q` from now on, with
        the current values: a caller that computes the linear term can then write it in
        place (the last entry, the extra variable's, must stay -1)."""
        if q.shape != self.q.shape or not q.flags.c_contiguous or q.dtype != np.float64:
            raise ValueError(f"q must be {self.q.shape[0]} contiguous floats")
        np.copyto(q, self.q)
        self.q = q

    def reset_warm_start(self) -> None:
        self.solver.warm_start(x=np.zeros(self.nt), y=np.zeros(self.m))
        if self._daqp_ready:
            self.daqp.update(sense=self._sense)

    def limit_iterations(self, max_iter: int) -> None:
        """Iteration limit of both solvers."""
        self.solver.update_settings(max_iter=int(max_iter))
        self.daqp.settings = {"iter_limit": int(max_iter)}

    # ------------------------------------------------------------------ solving
    def solve(self, rescue: bool = True) -> QPSolution:
        """Solve with the data in :attr:`q`, :attr:`l`, :attr:`u`: OSQP, accepted when
        certified (:meth:`certify`), else DAQP.

        ``rescue`` False: no DAQP when OSQP finds the problem infeasible (the caller has a
        next stage for that).
        """
        n = self.n
        t0 = time.perf_counter()
        status, its, x, y, certified = self._osqp()
        if certified:  # (residuals that pass are finite, so is x)
            return QPSolution(True, x[:n], y, "osqp", True, its, time.perf_counter() - t0, status)
        found = status in _OSQP_OK and bool(np.isfinite(x).all())
        if found and self.certify(x, y):
            return QPSolution(True, x[:n], y, "osqp", True, its, time.perf_counter() - t0, status)
        if not rescue and "infeasible" in status:
            reason = f"OSQP status '{status}'"
            return QPSolution(
                False, x, y, "osqp", False, its, time.perf_counter() - t0, status, reason
            )
        flag, d_its, xd, yd = self._daqp()
        its, elapsed = its + d_its, time.perf_counter() - t0
        if flag == 1:
            note = f"OSQP {status}, solved by DAQP"
            return QPSolution(True, xd[:n], yd, "daqp", True, its, elapsed, status, note)
        d_status = _DAQP_FLAGS.get(flag, f"exit flag {flag}")
        if found:
            note = f"OSQP {status} (KKT not met to {KKT_TOL:g}), DAQP {d_status}"
            return QPSolution(True, x[:n], y, "osqp", False, its, elapsed, status, note)
        reason = f"OSQP status '{status}', DAQP {d_status}"
        return QPSolution(False, x, y, "osqp", False, its, elapsed, status, reason)

    def _osqp(self) -> tuple[str, int, np.ndarray, np.ndarray, bool]:
        """OSQP's status, iterations, ``x``, ``y``, and whether its polished residuals
        certify the solution (see :meth:`certify`)."""
        if self._core is None:
            self.solver.update(q=self.q, l=self.l, u=self.u)
            res = self.solver.solve(raise_error=False)
            info, x, y = res.info, np.asarray(res.x), np.asarray(res.y)
        else:
            core = self._core
            if core.update_data_vec(self.q, self.l, self.u):  # (l > u, or not finite)
                return "data rejected", 0, np.full(self.nt, np.nan), np.zeros(self.m), False
            core.solve()
            info, sol = core.info, core.solution
            x, y = sol.x, sol.y
        if (
            info.status_val == 1
            and info.status_polish == 1
            and self._certified_residuals(
                info.prim_res, info.dual_res, info.duality_gap, info.obj_val
            )
        ):
            return "solved", info.iter, x, y, True
        return str(info.status), int(info.iter), x, y, False

    def _certified_residuals(self, prim: float, dual: float, gap: float, obj: float) -> bool:
        if not (prim <= KKT_TOL and abs(gap) <= KKT_TOL * (1 + abs(obj))):
            return False
        # (the scale 1 + |q| is at least 1: a residual below the bare tolerance passes)
        return dual <= KKT_TOL or dual <= KKT_TOL * (1.0 + np.abs(self.q).max())

    def _daqp(self) -> tuple[int, int, np.ndarray, np.ndarray]:
        if not self._daqp_ready:
            return -99, 0, np.zeros(self.nt), np.zeros(self.m)
        try:
            if self.daqp.update(f=self.q, bupper=self.u, blower=self.l) < 0:
                return -98, 0, np.zeros(self.nt), np.zeros(self.m)
            x, _, flag, info = self.daqp.solve()
        except (ValueError, RuntimeError):
            return -99, 0, np.zeros(self.nt), np.zeros(self.m)
        return int(flag), int(info["iterations"]), np.asarray(x), np.asarray(info["lam"])

    def certify(self, x: np.ndarray, y: np.ndarray) -> bool:
        """KKT conditions at ``(x, y)`` to ``KKT_TOL``.

        Primal feasibility (scaled units), stationarity ``|Px + q + A'y|`` (relative to
        ``1 + |q|``) and the complementarity gap ``sum y_i (b_i - a_i x)`` with ``b_i`` the
        bound that ``y_i``'s sign names (relative to ``1 + |cost|``), which bounds the
        cost error when the other two hold. After a successful polish OSQP has computed
        the same three figures (its residuals at a ``y`` projected onto the normal cone,
        and its duality gap); they are used instead of recomputing them here.
        """
        ax = self._a @ x
        if max((ax - self.u).max(), (self.l - ax).max()) > KKT_TOL:
            return False
        px = self._p @ x
        dual = np.abs(px + self.q + y @ self._a).max()
        gap = y @ (np.where(y > 0, self.u, self.l) - ax)
        return self._certified_residuals(0.0, dual, gap, 0.5 * x @ px + self.q @ x)
