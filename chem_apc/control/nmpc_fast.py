"""Nonlinear MPC on the stage-ordered NLP, with a choice of NLP solver and a cached target.

:class:`StagedNonlinearMPC` is :class:`~chem_apc.control.nmpc.NonlinearMPC` (same
estimator, target, fallback, result) on the NLP of :mod:`chem_apc.control.nmpc_nlp`,
solved by a backend of :mod:`chem_apc.control.nlp_backends` (default: real-time iteration,
one Gauss-Newton SQP step per sample, qpOASES), and with a steady-state target that is
solved again only when its inputs move by more than ``target_tolerance`` of their scale.
"""

from __future__ import annotations

import numpy as np

from chem_apc.control.config import MPCSettings
from chem_apc.control.nlp_backends import NLPBackendSettings, build_nlp_backend, nlp_size
from chem_apc.control.nmpc import NonlinearMPC, _Layout, _Problem
from chem_apc.control.nmpc_nlp import build_tracking_nlp
from chem_apc.control.result import DiagnosticLevel, MPCResult, SolveStatus
from chem_apc.estimation.ekf_fused import FusedExtendedKalmanFilter
from chem_apc.estimation.factory import nonlinear_estimator
from chem_apc.optimization.steady_state import SteadyStateResult


def fast_estimator(model, settings):
    """The estimator ``settings.estimator`` names, the EKF as one fused call
    (:class:`~chem_apc.estimation.ekf_fused.FusedExtendedKalmanFilter`)."""
    if settings.estimator == "kalman":
        return FusedExtendedKalmanFilter.from_settings(model, settings)
    return nonlinear_estimator(model, settings)


class TargetCache:
    """Steady-state targets kept while their inputs stay within ``tolerance`` of their
    scale (disturbances, output bias, setpoints; any other input must be equal)."""

    def __init__(self, tolerance: float, size: int = 32) -> None:
        self.tolerance, self.size = float(tolerance), int(size)
        self._entries: list[tuple[np.ndarray, tuple, SteadyStateResult]] = []
        self.solves = self.hits = 0

    def lookup(self, scaled: np.ndarray, exact: tuple) -> SteadyStateResult | None:
        for key, other, result in self._entries:
            if other == exact and np.max(np.abs(key - scaled), initial=0.0) <= self.tolerance:
                self.hits += 1
                return result
        return None

    def store(self, scaled: np.ndarray, exact: tuple, result: SteadyStateResult) -> None:
        self.solves += 1
        if not result.success:
            return
        self._entries.insert(0, (scaled.copy(), exact, result))
        del self._entries[self.size :]

    def clear(self) -> None:
        self._entries.clear()


