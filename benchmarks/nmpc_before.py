"""chem_apc's nonlinear MPC as it was before the fast NMPC: chem_apc/control/nmpc.py at commit
7a24ef4 (block-ordered NLP, IPOPT, the EKF and the steady-state target every step), frozen
here so that benchmarks/bench_nmpc.py compares the new controller with the old one in the
same run (with the EKF of that commit too). Not part of the package.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from chem_apc.control.config import MPCSettings
from chem_apc.control.mpc_base import PredictiveController
from chem_apc.control.result import DiagnosticLevel, FallbackPolicy, MPCResult, SolveStatus
from chem_apc.errors import ConfigError, SolverError
from chem_apc.estimation.ekf import Estimator
from chem_apc.estimation.factory import nonlinear_estimator
from chem_apc.models.base import ProcessModel
from chem_apc.models.discretize import rk4_step_function
from chem_apc.optimization.steady_state import ACCEPTED, SteadyStateResult, SteadyStateTarget

ACTIVE_TOL = 1e-5
"""Distance to a limit, as a fraction of the variable's scale, counted as active."""


class _Layout:
    """Named blocks (rows x cols, column-major) of a flat vector, and their shift in time."""

    def __init__(self, blocks: list[tuple[str, int, int]]) -> None:
        self.blocks, self.slices, start = blocks, {}, 0
        for name, rows, cols in blocks:
            self.slices[name] = slice(start, start + rows * cols)
            start += rows * cols
        self.size = start

    def get(self, vec: np.ndarray, name: str) -> np.ndarray:
        rows, cols = next((r, c) for n, r, c in self.blocks if n == name)
        return np.asarray(vec[self.slices[name]]).reshape((rows, cols), order="F")

    def shift(self, vec: np.ndarray) -> np.ndarray:
        """Every block one column earlier in time, its last column repeated."""
        out = np.array(vec, float)
        for name, _rows, cols in self.blocks:
            if cols > 1:
                block = self.get(out, name)
                out[self.slices[name]] = np.hstack([block[:, 1:], block[:, -1:]]).ravel(order="F")
        return out


@dataclass
class _Problem:
    """The NLP and what is needed to fill it."""

    solver: ca.Function
    w: _Layout
    g: _Layout
    p: _Layout
    outputs: ca.Function


def nonlinear_parts(
    model: ProcessModel, settings: MPCSettings
) -> tuple[Estimator, SteadyStateTarget]:
    """The estimator (EKF, bias or measured states) and the IPOPT steady-state target of a
    :class:`NonlinearMPC`, from the settings. The EKF takes its general path (predict, then
    update: the code of commit 7a24ef4), not the one-call step added since."""
    estimator = nonlinear_estimator(model, settings)
    if hasattr(estimator, "_fused"):
        estimator._fused = None
    return estimator, SteadyStateTarget(model, np.asarray(settings.cv_index, int))


