"""The QP layer of :mod:`chem_apc.control.linear_mpc`: the step's QP, solved exactly.

All quantities are scaled deviation variables (every MV divided by its scale, every CV by
its scale). The variables are the scaled moves ``v_j = (u_j - u_j-1) / su`` (moves after
``Nc`` held); the CVs follow from the condensed prediction ``Y = free + G v``
(:func:`condense`). The cost of a plan (:meth:`MoveQP.cost`) is::

    J(v) = |Y - Y_t|^2_Wy + |v|^2_Wdu + |U - U_t|^2_Wu + rho * sum(s + 0.1 s^2),
    s = max(0, Y - Y_hi, Y_lo - Y)        (the soft-limit violation of each CV and step)

It is minimised in up to three stages, each a QP built once and updated in place:

1. ``free``: no soft limits (rows: MV limits and rates, nearly a box). If its plan meets
   every soft limit, it is the optimum of ``J`` (the penalty is zero there and cannot be
   lower elsewhere);
2. ``hard``: the soft limits as hard rows. If it is feasible and no soft row's multiplier
   exceeds ``rho``, ``s = 0`` satisfies the KKT conditions of the full problem, so it is
   the optimum of ``J`` (the exact-penalty property, checked, not assumed);
3. ``slack``: ``J`` itself, with one slack per CV and step. A near-linear program when
   ``rho`` is far above the CV weights, which is slow for ADMM: stage 2 settles most steps
   where a limit binds but can be met.

Each stage is a :class:`QPInstance`: OSQP first (Ruiz scaling, polishing, warm start,
the cost divided by its Hessian scale so that the tolerances are relative), its solution
accepted only when the KKT conditions hold to ``KKT_TOL`` (:meth:`QPInstance.certify`);
otherwise DAQP (a dual active-set solver, exact, warm-started from its last active set)
solves the same QP. A polished OSQP solution or a DAQP one is exact to rounding; what is
returned either way is an optimum certified to ``KKT_TOL``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import daqp
import numpy as np
import osqp
import scipy.sparse as sp

from chem_apc.control.config import MPCSettings
from chem_apc.control.targets import SOFT_QUADRATIC
from chem_apc.estimation.kalman import AugmentedModel

OSQP_OPTIONS = dict(
    verbose=False,
    eps_abs=1e-5,
    eps_rel=1e-5,
    polishing=True,
    warm_starting=True,
)
"""ADMM only has to find the active set; polishing then solves the KKT system of that set."""
DAQP_OPTIONS = dict(primal_tol=1e-10)
"""Constraints met to 1e-10 of the scale (the default 1e-6 would cost ``rho * 1e-6``)."""
KKT_TOL = 1e-8
"""Accept a solution when primal and dual residuals and the complementarity gap are at
most this, relative to the problem's scale (variables are scaled, the cost normalised)."""
SOFT_STAGE_ADMM_ITERATIONS = 500
"""OSQP's iteration budget in stages 2 and 3 (at most ``max_iterations``): with binding
soft limits the problem is degenerate or nearly a linear program, where ADMM may need
thousands of iterations and DAQP, exact, takes tens of microseconds."""
VIOLATION_TOL = 1e-10
"""A stage-1 plan whose largest scaled soft-limit violation is at most this is final."""
INF = 1e30
"""OSQP's and DAQP's infinity."""
_OSQP_OK = ("solved", "solved inaccurate")
_DAQP_FLAGS = {
    1: "optimal",
    2: "soft optimal",
    -1: "primal infeasible",
    -2: "cycling",
    -3: "unbounded",
    -4: "iteration limit",
    -5: "nonconvex",
    -6: "overdetermined initial active set",
}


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


# ---------------------------------------------------------------------- one QP, two solvers
@dataclass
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
            if core.update_data_vec(q=self.q, l=self.l, u=self.u):  # (l > u, or not finite)
                return "data rejected", 0, np.full(self.nt, np.nan), np.zeros(self.m), False
            core.solve()
            info, sol = core.info, core.solution
            x, y = sol.x, sol.y
        certified = (
            info.status_val == 1
            and info.status_polish == 1
            and self._certified_residuals(
                info.prim_res, info.dual_res, info.duality_gap, info.obj_val
            )
        )
        return str(info.status), int(info.iter), x, y, certified

    def _certified_residuals(self, prim: float, dual: float, gap: float, obj: float) -> bool:
        scale = 1.0 + np.abs(self.q).max()
        return prim <= KKT_TOL and dual <= KKT_TOL * scale and abs(gap) <= KKT_TOL * (1 + abs(obj))

    def _daqp(self) -> tuple[int, int, np.ndarray, np.ndarray]:
        if not self._daqp_ready:
            return -99, 0, np.zeros(self.nt), np.zeros(self.m)
        try:
            self.daqp.update(f=self.q, bupper=self.u, blower=self.l)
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


