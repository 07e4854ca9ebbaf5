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

from chem_apc.errors import ConfigError, SolverError
from chem_apc.models.parameters import Parameter, check_parameter

__all__ = ["LinearStateSpaceModel", "Objective", "Parameter", "ProcessModel", "Variable"]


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
        deviation: the value is a deviation from an operating point (0 = that point), not
            an absolute value; reports and the operator view say so.
    """

    name: str
    unit: str
    lower: float = -math.inf
    upper: float = math.inf
    nominal: float = 0.0
    description: str = ""
    rate_limit: float = math.inf
    deviation: bool = False

    @property
    def scale(self) -> float:
        """A characteristic magnitude for scaling optimisation problems (same unit)."""
        if math.isfinite(self.lower) and math.isfinite(self.upper) and self.upper > self.lower:
            return self.upper - self.lower
        return max(abs(self.nominal), 1.0)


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
        economics_unit: unit of the profit rate of :meth:`economics` (e.g. ``"$/h"``).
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
    economics_unit: ClassVar[str] = ""

    def __init__(self, **parameter_overrides: float) -> None:
        known = {p.name: p.value for p in self.parameters}
        unknown = sorted(set(parameter_overrides) - set(known))
        if unknown:
            raise ConfigError(
                f"model '{self.name}' has no parameter(s) {unknown}; "
                f"known parameters: {sorted(known)}"
            )
        declared = {p.name: p for p in self.parameters}
        for key, value in parameter_overrides.items():
            check_parameter(declared[key], value, self.name)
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

    # ----------------------------------------------------------------- parameters
    def parameter(self, name: str) -> Parameter:
        """The declared constant ``name`` (its unit, description and range)."""
        for p in self.parameters:
            if p.name == name:
                return p
        raise ConfigError(
            f"model '{self.name}' has no parameter '{name}'; "
            f"known parameters: {sorted(self.parameter_names)}"
        )

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """Names of the parameter vector ``p``, in the order of ``parameters``."""
        return tuple(p.name for p in self.parameters)

    @property
    def n_parameters(self) -> int:
        return len(self.parameters)

    def parameter_vector(self, overrides: Mapping[str, float] | None = None) -> np.ndarray:
        """The model's parameter values as the vector ``p`` (``overrides`` by name on top)."""
        values = dict(self.p)
        for key, value in dict(overrides or {}).items():
            if key not in values:
                raise ConfigError(
                    f"model '{self.name}' has no parameter '{key}'; "
                    f"known parameters: {sorted(values)}"
                )
            values[key] = check_parameter(self.parameter(key), value, self.name)
        return np.array([values[n] for n in self.parameter_names], dtype=float)

    def _symbolic_parameters(self, p_sym: ca.SX):
        """Context in which ``self.p`` holds the symbols of ``p_sym`` (restored after)."""
        model = self

        class _Swap:
            def __enter__(self_inner):
                self_inner.saved = model.p
                model.p = {n: p_sym[i] for i, n in enumerate(model.parameter_names)}

            def __exit__(self_inner, *exc):
                model.p = self_inner.saved
                return False

        return _Swap()

    @cached_property
    def _parametric(self) -> dict:
        """Every model expression as a CasADi function of (x, u, d, p), built once.

        The model's methods are evaluated with ``self.p`` bound to symbolic parameters.
        A model whose expressions cannot take symbolic parameters (a ``math.*`` call or a
        ``float()`` on a parameter) is built with its numeric values instead;
        :attr:`parametric` is then ``False`` and :attr:`parametric_error` says why.
        """
        x, u, d = self.symbols
        p = ca.SX.sym("p", self.n_parameters)
        numeric = self._expressions(x, u, d)
        try:
            with self._symbolic_parameters(p):
                exprs = self._expressions(x, u, d)
            error = self._compare_builds(numeric, exprs, (x, u, d, p))
        except Exception as exc:  # a user's model may call float() on a parameter
            error = repr(exc)
        if error:
            exprs = numeric
            error = (
                f"model '{self.name}' cannot take its parameters as symbols ({error}); "
                "use casadi functions (ca.exp, ca.log, ...) instead of math.* or float() "
                "on self.p[...] inside dynamics/measurement/economics"
            )
        return {"symbols": (x, u, d, p), "exprs": exprs, "error": error}

    def _compare_builds(self, numeric: dict, symbolic: dict, syms) -> str:
        """'' when both builds agree at the nominal point; else what differs.

        ``math.log`` of a CasADi symbol silently gives NaN, so a symbolic build is only
        trusted when it reproduces the numeric one.
        """
        keys = [k for k in ("rhs", "y", "profit", "g", "g_lo", "g_hi") if numeric[k] is not None]
        keys += [f"objective:{k}" for k in numeric["objectives"]]

        def pick(e, k):
            return ca.SX(e["objectives"][k.split(":", 1)[1]]) if ":" in k else e[k]

        point = [self.nominal_state(), self.nominal_input(), self.nominal_disturbance()]
        pv = self.parameter_vector()
        for k in keys:
            if symbolic.get(k.split(":")[0]) is None and ":" not in k:
                return f"{k} missing"
            a = np.asarray(ca.Function("a", list(syms[:3]), [pick(numeric, k)])(*point), float)
            b = np.asarray(ca.Function("b", list(syms), [pick(symbolic, k)])(*point, pv), float)
            same = np.isclose(a, b, rtol=1e-9, atol=1e-12, equal_nan=True)
            if a.shape != b.shape or not np.all(same):
                return f"'{k}' differs: {a.ravel().tolist()} vs {b.ravel().tolist()}"
        return ""

    def _check_count(self, method: str, equations, names: tuple[str, ...]) -> None:
        """A ConfigError naming the model unless ``method()`` gave one equation per name."""
        count = ca.vertcat(*equations).numel() if len(equations) else 0
        if count != len(names):
            raise ConfigError(
                f"model '{self.name}': {method}() returned {count} equations, expected "
                f"{len(names)} (one per {list(names)})"
            )

    def _expressions(self, x, u, d) -> dict:
        xs, us, ds = self._as_dicts(x, u, d)
        rhs = self.dynamics(xs, us, ds)
        y = self.measurement(xs, us, ds)
        profit = self.economics(xs, us, ds)
        cons = self.steady_state_constraints(xs, us, ds)
        objectives = self.objective_expressions(xs, us, ds) if self.objectives else {}
        self._check_count("dynamics", rhs, self.state_names)
        self._check_count("measurement", y, self.output_names)
        return {
            "rhs": ca.vertcat(*rhs) if self.nx else ca.SX(0, 1),
            "y": ca.vertcat(*y) if self.ny else ca.SX(0, 1),
            "profit": None if profit is None else ca.SX(profit),
            "constraint_names": tuple(cons),
            "g": ca.vertcat(*[ca.SX(c[0]) for c in cons.values()]) if cons else ca.SX(0, 1),
            "g_lo": ca.vertcat(*[ca.SX(c[1]) for c in cons.values()]) if cons else ca.SX(0, 1),
            "g_hi": ca.vertcat(*[ca.SX(c[2]) for c in cons.values()]) if cons else ca.SX(0, 1),
            "objectives": objectives,
        }

    @property
    def parametric(self) -> bool:
        """Whether ``f_p``, ``h_p``, ... really depend on the parameter vector."""
        return not self._parametric["error"]

    @property
    def parametric_error(self) -> str:
        """Why the model is not parametric ('' when it is)."""
        return self._parametric["error"]

    def _function_p(self, name: str, outputs: list, out_names: list[str]) -> ca.Function:
        x, u, d, p = self._parametric["symbols"]
        return ca.Function(name, [x, u, d, p], outputs, ["x", "u", "d", "p"], out_names)

    @cached_property
    def f_p(self) -> ca.Function:
        """``f_p(x, u, d, p)``: the dynamics as a function of the parameter vector too."""
        return self._function_p("f_p", [self._parametric["exprs"]["rhs"]], ["rhs"])

    @cached_property
    def h_p(self) -> ca.Function:
        """``h_p(x, u, d, p)``: the outputs as a function of the parameter vector too."""
        return self._function_p("h_p", [self._parametric["exprs"]["y"]], ["y"])

    @cached_property
    def profit_p(self) -> ca.Function | None:
        """``profit_p(x, u, d, p)`` [economics unit], or ``None`` without economics."""
        expr = self._parametric["exprs"]["profit"]
        return None if expr is None else self._function_p("profit_p", [expr], ["profit"])

    @property
    def constraint_names(self) -> tuple[str, ...]:
        """Names of :meth:`steady_state_constraints`, in the order of ``constraints_p``."""
        return self._parametric["exprs"]["constraint_names"]

    @cached_property
    def constraints_p(self) -> ca.Function:
        """``constraints_p(x, u, d, p) -> (g, g_lower, g_upper)``: the steady-state
        operating constraints and their limits (limits may depend on ``p``)."""
        e = self._parametric["exprs"]
        return self._function_p("constraints_p", [e["g"], e["g_lo"], e["g_hi"]], ["g", "lo", "hi"])

    @cached_property
    def objective_function_p(self) -> ca.Function | None:
        """``objectives_p(x, u, d, p)`` -> one output per declared objective, or ``None``."""
        if not self.objectives:
            return None
        exprs = self._parametric["exprs"]["objectives"]
        names = [o.name for o in self.objectives]
        if sorted(exprs) != sorted(names):
            raise ConfigError(
                f"model '{self.name}': objective_expressions() must return exactly "
                f"{names}, got {sorted(exprs)}"
            )
        return self._function_p("objectives_p", [ca.SX(exprs[n]) for n in names], names)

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

    def _bind_values(self, fp: ca.Function, name: str) -> ca.Function:
        """``fp(x, u, d, p)`` with ``p`` fixed at the model's values: ``F(x, u, d)``."""
        x, u, d = self.symbols
        outs = fp(x, u, d, self.parameter_vector())
        outs = list(outs) if isinstance(outs, (tuple, list)) else [outs]
        return ca.Function(name, [x, u, d], outs, ["x", "u", "d"], fp.name_out())

    @cached_property
    def f(self) -> ca.Function:
        """``f(x, u, d)``: dx/dt [state unit / time_unit] or x[k+1] for discrete models,
        with the model's parameter values (``f_p`` takes them as an argument)."""
        return self._bind_values(self.f_p, "f")

    @cached_property
    def h(self) -> ca.Function:
        """``h(x, u, d)``: the outputs in the order of ``outputs``."""
        return self._bind_values(self.h_p, "h")

    @cached_property
    def profit(self) -> ca.Function | None:
        """``profit(x, u, d)`` when the model has economics, else ``None``."""
        return None if self.profit_p is None else self._bind_values(self.profit_p, "profit")

    @cached_property
    def objective_function(self) -> ca.Function | None:
        """``objectives(x, u, d)`` -> one output per declared objective, or ``None``."""
        fp = self.objective_function_p
        return None if fp is None else self._bind_values(fp, "objectives")

    def objective(self, name: str) -> Objective:
        """The declared objective ``name``; a ConfigError lists the declared ones."""
        for o in self.objectives:
            if o.name == name:
                return o
        raise ConfigError(
            f"model '{self.name}' declares no objective '{name}'; "
            f"it declares {[o.name for o in self.objectives]}"
        )

    def set_parameters(self, **values: float) -> None:
        """Change parameter values in place (adaptation, new prices).

        The parametric functions (``f_p``, ...) stay as they are; the value-bound ones
        (``f``, ``h``, ``profit``, ...) are rebuilt on next use. Objects that already hold
        ``model.f`` keep the old values: NLPs should take ``p`` as a parameter instead.
        """
        vector = self.parameter_vector(values)
        self.p = dict(zip(self.parameter_names, (float(v) for v in vector)))
        for key in ("f", "h", "profit", "objective_function", "_jacobians", "_steady_state_nlp"):
            self.__dict__.pop(key, None)

    # ----------------------------------------------------------------- steady state
    @cached_property
    def _steady_state_nlp(self) -> ca.Function:
        x, u, d, p = self._parametric["symbols"]
        x_ref = ca.SX.sym("x_ref", self.nx)
        scale = np.array([v.scale for v in self.states], float)
        rhs = self.f_p(x, u, d, p)
        residual = rhs if self.continuous else rhs - x
        nlp = {
            "x": x,
            "p": ca.vertcat(u, d, p, x_ref),
            "f": 1e-8 * ca.sumsqr((x - x_ref) / scale),
            "g": residual / scale,
        }
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {"print_level": 0, "sb": "yes", "tol": 1e-12, "max_iter": 500},
        }
        return ca.nlpsol(f"{self.name}_steady_state", "ipopt", nlp, opts)

    def solve_steady_state(self, u, d=None, parameters=None, x_guess=None) -> np.ndarray:
        """The steady state x [state units] with ``f(x, u, d, p) = 0`` (``x+ = x``).

        A generic numerical solve (IPOPT, within the state bounds, starting from
        ``x_guess`` or the nominal state, picking the root nearest the guess when there
        are several). Raises :class:`chem_apc.errors.SolverError` when none is found.
        ``parameters`` is ``{name: value}`` on top of the model's values.
        """
        if not self.nx:
            return np.zeros(0)
        d = self.nominal_disturbance() if d is None else np.asarray(d, float).ravel()
        x0 = self.nominal_state() if x_guess is None else np.asarray(x_guess, float).ravel()
        lbx, ubx = self.bounds("states")
        pv = np.concatenate(
            [np.asarray(u, float).ravel(), d, self.parameter_vector(parameters), x0]
        )
        solver = self._steady_state_nlp
        sol = solver(x0=np.clip(x0, lbx, ubx), p=pv, lbx=lbx, ubx=ubx, lbg=0.0, ubg=0.0)
        status = str(solver.stats().get("return_status", "unknown"))
        x = np.asarray(sol["x"], float).ravel()
        if status not in ("Solve_Succeeded", "Solved_To_Acceptable_Level") or not np.all(
            np.isfinite(x)
        ):
            raise SolverError(
                f"model '{self.name}': no steady state found for u={np.asarray(u).tolist()}, "
                f"d={d.tolist()} ({status}); give a better x_guess or check the inputs"
            )
        return x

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
