"""A two-objective steady-state problem on a model's declared objectives.

Decision variables are the model's inputs (and, for a model with states, its steady state
``f(x, u, d) = 0``); constraints are the input bounds, the model's state bounds and its
:meth:`~chem_apc.models.base.ProcessModel.steady_state_constraints`. Objectives are held
in minimisation form ``F = sign * f`` (``sign = -1`` for a declared ``"max"``), which is
what NSGA-II, the hypervolume and the epsilon-constraint solver work with; results are
reported back in the model's own units and senses.

A :class:`ModelSpec` (model name, user module, parameter overrides) is plain data: it is
what travels to pool and Ray workers, which build the model once per process
(:func:`build_problem` caches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from functools import cached_property

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.models.registry import create_model


@dataclass(frozen=True)
class ModelSpec:
    """Which model a study runs on: registry name, optional user module, overrides."""

    name: str
    module: str = ""
    parameters: tuple[tuple[str, float], ...] = ()

    @classmethod
    def of(cls, name: str, module: str = "", parameters: dict | None = None) -> ModelSpec:
        return cls(name, module, tuple(sorted((parameters or {}).items())))

    def create(self) -> ProcessModel:
        return create_model(self.name, dict(self.parameters), self.module)


@dataclass(frozen=True)
class ProblemSpec:
    """A model and the two objectives (names) a front trades off."""

    model: ModelSpec
    objectives: tuple[str, str]
    disturbance: tuple[float, ...] = field(default=())


_PROBLEMS: dict[ProblemSpec, ObjectiveProblem] = {}


def build_problem(spec: ProblemSpec) -> ObjectiveProblem:
    """The problem of ``spec``, built once per process."""
    problem = _PROBLEMS.get(spec)
    if problem is None:
        problem = _PROBLEMS[spec] = ObjectiveProblem(spec)
    return problem


class ObjectiveProblem:
    """Two declared objectives of a model over its steady-state feasible set.

    Attributes:
        model: the process model.
        names: the two objective names; ``objectives``: their declarations.
        sign: +1 for ``"min"``, -1 for ``"max"`` objectives (``F = sign * f``).
        d: the disturbance vector the problem is posed at.
    """

    def __init__(self, spec: ProblemSpec) -> None:
        self.spec = spec
        self.model = model = spec.model.create()
        if len(spec.objectives) != 2 or spec.objectives[0] == spec.objectives[1]:
            raise ConfigError(
                f"objectives: a front needs two different objectives, got {list(spec.objectives)}"
            )
        if model.objective_function is None:
            raise ConfigError(
                f"objectives: model '{model.name}' declares no objectives; declare "
                "'objectives' and objective_expressions() on the model"
            )
        self.objectives = tuple(model.objective(n) for n in spec.objectives)
        self.names = tuple(spec.objectives)
        self.sign = np.array([1.0 if o.sense == "min" else -1.0 for o in self.objectives])
        self.d = (
            np.asarray(spec.disturbance, float) if spec.disturbance else model.nominal_disturbance()
        )
        if self.d.size != model.nd:
            raise ConfigError(
                f"disturbance: model '{model.name}' has {model.nd} disturbances "
                f"{list(model.disturbance_names)}, got {self.d.size} values"
            )
        self.u_lo, self.u_hi = model.bounds("inputs")
        self.x_lo, self.x_hi = model.bounds("states")
        if not (np.all(np.isfinite(self.u_lo)) and np.all(np.isfinite(self.u_hi))):
            raise ConfigError(
                f"model '{model.name}': every input needs finite bounds for a Pareto study"
            )
        self._build_symbolic()

    # ------------------------------------------------------------------ symbolic
    def _build_symbolic(self) -> None:
        m = self.model
        x, u = ca.SX.sym("x", m.nx), ca.SX.sym("u", m.nu)
        d = ca.DM(self.d)
        values = m.objective_function(x, u, d)
        index = [o.name for o in m.objectives]
        picked = [values[index.index(n)] for n in self.names]
        self.F_sym = ca.vertcat(*[s * v for s, v in zip(self.sign, picked)])
        xd = {n: x[i] for i, n in enumerate(m.state_names)}
        ud = {n: u[i] for i, n in enumerate(m.input_names)}
        dd = {n: d[i] for i, n in enumerate(m.disturbance_names)}
        constraints = m.steady_state_constraints(xd, ud, dd)
        self.constraint_names = tuple(constraints)
        exprs = [c[0] for c in constraints.values()]
        self.g_sym = ca.vertcat(*exprs) if exprs else ca.SX(0, 1)
        self.g_lo = np.array([float(c[1]) for c in constraints.values()])
        self.g_hi = np.array([float(c[2]) for c in constraints.values()])
        residual = m.f(x, u, d)
        self.residual_sym = residual if m.continuous else residual - x
        self.x_sym, self.u_sym = x, u
        self.evaluate_fn = ca.Function(
            "front_eval",
            [x, u],
            [self.F_sym, self.g_sym, m.h(x, u, d)],
            ["x", "u"],
            ["F", "g", "y"],
        )
        self.residual_fn = ca.Function("residual", [x, u], [self.residual_sym])

    # ------------------------------------------------------------------ numeric
    @cached_property
    def steady_state_fn(self) -> ca.Function | None:
        """``x(u)`` by Newton from the nominal state, for models with states (else None)."""
        m = self.model
        if not m.nx:
            return None
        root = ca.rootfinder(
            "steady_state",
            "newton",
            self.residual_fn,
            {"error_on_fail": False, "max_iter": 100, "abstol": 1e-10},
        )
        return root

    def states_of(self, U: np.ndarray) -> np.ndarray:
        """Steady states (nx, N) of input columns ``U`` (nu, N); empty for nx = 0."""
        n = U.shape[1]
        if self.steady_state_fn is None:
            return np.zeros((0, n))
        x0 = np.repeat(self.model.nominal_state()[:, None], n, axis=1)
        return np.asarray(self.steady_state_fn(x0, U), float).reshape(self.model.nx, n)

    def evaluate(self, U: np.ndarray, X: np.ndarray | None = None) -> dict[str, np.ndarray]:
        """Objectives (minimisation form), constraint violation and outputs of ``U``.

        Args:
            U: inputs, shape (nu, N).
            X: steady states (nx, N); solved from ``U`` when omitted.

        Returns:
            ``{"F": (2, N), "violation": (n_viol, N) (<= 0 is feasible), "x", "y"}``.
        """
        U = np.atleast_2d(np.asarray(U, float))
        X = self.states_of(U) if X is None else np.asarray(X, float).reshape(self.model.nx, -1)
        n = U.shape[1]
        F, g, y = (np.asarray(v, float) for v in self.evaluate_fn(X, U))
        F, g = F.reshape(2, n), g.reshape(-1, n)
        parts = []
        for i in range(g.shape[0]):
            if math.isfinite(self.g_lo[i]):
                parts.append(self.g_lo[i] - g[i])
            if math.isfinite(self.g_hi[i]):
                parts.append(g[i] - self.g_hi[i])
        if self.model.nx:
            resid = np.asarray(self.residual_fn(X, U))
            scale = np.array([v.scale for v in self.model.states])[:, None]
            parts.append(np.max(np.abs(resid.reshape(self.model.nx, n)) / scale, axis=0) - 1e-8)
            for i in range(self.model.nx):
                if math.isfinite(self.x_lo[i]):
                    parts.append(self.x_lo[i] - X[i])
                if math.isfinite(self.x_hi[i]):
                    parts.append(X[i] - self.x_hi[i])
        violation = np.vstack(parts) if parts else np.zeros((0, n))
        return {"F": F, "violation": violation, "x": X, "y": y.reshape(self.model.ny, n)}

    def natural(self, F: np.ndarray) -> np.ndarray:
        """Objectives back in the model's senses: ``f = sign * F`` (rows = objectives)."""
        return self.sign[:, None] * np.asarray(F, float).reshape(2, -1)

    @property
    def n_violation(self) -> int:
        """Number of rows of ``evaluate()["violation"]``."""
        return int(self.evaluate(self.model.nominal_input()[:, None])["violation"].shape[0])
