"""The chapter's "NSGA-II" (section 3.8), reimplemented from its source for comparison.

The chapter's ``MultiObjectiveOptimizer.optimize`` is, as printed:

1. a uniform random population of ``population_size`` (50) in the bounds;
2. each generation: evaluate, non-dominated sort, then "select" the next population by
   filling fronts in order and cutting the last one by crowding distance. The selection
   always picks ``population_size`` of ``population_size`` individuals, so it only
   reorders the population (nobody is dropped: no elitism, no tournament);
3. pairs of consecutive individuals (in that order) are blended per coordinate with a
   uniform random weight ``alpha`` (``c1 = alpha a + (1 - alpha) b``, ``c2`` the mirror),
   which the text calls "SBX crossover (simplified)";
4. each child is mutated with probability 0.1 by Gaussian noise of 0.1 x the bounds'
   range in every coordinate ("polynomial mutation (simplified)"), then clipped;
5. the children replace the parents entirely; after ``generations`` (100) the first
   front of the last population is the answer.

That is kept exactly, with one change that makes it comparable: it runs on the objectives
of a :class:`~chem_apc.studies.problem.ObjectiveProblem` (minimisation form) rather than on
the chapter's own formulas, and draws from a seeded ``numpy`` Generator. SEED_NOTES row 7.
"""

from __future__ import annotations

import time

import numpy as np

from chem_apc.studies.exact_front import Front
from chem_apc.studies.problem import ObjectiveProblem


def _dominates(F: np.ndarray) -> np.ndarray:
    """``D[i, j]``: row i dominates row j (minimising)."""
    le = np.all(F[:, None, :] <= F[None, :, :], axis=2)
    lt = np.any(F[:, None, :] < F[None, :, :], axis=2)
    return le & lt


def non_dominated_sort(F: np.ndarray) -> list[list[int]]:
    """The chapter's fronts: index lists, best first (same result as its double loop)."""
    D = _dominates(F)
    count = D.sum(axis=0)
    fronts, current = [], [i for i in range(len(F)) if count[i] == 0]
    while current:
        fronts.append(current)
        nxt = []
        for i in current:
            for j in np.flatnonzero(D[i]):
                count[j] -= 1
                if count[j] == 0:
                    nxt.append(int(j))
        current = nxt
    return fronts


def crowding_distance(F: np.ndarray, front: list[int]) -> np.ndarray:
    """The chapter's crowding distance of the members of ``front``."""
    n = len(front)
    if n <= 2:
        return np.full(n, np.inf)
    distances = np.zeros(n)
    for m in range(F.shape[1]):
        order = np.argsort(F[front, m])
        distances[order[0]] = np.inf
        distances[order[-1]] = np.inf
        span = F[front[order[-1]], m] - F[front[order[0]], m]
        if span == 0:
            continue
        for i in range(1, n - 1):
            distances[order[i]] += (F[front[order[i + 1]], m] - F[front[order[i - 1]], m]) / span
    return distances


def chapter_ga(
    problem: ObjectiveProblem, population_size: int = 50, generations: int = 100, seed: int = 0
) -> Front:
    """Run the chapter's algorithm; the first front of its last population."""
    t0 = time.perf_counter()
    rng = np.random.default_rng(seed)
    lo, hi = problem.u_lo, problem.u_hi
    population = rng.uniform(lo, hi, (population_size, lo.size))
    evaluations = 0
    for _ in range(generations):
        F = problem.evaluate(population.T)["F"].T
        evaluations += len(population)
        order: list[int] = []
        for front in non_dominated_sort(F):
            if len(order) + len(front) <= population_size:
                order.extend(front)
            else:
                best = np.argsort(crowding_distance(F, front))[::-1]
                order.extend(front[i] for i in best[: population_size - len(order)])
                break
        selected = population[order]
        offspring = []
        for i in range(0, len(selected) - 1, 2):
            alpha = rng.random(lo.size)
            c1 = alpha * selected[i] + (1 - alpha) * selected[i + 1]
            c2 = (1 - alpha) * selected[i] + alpha * selected[i + 1]
            if rng.random() < 0.1:
                c1 = c1 + rng.standard_normal(lo.size) * 0.1 * (hi - lo)
            if rng.random() < 0.1:
                c2 = c2 + rng.standard_normal(lo.size) * 0.1 * (hi - lo)
            offspring.extend([np.clip(c1, lo, hi), np.clip(c2, lo, hi)])
        population = np.array(offspring[:population_size])
    values = problem.evaluate(population.T)
    evaluations += len(population)
    first = non_dominated_sort(values["F"].T)[0]
    return Front(
        values["F"].T[first],
        population[first],
        values["x"].T[first],
        time.perf_counter() - t0,
        evaluations,
    ).non_dominated()
