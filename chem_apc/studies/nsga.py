"""NSGA-II (pymoo) on two declared objectives of a model.

The decision variables are the model's inputs within their bounds; a model with states
gets its steady state by Newton from the nominal state, and a point whose Newton solve
does not converge (or leaves the state bounds) counts as infeasible. The model's
steady-state constraints are pymoo inequality constraints ``G <= 0``; pymoo's NSGA-II then
prefers feasible points (constraint domination). Every population is evaluated in one
vectorised CasADi call.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np
from pymoo.algorithms.moo.nsga2 import NSGA2
from pymoo.core.callback import Callback
from pymoo.core.problem import Problem
from pymoo.optimize import minimize

from chem_apc.studies.exact_front import Front
from chem_apc.studies.problem import ObjectiveProblem


@dataclass(frozen=True)
class NSGA2Settings:
    """NSGA-II budget: population size, generations, seed (pymoo's SBX and PM defaults)."""

    population: int = 100
    generations: int = 200
    seed: int = 1


class _PymooProblem(Problem):
    def __init__(self, problem: ObjectiveProblem) -> None:
        self.problem = problem
        super().__init__(
            n_var=problem.model.nu,
            n_obj=2,
            n_ieq_constr=problem.n_violation,
            xl=problem.u_lo,
            xu=problem.u_hi,
        )

    def _evaluate(self, x, out, *args, **kwargs):
        values = self.problem.evaluate(np.asarray(x, float).T)
        out["F"] = values["F"].T
        if self.n_ieq_constr:
            out["G"] = values["violation"].T


class _Bar(Callback):
    def __init__(self, total: int, label: str) -> None:
        super().__init__()
        from tqdm import tqdm

        self.bar = tqdm(total=total, desc=label, leave=False) if label else None

    def notify(self, algorithm):
        if self.bar is not None:
            self.bar.update()


def run_nsga2(
    problem: ObjectiveProblem, settings: NSGA2Settings, progress: str = "NSGA-II"
) -> Front:
    """NSGA-II's feasible final population (call ``.non_dominated()`` for its front).

    ``Front.solves`` is the number of model evaluations.
    """
    t0 = time.perf_counter()
    bar = _Bar(settings.generations, progress)
    result = minimize(
        _PymooProblem(problem),
        NSGA2(pop_size=int(settings.population)),
        ("n_gen", int(settings.generations)),
        seed=int(settings.seed),
        callback=bar,
        verbose=False,
    )
    if bar.bar is not None:
        bar.bar.close()
    pop = result.pop
    U = np.asarray(pop.get("X"), float)
    feasible = np.asarray(pop.get("FEAS"), bool).ravel()
    U = U[feasible]
    values = problem.evaluate(U.T)
    evaluations = int(result.algorithm.evaluator.n_eval)
    front = Front(values["F"].T, U, values["x"].T, time.perf_counter() - t0, evaluations)
    return front