# ---------------------------------------------------------------------- the step's QP
@dataclass
class StepData:
    """The data of one step (scaled units).

    Attributes:
        free: free response of the CVs (inputs held at u_prev), ``Np * ncv``.
        err: ``free - Y_t``.
        hold: scaled distance of the held input to the MV targets, per move (``Nc * nu``).
        const_u: the MV-target cost that no move changes (targets varying after ``Nc``).
        box_lo, box_hi: limits of ``cum(v)``, the inputs relative to u_prev (``Nc * nu``).
        soft_lo, soft_hi: soft CV limits per CV and step (``Np * ncv``, may be infinite).
    """

    free: np.ndarray
    err: np.ndarray
    hold: np.ndarray
    const_u: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    soft_lo: np.ndarray
    soft_hi: np.ndarray


@dataclass
class StepSolution:
    """The optimum of one step, summed over the stages that were solved.

    Attributes:
        ok: an optimum (or, ``certified`` False, OSQP's uncertified solution) was found.
        v: the scaled moves (``Nc * nu``).
        stage: the stage that gave it (``'free'``, ``'hard'``, ``'slack'``).
        solver: the solver that gave it (``'osqp'``, ``'daqp'``).
        certified: the KKT conditions hold.
        iterations, solve_time: summed over the stages' solvers [s].
        notes: what happened on the way (DAQP rescues), for diagnostics.
        reason: why nothing was found (``ok`` False).
    """

    ok: bool = False
    v: np.ndarray | None = None
    stage: str = ""
    solver: str = ""
    certified: bool = False
    iterations: int = 0
    solve_time: float = 0.0
    notes: str = ""
    reason: str = ""

    def add(self, sol: QPSolution, stage: str) -> QPSolution:
        self.iterations += sol.iterations
        self.solve_time += sol.solve_time
        self.stage = stage
        if not sol.ok:
            self.reason = sol.note
        elif sol.note:
            self.notes = (
                f"{self.notes}; {stage}: {sol.note}" if self.notes else f"{stage}: {sol.note}"
            )
        return sol

    def accept(self, sol: QPSolution, nv: int) -> StepSolution:
        """Take ``sol``'s first ``nv`` variables (the moves) as the step's optimum."""
        self.ok, self.solver, self.certified = True, sol.solver, sol.certified
        self.v = np.array(sol.x[:nv])
        return self


