"""The process-model core: every plant is described once, here, and everything else
(simulator, estimators, MPC, RTO) is built from that description.

A model declares named, unit-carrying variables and writes its dynamics as CasADi
expressions. Subclasses set the class attributes and implement :meth:`ProcessModel.dynamics`
(and, where they differ from the states, :meth:`ProcessModel.measurement`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import ClassVar

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError


@dataclass(frozen=True)
class Variable:
    """A named process variable.

    Attributes:
        name: identifier used in topics, YAML and result tables.
        unit: engineering unit, for example ``"K"`` or ``"m3/min"``.
        lower, upper: physical limits (``-inf``/``inf`` when unbounded).
        nominal: value at the model's nominal operating point.
        description: one line for humans.
        rate_limit: largest change per model time unit (manipulated variables only).
    """

    name: str
    unit: str
    lower: float = -math.inf
    upper: float = math.inf
    nominal: float = 0.0
    description: str = ""
    rate_limit: float = math.inf

    @property
    def scale(self) -> float:
        """A characteristic magnitude for scaling optimisation problems (same unit)."""
        if math.isfinite(self.lower) and math.isfinite(self.upper) and self.upper > self.lower:
            return self.upper - self.lower
        return max(abs(self.nominal), 1.0)


@dataclass(frozen=True)
class Parameter:
    """A fixed model constant that a scenario YAML may override."""

    name: str
    value: float
    unit: str
    description: str = ""


@dataclass(frozen=True)
class Objective:
    """A named objective that a study or an RTO can pick by name.

    Attributes:
        name: identifier (for example ``"productivity"``).
        unit: engineering unit of its value.
        sense: ``"max"`` or ``"min"``.
        description: one line for humans.
    """

    name: str
    unit: str
    sense: str
    description: str = ""

    def __post_init__(self) -> None:
        if self.sense not in ("max", "min"):
            raise ConfigError(f"objective '{self.name}': sense must be 'max' or 'min'")


def _names(variables: Sequence[Variable]) -> tuple[str, ...]:
    return tuple(v.name for v in variables)


class ProcessModel:
    """Base class of every plant model.

    Class attributes (set by subclasses):
        name: registry key.
        states, inputs, disturbances, outputs: the variables. ``inputs`` are the
            manipulated variables (MVs); ``outputs`` the measured/controlled variables.
        parameters: constants that ``__init__`` keyword arguments may override.
        time_unit, seconds_per_time_unit: the model's time axis (``"min"``, 60.0).
        sample_time: default control interval [time_unit].
        continuous: ``True`` when :meth:`dynamics` returns dx/dt, ``False`` when it
            returns x[k+1] of a discrete-time model with period ``sample_time``.
    """

    name: ClassVar[str] = ""
    description: ClassVar[str] = ""
    states: ClassVar[tuple[Variable, ...]] = ()
    inputs: ClassVar[tuple[Variable, ...]] = ()
    disturbances: ClassVar[tuple[Variable, ...]] = ()
    outputs: ClassVar[tuple[Variable, ...]] = ()
    parameters: ClassVar[tuple[Parameter, ...]] = ()
    objectives: ClassVar[tuple[Objective, ...]] = ()
    time_unit: ClassVar[str] = "min"
    seconds_per_time_unit: ClassVar[float] = 60.0
    sample_time: ClassVar[float] = 1.0
    continuous: ClassVar[bool] = True

    def __init__(self, **parameter_overrides: float) -> None:
        known = {p.name: p.value for p in self.parameters}
        unknown = sorted(set(parameter_overrides) - set(known))
        if unknown:
            raise ConfigError(
                f"model '{self.name}' has no parameter(s) {unknown}; "
                f"known parameters: {sorted(known)}"
            )
        for key, value in parameter_overrides.items():
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ConfigError(
                    f"model parameter '{key}' must be a number, "
                    f"got {value!r} ({type(value).__name__})"
                )
            if not math.isfinite(float(value)):
                raise ConfigError(f"model parameter '{key}' must be finite, got {value!r}")
        known.update({k: float(v) for k, v in parameter_overrides.items()})
        self.p: dict[str, float] = known

    # ----------------------------------------------------------------- to implement
    def dynamics(self, x: dict, u: dict, d: dict) -> Sequence:
        """Return dx/dt (continuous) or x[k+1] (discrete) in the order of ``states``.

        ``x``, ``u``, ``d`` map variable names to CasADi scalars. A steady-state-only
        model (no states) needs no dynamics.
        """
        if not self.states:
            return []
        raise NotImplementedError(f"model '{self.name}' must implement dynamics()")

    def measurement(self, x: dict, u: dict, d: dict) -> Sequence:
        """Return the outputs in the order of ``outputs``; default: the states."""
        return [x[v.name] for v in self.outputs]

    def economics(self, x: dict, u: dict, d: dict):
        """Return the profit rate as a CasADi expression, or ``None`` if not defined."""
        return None

    def objective_expressions(self, x: dict, u: dict, d: dict) -> dict:
        """The declared ``objectives`` as CasADi expressions ``{name: expr}``.

        A model that declares ``objectives`` returns one expression for each, in their
        units; none by default.
        """
        return {}

    def steady_state_constraints(self, x: dict, u: dict, d: dict) -> dict:
        """Operating constraints of the steady state: ``{name: (expr, lower, upper)}``.

        Used by steady-state optimisation (RTO); none by default.
        """
        return {}

    # ----------------------------------------------------------------- names
    @property
    def state_names(self) -> tuple[str, ...]:
        return _names(self.states)

    @property
    def input_names(self) -> tuple[str, ...]:
        return _names(self.inputs)

    @property
    def disturbance_names(self) -> tuple[str, ...]:
        return _names(self.disturbances)

    @property
    def output_names(self) -> tuple[str, ...]:
        return _names(self.outputs)

    @property
    def nx(self) -> int:
        return len(self.states)

    @property
    def nu(self) -> int:
        return len(self.inputs)

    @property
    def nd(self) -> int:
        return len(self.disturbances)

    @property
    def ny(self) -> int:
        return len(self.outputs)

    def index(self, kind: str, name: str) -> int:
        """Position of variable ``name`` among ``kind`` ('states', 'inputs', ...)."""
        names = _names(getattr(self, kind))
        if name not in names:
            raise ConfigError(
                f"model '{self.name}' has no {kind[:-1]} '{name}'; it has {list(names)}"
            )
        return names.index(name)

    # ----------------------------------------------------------------- nominal point
    def nominal_state(self) -> np.ndarray:
        return np.array([v.nominal for v in self.states], dtype=float)

    def nominal_input(self) -> np.ndarray:
        return np.array([v.nominal for v in self.inputs], dtype=float)

    def nominal_disturbance(self) -> np.ndarray:
        return np.array([v.nominal for v in self.disturbances], dtype=float)

    def bounds(self, kind: str) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper limits of ``kind`` ('states', 'inputs', 'outputs', ...)."""
        variables = getattr(self, kind)
        return (
            np.array([v.lower for v in variables], dtype=float),
            np.array([v.upper for v in variables], dtype=float),
        )

    # ----------------------------------------------------------------- CasADi
    @cached_property
    def symbols(self) -> tuple[ca.SX, ca.SX, ca.SX]:
        """The symbolic state, input and disturbance vectors (x, u, d)."""
        return ca.SX.sym("x", self.nx), ca.SX.sym("u", self.nu), ca.SX.sym("d", self.nd)

    def _as_dicts(self, x, u, d) -> tuple[dict, dict, dict]:
        return (
            {n: x[i] for i, n in enumerate(self.state_names)},
            {n: u[i] for i, n in enumerate(self.input_names)},
            {n: d[i] for i, n in enumerate(self.disturbance_names)},
        )

    @cached_property
    def f(self) -> ca.Function:
        """``f(x, u, d)``: dx/dt [state unit / time_unit] or x[k+1] for discrete models."""
        x, u, d = self.symbols
        rhs = self.dynamics(*self._as_dicts(x, u, d))
        return ca.Function(
            "f", [x, u, d], [ca.vertcat(*rhs) if self.nx else ca.SX(0, 1)], ["x", "u", "d"], ["rhs"]
        )

    @cached_property
    def h(self) -> ca.Function:
        """``h(x, u, d)``: the outputs in the order of ``outputs``."""
        x, u, d = self.symbols
        y = self.measurement(*self._as_dicts(x, u, d))
        return ca.Function("h", [x, u, d], [ca.vertcat(*y)], ["x", "u", "d"], ["y"])

    @cached_property
    def profit(self) -> ca.Function | None:
        """``profit(x, u, d)`` when the model has economics, else ``None``."""
        x, u, d = self.symbols
        expr = self.economics(*self._as_dicts(x, u, d))
        if expr is None:
            return None
        return ca.Function("profit", [x, u, d], [expr], ["x", "u", "d"], ["profit"])

    @cached_property
    def objective_function(self) -> ca.Function | None:
        """``objectives(x, u, d)`` -> one output per declared objective, or ``None``."""
        if not self.objectives:
            return None
        x, u, d = self.symbols
        exprs = self.objective_expressions(*self._as_dicts(x, u, d))
        names = [o.name for o in self.objectives]
        if sorted(exprs) != sorted(names):
            raise ConfigError(
                f"model '{self.name}': objective_expressions() must return exactly "
                f"{names}, got {sorted(exprs)}"
            )
        return ca.Function(
            "objectives", [x, u, d], [exprs[n] for n in names], ["x", "u", "d"], names
        )

    def objective(self, name: str) -> Objective:
        """The declared objective ``name``; a ConfigError lists the declared ones."""
        for o in self.objectives:
            if o.name == name:
                return o
        raise ConfigError(
            f"model '{self.name}' declares no objective '{name}'; "
            f"it declares {[o.name for o in self.objectives]}"
        )

    def evaluate_rhs(self, x, u, d) -> np.ndarray:
        """Numeric ``f(x, u, d)`` as a flat array."""
        return np.asarray(self.f(x, u, d), dtype=float).ravel()

    def evaluate_outputs(self, x, u, d) -> np.ndarray:
        """Numeric ``h(x, u, d)`` as a flat array."""
        return np.asarray(self.h(x, u, d), dtype=float).ravel()

    @cached_property
    def _jacobians(self) -> ca.Function:
        x, u, d = self.symbols
        rhs, y = self.f(x, u, d), self.h(x, u, d)
        return ca.Function(
            "model_jacobians",
            [x, u, d],
            [
                ca.jacobian(rhs, x),
                ca.jacobian(rhs, u),
                ca.jacobian(rhs, d),
                ca.jacobian(y, x),
                ca.jacobian(y, u),
                ca.jacobian(y, d),
            ],
        )

    def linearize(self, x0, u0, d0) -> dict[str, np.ndarray]:
        """Jacobians of ``f`` and ``h`` at (x0, u0, d0).

        Returns a dict with keys ``A, B, Bd, C, D, Dd`` (continuous-time for continuous
        models, discrete-time for discrete ones).
        """
        values = self._jacobians(x0, u0, d0)
        keys = ("A", "B", "Bd", "C", "D", "Dd")
        return {k: np.asarray(ca.DM(v), dtype=float) for k, v in zip(keys, values)}

    def describe(self) -> str:
        """A human-readable table of the model's variables."""
        lines = [f"{self.name}: {self.description}"]
        for kind in ("states", "inputs", "disturbances", "outputs"):
            for v in getattr(self, kind):
                lines.append(
                    f"  {kind[:-1]:<11} {v.name:<16} [{v.unit}] "
                    f"{v.lower:g}..{v.upper:g} nominal {v.nominal:g}"
                )
        return "\n".join(lines)


