"""Economic steady-state optimisation (the RTO layer) on any model with economics.

For a model with ``profit(x, u, d, p)`` the optimiser solves, with IPOPT::

    max_{x, u}  profit(x, u, d, p) + lambda' (u - u_ref)
    s.t.        f(x, u, d, p) = 0                      (x = f(x, u, d, p) if discrete)
                g_lo(p) <= g(x, u, d, p) + eps + gamma (u - u_ref) <= g_hi(p)
                y_lo <= h(x, u, d, p) + eps_y + gamma_y (u - u_ref) <= y_hi
                x and u within the model's bounds and the scenario's limits

``g`` are the model's :meth:`~chem_apc.models.base.ProcessModel.steady_state_constraints`,
``y`` its outputs (limited only where a scenario says, ``extra_limits``). Disturbances,
the whole parameter vector (prices and kinetic constants alike) and the modifier terms
(``lambda``, ``eps``, ``gamma``: modifier adaptation, zero by default) are NLP parameters;
limits are bound vectors. So the NLP is built once and a price change or an adapted
constant is a new parameter value, never a rebuild.

Global check: ``multistart=n`` solves again from ``n`` seeded Latin-hypercube points of
the input box (through :func:`chem_apc.optimization.executor.make_executor`) and keeps the
best feasible optimum; ``res.starts`` and ``res.distinct_optima`` say what was found.
"""

from __future__ import annotations

import enum
import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
CONTRADICTORY_LIMITS = "Contradictory_Limits"
INFEASIBLE = ("Infeasible_Problem_Detected", "Restoration_Failed", CONTRADICTORY_LIMITS)


class EconomicStatus(enum.StrEnum):
    """Outcome of one economic optimisation."""

    OPTIMAL = "optimal"
    INFEASIBLE = "infeasible"
    FAILED = "failed"


@dataclass
class Modifiers:
    """Modifier-adaptation terms (all default to zero: the plain model optimum).

    Attributes:
        u_ref: input at which the modifiers were computed [input units].
        gradient: ``lambda``, added to the profit gradient [profit unit / input unit].
        constraint_bias: ``eps`` per constraint of :attr:`EconomicOptimizer.constraint_names`.
        constraint_gradient: ``gamma`` (constraints x inputs), same order.
        plant_constraints: the plant's measured value of every constraint (same order) at
            ``u_ref``, where known (``None``: not measured); gives ``plant_margins``.
    """

    u_ref: np.ndarray
    gradient: np.ndarray
    constraint_bias: np.ndarray
    constraint_gradient: np.ndarray
    plant_constraints: np.ndarray | None = None


@dataclass
class EconomicResult:
    """One economic optimum, in the model's units.

    Attributes:
        status: optimal, infeasible or failed; ``solver_status`` is IPOPT's.
        x, u, y: steady state, inputs and every output at the returned point.
        profit: the model's profit rate at (x, u) [economics unit, e.g. $/h], modifiers
            not included.
        constraints: value of every constraint and limited output in the problem that was
            solved, by name: the model's value plus its modifiers ``eps + gamma (u -
            u_ref)`` (the model's own value without modifiers).
        margins: distance of each constraint, limited output and input to its nearest
            limit in the problem solved (modified; negative: violated), by name.
        active: names whose margin (modified) is within ``active_tol`` of their scale.
        model_constraints, model_margins: the same for the unmodified model at (x, u)
            (equal to ``constraints``, ``margins`` without modifiers).
        plant_margins: the plant's measured margins of the constraints at the point where
            the modifiers were computed (``Modifiers.plant_constraints``), where known;
            empty otherwise.
        iterations, solve_time_s: IPOPT iterations (best start) and wall time of all starts.
        starts: solves run (1 + multistart); distinct_optima: distinct feasible optima.
        message: one line for humans.
    """

    status: EconomicStatus
    solver_status: str
    x: np.ndarray
    u: np.ndarray
    y: np.ndarray
    profit: float
    constraints: dict[str, float] = field(default_factory=dict)
    margins: dict[str, float] = field(default_factory=dict)
    active: tuple[str, ...] = ()
    model_constraints: dict[str, float] = field(default_factory=dict)
    model_margins: dict[str, float] = field(default_factory=dict)
    plant_margins: dict[str, float] = field(default_factory=dict)
    iterations: int = 0
    solve_time_s: float = 0.0
    starts: int = 1
    distinct_optima: int = 1
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status is EconomicStatus.OPTIMAL


