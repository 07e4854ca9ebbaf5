"""Nonlinear MPC on CasADi, behind an EKF: the controller sees measurements only.

Each :meth:`NonlinearMPC.step` runs

1. the estimator (EKF on the model augmented with random-walk disturbances, one CasADi
   call per sample) with the move applied over the last interval and the new measurement;
   the measured disturbances (``settings.measured_disturbances``, feedforward) are its
   known inputs: the values of the previous sample over the interval, this sample's at
   the measurement;
2. the steady-state target (:class:`chem_apc.optimization.SteadyStateTarget`): the
   reachable steady state closest to the setpoint for the estimated and measured
   disturbances, solved again only when its inputs (every model disturbance, measured
   ones included, output bias, setpoints, MV references) move by more than
   ``target_tolerance`` of their scale, by SQP from the
   previous target (:mod:`chem_apc.control.nmpc_target`; IPOPT where SQP does not
   converge);
3. the dynamic NLP of :mod:`chem_apc.control.nmpc_nlp` (multiple shooting over ``Np`` RK4
   intervals of ``integrator_substeps`` steps, in stage order, all variables scaled),
   solved by the backend ``nlp_solver`` names (:mod:`chem_apc.control.nlp_backends`):
   by default one Gauss-Newton SQP step per sample with the states condensed out and the
   dense QP solved by DAQP (``rti_condensed``, :mod:`chem_apc.control.rti_condensed`;
   real-time iteration), or the sparse QP by HPIPM (``rti``), or the full NLP to
   convergence (``ipopt``, ``fatrop``, ``sqp``). A real-time iteration is globalised
   (:mod:`chem_apc.control.nmpc_globalise`): a cold start, a restart after a failure, a
   step whose setpoints, MV targets, measured disturbances or limits moved, or whose KKT
   residual after the real-time iteration (the shooting gaps against
   ``rti_residual_tolerance``; by default also the dual residual against
   ``rti_dual_tolerance``) is too large is solved to convergence by IPOPT, and the
   real-time iterations go on from its solution.

The prediction holds this sample's measured disturbances constant over the horizon (the
NLP's ``d`` parameter), so a measured step moves the target and the plan at once.

The NLP and the solver are built once. The estimate, disturbances, targets, previous move
and weights are parameters; MV limits, rates and soft limits are bound vectors. So
:meth:`update_settings` never rebuilds, and each solve is warm-started from the shifted
previous solution (primal and dual; after a failed solve, from holding the last move).

Soft limits: each CV is kept within ``cv_lower``/``cv_upper`` intersected with the output's
physical range; each state that is not itself a CV within its physical range. A violation
costs ``soft_limit_weight`` per unit of violation/scale, so a feasible plan always exists
and, above a finite weight, the limit is met whenever it can be. ``MPCResult.soft_violation``
is the largest slack over the horizon, as a fraction of the variable's scale.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from chem_apc.casadi_buffer import BufferedFunction, dense
from chem_apc.control.config import MPCSettings
from chem_apc.control.mpc_base import PredictiveController
from chem_apc.control.nlp_backends import (
    NLPBackendSettings,
    NLPSolution,
    build_nlp_backend,
    nlp_size,
)
from chem_apc.control.nmpc_globalise import Globaliser
from chem_apc.control.nmpc_nlp import StageLayout, build_tracking_nlp
from chem_apc.control.nmpc_target import SQPSteadyStateTarget, TargetCache
from chem_apc.control.result import DiagnosticLevel, FallbackPolicy, MPCResult, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.estimation.ekf import Estimator
from chem_apc.estimation.factory import nonlinear_estimator
from chem_apc.models.base import ProcessModel
from chem_apc.optimization.steady_state import SteadyStateResult, SteadyStateTarget

ACTIVE_TOL = 1e-5
"""Distance to a limit, as a fraction of the variable's scale, counted as active."""


class _Blocks:
    """Named blocks (rows x cols, column-major) of the flat parameter vector."""

    def __init__(self, blocks: list[tuple[str, int, int]]) -> None:
        self.blocks, self.slices, start = blocks, {}, 0
        for name, rows, cols in blocks:
            self.slices[name] = slice(start, start + rows * cols)
            start += rows * cols
        self.size = start


@dataclass
class _Problem:
    """The NLP's solver and what is needed to fill it."""

    solver: object
    w: StageLayout
    g: StageLayout
    p: _Blocks
    outputs: object