class NonlinearMPCBefore(PredictiveController):
    """Nonlinear MPC with an EKF and a steady-state target (see the module docstring).

    Args:
        model: the process model (continuous or discrete).
        settings: resolved settings (:func:`chem_apc.control.config.resolve_settings`).
        substeps: RK4 steps per control interval in the prediction (2 keeps the CSTR's
            one-interval error below 2e-4 K; raise it for stiffer models).
        ipopt_options: IPOPT options that override the defaults set here.
        estimator, target: injected (:func:`nonlinear_parts` builds both from the
            settings; left out, they are built that way here).

    Raises:
        ConfigError: if the settings do not fit the model.
        SolverError: if the NLP cannot be built.
    """

    def __init__(
        self,
        model: ProcessModel,
        settings: MPCSettings,
        *,
        substeps: int = 2,
        ipopt_options: dict | None = None,
        estimator: Estimator | None = None,
        target: SteadyStateTarget | None = None,
    ) -> None:
        super().__init__(model, settings)
        self.substeps = int(substeps)
        self.ipopt_options = dict(ipopt_options or {})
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
        self.problem = self._build()
        self.policy = FallbackPolicy(
            settings.mv_lower, settings.mv_upper, settings.max_consecutive_failures
        )
        self._warm: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None
        self._u_last = np.clip(self.u_nom, settings.mv_lower, settings.mv_upper)

    @property
    def solver(self) -> ca.Function:
        """The IPOPT solver object (built once)."""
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
        m, s, N, nc, ncv = self.model, self.settings, self.np_, self.nc, self.ncv
        nsx = len(self.soft_states)
        w = _Layout([("U", m.nu, nc), ("X", m.nx, N), ("Scv", ncv, N), ("Sx", nsx, N)])
        p = _Layout(
            [
                ("x0", m.nx, 1),
                ("d", m.nd, 1),
                ("bias", m.ny, 1),
                ("u_prev", m.nu, 1),
                ("yref", ncv, N),
                ("uref", m.nu, N),
                ("wcv", ncv, 1),
                ("wdu", m.nu, 1),
                ("wu", m.nu, 1),
                ("rho", 1, 1),
            ]
        )
        g = _Layout(
            [
                ("dyn", m.nx, N),
                ("rate", m.nu, nc),
                ("cv_lo", ncv, N),
                ("cv_hi", ncv, N),
                ("x_lo", nsx, N),
                ("x_hi", nsx, N),
            ]
        )
        W = {n: ca.SX.sym(n, r, c) for n, r, c in w.blocks}
        P = {n: ca.SX.sym(n, r, c) for n, r, c in p.blocks}
        step = rk4_step_function(m, s.sample_time, self.substeps)
        U = [ca.DM(self.u_nom) + self.su * W["U"][:, j] for j in range(nc)]
        X = [ca.DM(self.x_nom) + self.sx * W["X"][:, k] for k in range(N)]
        d, bias = P["d"], P["bias"]

        def y_cv(x, k):
            return (m.h(x, U[min(k, nc - 1)], d) + bias)[self.cv_index.tolist()]

        dyn, cost, ys = [], 0, [y_cv(P["x0"], 0)]
        x_prev = P["x0"]
        for k in range(N):
            u_k = U[min(k, nc - 1)]
            dyn.append((step(x_prev, u_k, d) - X[k]) / self.sx)
            x_prev = X[k]
            ys.append(y_cv(X[k], k + 1))
            cost += ca.sum1(P["wcv"] * ((ys[-1] - P["yref"][:, k]) / self.sy) ** 2)
            cost += ca.sum1(P["wu"] * ((u_k - P["uref"][:, k]) / self.su) ** 2)
        rate = []
        for j in range(nc):
            du = (U[j] - (U[j - 1] if j else P["u_prev"])) / self.su
            rate.append(du)
            cost += ca.sum1(P["wdu"] * du**2)
        cost += P["rho"] * (ca.sum1(ca.vec(W["Scv"])) + ca.sum1(ca.vec(W["Sx"])))
        yk = ca.horzcat(*ys[1:]) / self.sy
        gx = {
            "dyn": ca.horzcat(*dyn),
            "rate": ca.horzcat(*rate),
            "cv_lo": yk + W["Scv"],
            "cv_hi": yk - W["Scv"],
            "x_lo": W["X"][self.soft_states, :] + W["Sx"],
            "x_hi": W["X"][self.soft_states, :] - W["Sx"],
        }
        wv = ca.vertcat(*[ca.vec(W[n]) for n, _, _ in w.blocks])
        pv = ca.vertcat(*[ca.vec(P[n]) for n, _, _ in p.blocks])
        gv = ca.vertcat(*[ca.vec(gx[n]) for n, _, _ in g.blocks])
        ipopt = {
            "print_level": 0,
            "sb": "yes",
            "max_iter": int(s.max_iterations),
            "honor_original_bounds": "yes",
            "warm_start_init_point": "yes",
            "warm_start_bound_push": 1e-9,
            "warm_start_mult_bound_push": 1e-9,
            "warm_start_slack_bound_push": 1e-9,
            "mu_init": 1e-3,
            "mu_strategy": "adaptive",
        }
        ipopt.update(self.ipopt_options)
        opts = {"print_time": False, "error_on_fail": False, "calc_lam_p": False, "ipopt": ipopt}
        try:
            solver = ca.nlpsol("nmpc", "ipopt", {"x": wv, "p": pv, "f": cost, "g": gv}, opts)
        except RuntimeError as exc:
            raise SolverError(
                f"cannot build the NMPC NLP for model '{m.name}': {exc}. Check "
                "the model's dynamics and the 'ipopt_options'."
            ) from exc
        outputs = ca.Function("nmpc_outputs", [wv, pv], [ca.horzcat(*ys).T])
        return _Problem(solver, w, g, p, outputs)

    # ------------------------------------------------------------------ settings
    def _apply_settings(self, settings: MPCSettings) -> None:
        """New tunables (weights, MV limits, rates, soft limits) into the bound vectors
        and parameters of the next solve; the NLP is never rebuilt."""
        self.settings = settings
        self.policy.u_lower = np.asarray(settings.mv_lower, float)
        self.policy.u_upper = np.asarray(settings.mv_upper, float)
        self.policy.max_consecutive_failures = int(settings.max_consecutive_failures)

    # ------------------------------------------------------------------ bounds
    def _bounds(self) -> tuple[np.ndarray, ...]:
        s, w, g, N = self.settings, self.problem.w, self.problem.g, self.np_
        lbx, ubx = np.zeros(w.size), np.full(w.size, np.inf)
        ulo = (np.asarray(s.mv_lower) - self.u_nom) / self.su
        uhi = (np.asarray(s.mv_upper) - self.u_nom) / self.su
        lbx[w.slices["U"]], ubx[w.slices["U"]] = np.tile(ulo, self.nc), np.tile(uhi, self.nc)
        lbx[w.slices["X"]], ubx[w.slices["X"]] = -np.inf, np.inf
        lbg, ubg = np.full(g.size, -np.inf), np.full(g.size, np.inf)
        lbg[g.slices["dyn"]] = ubg[g.slices["dyn"]] = 0.0
        r = np.tile(np.asarray(s.mv_rate_limits) / self.su, self.nc)
        lbg[g.slices["rate"]], ubg[g.slices["rate"]] = -r, r
        cv_lo, cv_hi = np.maximum(s.cv_lower, self.y_lo), np.minimum(s.cv_upper, self.y_hi)
        lbg[g.slices["cv_lo"]] = np.tile(cv_lo / self.sy, N)
        ubg[g.slices["cv_hi"]] = np.tile(cv_hi / self.sy, N)
        soft = self.soft_states
        lbg[g.slices["x_lo"]] = np.tile((self.x_lo - self.x_nom)[soft] / self.sx[soft], N)
        ubg[g.slices["x_hi"]] = np.tile((self.x_hi - self.x_nom)[soft] / self.sx[soft], N)
        return lbx, ubx, lbg, ubg

    # ------------------------------------------------------------------ hooks of the base
    def _initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """The estimate starts from ``y`` (unmeasured states nominal) and is corrected by it
        once; the NLP's initial guess holds ``u``."""
        self.estimator.initialize(y, u)
        self.estimator.update(y, u)
        self._u_last = u.copy()
        self._warm = None
        self.policy.accept(np.tile(self._u_last, (self.nc, 1)))

    def _estimate(self, y: np.ndarray, u_prev: np.ndarray, fresh: bool, finite: bool) -> None:
        if fresh:  # non-finite entries of y are skipped by the update
            self.estimator.step(y, u_prev)

    def _solve_step(self, sp, u_prev, trajectory, mv_targets) -> MPCResult:
        # the target's stated reference: the MV targets where given, else the nominal input
        self._u_ref = np.where(np.isfinite(mv_targets), mv_targets, self.u_nom)
        with self._timed("target"):
            targets = self._targets(sp, trajectory, u_prev)
        with self._timed("optimisation"):
            return self._solve(targets, u_prev)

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

    def _target(self, sp: np.ndarray, u_prev: np.ndarray) -> SteadyStateResult:
        s, est = self.settings, self.estimator
        cold = not self.target.has_guess
        return self.target.solve(
            est.disturbances(),
            sp,
            s.cv_weights,
            s.mv_lower,
            s.mv_upper,
            y_bias=est.output_bias(),
            u_ref=self._u_ref,
            cv_lower=s.cv_lower,
            cv_upper=s.cv_upper,
            soft_limit_weight=s.soft_limit_weight,
            x_guess=est.x_hat if cold else None,
            u_guess=u_prev if cold else None,
        )

    def _targets(self, sp: np.ndarray, trajectory, u_prev: np.ndarray) -> dict:
        """Targets now and per prediction step: the steady state nearest each setpoint."""
        now = self._target(sp, u_prev)
        rows = [sp] * self.np_
        if self.settings.setpoint_preview and trajectory is not None:
            traj = np.asarray(trajectory, float)
            if traj.size and traj.size % self.ncv == 0 and np.all(np.isfinite(traj)):
                traj = traj.reshape(-1, self.ncv)  # rows beyond the last repeat it
                rows = [traj[min(k, len(traj) - 1)] for k in range(self.np_)]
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

    def _parameters(self, targets: dict, u_prev: np.ndarray) -> np.ndarray:
        s, est, p = self.settings, self.estimator, self.problem.p
        values = {
            "x0": est.x_hat,
            "d": est.disturbances(),
            "bias": est.output_bias(),
            "u_prev": u_prev,
            "yref": targets["yref"],
            "uref": targets["uref"],
            "wcv": s.cv_weights,
            "wdu": s.move_weights,
            "wu": s.mv_weights,
            "rho": [s.soft_limit_weight],
        }
        out = np.zeros(p.size)
        for name, _, _ in p.blocks:
            out[p.slices[name]] = np.asarray(values[name], float).ravel(order="F")
        return out

    def _cold_start(self, u_prev: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        w = self.problem.w
        w0 = np.zeros(w.size)
        w0[w.slices["U"]] = np.tile((u_prev - self.u_nom) / self.su, self.nc)
        w0[w.slices["X"]] = np.tile((self.estimator.x_hat - self.x_nom) / self.sx, self.np_)
        return w0, np.zeros(w.size), np.zeros(self.problem.g.size)

    def _shift_warm(self, w0, lam_x, lam_g):
        return self.problem.w.shift(w0), self.problem.w.shift(lam_x), self.problem.g.shift(lam_g)

    def _solve(self, targets: dict, u_prev: np.ndarray) -> MPCResult:
        lbx, ubx, lbg, ubg = self._bounds()
        warm = self._cold_start(u_prev) if self._warm is None else self._shift_warm(*self._warm)
        self._warm = warm
        w0 = np.clip(warm[0], lbx, ubx)
        p = self._parameters(targets, u_prev)
        solver = self.problem.solver
        start = time.perf_counter()
        try:
            sol = solver(
                x0=w0, lam_x0=warm[1], lam_g0=warm[2], p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg
            )
            stats = solver.stats()
            status = str(stats.get("return_status", "unknown"))
        except Exception as exc:  # CasADi raises on evaluation errors inside IPOPT
            return self._fallback(
                f"solver exception: {exc}",
                "exception",
                u_prev,
                targets,
                time.perf_counter() - start,
                0,
            )
        elapsed = time.perf_counter() - start
        iterations = int(stats.get("iter_count", 0))
        wopt = np.asarray(sol["x"], float).ravel()
        if status not in ACCEPTED or not np.all(np.isfinite(wopt)):
            reason = status if status not in ACCEPTED else f"{status} with a non-finite result"
            return self._fallback(f"IPOPT: {reason}", status, u_prev, targets, elapsed, iterations)
        self._warm = (
            wopt,
            np.asarray(sol["lam_x"], float).ravel(),
            np.asarray(sol["lam_g"], float).ravel(),
        )
        return self._success(wopt, p, targets, status, float(sol["f"]), elapsed, iterations, u_prev)

    def _plan(self, wopt: np.ndarray) -> np.ndarray:
        zu = self.problem.w.get(wopt, "U")
        return (self.u_nom[:, None] + self.su[:, None] * zu).T

    def _success(
        self, wopt, p, targets, status, objective, elapsed, iterations, u_prev
    ) -> MPCResult:
        s = self.settings
        plan = np.clip(self._plan(wopt), s.mv_lower, s.mv_upper)
        self.policy.accept(plan)
        u = plan[0].copy()
        self._u_last = u
        y_pred = np.asarray(self.problem.outputs(wopt, p), float)
        slacks = np.concatenate(
            [wopt[self.problem.w.slices["Scv"]], wopt[self.problem.w.slices["Sx"]]]
        )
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
            status,
            plan,
            y_pred,
            objective,
            iterations,
            elapsed,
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
        s, names = self.settings, []
        for i, n in enumerate(self.model.input_names):
            tol = ACTIVE_TOL * self.su[i]
            if u[i] <= s.mv_lower[i] + tol:
                names.append(f"{n}:lower")
            if u[i] >= s.mv_upper[i] - tol:
                names.append(f"{n}:upper")
            if abs(u[i] - u_prev[i]) >= s.mv_rate_limits[i] - tol:
                names.append(f"{n}:rate")
        for i, n in enumerate(s.cv_names):
            tol = ACTIVE_TOL * self.sy[i]
            if np.any(y_pred[1:, i] <= s.cv_lower[i] + tol):
                names.append(f"{n}:lower")
            if np.any(y_pred[1:, i] >= s.cv_upper[i] - tol):
                names.append(f"{n}:upper")
        return names
