"""Offset-free linear MPC on OSQP.

The controller works in scaled deviation variables of a discrete-time linear model --
the model itself for a :class:`~chem_apc.models.base.LinearStateSpaceModel`, else the
zero-order-hold linearisation of the model at an operating point -- augmented with
random-walk disturbances (see :mod:`chem_apc.estimation.kalman`). Inputs and outputs are
in absolute model units at the API.

Each step: estimator update -> steady-state target (:mod:`chem_apc.control.targets`) ->
QP -> result. The problem, every CV and MV divided by its scale::

    min  sum_k=1..Np |y_k - y_t,k|^2_Wy + sum_j=0..Nc-1 |u_j - u_j-1|^2_Wdu
         + sum_k=0..Np-1 |u_k - u_t,k|^2_Wu + rho * sum s + 0.1 rho * |s|^2
    s.t. x_k+1 = A x_k + B u_k + Bd p + c,  y_k = C x_k + D u_k-1 + Dd p   (p: estimate)
         u_lo <= u_j <= u_hi,  |u_j - u_j-1| <= du_max, u_-1 = u_prev        (hard)
         y_lo - s_k <= y_k <= y_hi + s_k,  s_k >= 0                          (soft)
         u_k = u_Nc-1 for k >= Nc                                           (blocking)

The QP is built once, at construction, in :mod:`chem_apc.control.qp`
(:class:`~chem_apc.control.qp.MoveQP`), and updated in place (``q``, ``l``, ``u`` each
step; the values of ``P`` when weights change). Its variables are the scaled moves
(states eliminated); it is solved in up to three stages: without the soft limits (the
answer when its plan meets them), with the soft limits as hard rows (the answer when
feasible and no multiplier exceeds ``rho``), and with slacks (the exact penalty itself).
Each stage runs OSQP first (polished, warm-started, cost normalised) and accepts its
solution only when the KKT conditions hold to 1e-8; otherwise DAQP, a dual active-set
solver, solves the same QP exactly. The step's targets come from
:class:`~chem_apc.control.targets.StepTargets` (reused while their inputs stay). This
module holds the controller: the estimator, the step, projection and the result.

Measured on the column: OSQP needs 25-75 ADMM iterations without binding soft limits.
With binding soft limits and ``soft_limit_weight`` far above the CV weights the slack
problem is nearly a linear program, slow for ADMM; stage 2 settles most steps where a
limit binds but can be met, and OSQP's budget in stages 2 and 3 is 200 iterations
(``qp.SOFT_STAGE_ADMM_ITERATIONS``) before DAQP takes over. ``objective`` in the result
is the applied plan's true cost: constant terms and the soft-limit penalty of its
predicted violations included.

``y_t, u_t`` come from the target calculation (setpoint per step when
``setpoint_preview`` is on and a trajectory is given, else the current setpoint); after
``Nc`` the held input's MV-target term is against the mean of the steps' targets plus a
constant (the spread of those targets), which :meth:`~chem_apc.control.qp.MoveQP.cost`
includes. The L1 term is an exact penalty: a soft limit is violated only if no plan within
the hard limits meets it (for ``rho`` above the constraint's multiplier; stage 2 checks
this).

Solver outcomes: a certified optimum (OSQP or DAQP) is applied with level OK, the
solver and stage in ``solver_status``; an OSQP solution that is not certified while DAQP
also failed is applied with WARN (the applied move is always projected onto the hard MV
limits and rates, so an inaccurate solution can cost optimality, never a hard limit);
anything else, a non-finite solution or an exception in a solver or the target QP goes to
the :class:`~chem_apc.control.result.FallbackPolicy`.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from chem_apc.control.config import MPCSettings
from chem_apc.control.linear_plan import PlanLimits, moves_of
from chem_apc.control.mpc_base import PredictiveController
from chem_apc.control.qp import MoveQP, StepSolution, condense
from chem_apc.control.result import DiagnosticLevel, FallbackPolicy, MPCResult, SolveStatus
from chem_apc.control.targets import SteadyStateTarget, StepTargets, TargetLimits
from chem_apc.errors import ConfigError
from chem_apc.estimation.factory import linear_estimator
from chem_apc.estimation.kalman import LinearEstimator, linear_deviation_model
from chem_apc.models.base import ProcessModel


@dataclass(slots=True)
class _Solved:
    """A solved step: projected plan (Nc x nu), CV prediction (current CVs, then Np
    steps: ``Np + 1 x ncv``, model units), the plan's hard-limit gaps
    (:meth:`~chem_apc.control.linear_plan.PlanLimits.check`; None: no limit is near), its
    true cost and how the QP was solved
    (:class:`~chem_apc.control.qp.MoveQP`)."""

    plan: np.ndarray
    y_pred: np.ndarray
    gaps: np.ndarray | None
    status: str
    objective: float
    iterations: int
    solve_time: float
    certified: bool
    note: str


def linear_parts(
    model: ProcessModel,
    settings: MPCSettings,
    operating_point: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
) -> tuple[LinearEstimator, SteadyStateTarget]:
    """The estimator and steady-state target of a :class:`LinearMPC`, from the settings.

    Both work on the augmented deviation model at ``operating_point`` (default nominal),
    which the estimator carries as ``estimator.aug``.

    Raises:
        ConfigError: for an estimator that cannot work on this model (detectability).
    """
    lin = linear_deviation_model(model, settings.sample_time, operating_point)
    estimator = linear_estimator(model, settings, lin)
    aug, cv = estimator.aug, np.asarray(settings.cv_index, int)
    scales = (
        np.array([v.scale for v in model.states]),
        np.array([v.scale for v in model.inputs]),
        np.array([model.outputs[i].scale for i in cv]),
    )
    limits = target_limits(settings, lin["u0"], lin["y0"][cv])
    return estimator, SteadyStateTarget(aug, cv, *scales, limits, settings.max_iterations)


def target_limits(s: MPCSettings, u0: np.ndarray, ycv0: np.ndarray) -> TargetLimits:
    """The tunable data of the linear target problem, in deviations from ``u0``, ``ycv0``."""
    return TargetLimits(
        s.mv_lower - u0,
        s.mv_upper - u0,
        s.cv_lower - ycv0,
        s.cv_upper - ycv0,
        np.asarray(s.cv_weights, float),
        float(s.soft_limit_weight),
    )


class LinearMPC(PredictiveController):
    """Offset-free linear MPC (OSQP) of ``model``; see the module docstring.

    Args:
        model: the process model.
        settings: resolved settings (:func:`chem_apc.control.config.resolve_settings`).
        operating_point: (x0, u0, d0) of the linearisation; default the nominal point.
        estimator, target: injected (:func:`linear_parts` builds both from the settings;
            left out, they are built that way here). The estimator's ``aug`` must be the
            linearisation at ``operating_point``.

    Raises:
        ConfigError: for an estimator that cannot work on this model (detectability), or
            injected parts that do not fit the model.
    """

    def __init__(
        self,
        model: ProcessModel,
        settings: MPCSettings,
        operating_point: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        *,
        estimator: LinearEstimator | None = None,
        target: SteadyStateTarget | None = None,
    ) -> None:
        super().__init__(model, settings)
        lin = linear_deviation_model(model, settings.sample_time, operating_point)
        self.x0, self.u0, self.d0, self.y0 = lin["x0"], lin["u0"], lin["d0"], lin["y0"]
        if estimator is None or target is None:
            built = linear_parts(model, settings, operating_point)
            estimator, target = estimator or built[0], target or built[1]
        self.estimator, self.target, self.aug = estimator, target, estimator.aug
        if (self.aug.nu, self.aug.ny, self.aug.nx) != (model.nu, model.ny, model.nx):
            raise ConfigError(
                f"the injected estimator's model ({self.aug.nx} states, {self.aug.nu} inputs, "
                f"{self.aug.ny} outputs) does not fit model '{model.name}'"
            )
        if not np.array_equal(self.aug.measured_index, self._dm_index):
            raise ConfigError(
                "the injected estimator's model takes the measured disturbances "
                f"{self.aug.measured_index.tolist()} as known inputs, the settings name "
                f"{self._dm_index.tolist()} ('measured_disturbances'); build both from the "
                "same settings (linear_parts)"
            )
        self.cv = np.asarray(settings.cv_index, int)
        self.ycv0 = self.y0[self.cv]
        self.su = np.array([v.scale for v in model.inputs])
        self.sy = np.array([model.outputs[i].scale for i in self.cv])
        self.np_, self.nc = settings.prediction_horizon, settings.control_horizon
        self.pred = condense(self.aug, self.cv, self.np_, self.nc, self.su, self.sy)
        self.fallback = FallbackPolicy(
            settings.mv_lower, settings.mv_upper, settings.max_consecutive_failures
        )
        self._dm0 = self.d0[self._dm_index]
        self._measured = bool(self._dm_index.size)  # (measured disturbances: known inputs)
        self.qp = MoveQP(
            self.pred,
            self.np_,
            self.nc,
            self.su,
            self.sy,
            self.ycv0,
            settings,
            (self.u0, self._dm0),
        )
        self.qps = self.qp.instances
        self._d0_est = self.d0[self.aug.disturbance_index]
        self._input_model = self.aug.kind == "input"  # (d_hat: model disturbances)
        self.step_targets = StepTargets(self.target, self.ycv0, self.np_)
        self._cache_settings()
        self._zero_u = np.zeros(model.nu)
        self._u_ref = self._zero_u
        self._u_last = self.u0.copy()
        self._last_iterations = 0
        self._reported: tuple = (None, ())  # (target, its y_target, u_target, reachable)

    # ------------------------------------------------------------------ set-up
    def _target_limits(self, s: MPCSettings) -> TargetLimits:
        return target_limits(s, self.u0, self.ycv0)

    def _cache_settings(self) -> None:
        """Arrays derived from the tunable settings."""
        s = self.settings
        self._cv_active = np.asarray(self.modes.cv_active(s.cv_names), bool)
        self.limits = PlanLimits(s, self.model.input_names, self.nc, self.su, self.sy)
        self.step_targets.reset(self._cv_active)

    # ------------------------------------------------------------------ hooks of the base
    def _initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """The estimate reproduces ``y`` and is as close to a steady state at ``u`` as the
        outputs allow; the plan is to hold ``u``."""
        if self._dm_index.size:
            self.estimator.initialize(y - self.y0, u - self.u0, self._dm - self._dm0)
        else:
            self.estimator.initialize(y - self.y0, u - self.u0)
        self.fallback.accept(np.tile(u, (self.nc, 1)))
        self._u_last = u.copy()
        self._reset_warm_start()

    def _apply_settings(self, settings: MPCSettings) -> None:
        """Tunable changes in place (OSQP ``Px`` values, limits, failure count)."""
        self.settings = settings
        self.qp.configure(settings)
        self._cache_settings()
        self.target.update_limits(self._target_limits(settings))
        self.fallback.u_lower = np.asarray(settings.mv_lower, float)
        self.fallback.u_upper = np.asarray(settings.mv_upper, float)
        self.fallback.max_consecutive_failures = int(settings.max_consecutive_failures)

    def _estimate(self, y: np.ndarray, u_prev: np.ndarray, fresh: bool, finite: bool) -> None:
        est = self.estimator
        known = (self._dm - self._dm0,) if self._measured else ()
        if not finite:
            est.predict(u_prev - self.u0, *known)
        elif fresh:
            est.update(y - self.y0, u_prev - self.u0, *known)
        elif known:  # (the sample of initialize(), with this step's disturbances)
            est.dm = known[0]

    def _solve_step(self, r, u_prev, trajectory, mv_targets) -> MPCResult:
        # the target's stated reference: the MV targets where given, else the nominal input
        if mv_targets is self._no_mv_targets:
            self._u_ref = self._zero_u
        else:
            self._u_ref = np.where(np.isfinite(mv_targets), mv_targets - self.u0, 0.0)
        return self._solve(r, self._reference_rows(trajectory), u_prev)

    # ------------------------------------------------------------------ the step
    def _reset_warm_start(self) -> None:
        self.qp.reset_warm_start()

    def _reference_rows(self, traj) -> np.ndarray | None:
        """The previewed trajectory when preview is on and one is given, else None."""
        if not (self.settings.setpoint_preview and traj is not None):
            return None
        rows = np.asarray(traj, float)
        if rows.shape != (self.np_, len(self.cv)):
            raise ConfigError(
                f"'setpoint_trajectory' must be {self.np_} x {len(self.cv)}, got {rows.shape}"
            )
        return rows

    def _targets(self, r: np.ndarray, rows: np.ndarray | None) -> tuple | None:
        """The target of the current setpoint and the CV and MV targets per prediction step
        (:meth:`~chem_apc.control.targets.StepTargets.get`); ``p`` is the disturbance
        estimate followed by the measured disturbances (deviations)."""
        p = self.estimator.z[self.aug.nx :]
        if self._measured:
            p = np.concatenate([p, self._dm - self._dm0])
        u_ref = self._u_ref
        return self.step_targets.get(
            r, rows, p, u_ref, b"" if u_ref is self._zero_u else u_ref.tobytes()
        )

    def _solve(self, r: np.ndarray, rows: np.ndarray | None, u_prev: np.ndarray) -> MPCResult:
        timing, t0 = self._timing, time.perf_counter()
        try:
            targets = self._targets(r, rows)
        except (ValueError, RuntimeError, np.linalg.LinAlgError) as exc:
            return self._fail(u_prev, f"target calculation raised {exc!r}", None)
        finally:
            t1 = time.perf_counter()
            timing.target += t1 - t0
        if targets is None:
            return self._not_solved(u_prev, "non-finite setpoint; holding u_prev")
        current, y_rows, u_rows, failed = targets
        if failed is not None:
            return self._fail(u_prev, failed.message, current)
        try:
            solved = self._run_qp(u_prev, y_rows, u_rows)
        finally:
            timing.optimisation += time.perf_counter() - t1
        if not isinstance(solved, _Solved):
            return self._fail(u_prev, solved, current)
        return self._success(solved, current)

    def _run_qp(self, u_prev: np.ndarray, y_rows: np.ndarray, u_rows: np.ndarray) -> _Solved | str:
        """Update and solve the step's QP; the projected plan with its true cost (soft-limit
        penalty included), or the reason nothing was found."""
        limits, qp = self.limits, self.qp
        bounds = limits.bounds(u_prev)
        step = qp.load(self.estimator.z, u_prev, self._dm, y_rows, u_rows, bounds, limits.signed)
        try:
            sol: StepSolution = qp.solve(step)
        except (ValueError, RuntimeError) as exc:
            return f"QP solver raised {exc!r}"
        if not sol.ok:
            self._last_iterations = sol.iterations
            return sol.reason
        out = qp.evaluate(sol.v)
        excess, gaps = limits.check(out[: 4 * qp.nv], bounds)  # (out[:nv]: the plan now)
        plan = out[: qp.nv].reshape(self.nc, -1)
        if not excess <= 0.0:  # (by rounding, or an uncertified plan; finite)
            plan = limits.project(plan, u_prev, limits.box_of(bounds))
            gaps = limits.plan_gaps(plan, u_prev, bounds)
            out = qp.evaluate((moves_of(plan, u_prev) / self.su).ravel())
        return _Solved(
            plan,
            qp.prediction(out, step),
            gaps,
            _status(sol.solver, sol.stage, sol.certified),
            qp.cost(out, step),
            sol.iterations,
            sol.solve_time,
            sol.certified,
            sol.notes,
        )

    def _success(self, sol: _Solved, current) -> MPCResult:
        plan, limits = sol.plan, self.limits
        self.fallback.accept(plan)
        u = plan[0].copy()
        self._u_last = u.copy()
        y_pred = sol.y_pred[1:]
        x_hat, d_hat = self._state_estimates()
        y_target, u_target, reachable = self._reported_target(current)
        return MPCResult(
            status=SolveStatus.OPTIMAL,
            u=u,
            level=DiagnosticLevel.OK if sol.certified else DiagnosticLevel.WARN,
            message=sol.note,
            solver_status=sol.status,
            u_plan=plan,
            y_pred=sol.y_pred,
            objective=sol.objective,
            iterations=sol.iterations,
            solve_time_s=sol.solve_time,
            consecutive_failures=0,
            active_constraints=limits.active(sol.gaps, y_pred),
            soft_violation=limits.violation(y_pred) if limits.soft else 0.0,
            x_hat=x_hat,
            d_hat=d_hat,
            y_target=y_target,
            u_target=u_target,
            target_reachable=reachable,
        )

    def _state_estimates(self) -> tuple[np.ndarray, np.ndarray]:
        """``x_hat`` and ``d_hat`` of the result (model units)."""
        z, nx = self.estimator.z, self.aug.nx
        p = z[nx:]
        return self.x0 + z[:nx], (self._d0_est + p if self._input_model else p.copy())

    def _reported_target(self, target) -> tuple[np.ndarray, np.ndarray, bool]:
        """``y_target``, ``u_target`` (model units, fresh arrays) and ``target_reachable``."""
        last, reported = self._reported
        if target is not last:  # (the step reuses its targets while the inputs stay)
            reported = (target.y + self.ycv0, target.u + self.u0, bool(target.reachable))
            self._reported = (target, reported)
        return reported[0].copy(), reported[1].copy(), reported[2]

    def _estimates(self, target) -> dict:
        """The result's estimates and, with a ``target``, its target fields."""
        x_hat, d_hat = self._state_estimates()
        out = {"x_hat": x_hat, "d_hat": d_hat}
        if target is not None:
            y_target, u_target, reachable = self._reported_target(target)
            out.update(y_target=y_target, u_target=u_target, target_reachable=reachable)
        return out

    # ------------------------------------------------------------------ failure paths
    def _fail(self, u_prev, reason: str, target) -> MPCResult:
        u, status, level, msg = self.fallback.fallback(u_prev, reason)
        iterations, self._last_iterations = self._last_iterations, 0
        u = self.limits.project(u[None, :], u_prev, self.limits.box(u_prev))[0]
        self._u_last = u.copy()
        self._reset_warm_start()
        return MPCResult(
            status=status,
            u=u,
            level=level,
            message=msg,
            solver_status=reason,
            iterations=iterations,
            y_pred=self._hold_prediction(u, u_prev),
            u_plan=np.tile(u, (self.nc, 1)),
            consecutive_failures=self.fallback.failures,
            **self._estimates(target),
        )

    def _hold_prediction(self, u: np.ndarray, u_prev: np.ndarray) -> np.ndarray:
        """CV prediction with ``u`` held over the horizon, the current CVs first (model
        units)."""
        return self.qp.held_prediction(self.estimator.z, u_prev, self._dm, u)

    def _not_solved(self, u_hold: np.ndarray, message: str) -> MPCResult:
        u = np.asarray(u_hold, float).copy()
        self._u_last = u.copy()
        return MPCResult(
            status=SolveStatus.NOT_SOLVED,
            u=u,
            level=DiagnosticLevel.WARN,
            message=message,
            solver_status="not solved",
            consecutive_failures=self.fallback.failures,
            **self._estimates(None),
        )


_STATUS: dict[tuple[str, str, bool], str] = {}


def _status(solver: str, stage: str, certified: bool) -> str:
    """The result's ``solver_status`` (one string per solver, stage and certificate)."""
    key = (solver, stage, certified)
    text = _STATUS.get(key)
    if text is None:
        text = f"solved ({solver}, {stage} QP)"
        if not certified:
            text = f"solved, KKT conditions not certified ({solver}, {stage} QP)"
        _STATUS[key] = text
    return text