def nonlinear_parts(
    model: ProcessModel, settings: MPCSettings
) -> tuple[Estimator, SteadyStateTarget]:
    """The estimator (EKF, bias or measured states) and the steady-state target (SQP from
    the previous target, IPOPT where that does not converge) of a :class:`NonlinearMPC`."""
    return nonlinear_estimator(model, settings), SQPSteadyStateTarget(
        model, np.asarray(settings.cv_index, int)
    )


def backend_settings(settings: MPCSettings, ipopt_options: dict | None = None):
    """The :class:`NLPBackendSettings` of ``settings`` (``nlp_solver``, ``qp_solver``,
    ``nlp_solver_options``, ``compile``, ``max_iterations``; the cold start of ``rti`` and
    ``rti_condensed`` is capped at 50 steps)."""
    name = settings.nlp_solver
    options = dict(settings.nlp_solver_options)
    if ipopt_options and name == "ipopt":
        options.update(ipopt_options)
    limit = int(settings.max_iterations)
    return NLPBackendSettings(
        name,
        settings.qp_solver,
        min(limit, 50) if name in ("rti", "rti_condensed") else limit,
        compile=bool(settings.compile),
        options=options,
        qp_max_iterations=int(settings.qp_max_iterations),
    )


class NonlinearMPC(PredictiveController):
    """Nonlinear MPC with an EKF and a steady-state target (see the module docstring).

    Args:
        model: the process model (continuous or discrete).
        settings: resolved settings (:func:`chem_apc.control.config.resolve_settings`).
        substeps: RK4 steps per control interval in the prediction; default the settings'
            ``integrator_substeps`` (2 keeps the CSTR's one-interval error below 2e-4 K).
        ipopt_options: IPOPT options (``nlp_solver: ipopt``) over ``nlp_solver_options``.
        solver: the NLP backend; default from the settings (:func:`backend_settings`).
        estimator, target: injected (:func:`nonlinear_parts` builds both from the
            settings; left out, they are built that way here).

    Raises:
        ConfigError: if the settings do not fit the model, or name an unknown solver.
        SolverError: if the NLP cannot be built.
    """

    def __init__(
        self,
        model: ProcessModel,
        settings: MPCSettings,
        *,
        substeps: int | None = None,
        ipopt_options: dict | None = None,
        solver: NLPBackendSettings | None = None,
        estimator: Estimator | None = None,
        target: SteadyStateTarget | None = None,
    ) -> None:
        super().__init__(model, settings)
        self.substeps = int(settings.integrator_substeps if substeps is None else substeps)
        self.solver_settings = solver or backend_settings(settings, ipopt_options)
        self._check(settings)
        self.np_, self.nc = settings.prediction_horizon, settings.control_horizon
        self.cv_index = np.asarray(settings.cv_index, int)
        self.ncv = len(self.cv_index)
        self.x_nom, self.u_nom = model.nominal_state(), model.nominal_input()
        self.sx = np.array([v.scale for v in model.states])
        self.su = np.array([v.scale for v in model.inputs])
        self.sy = np.array([model.outputs[i].scale for i in self.cv_index])
        self.x_lo, self.x_hi = model.bounds("states")
        self.y_lo, self.y_hi = (b[self.cv_index] for b in model.bounds("outputs"))
        # physical state bounds are soft limits too, unless the state is itself a CV
        self.soft_states = [
            i
            for i, v in enumerate(model.states)
            if v.name not in settings.cv_names and np.isfinite([v.lower, v.upper]).any()
        ]
        if estimator is None or target is None:
            built = nonlinear_parts(model, settings)
            estimator, target = estimator or built[0], target or built[1]
        self.estimator, self.target = estimator, target
        self.target_cache = TargetCache(settings.target_tolerance)
        self._key_scale = np.concatenate(
            [
                [v.scale for v in model.disturbances],
                [v.scale for v in model.outputs],
                self.sy,
                self.su,
            ]
        )
        self._bounds_cache: tuple | None = None
        self._limits_cache: tuple | None = None
        self._repeated: dict | None = None  # the last targets of a step without preview
        self._limit_names = [  # in the order of _active's flags
            *(f"{n}:{k}" for n in model.input_names for k in ("lower", "upper", "rate")),
            *(f"{n}:{k}" for n in settings.cv_names for k in ("lower", "upper")),
        ]
        self.problem = self._build()
        self.globaliser = Globaliser(
            self.nlp.nlp,
            self.nlp.equality,
            self.solver_settings.name,
            settings.rti_globalisation,
            settings.rti_residual_tolerance,
            settings.target_tolerance,
            np.concatenate(
                [self.sy, self.su, [model.disturbances[i].scale for i in self._dm_index]]
            ),
            settings.max_iterations,
            settings.rti_residual,
            settings.rti_dual_tolerance,
            self.problem.solver,
            # the first move: its MV limits (u_1's bounds) and rate limits (du_0's)
            np.concatenate(
                [self.problem.w.rows("u", slice(1, 2)), self.problem.w.rows("du", slice(0, 1))]
            ),
        )
        self._failed_before = False
        self.policy = FallbackPolicy(
            settings.mv_lower, settings.mv_upper, settings.max_consecutive_failures
        )
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._u_last = np.clip(self.u_nom, settings.mv_lower, settings.mv_upper)
        self._u_ref = self.u_nom.copy()

    @property
    def solver(self):
        """The NLP backend (built once); its ``name`` says which."""
        return self.problem.solver

    # ------------------------------------------------------------------ build
    def _check(self, s: MPCSettings) -> None:
        m = self.model
        per_mv = ("mv_lower", "mv_upper", "mv_rate_limits", "move_weights", "mv_weights")
        per_cv = ("cv_weights", "setpoints", "cv_lower", "cv_upper")
        sizes = {**{k: m.nu for k in per_mv}, **{k: len(s.cv_index) for k in per_cv}}
        for key, n in sizes.items():
            arr = getattr(s, key)
            if np.asarray(arr).size != n:
                raise ConfigError(
                    f"'{key}' has {np.asarray(arr).size} values, the model needs "
                    f"{n}; resolve the settings against model '{m.name}'"
                )

    def _build(self) -> _Problem:
        t = build_tracking_nlp(
            self.model,
            self.settings.sample_time,
            (self.np_, self.nc),
            self.cv_index,
            self.soft_states,
            self.substeps,
        )
        self.nlp, self.nlp_size = t, nlp_size(t.nlp, t.equalities)
        backend = build_nlp_backend(
            "nmpc", {**t.nlp, "residual": t.residual, "equality": t.equality}, self.solver_settings
        )
        self._stage0_rows = np.concatenate([t.w.rows(n, slice(0, 1)) for n in ("x", "u", "s")])
        self._outputs = BufferedFunction(t.outputs) if dense(t.outputs) else None
        blocks = _Blocks(t.p_names)
        self._p_slices = [(name, blocks.slices[name]) for name, _, _ in blocks.blocks]
        return _Problem(backend, t.w, t.g, blocks, t.outputs)

    # ------------------------------------------------------------------ settings
    def _apply_settings(self, settings: MPCSettings) -> None:
        """New tunables (weights, MV limits, rates, soft limits, target tolerance) into the
        bound vectors and parameters of the next solve; the NLP is never rebuilt."""
        before, self.settings = self.settings, settings
        self.policy.u_lower = np.asarray(settings.mv_lower, float)
        self.policy.u_upper = np.asarray(settings.mv_upper, float)
        self.policy.max_consecutive_failures = int(settings.max_consecutive_failures)
        self.target_cache.tolerance = float(settings.target_tolerance)
        self.target_cache.clear()
        self.globaliser.retune(
            settings.rti_residual_tolerance,
            settings.target_tolerance,
            changed=_problem_changed(before, settings),
            dual_tolerance=settings.rti_dual_tolerance,
        )
        self._bounds_cache = self._limits_cache = self._repeated = None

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
        lbx[w.rows("du")], ubx[w.rows("du")] = -du_hi, du_hi  # held after Nc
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

    def _bounds(self, u_prev: np.ndarray) -> tuple[np.ndarray, ...]:
        """This step's bounds: the settings' (kept until they change), stage 0 fixed to
        the estimate and ``u_prev``."""
        if self._bounds_cache is None:
            self._bounds_cache = self._static_bounds()
        lbx, ubx, lbg, ubg = (a.copy() for a in self._bounds_cache)
        lbx[self._stage0_rows] = ubx[self._stage0_rows] = self._stage0(u_prev)
        return lbx, ubx, lbg, ubg

    def _stage0(self, u_prev: np.ndarray) -> np.ndarray:
        zx = (self.estimator.x_hat - self.x_nom) / self.sx
        zu = (np.asarray(u_prev, float) - self.u_nom) / self.su
        return np.concatenate([zx, zu, np.zeros(self.problem.w.index["s"].shape[0])])

    # ------------------------------------------------------------------ hooks of the base
    def _initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """The estimate starts from ``y`` (unmeasured states nominal) and is corrected by it
        once; the NLP's initial guess holds ``u``."""
        if self._dm_index.size:  # feedforward: the estimator's known inputs
            self.estimator.initialize(y, u, d=self.disturbance_vector())
        else:  # (an injected estimator without feedforward need not accept d)
            self.estimator.initialize(y, u)
        self.estimator.update(y, u)
        self._u_last = u.copy()
        self._warm = None
        self.policy.accept(np.tile(self._u_last, (self.nc, 1)))

    def _estimate(self, y: np.ndarray, u_prev: np.ndarray, fresh: bool, finite: bool) -> None:
        if not self._dm_index.size:
            if fresh:  # non-finite entries of y are skipped by the update
                self.estimator.step(y, u_prev)
            return
        d = self.disturbance_vector()  # this sample's measured values, the rest nominal
        if fresh:
            self.estimator.step(y, u_prev, d)
        else:  # same sample: no new estimate, but the measured values in force now
            self.estimator.set_known_disturbances(d)

    def _solve_step(self, sp, u_prev, trajectory, mv_targets) -> MPCResult:
        # the target's stated reference: the MV targets where given, else the nominal input
        if mv_targets is self._no_mv_targets:
            self._u_ref = self.u_nom
        else:
            self._u_ref = np.where(np.isfinite(mv_targets), mv_targets, self.u_nom)
        est = self.estimator  # this step's estimate, read once
        self._d_now, self._bias_now = est.disturbances(), est.output_bias()
        t0 = time.perf_counter()  # (inline: a context manager costs microseconds)
        targets = self._targets(sp, trajectory, u_prev)
        t1 = time.perf_counter()
        self._timing.target += t1 - t0
        self._sp_now = sp
        try:
            return self._solve(targets, u_prev)
        finally:
            self._timing.optimisation += time.perf_counter() - t1

    def _not_solved(self, u_hold: np.ndarray, message: str) -> MPCResult:
        if self._warm is not None:
            self._warm = tuple(self._shift_warm(*self._warm))
        u = np.asarray(u_hold, float).copy()
        self._u_last = u.copy()
        return MPCResult(
            SolveStatus.NOT_SOLVED,
            u,
            DiagnosticLevel.WARN,
            message,
            x_hat=self.estimator.x_hat,
            d_hat=self.estimator.p_hat,
            consecutive_failures=self.policy.failures,
        )

    # ------------------------------------------------------------------ targets
    def _target(self, sp: np.ndarray, u_prev: np.ndarray) -> SteadyStateResult:
        """The target for setpoints ``sp``: the kept one while its inputs stay within the
        tolerance, else solved again."""
        s, est = self.settings, self.estimator
        key = np.concatenate([self._d_now, self._bias_now, sp, self._u_ref]) / self._key_scale
        cached = self.target_cache.lookup(key, (id(s),))
        if cached is not None:
            return cached
        cold = not self.target.has_guess
        result = self.target.solve(
            self._d_now,
            sp,
            s.cv_weights,
            s.mv_lower,
            s.mv_upper,
            y_bias=self._bias_now,
            u_ref=self._u_ref,
            cv_lower=s.cv_lower,
            cv_upper=s.cv_upper,
            soft_limit_weight=s.soft_limit_weight,
            x_guess=est.x_hat if cold else None,
            u_guess=u_prev if cold else None,
        )
        self.target_cache.store(key, (id(s),), result)
        return result

    def _targets(self, sp: np.ndarray, trajectory, u_prev: np.ndarray) -> dict:
        """Targets now and per prediction step: the steady state nearest each setpoint."""
        now = self._target(sp, u_prev)
        rows = None
        if self.settings.setpoint_preview and trajectory is not None:
            traj = np.asarray(trajectory, float)
            if traj.size and traj.size % self.ncv == 0 and np.all(np.isfinite(traj)):
                traj = traj.reshape(-1, self.ncv)  # rows beyond the last repeat it
                rows = [traj[min(k, len(traj) - 1)] for k in range(self.np_)]
        if rows is None:  # one setpoint over the horizon: one target, repeated
            kept = self._repeated
            if kept is not None and kept["now"] is now:  # (read-only downstream)
                return kept
            y_t, u_t = self._usable(now, sp, u_prev)
            out = {
                "now": now,
                "yref": np.repeat(np.asarray(y_t, float)[:, None], self.np_, axis=1),
                "uref": np.repeat(np.asarray(u_t, float)[:, None], self.np_, axis=1),
            }
            self._repeated = out if now.success else None  # else it holds sp and u_prev
            return out
        cache = {tuple(sp): now}
        for row in rows:
            if tuple(row) not in cache:
                cache[tuple(row)] = self._target(row, u_prev)
        per_step = [self._usable(cache[tuple(r)], r, u_prev) for r in rows]
        return {
            "now": now,
            "yref": np.array([t[0] for t in per_step]).T,
            "uref": np.array([t[1] for t in per_step]).T,
        }

    def _usable(self, t: SteadyStateResult, sp: np.ndarray, u_prev: np.ndarray):
        """(y, u) to track: the target if it solved, else the raw setpoint and ``u_prev``."""
        if t.success:
            return t.y_cv, t.u
        return sp, u_prev

    # ------------------------------------------------------------------ the NLP
    def _parameters(self, targets: dict, u_prev: np.ndarray) -> np.ndarray:
        s, est, p = self.settings, self.estimator, self.problem.p
        values = {
            "x0": est.x_hat,
            "d": self._d_now,
            "bias": self._bias_now,
            "u_prev": u_prev,
            "yref": targets["yref"],
            "uref": targets["uref"],
            "wcv": s.cv_weights,
            "wdu": s.move_weights,
            "wu": s.mv_weights,
            "rho": [s.soft_limit_weight],
        }
        out = np.empty(p.size)
        for name, rows in self._p_slices:
            out[rows] = np.ravel(values[name], order="F")
        return out

    def _cold_start(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Every stage at the estimate, holding ``u_prev``; zero multipliers."""
        w = self.problem.w
        w0 = np.zeros(w.size)
        z0 = self._stage0(u_prev)
        for k in range(self.np_ + 1):
            w0[np.concatenate([w.index[n][:, k] for n in ("x", "u", "s")])] = z0
        return w0, np.zeros(w.size), np.zeros(self.problem.g.size)

    def _shift_warm(self, w0, lam_x, lam_g):
        return self.problem.w.shift(w0), self.problem.w.shift(lam_x), self.problem.g.shift(lam_g)

    def _solve(self, targets: dict, u_prev: np.ndarray) -> MPCResult:
        bounds = self._bounds(u_prev)
        cold = self._warm is None
        warm = self._cold_start(u_prev) if cold else self._shift_warm(*self._warm)
        self._warm = warm
        w0 = np.clip(warm[0], bounds[0], bounds[1])
        p = self._parameters(targets, u_prev)
        self.last_problem = (p, *bounds)
        key = np.concatenate([self._sp_now, self._u_ref, self._dm])
        why = self.globaliser.reason(cold, self._failed_before, key)
        sol = self._solve_nlp(why, cold, w0, warm, p, bounds)
        self._failed_before = not sol.success
        if not sol.success:
            reason = f"{self.problem.solver.name}: {sol.status}"
            return self._fallback(
                reason, sol.status, u_prev, targets, sol.solve_time_s, sol.iterations
            )
        self._warm = (sol.x, sol.lam_x, sol.lam_g)
        return self._success(sol, p, targets, u_prev)

    def _solve_nlp(self, why: str, cold: bool, w0, warm, p, bounds) -> NLPSolution:
        """The backend's solve, globalised where :class:`Globaliser` says (``why``: the
        reason found before the solve); the time and iterations of every solve counted."""
        g, backend = self.globaliser, self.problem.solver
        if why:
            sol = g.solve(why, w0, warm[1], warm[2], p, bounds)
            if sol.success:
                return sol
            first = sol  # IPOPT failed: the backend's own (cold) iterations
            sol = backend.solve(w0, warm[1], warm[2], p, *bounds, cold=True)
            return _added(sol, first)
        sol = backend.solve(w0, warm[1], warm[2], p, *bounds, cold=cold)
        if not g.enabled:
            return sol
        why = g.residual_reason(sol, p, bounds, backend) if sol.success else "restart"
        if not why:
            return sol
        start = sol.x if sol.success else w0  # (after a failed RTI, from the warm start)
        redo = g.solve(why, start, warm[1], warm[2], p, bounds)
        if redo.success or not sol.success:
            return _added(redo, sol)
        return _added(sol, redo)  # IPOPT failed but the RTI step is a valid QP step

    def _plan(self, wopt: np.ndarray) -> np.ndarray:
        """The ``Nc`` moves of a solution [input units], one row per interval."""
        zu = self.problem.w.get(wopt, "u")[:, 1 : self.nc + 1]
        return (self.u_nom[:, None] + self.su[:, None] * zu).T

    def _predicted(self, wopt: np.ndarray, p: np.ndarray) -> np.ndarray:
        """The plan's CVs, rows k = 0..Np [output units] (a new array)."""
        if self._outputs is None:
            return np.asarray(self.problem.outputs(wopt, p), float)
        flat = self._outputs(wopt, p)[0]
        return flat.reshape(self.np_ + 1, self.ncv, order="F").copy()

    def _limits(self) -> tuple[np.ndarray, ...]:
        """The settings' MV limits and, for :meth:`_active`, the thresholds at which a
        limit counts as active (``ACTIVE_TOL`` of the scale inside it); kept until the
        settings change."""
        if self._limits_cache is None:
            s = self.settings
            lo, hi = np.asarray(s.mv_lower, float), np.asarray(s.mv_upper, float)
            tu, ty = ACTIVE_TOL * self.su, ACTIVE_TOL * self.sy
            self._limits_cache = (
                lo,
                hi,
                lo + tu,
                hi - tu,
                np.asarray(s.mv_rate_limits, float) - tu,
                np.asarray(s.cv_lower, float) + ty,
                np.asarray(s.cv_upper, float) - ty,
            )
        return self._limits_cache

    def _success(self, sol, p, targets, u_prev) -> MPCResult:
        lo, hi = self._limits()[:2]
        plan = np.clip(self._plan(sol.x), lo, hi)
        self.policy.accept(plan)
        u = plan[0].copy()
        self._u_last = u
        y_pred = self._predicted(sol.x, p)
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

    def _fallback(self, reason, status, u_prev, targets, elapsed, iterations) -> MPCResult:
        u, state, level, message = self.policy.fallback(u_prev, reason)
        self._u_last = u
        self._warm = None  # the guess may be what failed: start the next solve afresh
        now = targets["now"]
        return MPCResult(
            state,
            u,
            level,
            message,
            status,
            iterations=iterations,
            solve_time_s=elapsed,
            x_hat=self.estimator.x_hat,
            d_hat=self.estimator.p_hat,
            y_target=targets["yref"][:, 0].copy(),
            u_target=targets["uref"][:, 0].copy(),
            target_reachable=bool(now.reachable),
            consecutive_failures=self.policy.failures,
        )

    def _active(self, u: np.ndarray, u_prev: np.ndarray, y_pred: np.ndarray) -> list[str]:
        """Names of the limits active at the first move, and CV limits active in the plan."""
        _, _, u_lo, u_hi, rate, y_lo, y_hi = self._limits()
        plan = y_pred[1:]
        mv = np.empty((len(u), 3), bool)  # per MV: lower, upper, rate
        mv[:, 0], mv[:, 1] = u <= u_lo, u >= u_hi
        mv[:, 2] = np.abs(u - u_prev) >= rate
        cv = np.empty((plan.shape[1], 2), bool)  # per CV: lower, upper, anywhere in the plan
        cv[:, 0], cv[:, 1] = plan.min(axis=0) <= y_lo, plan.max(axis=0) >= y_hi
        if not (mv.any() or cv.any()):
            return []
        names = self._limit_names
        return [names[i] for i in np.flatnonzero(np.concatenate([mv.ravel(), cv.ravel()]))]


def _added(sol: NLPSolution, other: NLPSolution) -> NLPSolution:
    """``sol`` with the time and iterations of ``other`` (solved before it) added."""
    sol.solve_time_s += other.solve_time_s
    sol.iterations += other.iterations
    return sol


_PROBLEM_SETTINGS = (
    "mv_lower",
    "mv_upper",
    "mv_rate_limits",
    "cv_lower",
    "cv_upper",
    "cv_weights",
    "move_weights",
    "mv_weights",
    "soft_limit_weight",
)
"""The tunables that change the NLP's bounds or weights."""


def _problem_changed(before: MPCSettings, after: MPCSettings) -> bool:
    """Whether a limit or a weight differs between ``before`` and ``after``."""
    return any(
        not np.array_equal(np.asarray(getattr(before, k)), np.asarray(getattr(after, k)))
        for k in _PROBLEM_SETTINGS
    )
