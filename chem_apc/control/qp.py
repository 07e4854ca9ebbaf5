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

Each stage is a :class:`~chem_apc.control.exact_qp.QPInstance`: OSQP first (Ruiz
scaling, polishing, warm start; :class:`MoveQP` divides the cost by its Hessian scale so
that the tolerances are relative), its solution accepted only when the KKT conditions hold
to ``exact_qp.KKT_TOL``; otherwise DAQP (a dual active-set solver, exact, warm-started
from its last active set) solves the same QP. What is returned is an optimum certified to
that tolerance (or, when both fail, OSQP's uncertified solution, marked as such).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from chem_apc.control.config import MPCSettings
from chem_apc.control.exact_qp import INF, QPInstance, QPSolution
from chem_apc.control.targets import SOFT_QUADRATIC
from chem_apc.estimation.kalman import AugmentedModel

SOFT_STAGE_ADMM_ITERATIONS = 200
"""OSQP's iteration budget in stages 2 and 3 (at most ``max_iterations``): with binding
soft limits the problem is degenerate or nearly a linear program, where ADMM may need
thousands of iterations and DAQP, exact, takes tens of microseconds. On the binding-soft-
limit case of ``bench_linear_mpc`` (3 x 50 steps, default weights) budgets of 100, 200 and
500 let OSQP settle 114, 126 and 129 of the 150 steps, at a median step CPU time of
0.35, 0.48 and 0.56 ms (shared 2-core machine)."""
VIOLATION_TOL = 1e-10
"""A stage-1 plan whose largest scaled soft-limit violation is at most this is final."""


@dataclass
class Condensed:
    """Prediction of the scaled CVs over ``Np`` steps:
    ``Y = Phi z + G1 u_prev + Gm m + F + G v``.

    ``z`` is the augmented deviation state, ``u_prev`` the deviation input held over the
    last interval, ``m`` the measured disturbances (deviations, held over the horizon),
    ``v`` the scaled moves; rows are ``(k - 1) * ncv + i``. ``now`` maps ``[z; u_prev;
    m]`` to the current scaled CVs.
    """

    phi: np.ndarray
    g1: np.ndarray
    f: np.ndarray
    g: np.ndarray
    gm: np.ndarray
    now: np.ndarray


def condense(
    aug: AugmentedModel, cv: np.ndarray, n_p: int, n_c: int, su: np.ndarray, sy: np.ndarray
) -> Condensed:
    """Build the condensed prediction (moves after ``n_c`` held, measured disturbances
    held at their current value)."""
    na, nu, ncv = aug.na, aug.nu, len(cv)
    c, b, d = aug.C[cv], aug.B, aug.D[cv]
    bm, dm = aug.Bm, aug.Dm[cv]
    powers = [np.eye(na)]
    for _ in range(n_p):
        powers.append(aug.A @ powers[-1])
    phi = np.vstack([c @ powers[k] for k in range(1, n_p + 1)])
    gamma = np.zeros((n_p * ncv, n_c * nu))
    gm = np.zeros((n_p * ncv, bm.shape[1]))
    f = np.zeros(n_p * ncv)
    drift, known = np.zeros(na), np.zeros_like(bm)
    for k in range(1, n_p + 1):
        rows = slice((k - 1) * ncv, k * ncv)
        drift = aug.A @ drift + aug.offset
        known = aug.A @ known + bm
        f[rows] = c @ drift
        gm[rows] = c @ known + dm
        for j in range(k):
            blk = min(j, n_c - 1)
            gamma[rows, blk * nu : (blk + 1) * nu] += c @ powers[k - 1 - j] @ b
        blk = min(k - 1, n_c - 1)
        gamma[rows, blk * nu : (blk + 1) * nu] += d
    g1 = gamma @ np.tile(np.eye(nu), (n_c, 1))
    cum = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(nu))
    g = gamma @ cum * np.tile(su, n_c)
    inv = 1.0 / np.tile(sy, n_p)
    now = np.hstack([c, d, dm]) / sy[:, None]
    return Condensed(
        phi * inv[:, None], g1 * inv[:, None], f * inv, g * inv[:, None], gm * inv[:, None], now
    )