def _scales(variables) -> np.ndarray:
    return np.array([v.scale for v in variables], float)


class EconomicOptimizer:
    """Maximise a model's steady-state profit rate; built once, solved many times.

    Args:
        model: a model with :meth:`economics` (``model.profit_p`` not ``None``).
        extra_limits: ``{name: (lower, upper)}`` on inputs, states, outputs or the model's
            constraints, on top of the model's own bounds (``None`` or ``+-inf``: none).
            A limit on an output or a model constraint is a constraint of the NLP, which
            modifiers move, even when a state has the same name (``X_G``, a state measured
            as an output); a limit on a state that is no output is a fixed state bound
            (:attr:`fixed_state_limits`: no modifier can move it).
        multistart: extra starts from seeded Latin-hypercube points of the input box.
        executor: an :class:`~chem_apc.optimization.executor.Executor` for the extra
            starts (default: in this process).
        active_tol: margin (fraction of the variable's scale) under which a limit is active.
        feasibility_tol: largest constraint violation (fraction of scale) of an optimum.
        seed: seed of the multi-start points.
        tolerance: IPOPT's ``tol`` (its acceptable level is 1000 times larger).
    """

    def __init__(
        self,
        model: ProcessModel,
        extra_limits: Mapping[str, tuple[float, float]] | None = None,
        multistart: int = 0,
        executor: Any = None,
        active_tol: float = 1e-5,
        feasibility_tol: float = 1e-6,
        max_iterations: int = 500,
        seed: int = 0,
        tolerance: float = 1e-10,
    ) -> None:
        if model.profit_p is None:
            raise ConfigError(
                f"model '{model.name}' has no economics(); an economic optimiser needs a "
                "profit rate: implement economics(x, u, d) on the model"
            )
        if int(multistart) < 0:
            raise ConfigError(f"multistart must be >= 0, got {multistart}")
        self.model = model
        self.multistart = int(multistart)
        self.executor = executor
        self.active_tol = float(active_tol)
        self.feasibility_tol = float(feasibility_tol)
        self.seed = int(seed)
        self._max_iterations = int(max_iterations)
        self._tol = float(tolerance)
        self.constraint_names: tuple[str, ...] = model.constraint_names + model.output_names
        self.ng = len(self.constraint_names)
        self.x_nom, self.u_nom = model.nominal_state(), model.nominal_input()
        self.sx, self.su = _scales(model.states), _scales(model.inputs)
        self.sg = np.concatenate([self._constraint_scales(), _scales(model.outputs)])
        self._limits: dict[str, tuple[float, float]] = {}
        self.set_limits(extra_limits or {})
        self._build()
        self._guess: np.ndarray | None = None
        self._plant_values: np.ndarray | None = None
        self.last_optimal: EconomicResult | None = None
        self.solves = 0

    def _constraint_scales(self) -> np.ndarray:
        """A magnitude per model constraint: its largest finite limit (at least 1)."""
        m = self.model
        if not m.constraint_names:
            return np.zeros(0)
        point = (self.x_nom, self.u_nom, m.nominal_disturbance(), m.parameter_vector())
        _, lo, hi = (np.asarray(v, float).ravel() for v in m.constraints_p(*point))
        lo = np.where(np.isfinite(lo), np.abs(lo), 0.0)
        hi = np.where(np.isfinite(hi), np.abs(hi), 0.0)
        return np.maximum(np.maximum(lo, hi), 1.0)

    # ------------------------------------------------------------------ limits
    @property
    def limit_names(self) -> tuple[str, ...]:
        """Names a limit may be set on: inputs, states, outputs, model constraints."""
        m = self.model
        return m.input_names + m.state_names + m.output_names + m.constraint_names

    def set_limits(self, limits: Mapping[str, tuple[float, float]]) -> None:
        """Replace the scenario's extra limits (bound vectors only: no rebuild)."""
        checked: dict[str, tuple[float, float]] = {}
        for name, pair in dict(limits).items():
            if name not in self.limit_names:
                raise ConfigError(
                    f"limit on '{name}': model '{self.model.name}' has no such input, state, "
                    f"output or constraint; choose from {list(self.limit_names)}"
                )
            try:
                lo, hi = (float(v) for v in pair)
            except (TypeError, ValueError) as exc:
                msg = f"limit on '{name}' must be (lower, upper), got {pair!r}"
                raise ConfigError(msg) from exc
            if math.isnan(lo) or math.isnan(hi) or lo > hi:
                raise ConfigError(f"limit on '{name}': need lower <= upper, got ({lo}, {hi})")
            checked[name] = (lo, hi)
        self._limits = checked

    @property
    def limits(self) -> dict[str, tuple[float, float]]:
        """The scenario's extra limits now in force."""
        return dict(self._limits)

    @property
    def fixed_state_limits(self) -> tuple[str, ...]:
        """Limited names that are states only (no output, no constraint of that name):
        fixed bounds of the NLP, which no modifier moves."""
        return tuple(
            n
            for n in self._limits
            if n in self.model.state_names and n not in self.constraint_names
        )

    @property
    def limited_constraints(self) -> tuple[str, ...]:
        """Names of :attr:`constraint_names` with a finite limit: the model's constraints
        (their own bounds) and the outputs limited by the scenario."""
        m = self.model
        return m.constraint_names + tuple(n for n in m.output_names if n in self._limits)

    # ------------------------------------------------------------------ build
    def _build(self) -> None:
        m = self.model
        zx, zu = ca.SX.sym("zx", m.nx), ca.SX.sym("zu", m.nu)
        d, p = ca.SX.sym("d", m.nd), ca.SX.sym("p", m.n_parameters)
        u_ref, lam = ca.SX.sym("u_ref", m.nu), ca.SX.sym("lam", m.nu)
        eps, gam = ca.SX.sym("eps", self.ng), ca.SX.sym("gam", self.ng * m.nu)
        x, u = self.x_nom + self.sx * zx, self.u_nom + self.su * zu
        rhs = m.f_p(x, u, d, p)
        residual = rhs if m.continuous else rhs - x
        g_model, _, _ = m.constraints_p(x, u, d, p)
        g = ca.vertcat(g_model, m.h_p(x, u, d, p))
        du = u - u_ref
        g_mod = g + eps + ca.reshape(gam, self.ng, m.nu) @ du if m.nu else g + eps
        profit = m.profit_p(x, u, d, p)
        self.profit_scale = max(
            abs(float(m.profit(self.x_nom, self.u_nom, m.nominal_disturbance()))), 1.0
        )
        cost = -(profit + ca.dot(lam, du)) / self.profit_scale
        nlp = {
            "x": ca.vertcat(zx, zu),
            "p": ca.vertcat(d, p, u_ref, lam, eps, gam),
            "f": cost,
            "g": ca.vertcat(residual / self.sx, g_mod / self.sg),
        }
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "max_iter": self._max_iterations,
                "tol": self._tol,
                "acceptable_tol": 1e3 * self._tol,
            },
        }
        self.solver = ca.nlpsol(f"{m.name}_economic", "ipopt", nlp, opts)
        self._evaluate = ca.Function(
            "economic_point", [zx, zu, d, p], [profit, g, m.h_p(x, u, d, p), residual]
        )
        self._bounds = ca.Function("constraint_bounds", [p], list(m.constraints_p(x, u, d, p)[1:]))

    # ------------------------------------------------------------------ solve
    def optimize(
        self,
        d=None,
        parameters: Mapping[str, float] | None = None,
        initial_guess=None,
        modifiers: Modifiers | None = None,
    ) -> EconomicResult:
        """The economic optimum for disturbances ``d`` and parameter values.

        Args:
            d: every model disturbance [model units] (default: nominal).
            parameters: ``{name: value}`` on top of the model's values (prices, adapted
                constants); no rebuild.
            initial_guess: an :class:`EconomicResult`, an input vector, or ``(x, u)``
                (default: the last optimum, else the nominal point).
            modifiers: modifier-adaptation terms (default: none).

        Never raises on numerical trouble: the status says what happened.
        """
        m = self.model
        d = m.nominal_disturbance() if d is None else np.asarray(d, float).ravel()
        if d.size != m.nd:
            raise ConfigError(f"d must have {m.nd} values {list(m.disturbance_names)}")
        pv = m.parameter_vector(parameters)
        pvec = np.concatenate([d, pv, self._modifier_vector(modifiers)])
        self._plant_values = self._plant_vector(modifiers)
        start = time.perf_counter()
        results = [self._solve_from(self._start_point(initial_guess), pvec)]
        if self.multistart:
            results += self._multistart(pvec)
        best = self._best(results)
        elapsed = time.perf_counter() - start
        return self._finish(best, results, pvec, elapsed)

    def _solve_from(self, w0: np.ndarray, pvec: np.ndarray) -> tuple[np.ndarray, str, int, float]:
        lbx, ubx, lbg, ubg = self._bound_vectors(pvec)
        if np.any(lbx > ubx) or np.any(lbg > ubg):
            return w0, CONTRADICTORY_LIMITS, 0, math.inf
        w0 = np.clip(w0, lbx, ubx)
        try:
            sol = self.solver(x0=w0, p=pvec, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg)
            stats = self.solver.stats()
            status = str(stats.get("return_status", "unknown"))
            # IPOPT may end a hair outside a bound (its bound relaxation): back onto it
            w = np.clip(np.asarray(sol["x"], float).ravel(), lbx, ubx)
            return w, status, int(stats.get("iter_count", 0)), float(sol["f"])
        except Exception as exc:  # CasADi raises on evaluation errors (NaN parameters)
            return w0, f"exception: {exc}", 0, math.inf

    def _bound_vectors(self, pvec: np.ndarray):
        m = self.model
        pv = pvec[m.nd : m.nd + m.n_parameters]
        ulo, uhi = m.bounds("inputs")
        xlo, xhi = m.bounds("states")
        ulo, uhi = self._tighten(m.input_names, ulo, uhi)
        xlo, xhi = self._tighten(m.state_names, xlo, xhi, skip=self.constraint_names)
        glo_m, ghi_m = (np.asarray(v, float).ravel() for v in self._bounds(pv))
        glo = np.concatenate([glo_m, np.full(m.ny, -np.inf)])
        ghi = np.concatenate([ghi_m, np.full(m.ny, np.inf)])
        glo, ghi = self._tighten(self.constraint_names, glo, ghi)
        lbx = np.concatenate([(xlo - self.x_nom) / self.sx, (ulo - self.u_nom) / self.su])
        ubx = np.concatenate([(xhi - self.x_nom) / self.sx, (uhi - self.u_nom) / self.su])
        lbg = np.concatenate([np.zeros(m.nx), glo / self.sg])
        ubg = np.concatenate([np.zeros(m.nx), ghi / self.sg])
        return lbx, ubx, lbg, ubg

    def _tighten(self, names, lo: np.ndarray, hi: np.ndarray, skip: tuple[str, ...] = ()):
        lo, hi = lo.copy(), hi.copy()
        for i, n in enumerate(names):
            if n in self._limits and n not in skip:
                a, b = self._limits[n]
                lo[i], hi[i] = max(lo[i], a), min(hi[i], b)
        return lo, hi

    def _plant_vector(self, mod: Modifiers | None) -> np.ndarray | None:
        if mod is None or mod.plant_constraints is None:
            return None
        values = np.asarray(mod.plant_constraints, float).ravel()
        if values.size != self.ng:
            raise ConfigError(
                f"plant_constraints needs {self.ng} values {list(self.constraint_names)}"
            )
        return values

    def _modifier_vector(self, mod: Modifiers | None) -> np.ndarray:
        m = self.model
        if mod is None:
            return np.zeros(2 * m.nu + self.ng + self.ng * m.nu)
        gam = np.asarray(mod.constraint_gradient, float).reshape(self.ng, m.nu)
        parts = [mod.u_ref, mod.gradient, mod.constraint_bias, gam.ravel(order="F")]
        return np.concatenate([np.asarray(v, float).ravel() for v in parts])

    def _start_point(self, guess) -> np.ndarray:
        m = self.model
        if guess is None:
            if self._guess is not None:
                return self._guess.copy()
            return np.zeros(m.nx + m.nu)
        if isinstance(guess, EconomicResult):
            x, u = guess.x, guess.u
        elif isinstance(guess, tuple) and len(guess) == 2:
            x, u = (np.asarray(v, float).ravel() for v in guess)
        else:
            u = np.asarray(guess, float).ravel()
            x = self._steady_state_or_nominal(u)
        return np.concatenate([(x - self.x_nom) / self.sx, (u - self.u_nom) / self.su])

    def _steady_state_or_nominal(self, u: np.ndarray) -> np.ndarray:
        try:
            return self.model.solve_steady_state(u)
        except Exception:  # no steady state from the nominal guess: start from nominal
            return self.x_nom.copy()

    def _multistart(self, pvec: np.ndarray) -> list:
        points = self.start_points(self.multistart)
        if self.executor is None or getattr(self.executor, "name", "") == "inprocess":
            return [self._solve_from(w0, pvec) for w0 in points]
        spec = (type(self.model), dict(self.model.p), self._limits)
        items = [(spec, w0, pvec) for w0 in points]
        return list(self.executor.map(_solve_task, items))

    def start_points(self, n: int) -> list[np.ndarray]:
        """``n`` seeded Latin-hypercube starts in the (limited) input box, scaled."""
        m = self.model
        rng = np.random.default_rng(self.seed + self.solves)
        lbx, ubx, _, _ = self._bound_vectors(np.zeros(m.nd + m.n_parameters))
        lo = np.where(np.isfinite(lbx[m.nx :]), lbx[m.nx :], -1.0)
        hi = np.where(np.isfinite(ubx[m.nx :]), ubx[m.nx :], 1.0)
        strata = np.array([rng.permutation(n) for _ in range(m.nu)]).T
        unit = (strata + rng.random((n, m.nu))) / n
        points = []
        for row in unit:
            zu = lo + row * (hi - lo)
            x = self._steady_state_or_nominal(self.u_nom + self.su * zu)
            points.append(np.concatenate([(x - self.x_nom) / self.sx, zu]))
        return points

    # ------------------------------------------------------------------ results
    def _violation(self, w: np.ndarray, pvec: np.ndarray) -> float:
        m = self.model
        lbx, ubx, lbg, ubg = self._bound_vectors(pvec)
        d, pv = pvec[: m.nd], pvec[m.nd : m.nd + m.n_parameters]
        mod = pvec[m.nd + m.n_parameters :]
        zx, zu = w[: m.nx], w[m.nx :]
        _, g, _, residual = (np.asarray(v, float).ravel() for v in self._evaluate(zx, zu, d, pv))
        g_mod = g + self._modified_shift(mod, zu)
        viol = np.concatenate(
            [
                np.abs(residual / self.sx),
                np.maximum(lbg[m.nx :] - g_mod / self.sg, 0.0),
                np.maximum(g_mod / self.sg - ubg[m.nx :], 0.0),
                np.maximum(lbx - w, 0.0),
                np.maximum(w - ubx, 0.0),
            ]
        )
        return float(np.max(viol, initial=0.0)) if np.all(np.isfinite(viol)) else math.inf

    def _modified_shift(self, mod: np.ndarray, zu: np.ndarray) -> np.ndarray:
        m = self.model
        u_ref = mod[: m.nu]
        eps = mod[2 * m.nu : 2 * m.nu + self.ng]
        gam = mod[2 * m.nu + self.ng :].reshape(self.ng, m.nu, order="F")
        return eps + gam @ (self.u_nom + self.su * zu - u_ref)

    def _classify(self, status: str, violation: float) -> EconomicStatus:
        if status in ACCEPTED and violation <= self.feasibility_tol:
            return EconomicStatus.OPTIMAL
        if status in INFEASIBLE or (not status.startswith("exception") and violation > 1e-3):
            return EconomicStatus.INFEASIBLE
        return EconomicStatus.FAILED

    def _best(self, results: list) -> tuple:
        feasible = [r for r in results if r[1] in ACCEPTED and math.isfinite(r[3])]
        return min(feasible, key=lambda r: r[3]) if feasible else results[0]

    def _finish(self, best, results, pvec: np.ndarray, elapsed: float) -> EconomicResult:
        m = self.model
        w, status, iters, _ = best
        d, pv = pvec[: m.nd], pvec[m.nd : m.nd + m.n_parameters]
        violation = self._violation(w, pvec)
        verdict = self._classify(status, violation)
        zx, zu = w[: m.nx], w[m.nx :]
        x, u = self.x_nom + self.sx * zx, self.u_nom + self.su * zu
        try:
            profit, g, y, _ = (np.asarray(v, float).ravel() for v in self._evaluate(zx, zu, d, pv))
        except Exception:  # a NaN parameter: nothing to evaluate
            profit, g, y = np.array([math.nan]), np.full(self.ng, math.nan), np.full(m.ny, math.nan)
        g_mod = g + self._modified_shift(pvec[m.nd + m.n_parameters :], zu)
        margins = self._margins(u, g_mod, pvec)
        active = tuple(
            n for n, v in margins.items() if abs(v) <= self.active_tol * self._scale_of(n)
        )
        optima = [r[3] for r in results if r[1] in ACCEPTED and math.isfinite(r[3])]
        result = EconomicResult(
            status=verdict,
            solver_status=status,
            x=x,
            u=u,
            y=y,
            profit=float(profit[0]),
            constraints=self._constraint_values(g_mod),
            margins=margins,
            active=active,
            model_constraints=self._constraint_values(g),
            model_margins=self._margins(u, g, pvec),
            plant_margins=self._plant_margins(self._plant_values, pvec),
            iterations=iters,
            solve_time_s=elapsed,
            starts=len(results),
            distinct_optima=_distinct(optima),
            message=self._message(verdict, status, violation),
        )
        self.solves += 1
        if result.ok:
            self._guess = w.copy()
            self.last_optimal = result
        return result

    def _constraint_values(self, g: np.ndarray) -> dict[str, float]:
        m = self.model
        names = list(m.constraint_names) + [n for n in m.output_names if n in self._limits]
        return {n: float(g[self.constraint_names.index(n)]) for n in names}

    def _plant_margins(self, plant: np.ndarray | None, pvec) -> dict[str, float]:
        """Margins of the plant's measured constraint values (no inputs), where known."""
        if plant is None:
            return {}
        margins = self._margins(np.full(self.model.nu, np.nan), plant, pvec)
        return {n: v for n, v in margins.items() if n in self.constraint_names}

    def _margins(self, u, g, pvec) -> dict[str, float]:
        m = self.model
        lbx, ubx, lbg, ubg = self._bound_vectors(pvec)
        out: dict[str, float] = {}
        ulo, uhi = self.u_nom + self.su * lbx[m.nx :], self.u_nom + self.su * ubx[m.nx :]
        for i, n in enumerate(m.input_names):
            out[n] = float(min(u[i] - ulo[i], uhi[i] - u[i]))
        glo, ghi = lbg[m.nx :] * self.sg, ubg[m.nx :] * self.sg
        for i, n in enumerate(self.constraint_names):
            if math.isfinite(glo[i]) or math.isfinite(ghi[i]):
                out[n] = float(min(g[i] - glo[i], ghi[i] - g[i]))
        return out

    def _scale_of(self, name: str) -> float:
        m = self.model
        if name in m.input_names:
            return float(self.su[m.input_names.index(name)])
        return float(self.sg[self.constraint_names.index(name)])

    def _message(self, verdict: EconomicStatus, status: str, violation: float) -> str:
        if verdict is EconomicStatus.OPTIMAL:
            return f"economic optimum found ({status})"
        if verdict is EconomicStatus.INFEASIBLE:
            return (
                f"no feasible steady state within the limits ({status}, violation "
                f"{violation:.3g}); keep the previous targets and relax a limit"
            )
        return f"economic optimisation failed ({status}); keep the previous targets"


def _distinct(values: list[float], rel: float = 1e-6) -> int:
    kept: list[float] = []
    for v in sorted(values):
        if not kept or abs(v - kept[-1]) > rel * max(1.0, abs(v)):
            kept.append(v)
    return len(kept)


_WORKER_CACHE: dict[Any, EconomicOptimizer] = {}


def _solve_task(item) -> tuple[np.ndarray, str, int, float]:
    """One start of a multi-start check, in a worker process (optimiser built once there)."""
    (cls, params, limits), w0, pvec = item
    key = (cls, tuple(sorted(params.items())), tuple(sorted(limits.items())))
    opt = _WORKER_CACHE.get(key)
    if opt is None:
        opt = _WORKER_CACHE[key] = EconomicOptimizer(cls(**params), extra_limits=limits)
    return opt._solve_from(np.asarray(w0, float), np.asarray(pvec, float))
