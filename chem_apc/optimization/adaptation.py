"""Adapting the RTO's model to what the plant shows, before each optimisation.

Two methods, on the same model and the same :class:`EconomicOptimizer` (no rebuild):

* :class:`ParameterEstimator`, the **two-step approach** (the default of the RTO layer):
  from steady-state measurements ``y_meas`` at the applied inputs, estimate chosen model
  parameters (for example the pre-exponential factors) by weighted least squares subject
  to the steady-state equations, then optimise the model with them. It needs no plant
  gradients and moves an optimum that an *active constraint* sets (the CSTR's conversion
  limit), which gradient modifiers alone cannot; it converges to the plant's optimum when
  the model's structure is right and the chosen parameters are identifiable from the
  measured outputs.
* :class:`ModifierAdaptation` (Marchetti, Chachuat and Bonvin, 2009): zeroth-order
  constraint modifiers ``eps = g_plant - g_model`` and first-order modifiers of the profit
  and constraint gradients at the current input, first-order filtered. It reaches a KKT
  point of the plant even under structural mismatch, but needs plant gradients (here by
  finite differences of plant steady states: nu + 1 plant steady states per iteration).

Both return what :meth:`EconomicOptimizer.optimize` takes (``parameters`` or
``modifiers``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.optimization.economic import ACCEPTED, EconomicOptimizer, Modifiers


@dataclass
class EstimationResult:
    """Parameters estimated from one steady state.

    Attributes:
        success: IPOPT converged; ``status`` is its return status.
        parameters: ``{name: value}`` of the estimated parameters [model units].
        x: the model's steady state with them.
        residual: (model - measured) of each measured output [output units].
        solve_time_s: wall time [s].
    """

    success: bool
    status: str
    parameters: dict[str, float]
    x: np.ndarray
    residual: np.ndarray
    solve_time_s: float


class ParameterEstimator:
    """Weighted least-squares estimate of model parameters at a measured steady state.

    Solves, built once::

        min_{x, r}  sum_i ((h_i(x, u, d, p(r)) - y_i) / sigma_i)^2 + w_prior sum_j (r_j - r0_j)^2
        s.t.        f(x, u, d, p(r)) = 0,  r_lo <= r <= r_hi

    where ``r_j = theta_j / theta_j,nominal`` are the estimated parameters as ratios to
    their nominal values (well scaled whatever their magnitude) and ``r0`` the last
    estimate (a weak prior that keeps an under-determined problem well posed).

    Args:
        model: the RTO's model.
        estimated: names of the parameters to estimate.
        measured: names of the measured outputs used.
        sigma: per measured output, its noise standard deviation [output unit].
        ratio_bounds: (lower, upper) on every ratio.
        prior_weight: ``w_prior``.
    """

    def __init__(
        self,
        model: ProcessModel,
        estimated: Sequence[str],
        measured: Sequence[str],
        sigma: Sequence[float] | None = None,
        ratio_bounds: tuple[float, float] = (0.05, 20.0),
        prior_weight: float = 1e-6,
    ) -> None:
        if not model.parametric:
            raise ConfigError(model.parametric_error)
        self.model = model
        self.estimated = tuple(estimated)
        self.measured = tuple(measured)
        for n in self.estimated:
            if n not in model.parameter_names:
                raise ConfigError(
                    f"cannot estimate '{n}': model '{model.name}' has no such parameter"
                )
            if model.p[n] == 0.0:
                raise ConfigError(f"cannot estimate '{n}' as a ratio: its nominal value is 0")
        for n in self.measured:
            if n not in model.output_names:
                raise ConfigError(f"measured '{n}' is not an output of model '{model.name}'")
        self.sigma = np.ones(len(self.measured)) if sigma is None else np.asarray(sigma, float)
        if self.sigma.size != len(self.measured) or np.any(self.sigma <= 0):
            raise ConfigError("sigma needs one positive value per measured output")
        self.nominal = np.array([model.p[n] for n in self.estimated])
        self.ratio_bounds = tuple(float(v) for v in ratio_bounds)
        self.ratio = np.ones(len(self.estimated))
        self._build(float(prior_weight))

    def _build(self, prior_weight: float) -> None:
        m = self.model
        nr = len(self.estimated)
        x = ca.SX.sym("x", m.nx)
        r = ca.SX.sym("r", nr)
        u, d = ca.SX.sym("u", m.nu), ca.SX.sym("d", m.nd)
        base = ca.SX.sym("p_base", m.n_parameters)
        y_meas, r0 = ca.SX.sym("y_meas", len(self.measured)), ca.SX.sym("r0", nr)
        p = ca.SX(base)
        for j, n in enumerate(self.estimated):
            p[m.parameter_names.index(n)] = self.nominal[j] * r[j]
        sx = np.array([v.scale for v in m.states], float)
        rhs = m.f_p(x, u, d, p)
        residual = rhs if m.continuous else rhs - x
        idx = [m.output_names.index(n) for n in self.measured]
        y = m.h_p(x, u, d, p)[idx]
        cost = ca.sumsqr((y - y_meas) / self.sigma) + prior_weight * ca.sumsqr(r - r0)
        nlp = {
            "x": ca.vertcat(x, r),
            "p": ca.vertcat(u, d, base, y_meas, r0),
            "f": cost,
            "g": residual / sx,
        }
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12, "max_iter": 300},
        }
        self.solver = ca.nlpsol(f"{m.name}_estimation", "ipopt", nlp, opts)
        self._y = ca.Function("y_est", [x, r, u, d, base], [y])

    def estimate(self, u, y_measured, d=None, x_guess=None) -> EstimationResult:
        """Estimate the parameters from outputs ``y_measured`` (order of ``measured``)
        observed at steady state under inputs ``u`` and disturbances ``d``."""
        m = self.model
        d = m.nominal_disturbance() if d is None else np.asarray(d, float).ravel()
        y_meas = np.asarray(y_measured, float).ravel()
        if y_meas.size != len(self.measured) or not np.all(np.isfinite(y_meas)):
            raise ConfigError(
                f"y_measured needs {len(self.measured)} finite values {self.measured}"
            )
        base = m.parameter_vector()
        x0 = self._x_guess(u, d, x_guess)
        lo, hi = self.ratio_bounds
        xlo, xhi = m.bounds("states")
        lbx = np.concatenate([xlo, np.full(len(self.ratio), lo)])
        ubx = np.concatenate([xhi, np.full(len(self.ratio), hi)])
        pv = np.concatenate([np.asarray(u, float).ravel(), d, base, y_meas, self.ratio])
        start = time.perf_counter()
        sol = self.solver(
            x0=np.clip(np.concatenate([x0, self.ratio]), lbx, ubx),
            p=pv,
            lbx=lbx,
            ubx=ubx,
            lbg=0.0,
            ubg=0.0,
        )
        status = str(self.solver.stats().get("return_status", "unknown"))
        w = np.asarray(sol["x"], float).ravel()
        x, r = w[: m.nx], w[m.nx :]
        success = status in ACCEPTED and bool(np.all(np.isfinite(w)))
        if success:
            self.ratio = r.copy()
        y = np.asarray(self._y(x, r, u, d, base), float).ravel()
        return EstimationResult(
            success,
            status,
            dict(zip(self.estimated, (float(v) for v in self.nominal * r))),
            x,
            y - y_meas,
            time.perf_counter() - start,
        )

    def _x_guess(self, u, d, x_guess) -> np.ndarray:
        if x_guess is not None:
            return np.asarray(x_guess, float).ravel()
        try:
            params = dict(zip(self.estimated, self.nominal * self.ratio))
            return self.model.solve_steady_state(u, d, params)
        except Exception:  # start from the nominal state
            return self.model.nominal_state()

    @property
    def parameters(self) -> dict[str, float]:
        """The current estimate ``{name: value}``."""
        return dict(zip(self.estimated, (float(v) for v in self.nominal * self.ratio)))


PlantResponse = Callable[[np.ndarray], tuple[float, np.ndarray]]
"""``plant(u) -> (profit, constraint values)`` at the plant's steady state under ``u``:
the measured values of ``optimizer.constraint_names`` (the model's steady-state
constraints, then every model output), in that order."""


class ModifierAdaptation:
    """Modifiers from plant measurements (profit and constraints) for the optimiser.

    Args:
        optimizer: the :class:`EconomicOptimizer` whose model is adapted.
        constraints: names (of ``optimizer.constraint_names``) to modify; others keep 0.
            Default (``None``): every constrained name, at each update: the model's
            steady-state constraints and every output the optimiser's limits name
            (``extra_limits={"X_G": (0, 0.08)}`` included, a state of that name or not).
        gain: first-order filter gain ``K`` in (0, 1] of every modifier.
        step: relative finite-difference step on each input (fraction of its scale).

    Raises:
        ConfigError: for an unknown name, a gain outside (0, 1], or a limit on a state
            that is no output (the plant's value of it is not measured, so no modifier
            can correct it: declare the variable as an output of the model, or as one of
            its ``steady_state_constraints()``).
    """

    def __init__(
        self,
        optimizer: EconomicOptimizer,
        constraints: Sequence[str] | None = None,
        gain: float = 1.0,
        step: float = 1e-3,
    ) -> None:
        if not 0.0 < gain <= 1.0:
            raise ConfigError(f"modifier filter gain must be in (0, 1], got {gain}")
        self.opt = optimizer
        self._check_limits()
        self.names = None if constraints is None else tuple(constraints)
        for n in self.names or ():
            if n not in optimizer.constraint_names:
                raise ConfigError(f"cannot modify '{n}': choose from {optimizer.constraint_names}")
        self.gain, self.step = float(gain), float(step)
        m = optimizer.model
        self.modifiers = Modifiers(
            m.nominal_input(),
            np.zeros(m.nu),
            np.zeros(optimizer.ng),
            np.zeros((optimizer.ng, m.nu)),
        )

    def _check_limits(self) -> None:
        fixed = self.opt.fixed_state_limits
        if fixed:
            raise ConfigError(
                f"modifier adaptation: the limits on {list(fixed)} are bounds of states that "
                f"model '{self.opt.model.name}' does not output, so the plant's value is not "
                "measured and no modifier can correct them; declare each as an output "
                "(outputs + measurement()) or in steady_state_constraints(), or drop the limit"
            )

    @property
    def modified(self) -> tuple[str, ...]:
        """The constraint names whose modifiers are updated (see ``constraints``)."""
        return self.opt.limited_constraints if self.names is None else self.names

    @property
    def index(self) -> list[int]:
        """Positions of :attr:`modified` in ``optimizer.constraint_names``."""
        return [self.opt.constraint_names.index(n) for n in self.modified]

    def model_response(self, u, d=None, parameters: Mapping[str, float] | None = None):
        """(profit, constraint values) of the model's steady state under ``u``."""
        m = self.opt.model
        d = m.nominal_disturbance() if d is None else np.asarray(d, float)
        x = m.solve_steady_state(u, d, parameters)
        pv = m.parameter_vector(parameters)
        profit = float(m.profit_p(x, u, d, pv))
        g = np.concatenate(
            [
                np.asarray(m.constraints_p(x, u, d, pv)[0], float).ravel(),
                np.asarray(m.h_p(x, u, d, pv), float).ravel(),
            ]
        )
        return profit, g

    def gradients(self, response: PlantResponse, u: np.ndarray):
        """Forward-difference gradients of profit and constraints of ``response`` at ``u``."""
        su = self.opt.su
        f0, g0 = response(u)
        grad = np.zeros(u.size)
        jac = np.zeros((g0.size, u.size))
        for j in range(u.size):
            h = self.step * su[j]
            up = u.copy()
            up[j] += h
            f1, g1 = response(up)
            grad[j] = (f1 - f0) / h
            jac[:, j] = (g1 - g0) / h
        return f0, g0, grad, jac

    def update(self, u, plant: PlantResponse, d=None, parameters=None) -> Modifiers:
        """New filtered modifiers at input ``u`` from the plant's response."""
        u = np.asarray(u, float).ravel()
        self._check_limits()  # limits may have changed since (set_limits)
        _, gp, dfp, dgp = self.gradients(u=u, response=plant)
        if gp.size != self.opt.ng:
            raise ConfigError(
                f"the plant response gave {gp.size} constraint values; give one per "
                f"optimizer.constraint_names {list(self.opt.constraint_names)}, in that order"
            )
        _, gm, dfm, dgm = self.gradients(
            u=u, response=lambda v: self.model_response(v, d, parameters)
        )
        k = self.gain
        old = self.modifiers
        eps, gam = np.zeros_like(old.constraint_bias), np.zeros_like(old.constraint_gradient)
        eps[self.index] = (gp - gm)[self.index]
        gam[self.index] = (dgp - dgm)[self.index]
        self.modifiers = Modifiers(
            u.copy(),
            (1 - k) * old.gradient + k * (dfp - dfm),
            (1 - k) * old.constraint_bias + k * eps,
            (1 - k) * old.constraint_gradient + k * gam,
            np.asarray(gp, float).copy(),
        )
        return self.modifiers
