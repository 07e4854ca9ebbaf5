"""The RTO's economic optimiser against the chapter's SciPy method, on the same corrected
models, objectives and constraints (sections 3.2, 3.3, 3.9).

Chapter method: SciPy ``minimize`` in the reduced space of the decision variables (the
steady state in closed form inside the objective), finite-difference gradients, the
chapter's optimiser (SLSQP for 3.2 and 3.9, L-BFGS-B for 3.3), its start point and
options. chem_apc: :class:`EconomicOptimizer` (full space: states, inputs, ``f = 0`` as
constraints; exact derivatives by CasADi; IPOPT), built once, started from the same point
(cold) and, separately, from its last optimum (warm, as in a running RTO). The reference
optimum is a dense grid refined by SLSQP with a tight tolerance.

    python benchmarks/bench_rto.py [--repeats 20]
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from functools import partial
from pathlib import Path

import numpy as np
from scipy.optimize import NonlinearConstraint, minimize

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from benchmarks.report import machine_line, write_section  # noqa: E402
from chem_apc.models import create_model  # noqa: E402
from chem_apc.optimization import EconomicOptimizer  # noqa: E402


class Case:
    """One chapter problem in reduced space: z -> (profit, constraint >= 0 values)."""

    def __init__(self, name, model, x0, bounds, method, options, constraint, full_point):
        self.name, self.model, self.x0 = name, model, np.asarray(x0, float)
        self.bounds, self.method, self.options = bounds, method, options
        self.constraint = constraint  # z -> g(z) >= 0, or None
        self.full_point = full_point  # z -> (x, u, d)

    def profit(self, z) -> float:
        x, u, d = self.full_point(z)
        return float(self.model.profit(x, u, d))

    def violation(self, z) -> float:
        lo = np.array([b[0] for b in self.bounds])
        hi = np.array([b[1] for b in self.bounds])
        v = max(float(np.max(lo - z, initial=0)), float(np.max(z - hi, initial=0)))
        if self.constraint is not None:
            v = max(v, -float(self.constraint(z)))
        return max(v, 0.0)

    def chapter_solve(self):
        cons = [NonlinearConstraint(self.constraint, 0, np.inf)] if self.constraint else []
        return minimize(
            lambda z: -self.profit(z),
            self.x0,
            method=self.method,
            bounds=self.bounds,
            constraints=cons,
            options=self.options,
        )

    def reference(self) -> tuple[float, np.ndarray]:
        grids = [np.linspace(a, b, 41) for a, b in self.bounds]
        mesh = np.stack([m.ravel() for m in np.meshgrid(*grids, indexing="ij")], axis=1)
        best, best_z = -np.inf, None
        for z in mesh:
            if self.constraint is None or self.constraint(z) >= 0:
                p = self.profit(z)
                if p > best:
                    best, best_z = p, z
        cons = [NonlinearConstraint(self.constraint, 0, np.inf)] if self.constraint else []
        sol = minimize(
            lambda z: -self.profit(z),
            best_z,
            method="SLSQP",
            bounds=self.bounds,
            constraints=cons,
            options={"ftol": 1e-14, "maxiter": 1000},
        )
        return max(-sol.fun, best), sol.x


def cases() -> list[Case]:
    cstr = create_model("cstr_rto")
    d_c = cstr.nominal_disturbance()
    mp = create_model("multiproduct")
    rc = create_model("reactor_column")
    d_r = rc.nominal_disturbance()
    return [
        Case(
            "3.2 CSTR (T, F; conversion >= 0.85)",
            cstr,
            [350.0, 2.0],
            [(320.0, 380.0), (0.5, 5.0)],
            "SLSQP",
            {"ftol": 1e-6},
            lambda z: 1.0 - cstr.steady_state(z, d_c)[0] / d_c[0] - 0.85,
            lambda z: (cstr.steady_state(z, d_c), z, d_c),
        ),
        Case(
            "3.3 multi-product (feed, T, P; bounds)",
            mp,
            [60.0, 400.0, 20.0],
            [(40.0, 100.0), (350.0, 450.0), (10.0, 40.0)],
            "L-BFGS-B",
            {"ftol": 1e-6},
            None,
            lambda z: (np.zeros(0), z, np.zeros(0)),
        ),
        Case(
            "3.9 reactor + column (T, R; purity >= 0.95)",
            rc,
            [370.0, 3.0],
            [(350.0, 390.0), (2.0, 5.0)],
            "SLSQP",
            {},
            lambda z: float(rc.purity(z[1])) - 0.95,
            lambda z: (np.asarray(z, float), rc.steady_input(z, d_r), d_r),
        ),
    ]


def chem_apc_guess(case: Case):
    x, u, _ = case.full_point(case.x0)
    return (np.asarray(x, float), np.asarray(u, float))


def time_it(fn, repeats: int):
    times, out = [], None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return np.array(times) * 1e3, out


def run(repeats: int) -> str:
    rows = []
    for case in cases():
        ref_profit, _ = case.reference()
        opt = EconomicOptimizer(case.model)
        loose = EconomicOptimizer(case.model, tolerance=1e-6)
        guess = chem_apc_guess(case)
        t_cold, res_cold = time_it(partial(opt.optimize, initial_guess=guess), repeats)
        t_loose, res_loose = time_it(partial(loose.optimize, initial_guess=guess), repeats)
        t_warm, res_warm = time_it(opt.optimize, repeats)
        t_ch, sol = time_it(case.chapter_solve, repeats)
        variants = [("chapter: SciPy " + case.method, t_ch, -sol.fun, sol.x, sol.success, sol.nit)]
        for label, t, res in (
            ("chem_apc, cold start (tol 1e-10)", t_cold, res_cold),
            ("chem_apc, cold start (tol 1e-6)", t_loose, res_loose),
            ("chem_apc, warm start (tol 1e-10)", t_warm, res_warm),
        ):
            z = res.x if case.name.startswith("3.9") else res.u
            variants.append((label, t, res.profit, z, res.ok, res.iterations))
        for label, t, profit, z, ok, iters in variants:
            gap = (ref_profit - profit) / abs(ref_profit) * 100
            rows.append(
                f"| {case.name} | {label} | {np.median(t):.2f} | {np.percentile(t, 90):.2f} | "
                f"{iters} | {profit:.2f} | {gap:.2e} | {case.violation(np.asarray(z)):.1e} | "
                f"{', '.join(f'{v:.4f}' for v in z)} | {ok} |"
            )
        rows.append(
            f"| {case.name} | reference (grid + SLSQP ftol 1e-14) | | | | "
            f"{ref_profit:.2f} | 0 | | | |"
        )
    header = (
        "| problem | method | median [ms] | p90 [ms] | iterations | profit [$/h] | "
        "gap to reference [%] | max violation | decision variables | success |\n"
        "|---|---|---|---|---|---|---|---|---|---|"
    )
    return "\n".join(
        [
            "## RTO: chem_apc EconomicOptimizer against the chapter's SciPy method "
            "(sections 3.2, 3.3, 3.9)",
            "",
            f"Machine: {machine_line()}; load average {os.getloadavg()[0]:.1f} at the start "
            f"(a shared machine). Script: `benchmarks/bench_rto.py`, {repeats} solves of "
            "each method per problem, one process, problem by problem.",
            "",
            "Same corrected models, objectives and constraints for every method (the "
            "models in `chem_apc/models/`, evaluated through the same CasADi profit "
            "function). Chapter method: SciPy `minimize` over the decision variables with "
            "the closed-form steady state inside the objective, finite differences, its "
            "optimiser, start point and options (3.2: SLSQP ftol 1e-6 from (350 K, 2 m3/h); "
            "3.3: L-BFGS-B ftol 1e-6 from (60 t/h, 400 K, 20 bar); 3.9: SLSQP defaults from "
            "(370 K, 3.0)). chem_apc: IPOPT on the full-space NLP (states and inputs, "
            "f = 0 as equality constraints, exact derivatives), built once; cold = "
            "started at the chapter's point every solve (IPOPT tol 1e-10, the default, and "
            "1e-6, the chapter's ftol); warm = from its last optimum, as a running RTO is. "
            "Reference: the best of a 41-point-per-axis grid, refined "
            "by SLSQP with ftol 1e-14. Violation: of bounds and the quality constraint, in "
            "their units. 3.9's decision variables are the states (T_reactor, reflux "
            "ratio), as in the chapter.",
            "",
            header,
            *rows,
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=20)
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args()
    section = run(args.repeats)
    print(section)
    if args.write_docs:
        write_section("rto", section)


if __name__ == "__main__":
    main()