class LinearStateSpaceModel(ProcessModel):
    """A discrete-time linear plant ``x+ = A x + B u + Bd d``, ``y = C x``.

    Subclasses set ``A``, ``B``, ``C`` (and ``Bd`` if there are disturbances) as nested
    lists or arrays; variables are deviations from an operating point.
    """

    continuous: ClassVar[bool] = False
    A: ClassVar[Sequence] = ()
    B: ClassVar[Sequence] = ()
    C: ClassVar[Sequence] = ()
    Bd: ClassVar[Sequence] = ()

    def matrices(self) -> dict[str, np.ndarray]:
        """A, B, Bd, C as numpy arrays with consistent shapes."""
        a = np.asarray(self.A, dtype=float).reshape(self.nx, self.nx)
        b = np.asarray(self.B, dtype=float).reshape(self.nx, self.nu)
        c = np.asarray(self.C, dtype=float).reshape(self.ny, self.nx)
        bd = (
            np.asarray(self.Bd, dtype=float).reshape(self.nx, self.nd)
            if self.nd
            else np.zeros((self.nx, 0))
        )
        return {"A": a, "B": b, "Bd": bd, "C": c}

    def dynamics(self, x, u, d):
        m = self.matrices()
        xv = ca.vertcat(*[x[n] for n in self.state_names])
        uv = ca.vertcat(*[u[n] for n in self.input_names])
        nxt = ca.mtimes(ca.DM(m["A"]), xv) + ca.mtimes(ca.DM(m["B"]), uv)
        if self.nd:
            dv = ca.vertcat(*[d[n] for n in self.disturbance_names])
            nxt = nxt + ca.mtimes(ca.DM(m["Bd"]), dv)
        return [nxt[i] for i in range(self.nx)]

    def measurement(self, x, u, d):
        c = self.matrices()["C"]
        xv = ca.vertcat(*[x[n] for n in self.state_names])
        y = ca.mtimes(ca.DM(c), xv)
        return [y[i] for i in range(self.ny)]


def vector_from_mapping(values: Mapping[str, float], names: Sequence[str], what: str) -> np.ndarray:
    """Order a {name: value} mapping as a vector; refuse missing or unknown names."""
    missing = [n for n in names if n not in values]
    extra = [n for n in values if n not in names]
    if missing or extra:
        raise ConfigError(
            f"{what}: expected exactly {list(names)}; missing {missing}, unknown {extra}"
        )
    return np.array([float(values[n]) for n in names], dtype=float)
