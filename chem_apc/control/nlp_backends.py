"""NLP solvers for the nonlinear MPC, one interface, a registry by name.

A backend turns one CasADi NLP ``{"x", "p", "f", "g"}`` (built once) into a solver that is
called every control step with a warm start and returns an :class:`NLPSolution` with a
status on every result. The built-in backends:

``ipopt``
    the full NLP solved to convergence by IPOPT (interior point, MUMPS), warm-started from
    the shifted previous primal and dual solution.
``rti``
    real-time iteration, as acados does: one SQP step per sample (CasADi ``sqpmethod``
    with ``max_iter`` 1, exact Hessian, no line search) from the shifted previous solution,
    with a sparse QP solver: ``qpoases`` (default, active set), ``hpipm``, ``osqp`` or
    ``daqp``. The result is the QP's step, accepted when the QP solved.
``rti_condensed``
    the same Gauss-Newton real-time iteration with the states condensed out: one CasADi
    call for the linearisation, a triangular solve, and the dense QP in the moves and
    slacks solved by DAQP (:mod:`chem_apc.control.rti_condensed`).
``sqp``
    the same SQP iterated to convergence (``max_iter`` from the settings, line search on).

Options a user gives go to the plugin (``ipopt``: IPOPT's own options; ``rti``/``sqp``:
``sqpmethod`` options, ``qpsol_options`` for the QP solver).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError, SolverError

IPOPT_ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
QP_SOLVERS = ("hpipm", "qpoases", "osqp", "daqp")
"""QP solvers of the SQP backends (the RTI's default: HPIPM, a Riccati-based interior point
that exploits the stage structure)."""
NLP_SOLVERS = ("rti", "rti_condensed", "ipopt", "fatrop", "sqp", "sqp_rti")
"""The built-in backends (the nonlinear MPC's default: ``rti_condensed``)."""


@dataclass
class NLPSolution:
    """One NLP solve.

    Attributes:
        x, lam_x, lam_g: primal solution and multipliers (scaled variables).
        objective: cost at ``x``.
        status: the solver's own return status (or the exception text).
        success: whether ``x`` may be applied.
        iterations: solver iterations (SQP steps or interior-point iterations).
        solve_time_s: wall time of the solver call [s].
    """

    x: np.ndarray
    lam_x: np.ndarray
    lam_g: np.ndarray
    objective: float
    status: str
    success: bool
    iterations: int
    solve_time_s: float


@dataclass(frozen=True)
class NLPSize:
    """Size of the NLP: variables, constraints (equalities among them), parameters, and
    the non-zeros of the constraint Jacobian and of the Lagrangian's Hessian."""

    variables: int
    constraints: int
    equalities: int
    parameters: int
    jacobian_nonzeros: int
    hessian_nonzeros: int

    def as_text(self) -> str:
        return (
            f"{self.variables} variables, {self.constraints} constraints "
            f"({self.equalities} equalities), {self.parameters} parameters, "
            f"{self.jacobian_nonzeros} Jacobian and {self.hessian_nonzeros} Hessian non-zeros"
        )


def nlp_size(nlp: Mapping[str, ca.SX], equalities: int) -> NLPSize:
    """:class:`NLPSize` of ``nlp`` (``equalities``: how many rows of ``g`` are equalities)."""
    x, g, f = nlp["x"], nlp["g"], nlp["f"]
    lam = ca.SX.sym("lam", g.shape[0])
    hess = ca.hessian(f + ca.dot(lam, g), x)[0]
    return NLPSize(
        int(x.shape[0]),
        int(g.shape[0]),
        int(equalities),
        int(nlp["p"].shape[0]),
        int(ca.jacobian(g, x).nnz()),
        int(ca.triu(hess).nnz()),
    )


@dataclass
class NLPBackendSettings:
    """Which NLP solver the nonlinear MPC uses, and its options.

    Attributes:
        name: a registered backend (``ipopt``, ``rti``, ``sqp``, ``sqp_rti``).
        qp_solver: QP solver of the SQP backends (:data:`QP_SOLVERS`).
        max_iterations: iteration limit (``ipopt``, ``sqp``; ``rti``: SQP steps from a cold
            start, one step per call otherwise).
        hessian: ``gauss-newton`` (``2 J_r' J_r`` of the cost's residual) or ``exact``
            (``rti``; the SQP backends of sqpmethod use the exact Hessian).
        compile: build the QP-data function of ``rti`` with gcc (cached on disk).
        options: plugin options that override the defaults set here (``ipopt``: IPOPT's;
            ``sqp``/``sqp_rti``: sqpmethod's; ``rti``: the QP solver's).
        qp_max_iterations: iteration limit of each QP solve (``rti``, ``rti_condensed``,
            ``sqp``, ``sqp_rti``; see :func:`_qp_options`), so that a failing step's time
            is bounded.
    """

    name: str = "rti"
    qp_solver: str = "hpipm"
    max_iterations: int = 100
    hessian: str = "gauss-newton"
    compile: bool = False
    options: dict = field(default_factory=dict)
    qp_max_iterations: int = 1000


class NLPBackend:
    """A CasADi ``nlpsol`` built once, called with a warm start (see the module docstring)."""

    def __init__(self, solver: ca.Function, accept: Callable[[dict], bool], name: str) -> None:
        self.solver, self._accept, self.name = solver, accept, name

    def solve(self, x0, lam_x0, lam_g0, p, lbx, ubx, lbg, ubg, *, cold=False) -> NLPSolution:
        """Solve from the given warm start; never raises on numerical trouble (``cold``:
        no previous solution; the solver iterates to convergence either way)."""
        start = time.perf_counter()
        try:
            sol = self.solver(
                x0=x0, lam_x0=lam_x0, lam_g0=lam_g0, p=p, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg
            )
            stats = self.solver.stats()
        except Exception as exc:  # CasADi raises on evaluation errors inside a plugin
            elapsed = time.perf_counter() - start
            empty = np.zeros(0)
            return NLPSolution(empty, empty, empty, np.nan, f"exception: {exc}", False, 0, elapsed)
        elapsed = time.perf_counter() - start
        x = np.asarray(sol["x"], float).ravel()
        status = str(stats.get("return_status", "unknown"))
        ok = bool(self._accept(stats)) and bool(np.all(np.isfinite(x)))
        if self._accept(stats) and not ok:
            status = f"{status} with a non-finite result"
        return NLPSolution(
            x,
            np.asarray(sol["lam_x"], float).ravel(),
            np.asarray(sol["lam_g"], float).ravel(),
            float(sol["f"]),
            status,
            ok,
            int(stats.get("iter_count", 0)),
            elapsed,
        )


BackendBuilder = Callable[[str, dict, NLPBackendSettings], "NLPBackend | RTIBackend"]
_BACKENDS: dict[str, BackendBuilder] = {}


def register_nlp_backend(name: str, builder: BackendBuilder | None = None):
    """Register ``builder(name, nlp, settings) -> NLPBackend`` under ``name`` (a call or a
    decorator)."""

    def add(b: BackendBuilder) -> BackendBuilder:
        _BACKENDS[name] = b
        return b

    return add(builder) if builder is not None else add


def nlp_backend_names() -> tuple[str, ...]:
    return tuple(sorted(_BACKENDS))


def build_nlp_backend(label: str, nlp: dict, settings: NLPBackendSettings):
    """The backend ``settings.name`` for ``nlp`` (an ``nlpsol`` dict; ``nlp["residual"]``,
    where given, is the least-squares residual of the cost, for a Gauss-Newton Hessian).

    Raises:
        ConfigError: for an unknown backend or QP solver.
        SolverError: if CasADi cannot build the solver (a bad option, for example).
    """
    if settings.name not in _BACKENDS:
        raise ConfigError(
            f"nlp_solver '{settings.name}' is not known; choose one of {list(nlp_backend_names())}"
        )
    try:
        return _BACKENDS[settings.name](label, nlp, settings)
    except RuntimeError as exc:
        raise SolverError(
            f"cannot build the '{settings.name}' solver: {exc}. Check 'nlp_solver_options'."
        ) from exc


def _plain(nlp: dict) -> dict:
    """The ``nlpsol`` keys of ``nlp``."""
    return {k: nlp[k] for k in ("x", "p", "f", "g")}


def _merged(defaults: dict, overrides: Mapping) -> dict:
    out = dict(defaults)
    for key, value in overrides.items():
        if isinstance(value, Mapping) and isinstance(out.get(key), Mapping):
            out[key] = _merged(out[key], value)
        else:
            out[key] = value
    return out


@register_nlp_backend("ipopt")
def _ipopt(label: str, nlp: dict, s: NLPBackendSettings) -> NLPBackend:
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
    opts = {
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
        "ipopt": _merged(ipopt, s.options),
    }
    solver = ca.nlpsol(label, "ipopt", _plain(nlp), opts)
    return NLPBackend(solver, lambda st: str(st.get("return_status")) in IPOPT_ACCEPTED, "ipopt")


def _qp_options(qp: str, max_iterations: int = 1000) -> dict:
    """The conic options of ``qp``: DAQP and qpOASES stop after ``max_iterations``
    iterations a solve, HPIPM after the lower of it and 100 (its own default); OSQP keeps
    its own limit (4000: a first-order method needs many more)."""
    if qp not in QP_SOLVERS:
        raise ConfigError(f"qp_solver '{qp}' is not supported; choose one of {list(QP_SOLVERS)}")
    n = int(max_iterations)
    return {
        "qpoases": {"printLevel": "none", "sparse": True, "error_on_fail": False, "nWSR": n},
        "hpipm": {"error_on_fail": False, "hpipm": {"iter_max": min(n, 100), "warm_start": 1}},
        "osqp": {
            "error_on_fail": False,
            "warm_start_primal": True,
            "osqp": {"verbose": False, "eps_abs": 1e-8, "eps_rel": 1e-8, "polish": True},
        },
        "daqp": {"error_on_fail": False, "daqp": {"iter_limit": n}},
    }[qp]


def _sqp_options(s: NLPBackendSettings, rti: bool) -> dict:
    opts = {
        "qpsol": s.qp_solver,
        "qpsol_options": _qp_options(s.qp_solver, s.qp_max_iterations),
        "hessian_approximation": "exact",
        "convexify_strategy": "regularize",
        "max_iter": 1 if rti else int(s.max_iterations),
        "print_header": False,
        "print_iteration": False,
        "print_status": False,
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
    }
    if rti:
        opts["max_iter_ls"] = 0
    return _merged(opts, s.options)


def _rti_accept(stats: dict) -> bool:
    """One SQP step ends at the iteration limit; accept it unless the QP or an evaluation
    failed (sqpmethod then reports another status)."""
    status = str(stats.get("return_status", ""))
    return status in ("Maximum_Iterations_Exceeded", "Solve_Succeeded")


@register_nlp_backend("sqp_rti")
def _sqp_rti(label: str, nlp: dict, s: NLPBackendSettings) -> NLPBackend:
    solver = ca.nlpsol(label, "sqpmethod", _plain(nlp), _sqp_options(s, rti=True))
    return NLPBackend(solver, _rti_accept, f"sqp_rti/{s.qp_solver}")


@register_nlp_backend("sqp")
def _sqp(label: str, nlp: dict, s: NLPBackendSettings) -> NLPBackend:
    solver = ca.nlpsol(label, "sqpmethod", _plain(nlp), _sqp_options(s, rti=False))
    return NLPBackend(
        solver, lambda st: str(st.get("return_status")) == "Solve_Succeeded", f"sqp/{s.qp_solver}"
    )


class RTIBackend:
    """Real-time iteration: one SQP step per call, from the (shifted) previous solution.

    The QP data (Hessian, cost gradient, constraint values and Jacobian) come from one
    CasADi function built once (compiled when ``compile`` is set); the QP is solved by a
    CasADi ``conic`` built once. From a cold start (``cold=True``) the step is repeated
    until the step is below ``STEP_TOL`` (at most ``max_iterations`` times), so that the
    first plan is converged, as in acados' initial iterations.
    """

    STEP_TOL = 1e-7
    """Inf-norm of the scaled step that ends the cold-start iterations."""

    def __init__(self, label: str, nlp: dict, s: NLPBackendSettings) -> None:
        x, p, f, g = nlp["x"], nlp["p"], nlp["f"], nlp["g"]
        lam_g = ca.SX.sym("lam_g", g.shape[0])
        if s.hessian == "gauss-newton":
            if nlp.get("residual") is None:
                raise ConfigError("hessian 'gauss-newton' needs the cost's residual")
            jr = ca.jacobian(nlp["residual"], x)
            hess = 2 * ca.mtimes(jr.T, jr)
        elif s.hessian == "exact":
            hess = ca.hessian(f + ca.dot(lam_g, g), x)[0]
        else:
            raise ConfigError(f"hessian must be 'gauss-newton' or 'exact', got '{s.hessian}'")
        eps = float(s.options.get("hessian_regularization", 1e-6))
        hess = hess + eps * ca.SX.eye(x.shape[0])
        data = ca.Function(
            f"{label}_qp_data",
            [x, p, lam_g],
            [hess, ca.gradient(f, x), g, ca.jacobian(g, x)],
        )
        self._objective = ca.Function(f"{label}_objective", [x, p], [f])
        if s.compile:
            from chem_apc.control.codegen import compiled

            data, self._objective = compiled(data), compiled(self._objective)
        self._data = data
        qp_opts = _merged(
            _qp_options(s.qp_solver, s.qp_max_iterations),
            {k: v for k, v in s.options.items() if k != "hessian_regularization"},
        )
        self._qp = ca.conic(
            f"{label}_qp",
            s.qp_solver,
            {"h": hess.sparsity(), "a": ca.jacobian(g, x).sparsity()},
            qp_opts,
        )
        self.max_iterations = int(s.max_iterations)
        self.name = f"rti/{s.qp_solver}" + ("/compiled" if s.compile else "")
        self.qp_iterations = 0

    def solve(self, x0, lam_x0, lam_g0, p, lbx, ubx, lbg, ubg, *, cold: bool = False):
        """One SQP step from ``x0``; from a cold start, steps until converged (a start that
        has not converged within ``max_iterations`` is a failure with status
        ``Maximum_Iterations_Exceeded``). Never raises on numerical trouble.
        ``iterations`` counts SQP steps; ``qp_iterations`` the QP solver's."""
        start = time.perf_counter()
        x, lam_x, lam_g = (np.asarray(v, float).ravel() for v in (x0, lam_x0, lam_g0))
        p = np.asarray(p, float).ravel()
        steps, self.qp_iterations = 0, 0
        status, ok, converged = "not started", False, not cold
        for _ in range(self.max_iterations if cold else 1):
            step = self._step(x, lam_x, lam_g, p, (lbx, ubx, lbg, ubg))
            status, ok = step[0], step[1]
            if not ok:
                break
            dx, lam_x, lam_g = step[2:]
            steps += 1
            x = x + dx
            if cold and np.max(np.abs(dx), initial=0.0) < self.STEP_TOL:
                converged = True
                break
        if ok and not converged:
            status, ok = "Maximum_Iterations_Exceeded", False
        objective = self.objective(x, p) if ok else float("nan")
        return NLPSolution(
            x, lam_x, lam_g, objective, status, ok, steps, time.perf_counter() - start
        )

    def objective(self, x: np.ndarray, p: np.ndarray) -> float:
        """The NLP's cost at ``x``."""
        return float(self._objective(x, p))

    def _step(self, x, lam_x, lam_g, p, bounds) -> tuple:
        """(status, ok, dx, lam_x, lam_g) of the QP at ``x``."""
        lbx, ubx, lbg, ubg = bounds
        try:
            h, grad, gv, jac = self._data(x, p, lam_g)
            gv = np.asarray(gv, float).ravel()
            sol = self._qp(
                h=h,
                g=grad,
                a=jac,
                lbx=lbx - x,
                ubx=ubx - x,
                lba=lbg - gv,
                uba=ubg - gv,
                lam_x0=lam_x,
                lam_a0=lam_g,
            )
            stats = self._qp.stats()
        except Exception as exc:  # evaluation errors inside CasADi
            return (f"exception: {exc}", False)
        status = str(stats.get("return_status", "unknown"))
        self.qp_iterations += int(stats.get("iter_count", 0) or 0)
        dx = np.asarray(sol["x"], float).ravel()
        if not stats.get("success", False) or not np.all(np.isfinite(dx)):
            return (f"QP: {status}", False)
        return (
            "Solve_Succeeded",
            True,
            dx,
            np.asarray(sol["lam_x"], float).ravel(),
            np.asarray(sol["lam_a"], float).ravel(),
        )


@register_nlp_backend("rti")
def _rti(label: str, nlp: dict, s: NLPBackendSettings) -> RTIBackend:
    return RTIBackend(label, nlp, s)


@register_nlp_backend("fatrop")
def _fatrop(label: str, nlp: dict, s: NLPBackendSettings) -> NLPBackend:
    if nlp.get("equality") is None:
        raise ConfigError("fatrop needs the NLP's 'equality' vector (a stage-ordered NLP)")
    fatrop = {"print_level": 0, "max_iter": int(s.max_iterations), "mu_init": 1e-3}
    opts = {
        "print_time": False,
        "error_on_fail": False,
        "calc_lam_p": False,
        "structure_detection": "auto",
        "equality": [bool(e) for e in nlp["equality"]],
        "fatrop": _merged(fatrop, s.options),
    }
    solver = ca.nlpsol(label, "fatrop", _plain(nlp), opts)
    return NLPBackend(solver, lambda st: bool(st.get("success", False)), "fatrop")


# The condensed RTI registers itself on import (it builds on RTIBackend above).
from chem_apc.control import rti_condensed as _rti_condensed  # noqa: E402, F401
