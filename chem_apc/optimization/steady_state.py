"""Steady-state targets: the steady state closest to a setpoint that the MVs can reach.

Solves, with IPOPT, for a model ``dx/dt = f(x, u, d)`` (or ``x+ = f(x, u, d)``)::

    min_{x, u, s}  sum_i w_i ((y_i - ysp_i) / scale_i)^2 + eps sum_j ((u_j - u_ref_j) / scale_j)^2
                   + rho sum_i s_i
    s.t.           f(x, u, d) = 0        (x+ = x for discrete models)
                   u_lower <= u <= u_upper,   model state bounds on x
                   y_lo - s <= y <= y_hi + s,  s >= 0        (soft CV limits, exact L1 penalty)

with ``y = h(x, u, d) + bias`` restricted to the controlled outputs. The NLP is built once;
the disturbance, bias, setpoint, weights, the model's parameter vector (``f_p``, ``h_p``)
and limits are parameters or bound vectors, so the same object serves every control step,
and an adapted model constant is a new parameter value, not a rebuild. The setpoint is reported
reachable when every weighted CV meets it to within ``reachable_tol`` of its scale.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from chem_apc.casadi_buffer import BufferedFunction
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")


@dataclass
class SteadyStateResult:
    """One steady-state target, in the model's units.

    Attributes:
        x, u: the steady state and input.
        y: every model output at (x, u, d), bias included.
        y_cv: the controlled outputs.
        reachable: the setpoint is met (within tolerance) by a steady state inside the limits.
        success: IPOPT converged (``status`` is one of :data:`ACCEPTED`).
        status: IPOPT's return status, or the exception text.
        objective: optimal cost (dimensionless).
        soft_violation: largest soft-limit violation, as a fraction of the CV's scale.
        solve_time_s: wall time of the solver call [s].
    """

    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    y_cv: np.ndarray
    reachable: bool
    success: bool
    status: str
    objective: float = float("nan")
    iterations: int = 0
    soft_violation: float = 0.0
    solve_time_s: float = 0.0
    message: str = ""
    cv_error: np.ndarray = field(default_factory=lambda: np.zeros(0))


def _scales(variables) -> np.ndarray:
    return np.array([v.scale for v in variables], float)


class SteadyStateTarget:
    """Best reachable steady state for given disturbances and setpoints (IPOPT, built once).

    Args:
        model: the process model.
        cv_index: positions of the controlled outputs in ``model.outputs`` (default: all).
        reachable_tol: largest |y - ysp| / scale of a weighted CV still called reachable.
        regularization: weight ``eps`` that picks, among equally good steady states, the one
            with the input closest to ``u_ref`` (keep it small: it biases the target by
            about ``eps`` / weight of the CV scale).
        max_iterations: IPOPT iteration limit.
    """

    def __init__(
        self,
        model: ProcessModel,
        cv_index=None,
        reachable_tol: float = 1e-4,
        regularization: float = 1e-6,
        max_iterations: int = 200,
    ) -> None:
        self.model = model
        self.cv_index = (
            np.arange(model.ny) if cv_index is None else np.asarray(cv_index, int).ravel()
        )
        if (
            self.cv_index.size == 0
            or np.any(self.cv_index < 0)
            or np.any(self.cv_index >= model.ny)
        ):
            raise ConfigError(
                f"cv_index {self.cv_index.tolist()} must pick among the "
                f"{model.ny} outputs of model '{model.name}'"
            )
        self.reachable_tol = float(reachable_tol)
        self.ncv = int(self.cv_index.size)
        self.x_nom, self.u_nom = model.nominal_state(), model.nominal_input()
        self.sx, self.su = _scales(model.states), _scales(model.inputs)
        self.sy = _scales([model.outputs[i] for i in self.cv_index])
        self.x_lo, self.x_hi = model.bounds("states")
        self._build(regularization, max_iterations)
        self._guess: np.ndarray | None = None

    # ------------------------------------------------------------------ build
    def _build(self, eps: float, max_iterations: int) -> None:
        m, ncv = self.model, self.ncv
        zx, zu, s = ca.SX.sym("zx", m.nx), ca.SX.sym("zu", m.nu), ca.SX.sym("s", ncv)
        d, bias = ca.SX.sym("d", m.nd), ca.SX.sym("bias", m.ny)
        pm = ca.SX.sym("p_model", m.n_parameters)
        ysp, w, u_ref, rho = (
            ca.SX.sym("ysp", ncv),
            ca.SX.sym("w", ncv),
            ca.SX.sym("u_ref", m.nu),
            ca.SX.sym("rho"),
        )
        x = self.x_nom + self.sx * zx
        u = self.u_nom + self.su * zu
        rhs = m.f_p(x, u, d, pm)
        residual = rhs if m.continuous else rhs - x
        y_all = m.h_p(x, u, d, pm) + bias
        y = y_all[self.cv_index.tolist()]
        ys = y / self.sy
        err = (y - ysp) / self.sy
        cost = ca.sum1(w * err**2) + eps * ca.sum1(((u - u_ref) / self.su) ** 2) + rho * ca.sum1(s)
        g = ca.vertcat(residual / self.sx, ys + s, ys - s)
        nlp = {
            "x": ca.vertcat(zx, zu, s),
            "p": ca.vertcat(d, bias, ysp, w, u_ref, rho, pm),
            "f": cost,
            "g": g,
        }
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": int(max_iterations),
                "tol": 1e-10,
                "acceptable_tol": 1e-7,
                # No relaxation of the slacks' s >= 0 (relaxed by 1e-8, rho * s with rho 1e4
                # outweighs the regularisation), and the objective scaled up so that IPOPT
                # does not stop while the tiny regularisation term still moves the target
                # along a valley of equally good steady states (1 CV, 2 MVs).
                "bound_relax_factor": 0.0,
                "obj_scaling_factor": 1.0e4,
            },
        }
        self.solver = ca.nlpsol("steady_state_target", "ipopt", nlp, opts)
        # (through its buffer: a plain call of this small function cost 0.1 ms)
        self._y_all_p = BufferedFunction(
            ca.Function("y_all", [zx, zu, d, bias, pm], [ca.densify(y_all)])
        )
        self._p_model = m.parameter_vector()

    def _y_all(self, zx, zu, d, bias) -> np.ndarray:
        """Every model output at the scaled state and input [output units] (a new array)."""
        return self._y_all_p(zx, zu, d, bias, self._p_model)[0].copy()

    @property
    def has_guess(self) -> bool:
        """Whether a previous solution is kept as the next initial guess."""
        return self._guess is not None

    # ------------------------------------------------------------------ solve
    def solve(
        self,
        d,
        setpoints,
        cv_weights,
        u_lower,
        u_upper,
        *,
        y_bias=None,
        u_ref=None,
        cv_lower=None,
        cv_upper=None,
        soft_limit_weight: float = 1.0e4,
        x_guess=None,
        u_guess=None,
        parameters=None,
    ) -> SteadyStateResult:
        """The steady-state target for disturbances ``d`` and CV ``setpoints``.

        Args:
            d: every model disturbance [model units].
            setpoints, cv_weights: per CV [output units], weight of (CV/scale)^2.
            u_lower, u_upper: MV limits [input units].
            y_bias: additive output bias, per model output (default 0).
            u_ref: input that the regularisation pulls towards (default: the guess).
            cv_lower, cv_upper: soft CV limits (default: none).
            soft_limit_weight: exact-penalty weight of a violation (of violation/scale).
            x_guess, u_guess: initial guess (default: the previous solution, else nominal).
            parameters: ``{name: value}`` of model parameters on top of the model's values
                (an adapted constant); an NLP parameter, no rebuild.

        Never raises on numerical trouble: a failed solve has ``success=False`` and the
        best point IPOPT returned.
        """
        m, ncv = self.model, self.ncv
        ysp = np.asarray(setpoints, float).ravel()
        w0 = self._initial_guess(x_guess, u_guess)
        u_ref = self.u_nom + self.su * w0[m.nx : m.nx + m.nu] if u_ref is None else u_ref
        bias = np.zeros(m.ny) if y_bias is None else np.asarray(y_bias, float).ravel()
        self._p_model = m.parameter_vector(parameters)
        p = np.concatenate(
            [
                np.asarray(d, float).ravel(),
                bias,
                ysp,
                np.asarray(cv_weights, float).ravel(),
                np.asarray(u_ref, float).ravel(),
                [float(soft_limit_weight)],
                self._p_model,
            ]
        )
        lbx, ubx = self._variable_bounds(u_lower, u_upper)
        lo = np.full(ncv, -np.inf) if cv_lower is None else np.asarray(cv_lower, float)
        hi = np.full(ncv, np.inf) if cv_upper is None else np.asarray(cv_upper, float)
        lbg = np.concatenate([np.zeros(m.nx), lo / self.sy, np.full(ncv, -np.inf)])
        ubg = np.concatenate([np.zeros(m.nx), np.full(ncv, np.inf), hi / self.sy])
        w0 = np.clip(w0, lbx, ubx)
        start = time.perf_counter()
        try:
            sol = self.solver(x0=w0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            status = str(self.solver.stats().get("return_status", "unknown"))
        except Exception as exc:  # IPOPT/CasADi may raise on evaluation errors
            return self._failed(w0, d, bias, ysp, f"exception: {exc}", time.perf_counter() - start)
        elapsed = time.perf_counter() - start
        w = np.asarray(sol["x"], float).ravel()
        if not np.all(np.isfinite(w)):
            return self._failed(w0, d, bias, ysp, f"{status} (non-finite result)", elapsed)
        return self._result(
            w, d, bias, ysp, np.asarray(cv_weights, float), status, float(sol["f"]), elapsed
        )

    def _initial_guess(self, x_guess, u_guess) -> np.ndarray:
        m = self.model
        w0 = self._guess.copy() if self._guess is not None else np.zeros(m.nx + m.nu + self.ncv)
        if x_guess is not None:
            w0[: m.nx] = (np.asarray(x_guess, float) - self.x_nom) / self.sx
        if u_guess is not None:
            w0[m.nx : m.nx + m.nu] = (np.asarray(u_guess, float) - self.u_nom) / self.su
        w0[m.nx + m.nu :] = 0.0
        return w0

    def _variable_bounds(self, u_lower, u_upper) -> tuple[np.ndarray, np.ndarray]:
        ulo = (np.asarray(u_lower, float) - self.u_nom) / self.su
        uhi = (np.asarray(u_upper, float) - self.u_nom) / self.su
        xlo = (self.x_lo - self.x_nom) / self.sx
        xhi = (self.x_hi - self.x_nom) / self.sx
        zeros, infs = np.zeros(self.ncv), np.full(self.ncv, np.inf)
        return np.concatenate([xlo, ulo, zeros]), np.concatenate([xhi, uhi, infs])

    def _result(self, w, d, bias, ysp, weights, status, objective, elapsed) -> SteadyStateResult:
        m = self.model
        zx, zu, s = w[: m.nx], w[m.nx : m.nx + m.nu], w[m.nx + m.nu :]
        x, u = self.x_nom + self.sx * zx, self.u_nom + self.su * zu
        y = np.asarray(self._y_all(zx, zu, d, bias), float).ravel()
        y_cv = y[self.cv_index]
        err = (y_cv - ysp) / self.sy
        success = status in ACCEPTED
        weighted = weights > 0
        reachable = bool(success and np.all(np.abs(err[weighted]) <= self.reachable_tol))
        iters = int(self.solver.stats().get("iter_count", 0))
        if success:
            self._guess = w.copy()
        msg = (
            "setpoint reachable"
            if reachable
            else (
                "setpoint not reachable: best reachable steady state"
                if success
                else f"steady-state target failed ({status})"
            )
        )
        return SteadyStateResult(
            x,
            u,
            y,
            y_cv,
            reachable,
            success,
            status,
            objective,
            iters,
            float(np.max(s, initial=0.0)),
            elapsed,
            msg,
            err * self.sy,
        )

    def _failed(self, w0, d, bias, ysp, status, elapsed) -> SteadyStateResult:
        m = self.model
        zx, zu = w0[: m.nx], w0[m.nx : m.nx + m.nu]
        try:
            y = np.asarray(self._y_all(zx, zu, d, bias), float).ravel()
        except Exception:  # a non-finite parameter can make even the evaluation fail
            y = np.full(m.ny, np.nan)
        x, u = self.x_nom + self.sx * zx, self.u_nom + self.su * zu
        return SteadyStateResult(
            x,
            u,
            y,
            y[self.cv_index],
            False,
            False,
            status,
            solve_time_s=elapsed,
            message=f"steady-state target failed ({status})",
            cv_error=y[self.cv_index] - ysp,
        )