class MoveQP:
    """The step's QP in the scaled moves (see the module docstring): three stages built
    once; weights, rates and limits are updated in place (:meth:`configure`).

    Args:
        pred: the condensed prediction.
        n_p, n_c: horizons.
        su, sy: MV and CV scales.
        y_offset: the CVs at the operating point (soft limits are relative to it).
        settings: resolved settings (weights, rates, soft limits, ``soft_limit_weight``,
            ``max_iterations``).
    """

    def __init__(
        self,
        pred: Condensed,
        n_p: int,
        n_c: int,
        su: np.ndarray,
        sy: np.ndarray,
        y_offset: np.ndarray,
        settings: MPCSettings,
    ) -> None:
        self.pred, self.n_p, self.n_c, self.su, self.sy = pred, n_p, n_c, su, sy
        self.y_offset = np.asarray(y_offset, float)
        self.nu, self.ncv = len(su), len(sy)
        self.nv, self.ns = n_c * self.nu, n_p * self.ncv
        nv, ns, g = self.nv, self.ns, pred.g
        self.cum = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(self.nu))
        self._phi_g1 = np.hstack([pred.phi, pred.g1])
        self._inv_su = 1.0 / su
        self._cv_of_row = np.tile(np.arange(self.ncv), n_p)
        self._no_hold = np.zeros(nv)
        self._weights(settings)
        h = self.hessians()
        structure = (np.abs(g).T @ np.abs(g) + np.eye(nv) + self.cum.T @ self.cum) != 0
        pattern = np.zeros((nv + ns, nv + ns), bool)
        pattern[:nv, :nv] = structure
        pattern[nv:, nv:] = np.eye(ns, dtype=bool)
        slack_rows = np.block([[self.cum, np.zeros((nv, ns))], [g, np.eye(ns)], [g, -np.eye(ns)]])
        its = settings.max_iterations
        budget = min(its, SOFT_STAGE_ADMM_ITERATIONS)
        self.instances = {
            "free": QPInstance(h["free"], self.cum, its, structure),
            "hard": QPInstance(h["free"], np.vstack([self.cum, g]), its, structure, budget),
            "slack": QPInstance(h["slack"], slack_rows, its, pattern, budget),
        }
        self._static_bounds()

    # ------------------------------------------------------------------ settings
    def _weights(self, s: MPCSettings) -> None:
        counts = np.ones(self.n_c)
        counts[-1] = self.n_p - self.n_c + 1
        self.wy = np.tile(np.asarray(s.cv_weights, float), self.n_p)
        self.wu = np.kron(counts, np.asarray(s.mv_weights, float))
        self.wu_step = np.asarray(s.mv_weights, float)
        self.has_wu = bool(np.any(self.wu_step > 0))
        self.wm = np.tile(np.asarray(s.move_weights, float), self.n_c)
        self.rho = float(s.soft_limit_weight)
        self.rate = np.tile(np.asarray(s.mv_rate_limits, float) / self.su, self.n_c)
        soft_lo = np.tile((np.asarray(s.cv_lower, float) - self.y_offset) / self.sy, self.n_p)
        soft_hi = np.tile((np.asarray(s.cv_upper, float) - self.y_offset) / self.sy, self.n_p)
        self.soft_lo, self.soft_hi = soft_lo, soft_hi
        self.soft = bool(np.isfinite(soft_lo).any() or np.isfinite(soft_hi).any())
        g, cum = self.pred.g, self.cum
        self.h = g.T @ (self.wy[:, None] * g) + np.diag(self.wm) + cum.T @ (self.wu[:, None] * cum)
        self.c = max(2.0 * float(np.abs(np.diag(self.h)).max()), 1e-12)
        """Cost scale: the solvers minimise ``J / c`` (largest Hessian diagonal 1)."""
        self._gw = (2.0 / self.c) * g.T * self.wy
        self._cw = (2.0 / self.c) * cum.T * self.wu

    def hessians(self) -> dict[str, np.ndarray]:
        """Normalised Hessians ``2 H / c`` of the stages (the slack one block-diagonal)."""
        nv, ns = self.nv, self.ns
        p = 2.0 * self.h / self.c
        slack = np.zeros((nv + ns, nv + ns))
        slack[:nv, :nv] = p
        slack[nv:, nv:] = np.eye(ns) * max(2.0 * SOFT_QUADRATIC * self.rho, 1e-12) / self.c
        return {"free": p, "slack": slack}

    def _static_bounds(self) -> None:
        """The parts of the bounds that only the settings change (rates, slack signs)."""
        nv, ns = self.nv, self.ns
        for name in ("free", "hard"):
            qp = self.instances[name]
            qp.l[:nv], qp.u[:nv] = -self.rate, self.rate
        slack = self.instances["slack"]
        slack.l[:nv], slack.u[:nv] = -self.rate, self.rate
        slack.l[nv : nv + ns], slack.u[nv : nv + ns] = 0.0, INF
        slack.q[nv : nv + ns] = self.rho / self.c
        top = slack.nt + nv
        slack.u[top : top + ns] = INF
        slack.l[top + ns :] = -INF

    def configure(self, s: MPCSettings) -> None:
        """New tunable settings: Hessian values and bounds in place (same patterns)."""
        self._weights(s)
        h = self.hessians()
        self.instances["free"].set_hessian(h["free"])
        self.instances["hard"].set_hessian(h["free"])
        self.instances["slack"].set_hessian(h["slack"])
        self._static_bounds()

    def reset_warm_start(self) -> None:
        for qp in self.instances.values():
            qp.reset_warm_start()

    # ------------------------------------------------------------------ data
    def data(
        self,
        z: np.ndarray,
        u_dev: np.ndarray,
        u_prev: np.ndarray,
        targets: list,
        runs: np.ndarray,
        box: tuple[np.ndarray, np.ndarray],
    ) -> StepData:
        """The step's data: state ``z`` and held input ``u_dev`` (deviations), ``u_prev``
        and the MV limits per move ``box`` (Nc x nu each, input units), and the steady-state
        targets (deviations, with ``.y`` and ``.u``) that hold for ``runs`` consecutive
        prediction steps each (one target for the whole horizon when not previewing)."""
        free = self._phi_g1 @ np.concatenate([z, u_dev]) + self.pred.f
        if len(targets) == 1:
            err = free - (targets[0].y / self.sy)[self._cv_of_row]
        else:
            y_ref = np.repeat(np.array([t.y for t in targets]) / self.sy, runs, axis=0)
            err = free - y_ref.ravel()
        if self.has_wu:
            b = np.repeat(np.array([t.u for t in targets]) * self._inv_su, runs, axis=0)
            tail = b[self.n_c - 1 :]
            mean = tail.mean(axis=0)
            hold = np.tile(u_dev * self._inv_su, self.n_c) - np.concatenate(
                [b[: self.n_c - 1].ravel(), mean]
            )
            const_u = float(((tail - mean) ** 2 * self.wu_step).sum())
        else:
            hold, const_u = self._no_hold, 0.0
        lo = ((box[0] - u_prev) * self._inv_su).ravel()
        hi = ((box[1] - u_prev) * self._inv_su).ravel()
        return StepData(free, err, hold, const_u, lo, hi, self.soft_lo, self.soft_hi)

    def cost(self, v: np.ndarray, d: StepData, gv: np.ndarray | None = None) -> float:
        """``J(v)``, the plan's true cost, soft-limit penalty included (module docstring).

        ``gv``: ``G v`` if the caller has it already.
        """
        gv = self.pred.g @ v if gv is None else gv
        y = d.err + gv
        total = y @ (self.wy * y) + v @ (self.wm * v)
        if self.has_wu:
            u = d.hold + self.cum @ v
            total += u @ (self.wu * u) + d.const_u
        if self.soft:
            s = self._violations(d.free + gv)
            total += self.rho * (s.sum() + SOFT_QUADRATIC * s @ s)
        return float(total)

    def violations(self, v: np.ndarray, d: StepData) -> np.ndarray:
        """Scaled soft-limit violation per CV and step of the plan ``v`` (zero where met)."""
        return self._violations(d.free + self.pred.g @ v)

    def _violations(self, y: np.ndarray) -> np.ndarray:
        return np.maximum(np.maximum(y - self.soft_hi, self.soft_lo - y), 0.0)

    # ------------------------------------------------------------------ solving
    def solve(self, d: StepData) -> StepSolution:
        """The optimum of ``J`` for the data ``d`` (stages 1-3; ``ok`` False: none found)."""
        nv, ns = self.nv, self.ns
        q = self._gw @ d.err
        if self.has_wu:
            q += self._cw @ d.hold
        tally = StepSolution()
        free = self.instances["free"]
        free.q[:nv] = q
        free.l[free.nt :], free.u[free.nt :] = d.box_lo, d.box_hi
        sol = tally.add(free.solve(), "free")
        if not sol.ok:
            return tally
        if not self.soft or self.violations(sol.x, d).max() <= VIOLATION_TOL:
            return tally.accept(sol, nv)
        rows = (np.maximum(d.soft_lo - d.free, -INF), np.minimum(d.soft_hi - d.free, INF))
        hard = self.instances["hard"]
        hard.q[:nv] = q
        top = hard.nt + nv
        hard.l[hard.nt : top], hard.u[hard.nt : top] = d.box_lo, d.box_hi
        hard.l[top:], hard.u[top:] = rows
        sol = tally.add(hard.solve(rescue=False), "hard")
        if sol.ok and sol.certified and np.abs(sol.y[top:]).max() * self.c <= self.rho:
            return tally.accept(sol, nv)
        slack = self.instances["slack"]
        slack.q[:nv] = q
        top = slack.nt + nv
        slack.l[slack.nt : top], slack.u[slack.nt : top] = d.box_lo, d.box_hi
        slack.l[top : top + ns], slack.u[top + ns :] = rows
        sol = tally.add(slack.solve(), "slack")
        if not sol.ok:
            tally.reason += " (soft limits binding)"
            return tally
        return tally.accept(sol, nv)