class StagedNonlinearMPC(NonlinearMPC):
    """See the module docstring.

    Args:
        model, settings, substeps, estimator, target: as for ``NonlinearMPC``.
        solver: the NLP backend and its options (default: ``rti`` with qpOASES).
        target_tolerance: largest change of a target input, as a fraction of its scale,
            that keeps the previous target (0: solve every step).
    """

    DEFAULT_TARGET_TOLERANCE = 3e-3
    """Default ``target_tolerance`` (benchmarks/bench_nmpc.py: within 0.01 % of the
    closed-loop cost of a target solved every step on the chapter CSTR)."""

    def __init__(
        self,
        model,
        settings: MPCSettings,
        *,
        substeps: int = 2,
        solver: NLPBackendSettings | None = None,
        target_tolerance: float = DEFAULT_TARGET_TOLERANCE,
        estimator=None,
        target=None,
    ) -> None:
        self.solver_settings = solver or NLPBackendSettings(
            "rti", "hpipm", max_iterations=min(50, int(settings.max_iterations))
        )
        self.target_cache = TargetCache(target_tolerance)
        self._bounds_cache: tuple | None = None
        if estimator is None:
            estimator = fast_estimator(model, settings)
        super().__init__(model, settings, substeps=substeps, estimator=estimator, target=target)
        d_scale = np.array([v.scale for v in model.disturbances])
        y_scale = np.array([v.scale for v in model.outputs])
        self._key_scale = np.concatenate([d_scale, y_scale, self.sy])

    # ------------------------------------------------------------------ build
    def _build(self) -> _Problem:
        t = build_tracking_nlp(
            self.model,
            self.settings.sample_time,
            (self.np_, self.nc),
            self.cv_index,
            self.soft_states,
            self.substeps,
        )
        self.nlp = t
        self.nlp_size = nlp_size(t.nlp, t.equalities)
        self.backend = build_nlp_backend(
            "nmpc", {**t.nlp, "residual": t.residual, "equality": t.equality}, self.solver_settings
        )
        return _Problem(
            getattr(self.backend, "solver", None), t.w, t.g, _Layout(t.p_names), t.outputs
        )

    @property
    def solver(self):
        return self.backend

    def _apply_settings(self, settings: MPCSettings) -> None:
        super()._apply_settings(settings)
        self._bounds_cache = None
        self.target_cache.clear()

    # ------------------------------------------------------------------ bounds
    def _static_bounds(self) -> tuple[np.ndarray, ...]:
        s, w, g, N, nc = self.settings, self.problem.w, self.problem.g, self.np_, self.nc
        lbx, ubx = np.full(w.size, -np.inf), np.full(w.size, np.inf)
        ulo = (np.asarray(s.mv_lower) - self.u_nom) / self.su
        uhi = (np.asarray(s.mv_upper) - self.u_nom) / self.su
        rows = w.rows("u", slice(1, None))
        lbx[rows], ubx[rows] = np.tile(ulo, N), np.tile(uhi, N)
        r = np.asarray(s.mv_rate_limits, float) / self.su
        du_hi = np.concatenate([np.tile(r, nc), np.zeros(self.model.nu * (N - nc))])
        lbx[w.rows("du")], ubx[w.rows("du")] = -du_hi, du_hi
        lbx[w.rows("s")], lbx[w.rows("sigma")] = 0.0, 0.0
        lbg, ubg = np.full(g.size, -np.inf), np.full(g.size, np.inf)
        lbg[g.rows("dyn")] = ubg[g.rows("dyn")] = 0.0
        cv_lo, cv_hi = np.maximum(s.cv_lower, self.y_lo), np.minimum(s.cv_upper, self.y_hi)
        lbg[g.rows("cv_lo")] = np.tile(cv_lo / self.sy, N)
        ubg[g.rows("cv_hi")] = np.tile(cv_hi / self.sy, N)
        soft = self.soft_states
        if soft:
            lbg[g.rows("x_lo")] = np.tile((self.x_lo - self.x_nom)[soft] / self.sx[soft], N)
            ubg[g.rows("x_hi")] = np.tile((self.x_hi - self.x_nom)[soft] / self.sx[soft], N)
        return lbx, ubx, lbg, ubg

    def _bounds(self, u_prev: np.ndarray | None = None) -> tuple[np.ndarray, ...]:
        """Bounds of this step: the settings' (cached) with stage 0 fixed to the estimate
        and ``u_prev``."""
        if self._bounds_cache is None:
            self._bounds_cache = self._static_bounds()
        lbx, ubx, lbg, ubg = (a.copy() for a in self._bounds_cache)
        z0 = self._stage0(u_prev if u_prev is not None else self._u_last)
        rows = np.concatenate([self.problem.w.rows(n, slice(0, 1)) for n in ("x", "u", "s")])
        lbx[rows] = ubx[rows] = z0
        return lbx, ubx, lbg, ubg

    def _stage0(self, u_prev: np.ndarray) -> np.ndarray:
        zx = (self.estimator.x_hat - self.x_nom) / self.sx
        zu = (np.asarray(u_prev, float) - self.u_nom) / self.su
        return np.concatenate([zx, zu, np.zeros(self.problem.w.index["s"].shape[0])])

    # ------------------------------------------------------------------ warm start
    def _cold_start(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = self.problem.w
        w0 = np.zeros(w.size)
        z0 = self._stage0(u_prev)
        for k in range(self.np_ + 1):
            w0[np.concatenate([w.index[n][:, k] for n in ("x", "u", "s")])] = z0
        return w0, np.zeros(w.size), np.zeros(self.problem.g.size)

    def _plan(self, wopt: np.ndarray) -> np.ndarray:
        zu = self.problem.w.get(wopt, "u")[:, 1 : self.nc + 1]
        return (self.u_nom[:, None] + self.su[:, None] * zu).T

    # ------------------------------------------------------------------ target
    def _target(self, sp: np.ndarray, u_prev: np.ndarray) -> SteadyStateResult:
        s, est = self.settings, self.estimator
        key = np.concatenate([est.disturbances(), est.output_bias(), sp]) / self._key_scale
        exact = (id(s),)
        cached = self.target_cache.lookup(key, exact)
        if cached is not None:
            return cached
        result = super()._target(sp, u_prev)
        self.target_cache.store(key, exact, result)
        return result

    # ------------------------------------------------------------------ solve
    def _solve(self, targets: dict, u_prev: np.ndarray) -> MPCResult:
        lbx, ubx, lbg, ubg = self._bounds(u_prev)
        cold = self._warm is None
        warm = self._cold_start(u_prev) if cold else self._shift_warm(*self._warm)
        self._warm = warm
        w0 = np.clip(warm[0], lbx, ubx)
        p = self._parameters(targets, u_prev)
        self.last_problem = (p, lbx, ubx, lbg, ubg)
        sol = self.backend.solve(w0, warm[1], warm[2], p, lbx, ubx, lbg, ubg, cold=cold)
        if not sol.success:
            return self._fallback(
                f"{self.backend.name}: {sol.status}",
                sol.status,
                u_prev,
                targets,
                sol.solve_time_s,
                sol.iterations,
            )
        self._warm = (sol.x, sol.lam_x, sol.lam_g)
        return self._staged_success(sol, p, targets, u_prev)

    def _staged_success(self, sol, p, targets, u_prev) -> MPCResult:
        s = self.settings
        plan = np.clip(self._plan(sol.x), s.mv_lower, s.mv_upper)
        self.policy.accept(plan)
        u = plan[0].copy()
        self._u_last = u
        y_pred = np.asarray(self.problem.outputs(sol.x, p), float)
        slacks = self.problem.w.get(sol.x, "s")
        now = targets["now"]
        level, message = DiagnosticLevel.OK, "optimal"
        if not now.reachable:
            level = DiagnosticLevel.WARN
            message = (
                "optimal; setpoint not reachable within the MV limits, tracking the best "
                "reachable steady state"
                if now.success
                else f"optimal; {now.message}, tracking the raw setpoint"
            )
        return MPCResult(
            SolveStatus.OPTIMAL,
            u,
            level,
            message,
            sol.status,
            plan,
            y_pred,
            sol.objective,
            sol.iterations,
            sol.solve_time_s,
            self.estimator.x_hat,
            self.estimator.p_hat,
            targets["yref"][:, 0].copy(),
            targets["uref"][:, 0].copy(),
            bool(now.reachable),
            self._active(u, u_prev, y_pred),
            float(np.max(slacks, initial=0.0)),
            self.policy.failures,
        )
