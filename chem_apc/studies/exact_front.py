"""The exact Pareto front by an epsilon-constraint sweep with IPOPT.

With both objectives in minimisation form ``F1, F2``, each front point solves

    min_w  F1(w)   s.t.  F2(w) <= eps,   model constraints,   bounds on u (and x),
                         f(x, u, d) = 0   (models with states)

for ``eps`` on a dense grid between the front's two ends. The ends (anchors) are found
lexicographically from several starts: ``min F1``, then ``min F2`` with ``F1`` held at its
optimum (and the other way round), so neither end is a weakly dominated point.

One NLP is built per problem and process; the weights of the objective and the bounds of
``F1`` and ``F2`` are per-call parameters and bounds, so no solve rebuilds it. The grid is
cut into contiguous chunks (up to ten, or one per worker if more); each chunk is swept
forwards and backwards, each sweep starting from the nearer end's solution and
warm-starting every point from the one before, and keeps the better of the two answers
at every point, which guards against a local optimum carried along one direction.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from chem_apc.errors import SolverError
from chem_apc.optimization.executor import Executor, InProcessExecutor, chunk_count, chunks
from chem_apc.studies.hypervolume import non_dominated
from chem_apc.studies.problem import ObjectiveProblem, ProblemSpec, build_problem

ACCEPTED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
# IPOPT meets the bound F2 <= eps to its constraint tolerance, a few 1e-8 relative.
_F2_TOL = 1e-6
_SOLVERS: dict[ProblemSpec, EpsilonConstraint] = {}


@dataclass
class Solution:
    """One IPOPT answer: ``F`` in minimisation form, ``u``/``x`` in model units."""

    ok: bool
    status: str
    F: np.ndarray
    u: np.ndarray
    x: np.ndarray
    w: np.ndarray
    iterations: int = 0


@dataclass
class Front:
    """Points of a front (rows), objectives in minimisation form ``F`` (N, 2)."""

    F: np.ndarray
    U: np.ndarray
    X: np.ndarray
    solve_time_s: float = 0.0
    solves: int = 0
    failed: int = 0

    def sorted(self) -> Front:
        order = np.argsort(self.F[:, 0])
        return Front(
            self.F[order], self.U[order], self.X[order], self.solve_time_s, self.solves, self.failed
        )

    def non_dominated(self) -> Front:
        keep = non_dominated(self.F)
        return Front(
            self.F[keep], self.U[keep], self.X[keep], self.solve_time_s, self.solves, self.failed
        ).sorted()


def epsilon_solver(spec: ProblemSpec) -> EpsilonConstraint:
    """The epsilon-constraint solver of ``spec``, built once per process."""
    solver = _SOLVERS.get(spec)
    if solver is None:
        solver = _SOLVERS[spec] = EpsilonConstraint(build_problem(spec))
    return solver


class EpsilonConstraint:
    """``min c1 F1 + c2 F2  s.t.  F1 <= e1, F2 <= e2`` on a problem, IPOPT, built once."""

    def __init__(self, problem: ObjectiveProblem, tol: float = 1e-10, max_iter: int = 500):
        self.problem = problem
        m = problem.model
        self.sx = np.array([v.scale for v in m.states], float)
        self.su = np.array([v.scale for v in m.inputs], float)
        self.x_nom, self.u_nom = m.nominal_state(), m.nominal_input()
        F_nom = problem.evaluate(self.u_nom[:, None])["F"].ravel()
        self.sF = np.maximum(np.abs(F_nom), 1e-3)
        self._build(tol, max_iter)

    def _build(self, tol: float, max_iter: int) -> None:
        p, m = self.problem, self.problem.model
        zx, zu = ca.SX.sym("zx", m.nx), ca.SX.sym("zu", m.nu)
        c = ca.SX.sym("c", 2)
        x = self.x_nom + self.sx * zx
        u = self.u_nom + self.su * zu
        sub = ca.Function("sub", [p.x_sym, p.u_sym], [p.F_sym, p.g_sym, p.residual_sym])
        F, g, residual = sub(x, u)
        Fs = F / self.sF
        nlp = {
            "x": ca.vertcat(zx, zu),
            "p": c,
            "f": c[0] * Fs[0] + c[1] * Fs[1],
            "g": ca.vertcat(Fs, g, residual / self.sx if m.nx else ca.SX(0, 1)),
        }
        opts = {
            "print_time": False,
            "error_on_fail": False,
            "ipopt": {
                "print_level": 0,
                "sb": "yes",
                "tol": tol,
                "acceptable_tol": 1e-7,
                "max_iter": max_iter,
            },
        }
        self.solver = ca.nlpsol("epsilon_constraint", "ipopt", nlp, opts)
        x_lo, x_hi = p.x_lo, p.x_hi
        self.lbx = np.concatenate([(x_lo - self.x_nom) / self.sx, (p.u_lo - self.u_nom) / self.su])
        self.ubx = np.concatenate([(x_hi - self.x_nom) / self.sx, (p.u_hi - self.u_nom) / self.su])
        self.g_lo = np.concatenate([p.g_lo, np.zeros(m.nx)])
        self.g_hi = np.concatenate([p.g_hi, np.zeros(m.nx)])

    def to_w(self, u: np.ndarray, x: np.ndarray | None = None) -> np.ndarray:
        """Scaled decision vector of ``u`` (and ``x``; solved from ``u`` when omitted)."""
        u = np.asarray(u, float).ravel()
        if x is None:
            x = self.problem.states_of(u[:, None]).ravel()
        return np.concatenate(
            [(np.asarray(x, float) - self.x_nom) / self.sx, (u - self.u_nom) / self.su]
        )

    def solve(self, weights, upper=(math.inf, math.inf), w0=None) -> Solution:
        """One solve: minimise ``weights . F`` with ``F <= upper`` (minimisation form)."""
        nx = self.problem.model.nx
        w0 = self.to_w(self.u_nom) if w0 is None else np.asarray(w0, float)
        ub = np.concatenate([np.asarray(upper, float) / self.sF, self.g_hi])
        lb = np.concatenate([[-math.inf, -math.inf], self.g_lo])
        sol = self.solver(
            x0=w0, p=np.asarray(weights, float), lbx=self.lbx, ubx=self.ubx, lbg=lb, ubg=ub
        )
        stats = self.solver.stats()
        status = str(stats.get("return_status", "unknown"))
        w = np.asarray(sol["x"], float).ravel()
        x, u = self.x_nom + self.sx * w[:nx], self.u_nom + self.su * w[nx:]
        F = np.asarray(sol["g"], float).ravel()[:2] * self.sF
        return Solution(status in ACCEPTED, status, F, u, x, w, int(stats.get("iter_count", 0)))

    def starts(self, count: int = 6, seed: int = 0) -> list[np.ndarray]:
        """Start points: the nominal input, the box centre, near-corners, seeded random."""
        p = self.problem
        lo, hi = p.u_lo, p.u_hi
        us = [self.u_nom, 0.5 * (lo + hi), lo + 0.1 * (hi - lo), hi - 0.1 * (hi - lo)]
        rng = np.random.default_rng(seed)
        us += [lo + rng.random(lo.size) * (hi - lo) for _ in range(max(0, count - len(us)))]
        return [self.to_w(u) for u in us]

    def best(self, weights, upper=(math.inf, math.inf), starts=()) -> Solution:
        """The best feasible answer over ``starts`` (SolverError if none converges)."""
        found = [s for s in (self.solve(weights, upper, w0) for w0 in starts) if s.ok]
        if not found:
            raise SolverError(
                f"IPOPT found no feasible point for {self.problem.names} with weights "
                f"{list(weights)} and bounds {list(upper)}; check the model's constraints"
            )
        return min(found, key=lambda s: float(np.dot(weights, s.F)))

    def anchor(self, primary: int, starts) -> Solution:
        """End of the front best in objective ``primary``, lexicographically."""
        other = 1 - primary
        weights = np.eye(2)[primary]
        first = self.best(weights, starts=starts)
        upper = [math.inf, math.inf]
        upper[primary] = first.F[primary] + 1e-8 * self.sF[primary]
        second = self.solve(np.eye(2)[other], upper, first.w)
        return second if second.ok and second.F[other] <= first.F[other] else first


def _sweep(solver: EpsilonConstraint, eps: list[float], w0: np.ndarray) -> list[Solution]:
    out, w = [], w0
    for e in eps:
        s = solver.solve((1.0, 0.0), (math.inf, e), w)
        out.append(s)
        if s.ok:
            w = s.w
    return out


def _better(a: Solution, b: Solution) -> Solution:
    if a.ok != b.ok:
        return a if a.ok else b
    return a if a.F[0] <= b.F[0] else b


def solve_chunk(task: tuple) -> list[tuple[bool, np.ndarray, np.ndarray, np.ndarray]]:
    """Executor task: ``(spec, eps values, start w forward, start w backward)``.

    Returns ``(ok, F, u, x)`` per eps, the better of a forward and a backward sweep.
    """
    spec, eps, w_first, w_last = task
    solver = epsilon_solver(spec)
    forward = _sweep(solver, list(eps), w_first)
    backward = _sweep(solver, list(eps)[::-1], w_last)[::-1]
    best = [_better(a, b) for a, b in zip(forward, backward)]
    return [(s.ok, s.F, s.u, s.x) for s in best]


def exact_front(
    spec: ProblemSpec,
    points: int = 201,
    executor: Executor | None = None,
    starts: int = 6,
    progress: str = "exact front",
) -> Front:
    """The epsilon-constraint front of ``spec`` with ``points`` grid values (>= 2).

    Returns the non-dominated converged points, sorted by ``F1``; ``failed`` counts the
    grid points IPOPT did not solve.
    """
    if points < 2:
        raise ValueError(f"exact_points must be at least 2, got {points}")
    executor = executor or InProcessExecutor()
    t0 = time.perf_counter()
    solver = epsilon_solver(spec)
    w_starts = solver.starts(starts)
    a, b = solver.anchor(0, w_starts), solver.anchor(1, w_starts)
    eps = np.linspace(b.F[1], a.F[1], points)
    # The ends are the anchors themselves; keep their lexicographic answers.
    parts = chunks(list(eps[1:-1]), chunk_count(executor, points - 2))
    tasks = []
    for part in parts:
        frac0 = (part[0] - b.F[1]) / max(a.F[1] - b.F[1], 1e-300)
        # start each chunk from the nearer anchor's solution
        w_first = b.w if frac0 < 0.5 else a.w
        frac1 = (part[-1] - b.F[1]) / max(a.F[1] - b.F[1], 1e-300)
        w_last = b.w if frac1 < 0.5 else a.w
        tasks.append((spec, part, w_first, w_last))
    results = [r for chunk in executor.map(solve_chunk, tasks, progress=progress) for r in chunk]
    rows = [(True, b.F, b.u, b.x), *results, (True, a.F, a.u, a.x)]
    ok = [r for r in rows if r[0]]
    front = Front(
        np.array([r[1] for r in ok]),
        np.array([r[2] for r in ok]),
        np.array([r[3] for r in ok]).reshape(len(ok), -1),
        time.perf_counter() - t0,
        solves=2 * len(results) + 2,
        failed=len(rows) - len(ok),
    )
    return front.non_dominated()


def refine_chunk(task: tuple) -> list[tuple[bool, np.ndarray, np.ndarray, np.ndarray]]:
    """Executor task: ``(spec, [(F2 bound, u, x), ...])``: improve each point's ``F1``."""
    spec, items = task
    solver = epsilon_solver(spec)
    out = []
    for bound, u, x in items:
        s = solver.solve((1.0, 0.0), (math.inf, bound), solver.to_w(u, x))
        out.append((s.ok, s.F, s.u, s.x))
    return out


def refine(
    spec: ProblemSpec, front: Front, executor: Executor | None = None, progress: str = "refine"
) -> Front:
    """Local IPOPT refinement of a front's points (NSGA-II's final population).

    Each point keeps its ``F2`` as the bound and IPOPT, warm-started at the point,
    minimises ``F1``; a point whose refinement fails or is worse keeps its own values.
    """
    executor = executor or InProcessExecutor()
    t0 = time.perf_counter()
    items = [(float(F[1]), u, x) for F, u, x in zip(front.F, front.U, front.X)]
    tasks = [(spec, part) for part in chunks(items, chunk_count(executor, len(items)))]
    refined = [r for c in executor.map(refine_chunk, tasks, progress=progress) for r in c]
    F, U, X = front.F.copy(), front.U.copy(), front.X.copy()
    failed = 0
    for i, (ok, Fi, ui, xi) in enumerate(refined):
        if ok and Fi[0] <= F[i, 0] and Fi[1] <= F[i, 1] + _F2_TOL * max(abs(F[i, 1]), 1.0):
            F[i], U[i], X[i] = Fi, ui, xi
        elif not ok:
            failed += 1
    return Front(F, U, X, time.perf_counter() - t0, len(items), failed).non_dominated()