# ---------------------------------------------------------------------- the step's QP
@dataclass(slots=True)
class StepData:
    """The data of one step (scaled units): views of the step's product (:meth:`MoveQP.load`)
    and of stage 1's bounds, the same objects from step to step while the targets stay.

    Attributes:
        response: ``now`` followed by ``free``.
        now: the current CVs (``ncv``).
        free: free response of the CVs (inputs held at u_prev), ``Np * ncv``.
        q: the linear cost term of the moves (normalised, ``Nc * nu``).
        residual: the cost's residual vector with no move (:meth:`MoveQP.cost`).
        y_pred: the CVs with no move (current, then ``Np`` steps; model units).
        const_u: the MV-target cost that no move changes (targets varying after ``Nc``).
        box_lo, box_hi: limits of ``cum(v)``, the inputs relative to u_prev (``Nc * nu``).
        soft_lo, soft_hi: soft CV limits per CV and step (``Np * ncv``, may be infinite).
    """

    response: np.ndarray
    now: np.ndarray
    free: np.ndarray
    q: np.ndarray
    residual: np.ndarray
    y_pred: np.ndarray
    const_u: float
    box_lo: np.ndarray
    box_hi: np.ndarray
    soft_lo: np.ndarray
    soft_hi: np.ndarray


@dataclass(slots=True)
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

    The step's data is affine in ``w = [z; u_prev; m; 1]`` (augmented deviation state,
    the applied input and the measured disturbances, both in model units): one product
    ``w' M`` (:meth:`load`) gives the current CVs, the free response, the linear cost term
    (written where stage 1's solvers read it), the cost's residual with no move and the
    CV prediction with no move in model units. The last row of ``M`` holds the operating
    point and the targets' part, rewritten when the targets change (the controller
    reuses its target arrays while their inputs stay). One product of the moves
    (:meth:`evaluate`) then gives the plan's rows against its limits, its cost's
    residual and its prediction.

    Args:
        pred: the condensed prediction.
        n_p, n_c: horizons.
        su, sy: MV and CV scales.
        y_offset: the CVs at the operating point (soft limits are relative to it).
        settings: resolved settings (weights, rates, soft limits, ``soft_limit_weight``,
            ``max_iterations``).
        origin: the operating point's input and measured disturbances (model units).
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
        origin: tuple[np.ndarray, np.ndarray],
    ) -> None:
        self.pred, self.n_p, self.n_c, self.su, self.sy = pred, n_p, n_c, su, sy
        self.y_offset = np.asarray(y_offset, float)
        self.nu, self.ncv = len(su), len(sy)
        self.nv, self.ns = n_c * self.nu, n_p * self.ncv
        nv, ns, g = self.nv, self.ns, pred.g
        self.cum = np.kron(np.tril(np.ones((n_c, n_c))), np.eye(self.nu))
        self._inv_su = 1.0 / su
        self._inv_sy = 1.0 / sy
        self._neg_inv_su = -np.tile(self._inv_su, n_c)
        self._inv_su_rep = np.tile(self._inv_su, n_c)
        na = pred.phi.shape[1]
        self._origin = np.concatenate([np.zeros(na), *origin, [0.0]])
        self._w = np.zeros(len(self._origin))
        self._w[-1] = 1.0
        nm = len(origin[1])
        self._w_parts = (slice(0, na), slice(na, na + self.nu), slice(na + self.nu, -1), nm > 0)
        self._box = np.zeros(2 * nv)
        self._box_halves = (self._box[:nv], self._box[nv:])
        its = settings.max_iterations
        self._weights(settings)
        h = self.hessians()
        structure = (np.abs(g).T @ np.abs(g) + np.eye(nv) + self.cum.T @ self.cum) != 0
        pattern = np.zeros((nv + ns, nv + ns), bool)
        pattern[:nv, :nv] = structure
        pattern[nv:, nv:] = np.eye(ns, dtype=bool)
        slack_rows = np.block([[self.cum, np.zeros((nv, ns))], [g, np.eye(ns)], [g, -np.eye(ns)]])
        budget = min(its, SOFT_STAGE_ADMM_ITERATIONS)
        self.instances = {
            "free": QPInstance(h["free"], self.cum, its, structure),
            "hard": QPInstance(h["free"], np.vstack([self.cum, g]), its, structure, budget),
            "slack": QPInstance(h["slack"], slack_rows, its, pattern, budget),
        }
        self._free = self.instances["free"]
        self._static_bounds()
        self._step_data()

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
        self._root_wy, self._root_wu = np.sqrt(self.wy), np.sqrt(self.wu)
        self._affine_map()
        self._plan_map()

    def _affine_map(self) -> None:
        """``M`` (class docstring), stored transposed, its last row without the targets'
        part, and where each block of ``w' M`` lies."""
        p, nu, nv, ns, ncv = self.pred, self.nu, self.nv, self.ns, self.ncv
        response = np.hstack([p.phi, p.g1, p.gm, np.zeros((ns, 1))])  # (w -> free - f)
        now = np.hstack([p.now, np.zeros((ncv, 1))])
        held = np.zeros((nv, response.shape[1]))  # w -> the held input, scaled, per move
        na = p.phi.shape[1]
        held[:, na : na + nu] = np.tile(np.diag(self._inv_su), (self.n_c, 1))
        rows_of_y = np.tile(self.sy, self.n_p + 1)[:, None]
        blocks = [  # (rows acting on w - origin, their constant)
            (now, np.zeros(ncv)),
            (response, p.f),
            (self._gw @ response + self._cw @ held, self._gw @ p.f),
            (np.zeros((1, len(self._w))), np.array([-1.0])),  # (QPInstance's extra variable)
            (self._root_wy[:, None] * response, self._root_wy * p.f),
            (np.zeros((nv, len(self._w))), np.zeros(nv)),
            (self._root_wu[:, None] * held, np.zeros(nv)),
            (rows_of_y * np.vstack([now, response]), rows_of_y[:, 0] * np.r_[np.zeros(ncv), p.f]),
        ]
        sizes = np.cumsum([0] + [len(k) for _, k in blocks])
        self._at = {
            name: slice(int(sizes[i]), int(sizes[j]))
            for name, i, j in [
                ("response", 0, 2), ("q", 2, 4), ("residual", 4, 7), ("fit", 4, 5),
                ("hold", 6, 7), ("y_pred", 7, 8),
            ]
        }  # fmt: skip
        m = np.vstack([r for r, _ in blocks])
        base = np.concatenate([k for _, k in blocks]) - m @ self._origin
        base[self._at["y_pred"]] += np.tile(self.y_offset, self.n_p + 1)
        m[:, -1] = base
        self._map_t = np.ascontiguousarray(m.T)
        self._base = base
        self._buffer = np.zeros(len(base))
        self._for_targets: tuple = (None, None)  # (y_rows, u_rows) of the last row of M
        self._target_maps()

    def _plan_map(self) -> None:
        """``v`` to ``[plan - u_prev; u_prev - plan; moves; -moves]`` (model units), the
        residual's change, the prediction's change (model units, the current CVs first)
        and ``G v`` (scaled): :meth:`evaluate`."""
        g, nv, n_c = self.pred.g, self.nv, self.n_c
        to_plan, to_moves = self.cum * np.tile(self.su, n_c), np.diag(np.tile(self.su, n_c))
        root_wm, root_wu = np.diag(np.sqrt(self.wm)), self._root_wu[:, None]
        residual = np.vstack([self._root_wy[:, None] * g, root_wm, root_wu * self.cum])
        y_pred = np.vstack([np.zeros((self.ncv, nv)), np.tile(self.sy, self.n_p)[:, None] * g])
        blocks = [to_plan, -to_plan, to_moves, -to_moves, residual, y_pred, g]
        ends = np.cumsum([len(b) for b in blocks])
        self._residual_rows = slice(int(ends[3]), int(ends[4]))
        self._y_pred_rows = slice(int(ends[4]), int(ends[5]))
        self._gv_rows = slice(int(ends[5]), int(ends[6]))
        self._out_map = np.vstack(blocks)

    def _step_data(self) -> None:
        """The step's :class:`StepData`: views of the product and of stage 1's bounds."""
        at, buf, free = self._at, self._buffer, self.instances["free"]
        q = buf[at["q"]]
        free.share_q(q)
        top = at["response"].start + self.ncv
        self._data = StepData(
            buf[at["response"]],
            buf[:top],
            buf[top : at["response"].stop],
            q[: self.nv],
            buf[at["residual"]],
            buf[at["y_pred"]],
            0.0,
            free.l[free.nt :],
            free.u[free.nt :],
            self.soft_lo,
            self.soft_hi,
        )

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
        self._step_data()

    def reset_warm_start(self) -> None:
        for qp in self.instances.values():
            qp.reset_warm_start()

    # ------------------------------------------------------------------ data
    def _target_rows(self, y_rows: np.ndarray, u_rows: np.ndarray) -> None:
        """The targets' part of ``M``'s last row (linear in the targets: one product each),
        and their constant cost. Kept for the same ``y_rows`` and ``u_rows`` objects
        (:meth:`load`)."""
        if y_rows is self._for_targets[0] and u_rows is self._for_targets[1]:
            return
        one = len(y_rows) == 1
        last = (self._of_y1 if one else self._of_y).dot(y_rows.ravel())
        const_u = 0.0
        if self.has_wu:
            last += (self._of_u1 if one else self._of_u).dot(u_rows.ravel())
            u_t = np.broadcast_to(u_rows * self._inv_su, (self.n_p, self.nu))
            tail = u_t[self.n_c - 1 :]
            const_u = float(((tail - tail.mean(axis=0)) ** 2 * self.wu_step).sum())
        np.add(last, self._base, out=self._map_t[-1])
        self._data.const_u = const_u
        self._for_targets = (y_rows, u_rows)

    def _target_maps(self) -> None:
        """The maps of :meth:`_target_rows`: CV targets per step (``Np * ncv``,
        deviations, model units) and MV targets per step (``Np * nu``) to their part of
        ``M``'s last row, and the same for one target for the whole horizon. The MV
        targets' part goes through their scaled value per move (the last move's: the
        mean over the steps it is held)."""
        at, n_p, n_c, nu = self._at, self.n_p, self.n_c, self.nu
        y_ref = np.diag(np.tile(self._inv_sy, n_p))  # (y targets -> scaled, per step)
        of_y = np.zeros((len(self._base), self.ns))
        of_y[at["q"].start : at["q"].start + self.nv] = -self._gw @ y_ref
        of_y[at["fit"]] = -self._root_wy[:, None] * y_ref
        per_move = np.zeros((n_c, n_p))  # (u targets per step -> per move)
        per_move[np.arange(n_c - 1), np.arange(n_c - 1)] = 1.0
        per_move[n_c - 1, n_c - 1 :] = 1.0 / (n_p - n_c + 1)
        b_dev = np.kron(per_move, np.diag(self._inv_su))
        of_u = np.zeros((len(self._base), n_p * nu))
        of_u[at["q"].start : at["q"].start + self.nv] = -self._cw @ b_dev
        of_u[at["hold"]] = -self._root_wu[:, None] * b_dev
        self._of_y, self._of_y1 = of_y, of_y @ np.tile(np.eye(self.ncv), (n_p, 1))
        self._of_u, self._of_u1 = of_u, of_u @ np.tile(np.eye(nu), (n_p, 1))

    def load(
        self,
        z: np.ndarray,
        u_prev: np.ndarray,
        dm: np.ndarray,
        y_rows: np.ndarray,
        u_rows: np.ndarray,
        bounds: np.ndarray,
        signed: np.ndarray,
    ) -> StepData:
        """The step's data, and stage 1's vectors written into its instance.

        ``z`` the augmented deviation state, ``u_prev`` and ``dm`` (the measured
        disturbances) in model units; ``y_rows`` and ``u_rows`` the steady-state CV and MV
        targets (deviations) of each prediction step (``Np x ncv``, ``Np x nu``), or one
        row each for the whole horizon; ``bounds`` the MV limits per move, flat and
        move-major, ``[hi; -lo; ...]`` and ``signed`` ``[u_prev; -u_prev]`` per move
        (:meth:`chem_apc.control.linear_plan.PlanLimits.bounds`, model units).
        ``y_rows`` and ``u_rows`` must not be changed afterwards (their part is kept while
        they are the same objects). The returned data is overwritten by the next call.
        """
        self._target_rows(y_rows, u_rows)
        w, (zs, us, ms, measured) = self._w, self._w_parts
        w[zs] = z
        w[us] = u_prev
        if measured:
            w[ms] = dm
        np.dot(w, self._map_t, out=self._buffer)  # (w' M: the fastest form of the product)
        d, (hi, lo) = self._data, self._box_halves
        # cum(v) <= hi - u_prev and >= lo - u_prev, scaled: [hi - u_prev; u_prev - lo] first
        np.subtract(bounds[: 2 * self.nv], signed, out=self._box)
        np.multiply(hi, self._inv_su_rep, out=d.box_hi)
        np.multiply(lo, self._neg_inv_su, out=d.box_lo)
        return d

    def held_prediction(
        self, z: np.ndarray, u_prev: np.ndarray, dm: np.ndarray, u: np.ndarray
    ) -> np.ndarray:
        """The CVs (current, then ``Np`` steps, ``Np + 1 x ncv``, model units) with ``u``
        held over the horizon from the state ``z`` reached under ``u_prev``."""
        w, (zs, us, ms, _) = self._w.copy(), self._w_parts
        w[zs], w[us], w[ms] = z, u_prev, dm
        m = self._map_t[:, self._at["y_pred"]]
        now = w.dot(m)[: self.ncv]
        w[us] = u
        return np.concatenate([now, w.dot(m)[self.ncv :]]).reshape(self.n_p + 1, -1)

    def evaluate(self, v: np.ndarray) -> np.ndarray:
        """``[plan - u_prev; u_prev - plan; moves; -moves]`` (model units, ``4 Nc nu``) of
        the moves ``v``, followed by what :meth:`cost` and :meth:`prediction` read."""
        return self._out_map.dot(v)

    def prediction(self, out: np.ndarray, d: StepData) -> np.ndarray:
        """The CVs of the plan (current, then ``Np`` steps: ``Np + 1 x ncv``, model units),
        from :meth:`evaluate`'s ``out``."""
        return (d.y_pred + out[self._y_pred_rows]).reshape(self.n_p + 1, self.ncv)

    def cost(self, out: np.ndarray, d: StepData) -> float:
        """``J(v)``, the plan's true cost, soft-limit penalty included (module docstring),
        from :meth:`evaluate`'s ``out``: the weighted residuals ``r = r_0 + R v`` (CV error
        per step, moves, MV-target error per move, each times the root of its weight)
        give ``|r|^2``."""
        r = d.residual + out[self._residual_rows]
        total = r.dot(r) + d.const_u
        if self.soft:
            s = self._violations(d.free + out[self._gv_rows])
            total += self.rho * (s.sum() + SOFT_QUADRATIC * s.dot(s))
        return float(total)

    def violations(self, v: np.ndarray, d: StepData) -> np.ndarray:
        """Scaled soft-limit violation per CV and step of the plan ``v`` (zero where met)."""
        return self._violations(d.free + self.pred.g @ v)

    def _violations(self, y: np.ndarray) -> np.ndarray:
        return np.maximum(np.maximum(y - self.soft_hi, self.soft_lo - y), 0.0)

    # ------------------------------------------------------------------ solving
    def solve(self, d: StepData) -> StepSolution:
        """The optimum of ``J`` for the data ``d`` of :meth:`load` (stages 1-3; ``ok``
        False: none found)."""
        nv, ns = self.nv, self.ns
        sol = self._free.solve()  # (its q, l and u hold the data: load)
        if sol.ok and not self.soft and not sol.note:  # (the common case, in short)
            return StepSolution(
                True, sol.x, "free", sol.solver, sol.certified, sol.iterations, sol.solve_time
            )
        tally = StepSolution()
        tally.add(sol, "free")
        if not sol.ok:
            return tally
        if not self.soft or self.violations(sol.x, d).max() <= VIOLATION_TOL:
            return tally.accept(sol, nv)
        q = d.q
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
