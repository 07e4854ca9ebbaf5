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
    """The data of one step (scaled units).

    Attributes:
        response: ``now`` followed by ``free`` (views of one array).
        now: the current CVs (``ncv``).
        free: free response of the CVs (inputs held at u_prev), ``Np * ncv``.
        y_ref: the CV targets per step (``Np * ncv``).
        q: the linear cost term of the moves (normalised, ``Nc * nu``).
        hold: scaled distance of the held input to the MV targets, per move (``Nc * nu``).
        const_u: the MV-target cost that no move changes (targets varying after ``Nc``).
        box_lo, box_hi: limits of ``cum(v)``, the inputs relative to u_prev (``Nc * nu``).
        soft_lo, soft_hi: soft CV limits per CV and step (``Np * ncv``, may be infinite).
    """

    response: np.ndarray
    now: np.ndarray
    free: np.ndarray
    y_ref: np.ndarray
    q: np.ndarray
    hold: np.ndarray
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

    The step's data is affine in ``w = [z; u_prev; m]`` (augmented deviation state, the
    applied input and the measured disturbances, both in model units): one product
    ``M w + m0`` gives the current CVs, the free response and the linear cost term
    (:meth:`load`); ``m0`` holds the operating point and the targets' part, kept while the
    targets are the same objects (the controller reuses its targets while their inputs
    stay).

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
        self._neg_inv_su = -np.tile(self._inv_su, n_c)
        self._inv_su_rep = np.tile(self._inv_su, n_c)
        self._origin = np.concatenate([np.zeros(pred.phi.shape[1]), *origin])
        self._u0_s = np.asarray(origin[0], float) * self._inv_su
        self._cv_of_row = np.tile(np.arange(self.ncv), n_p)
        self._no_hold = np.zeros(nv)
        to_plan, to_moves = self.cum * np.tile(su, n_c), np.diag(np.tile(su, n_c))
        self.out_map = np.vstack([to_plan, -to_plan, to_moves, -to_moves, g])
        """``v`` to ``[plan - u_prev; u_prev - plan; moves; -moves; G v]`` (model units,
        the last scaled)."""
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
        free = self.instances["free"]
        self._box_views = (free.l[free.nt :], free.u[free.nt :])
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
        self._affine_map()

    def _affine_map(self) -> None:
        """``M`` and the target-free part of ``m0`` (class docstring)."""
        p, nu = self.pred, self.nu
        response = np.hstack([p.phi, p.g1, p.gm])
        held = np.zeros((self.nv, response.shape[1]))  # w -> the held input, scaled, per move
        na = p.phi.shape[1]
        held[:, na : na + nu] = np.tile(np.diag(self._inv_su), (self.n_c, 1))
        self._map = np.vstack([p.now, response, self._gw @ response + self._cw @ held])
        self._m0 = np.concatenate([np.zeros(self.ncv), p.f, self._gw @ p.f]) - (
            self._map @ self._origin
        )
        self._for_targets: tuple = (None, None, None)  # (targets, runs, their data)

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
    def _target_data(self, targets: list, runs: np.ndarray) -> tuple:
        """``(m0, y_ref, b, const_u)`` of the targets: ``m0`` with their part of the
        cost, the CV targets per step, the scaled MV targets per move (``Nc x nu``, model
        units over the scale) and their constant cost. Kept for the same target and run
        objects."""
        last = self._for_targets
        if targets is last[0] and runs is last[1]:
            return last[2]
        if len(targets) == 1:
            y_ref = (targets[0].y / self.sy)[self._cv_of_row]
        else:  # (a few runs: built as a Python list, one array at the end)
            flat: list[float] = []
            for t, n in zip(targets, runs.tolist()):
                flat.extend((t.y / self.sy).tolist() * n)
            y_ref = np.array(flat)
        q_t = -self._gw.dot(y_ref)
        b, const_u = self._no_hold.reshape(self.n_c, self.nu), 0.0
        if self.has_wu:
            u_t = np.repeat(np.array([t.u for t in targets]) * self._inv_su, runs, axis=0)
            tail = u_t[self.n_c - 1 :]
            mean = tail.mean(axis=0)
            b_dev = np.vstack([u_t[: self.n_c - 1], mean])
            const_u = float(((tail - mean) ** 2 * self.wu_step).sum())
            q_t -= self._cw @ b_dev.ravel()
            b = b_dev + self._u0_s
        m0 = self._m0.copy()
        m0[self.ncv + self.ns :] += q_t
        data = (m0, y_ref, b, const_u)
        self._for_targets = (targets, runs, data)
        return data

    def load(
        self,
        w: np.ndarray,
        u_prev: np.ndarray,
        targets: list,
        runs: np.ndarray,
        limits: np.ndarray,
        u_rep: np.ndarray,
    ) -> StepData:
        """The step's data, and stage 1's bounds written into its instance.

        ``w = [z; u_prev; m]`` (deviation state; input and measured disturbances in model
        units), ``limits`` the MV limits per move as ``[hi; -lo]`` (flat, move-major, model
        units; :meth:`chem_apc.control.linear_plan.PlanLimits.bounds`) and ``u_rep``
        ``u_prev`` repeated per move (``Nc * nu``), the
        steady-state targets (deviations, with ``.y`` and ``.u``) holding for ``runs``
        consecutive prediction steps each (one target for the whole horizon when not
        previewing). ``targets`` and ``runs`` must not be changed afterwards (their data
        is kept while they are the same objects).
        """
        m0, y_ref, b, const_u = self._target_data(targets, runs)
        out = self._map.dot(w)  # (.dot: matmul's iterator set-up costs more here)
        out += m0
        ncv, top = self.ncv, self.ncv + self.ns
        if self.has_wu:
            hold = (u_prev * self._inv_su - b).ravel()
        else:
            hold = self._no_hold
        lo, hi, nv = self._box_views[0], self._box_views[1], self.nv
        np.add(limits[nv : 2 * nv], u_rep, out=lo)  # (-(lo - u_prev), exactly)
        lo *= self._neg_inv_su
        np.subtract(limits[:nv], u_rep, out=hi)
        hi *= self._inv_su_rep
        return StepData(
            out[:top],
            out[:ncv],
            out[ncv:top],
            y_ref,
            out[top:],
            hold,
            const_u,
            lo,
            hi,
            self.soft_lo,
            self.soft_hi,
        )

    def response(self, w: np.ndarray) -> np.ndarray:
        """The current and free-response CVs (scaled, ``ncv + Np * ncv``) at ``w``."""
        top = self.ncv + self.ns
        return self._map[:top] @ w + self._m0[:top]

    def cost(self, v: np.ndarray, d: StepData, y: np.ndarray | None = None) -> float:
        """``J(v)``, the plan's true cost, soft-limit penalty included (module docstring).

        ``y``: the predicted scaled CVs ``free + G v`` if the caller has them already.
        """
        y = d.free + self.pred.g.dot(v) if y is None else y
        e = y - d.y_ref
        total = e.dot(self.wy * e) + v.dot(self.wm * v)
        if self.has_wu:
            u = d.hold + self.cum @ v
            total += u @ (self.wu * u) + d.const_u
        if self.soft:
            s = self._violations(y)
            total += self.rho * (s.sum() + SOFT_QUADRATIC * s @ s)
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
        q = d.q
        free = self.instances["free"]
        free.q[:nv] = q
        sol = free.solve()
        if sol.ok and not self.soft and not sol.note:  # (the common case, in short)
            x = sol.x[:nv].copy()
            return StepSolution(
                True, x, "free", sol.solver, sol.certified, sol.iterations, sol.solve_time
            )
        tally = StepSolution()
        tally.add(sol, "free")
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
