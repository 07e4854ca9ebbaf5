"""Linear MPC of the distillation column: the chapter's SciPy SLSQP controller against
chem_apc's LinearMPC (OSQP) on the same problem, at the same states.

One closed loop is run with the chapter's controller (its scenario: setpoint steps at 10
and 30 min, state noise 0.05, seeded); both controllers then solve the problem of every
recorded state. LinearMPC is configured to optimise the chapter's objective:

* the chapter weights raw units; LinearMPC weights CV/scale and move/scale, so
  ``cv_weights = Q * scale_y**2`` (scale 40 K) and ``move_weights = R * scale_u**2``
  (scales 4 and 10);
* the chapter previews the setpoint (row k of its setpoint sequence is compared with
  the prediction at step k + 1): ``setpoint_preview`` on, the same rows as the trajectory;
* the chapter's controller reads the plant state: estimator 'none' (y = x);
* the same MV limits, rate limits (first move included), Np = 10, Nc = 5.

Both solutions are then scored with the chapter's own objective function.

Run: ``python -m benchmarks.bench_linear_mpc`` (about a minute).

The soft-limit part runs the same scenario with binding soft CV limits in closed loop
under three tunings and counts failed solves, the solver and stage of every step, and
steps where the soft limit is missed although a linear program finds it can be met.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import Counter

import numpy as np
from scipy.optimize import NonlinearConstraint, linprog, minimize

from benchmarks.report import machine_line, write_section
from chem_apc.control.config import resolve_settings
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.control.qp import SOFT_STAGE_ADMM_ITERATIONS
from chem_apc.models.registry import create_model

REPEATS = 5
MPC_PASSES = 10
SEED = 0
T_SIM = 50


class ChapterDistillationMPC:
    """The chapter's DistillationMPC (section 3.4), as printed; ``solve_plan`` is its
    ``solve`` returning the whole optimal sequence instead of its first row."""

    def __init__(self, prediction_horizon: int = 10, control_horizon: int = 5):
        self.Np = prediction_horizon
        self.Nc = control_horizon
        self.dt = 1.0
        self.A = np.array([[0.85, 0.10], [0.05, 0.90]])
        self.B = np.array([[0.5, 0.1], [0.1, 0.4]])
        self.C = np.eye(2)
        self.u_min = np.array([-2.0, -5.0])
        self.u_max = np.array([2.0, 5.0])
        self.delta_u_max = np.array([0.5, 1.0])
        self.Q = np.diag([10.0, 8.0])
        self.R = np.diag([1.0, 1.0])

    def predict(self, x0, u_sequence):
        x = x0.copy()
        y_pred = np.zeros((self.Np, 2))
        for k in range(self.Np):
            u = u_sequence[k] if k < self.Nc else u_sequence[-1]
            x = self.A @ x + self.B @ u
            y_pred[k] = self.C @ x
        return y_pred

    def mpc_objective(self, u_flat, x0, r, u_prev):
        u_sequence = u_flat.reshape(self.Nc, 2)
        y_pred = self.predict(x0, u_sequence)
        tracking_error = 0.0
        for k in range(self.Np):
            e = y_pred[k] - r[k]
            tracking_error += e.T @ self.Q @ e
        control_effort = 0.0
        for k in range(self.Nc):
            du = u_sequence[k] - u_prev if k == 0 else u_sequence[k] - u_sequence[k - 1]
            control_effort += du.T @ self.R @ du
        return tracking_error + control_effort

    def solve_plan(self, x0, r, u_prev):
        u0_flat = np.zeros(self.Nc * 2)
        bounds = []
        for _ in range(self.Nc):
            bounds.extend([(self.u_min[0], self.u_max[0]), (self.u_min[1], self.u_max[1])])

        def delta_u_constraint(u_flat):
            u_seq = u_flat.reshape(self.Nc, 2)
            violations = []
            for k in range(self.Nc):
                if k == 0:
                    du = np.abs(u_seq[k] - u_prev)
                else:
                    du = np.abs(u_seq[k] - u_seq[k - 1])
                violations.extend((self.delta_u_max - du).tolist())
            return np.array(violations)

        nlc = NonlinearConstraint(delta_u_constraint, 0, np.inf)
        result = minimize(
            lambda u: self.mpc_objective(u, x0, r, u_prev),
            u0_flat,
            method="SLSQP",
            bounds=bounds,
            constraints=[nlc],
            options={"ftol": 1e-4, "disp": False},
        )
        return result.x.reshape(self.Nc, 2)

    def solve(self, x0, r, u_prev):
        return self.solve_plan(x0, r, u_prev)[0]


def setpoint_rows(k: int, n_p: int) -> np.ndarray:
    """The chapter's setpoint sequence at step k (steps at 10 and 30 min, held at the end)."""
    r_top = np.zeros(T_SIM)
    r_bottom = np.zeros(T_SIM)
    r_top[10:] = -1.5
    r_bottom[30:] = 1.0
    rows = np.zeros((n_p, 2))
    for i in range(n_p):
        j = min(k + i, T_SIM - 1)
        rows[i] = [r_top[j], r_bottom[j]]
    return rows


def record_states(chapter: ChapterDistillationMPC) -> list[tuple]:
    """The chapter's closed loop (its controller applied); (x, r, u_prev) at every step."""
    rng = np.random.default_rng(SEED)
    x, u, states = np.zeros(2), np.zeros(2), []
    for k in range(T_SIM):
        r = setpoint_rows(k, chapter.Np)
        states.append((x.copy(), r, u.copy()))
        u = chapter.solve(x, r, u)
        x = chapter.A @ x + chapter.B @ u + rng.standard_normal(2) * 0.05
    return states


def build_linear_mpc() -> LinearMPC:
    model = create_model("distillation_column")
    scale_y = np.array([v.scale for v in model.outputs])
    scale_u = np.array([v.scale for v in model.inputs])
    values = {
        "model": "distillation_column",
        "estimator": "none",
        "setpoint_preview": True,
        "prediction_horizon": 10,
        "control_horizon": 5,
        "cv_weights": (np.array([10.0, 8.0]) * scale_y**2).tolist(),
        "move_weights": (np.array([1.0, 1.0]) * scale_u**2).tolist(),
    }
    return LinearMPC(model, resolve_settings(model, values))


def violation(plan: np.ndarray, u_prev: np.ndarray, chapter: ChapterDistillationMPC) -> float:
    """Largest violation of the MV limits and rate limits by a plan."""
    moves = np.abs(np.diff(np.vstack([u_prev, plan]), axis=0))
    return float(
        max(
            np.max(plan - chapter.u_max),
            np.max(chapter.u_min - plan),
            np.max(moves - chapter.delta_u_max),
            0.0,
        )
    )


def run() -> dict:
    """Time both controllers over the recorded states and score both plans at every state.

    Each repeat makes one SLSQP pass over the states, then ``MPC_PASSES`` LinearMPC passes
    (a fresh controller each, run in order, warm-started), so that one controller does not
    run with the other's caches and a slow spell of the shared machine hits both.
    """
    chapter = ChapterDistillationMPC()
    states = record_states(chapter)
    t_chapter, steps, per_repeat = [], [], []
    plans_c, results = [], []
    for rep in range(REPEATS):
        t_rep = []
        for x, r, u_prev in states:
            t0, c0 = time.perf_counter(), time.thread_time()
            plan_c = chapter.solve_plan(x, r, u_prev)
            t_rep.append((time.perf_counter() - t0, time.thread_time() - c0))
            if rep == 0:
                plans_c.append(plan_c)
        s_rep = []
        for rnd in range(MPC_PASSES):
            mpc = build_linear_mpc()
            mpc.initialize(states[0][0], states[0][2])
            for x, r, u_prev in states:
                c0 = time.thread_time()
                res = mpc.step(x, r[0], u_prev, setpoint_trajectory=r)
                cpu = time.thread_time() - c0
                t = res.timing
                s_rep.append(
                    (
                        t.step,
                        t.estimator,
                        t.target,
                        t.optimisation,
                        res.solve_time_s,
                        res.iterations,
                        cpu,
                    )
                )
                if rep == 0 and rnd == 0:
                    assert res.success, res.message
                    results.append(res)
        t_chapter += t_rep
        steps += s_rep
        t_rep, s_rep = np.array(t_rep), np.array(s_rep)
        per_repeat.append(
            (
                np.median(t_rep[:, 0]),
                np.median(s_rep[:, 0]),
                np.median(t_rep[:, 1]),
                np.median(s_rep[:, 6]),
            )
        )
    rows = []
    for (x, r, u_prev), plan_c, res in zip(states, plans_c, results):
        rows.append(
            (
                chapter.mpc_objective(plan_c.ravel(), x, r, u_prev),
                chapter.mpc_objective(res.u_plan.ravel(), x, r, u_prev),
                violation(plan_c, u_prev, chapter),
                violation(res.u_plan, u_prev, chapter),
                float(np.abs(plan_c[0] - res.u).max()),
            )
        )
    return {
        "chapter": np.array(t_chapter),
        "steps": np.array(steps),
        "per_repeat": np.array(per_repeat),
        "rows": np.array(rows),
        "solvers": Counter(res.solver_status for res in results),
        "n": len(states),
    }


def least_violation(mpc: LinearMPC, x: np.ndarray, u_prev: np.ndarray) -> float:
    """Least sum of scaled soft-limit violations that any plan within the hard MV limits
    and rates reaches from state ``x`` (a linear program, HiGHS; predictions simulated
    with the model's own A, B, independent of the controller's QP)."""
    s, model = mpc.settings, mpc.model
    a, b = np.array(model.A), np.array(model.B)
    n_p, n_c, nu = mpc.np_, mpc.nc, model.nu
    sy = np.array([v.scale for v in model.outputs])
    nw, ns = n_c * nu, n_p * model.ny

    def simulate(plan: np.ndarray) -> np.ndarray:
        xk, out = x.copy(), []
        for k in range(n_p):
            xk = a @ xk + b @ plan[min(k, n_c - 1)]
            out.append(xk / sy)
        return np.concatenate(out)

    y0 = simulate(np.zeros((n_c, nu)))
    gain = np.column_stack([simulate(np.eye(nw)[i].reshape(n_c, nu)) - y0 for i in range(nw)])
    diff = np.eye(nw) - np.eye(nw, k=-nu)
    first = np.concatenate([u_prev, np.zeros(nw - nu)])
    rate = np.tile(s.mv_rate_limits, n_c)
    hi = np.tile(s.cv_upper / sy, n_p) - y0
    eye = np.eye(ns)
    a_ub = np.vstack([np.hstack([diff, 0 * gain.T]), np.hstack([-diff, 0 * gain.T])])
    a_ub = np.vstack([a_ub, np.hstack([gain, -eye])])
    b_ub = np.concatenate([rate + first, rate - first, hi])
    bounds = [(lo, up) for lo, up in zip(np.tile(s.mv_lower, n_c), np.tile(s.mv_upper, n_c))]
    keep = np.isfinite(b_ub)
    lp = linprog(
        np.r_[np.zeros(nw), np.ones(ns)],
        A_ub=a_ub[keep],
        b_ub=b_ub[keep],
        bounds=bounds + [(0, None)] * ns,
        method="highs",
    )
    assert lp.status == 0, lp.message
    return float(lp.fun)


def soft_limit_cases() -> list[dict]:
    """The chapter scenario with binding soft CV limits, closed loop, three tunings."""
    out = []
    model = create_model("distillation_column")
    a, b = np.array(model.A), np.array(model.B)
    cases = [
        ("default weights (cv 1, soft 1e4)", {}),
        ("cv weights 100, soft 1e4", {"cv_weights": [100.0, 100.0]}),
        ("default weights, soft 100", {"soft_limit_weight": 100.0}),
    ]
    for name, extra in cases:
        values = {
            "model": "distillation_column",
            "estimator": "none",
            "setpoint_preview": True,
            "cv_upper": [-1.2, 0.9],
            **extra,
        }
        mpc = LinearMPC(model, resolve_settings(model, values))
        rng = np.random.default_rng(SEED)
        x, u = np.zeros(2), np.zeros(2)
        mpc.initialize(x, u)
        its, times, fails, missed, forced = [], [], 0, 0, 0
        solvers: Counter = Counter()
        for k in range(T_SIM):
            r = setpoint_rows(k, 10)
            res = mpc.step(x, r[0], u, setpoint_trajectory=r)
            its.append(res.iterations)
            times.append(res.timing.step)
            fails += not res.success
            solvers[res.solver_status] += 1
            if least_violation(mpc, x, u) <= 1e-9:
                missed += res.soft_violation > 1e-7
            else:
                forced += 1
            u = res.u
            x = a @ x + b @ u + rng.standard_normal(2) * 0.05
        out.append(
            dict(
                name=name,
                its=np.array(its),
                times=np.array(times),
                fails=fails,
                missed=missed,
                forced=forced,
                solvers=solvers,
            )
        )
    return out


def _spread(values: np.ndarray, scale: float = 1e3, fmt: str = ".3f") -> str:
    return f"{np.min(values) * scale:{fmt}}-{np.max(values) * scale:{fmt}}"


def report(data: dict, soft: list[dict], load: tuple[tuple, tuple]) -> str:
    ms = 1e3
    rows, st = data["rows"], data["steps"]
    diff = rows[:, 1] - rows[:, 0]
    rel = diff / np.maximum(np.abs(rows[:, 0]), 1e-12)
    step, est, tgt, opt, qp = st[:, 0], st[:, 1], st[:, 2], st[:, 3], st[:, 4]
    rest = step - est - tgt - opt
    wall_c, cpu_c, cpu = data["chapter"][:, 0], data["chapter"][:, 1], st[:, 6]
    med_c, p90_c = np.median(wall_c), np.percentile(wall_c, 90)
    pr = data["per_repeat"]
    ratios, cpu_ratios = pr[:, 0] / pr[:, 1], pr[:, 2] / pr[:, 3]
    share = np.median(step)

    def part(name: str, v: np.ndarray) -> str:
        return (
            f"| {name} | {np.median(v) * ms:.4f} | {np.percentile(v, 99) * ms:.4f} | "
            f"{np.median(v) / share * 100:.0f} % |"
        )

    solvers = ", ".join(f"{k}: {v}" for k, v in sorted(data["solvers"].items()))
    lines = [
        "## Linear MPC: chem_apc LinearMPC (OSQP, DAQP) against the chapter's SLSQP "
        "controller (distillation column, chapter section 3.4)",
        "",
        f"Machine: {machine_line()}. Load average (1, 5, 15 min) at the start "
        f"{'/'.join(f'{v:.1f}' for v in load[0])}, at the end "
        f"{'/'.join(f'{v:.1f}' for v in load[1])} (other agents share the 2 cores). "
        f"Script: `benchmarks/bench_linear_mpc.py`, {REPEATS} repeats; each repeat is one "
        f"SLSQP pass and {MPC_PASSES} LinearMPC passes over the {data['n']} states.",
        "",
        "Method: one closed loop of the chapter's scenario (its controller applied; setpoint "
        "steps T_top -1.5 K at 10 min and T_bottom +1.0 K at 30 min; state noise std 0.05, "
        f"seed {SEED}) gives 50 states (x, setpoint sequence, u_prev). At each, both "
        "controllers solve the chapter's problem: Np=10, Nc=5, Q=diag(10, 8) on outputs, "
        "R=diag(1, 1) on moves (the first relative to u_prev), |u| <= (2, 5), "
        "|du| <= (0.5, 1.0) per min, previewed setpoints. The chapter's solve is copied "
        "as printed (SLSQP, abs() rate constraints, finite differences, cold start from zero, "
        "ftol 1e-4). LinearMPC: estimator 'none' (the state is measured, as the chapter "
        "assumes), setpoint_preview on, cv_weights = Q x 40^2 and move_weights = R x "
        "(4^2, 10^2), because chem_apc weights CV/scale and move/scale: the two objectives "
        "are then equal term by term. Its QP is solved exactly (OSQP, polished, accepted "
        "when its KKT residuals are below 1e-8; DAQP otherwise). Each pass of LinearMPC "
        "runs the states in order with a fresh controller, warm-started from step to step; "
        "the whole step() is timed with perf_counter, and its parts from the result's "
        "timing (estimator, steady-state target(s), optimisation = building the QP data, "
        "OSQP/DAQP, projection and the plan's cost; the rest = input checks, diagnostics, "
        "active constraints and the result object). Both plans are scored with the "
        "chapter's own mpc_objective.",
        "",
        "Wall-clock time (perf_counter) is what a control loop sees, preemption by the "
        "machine's other processes included; CPU time of the calling thread (thread_time) "
        "leaves preemption out and is the fairer measure of each controller's own work on "
        "a shared machine. Both are reported.",
        "",
        "| controller | median [ms] | p90 [ms] | p99 [ms] | CPU median [ms] | CPU p99 [ms] "
        "| speed-up (median: wall / CPU) |",
        "|---|---|---|---|---|---|---|",
        f"| chapter: SciPy SLSQP solve() | {med_c * ms:.2f} | {p90_c * ms:.2f} | "
        f"{np.percentile(wall_c, 99) * ms:.2f} | {np.median(cpu_c) * ms:.2f} | "
        f"{np.percentile(cpu_c, 99) * ms:.2f} | 1x |",
        f"| LinearMPC.step(), whole step | {np.median(step) * ms:.3f} | "
        f"{np.percentile(step, 90) * ms:.3f} | {np.percentile(step, 99) * ms:.3f} | "
        f"{np.median(cpu) * ms:.3f} | {np.percentile(cpu, 99) * ms:.3f} | "
        f"{med_c / np.median(step):.0f}x / {np.median(cpu_c) / np.median(cpu):.0f}x |",
        f"| LinearMPC QP solvers only (solve_time_s) | {np.median(qp) * ms:.4f} | "
        f"{np.percentile(qp, 90) * ms:.4f} | {np.percentile(qp, 99) * ms:.4f} | | | "
        f"{med_c / np.median(qp):.0f}x (wall) |",
        "",
        f"Spread over the {REPEATS} repeats (median of each repeat, min-max): SLSQP "
        f"{_spread(pr[:, 0], fmt='.2f')} ms wall, {_spread(pr[:, 2], fmt='.2f')} ms CPU; "
        f"LinearMPC step {_spread(pr[:, 1])} ms wall, {_spread(pr[:, 3])} ms CPU; speed-up "
        f"{ratios.min():.0f}x-{ratios.max():.0f}x wall (median {np.median(ratios):.0f}x), "
        f"{cpu_ratios.min():.0f}x-{cpu_ratios.max():.0f}x CPU (median "
        f"{np.median(cpu_ratios):.0f}x).",
        "",
        "Where the time of a LinearMPC step goes (pooled over all passes):",
        "",
        "| part | median [ms] | p99 [ms] | share of the median step |",
        "|---|---|---|---|",
        part("estimator", est),
        part("steady-state target(s)", tgt),
        part("optimisation (QP data, solvers, projection, cost)", opt),
        part("  of which OSQP/DAQP calls", qp),
        part("result (checks, diagnostics, active set, result object)", rest),
        part("whole step", step),
        "",
        f"Iterations per step: median {np.median(st[:, 5]):.0f}, max {int(st[:, 5].max())}. "
        f"Who solved the first pass's 50 QPs: {solvers}.",
        "",
        "Chapter objective at the same states (LinearMPC minus SLSQP): max "
        f"{diff.max():+.3g} (relative {rel.max():+.2e}), min {diff.min():+.3g}; LinearMPC "
        f"lower at {int((diff < 0).sum())} of {len(diff)} states. Largest difference of the "
        f"applied first move: {rows[:, 4].max():.3g}. Largest violation of MV or rate "
        f"limits by the plans: SLSQP {rows[:, 2].max():.2e}, LinearMPC "
        f"{rows[:, 3].max():.2e}. (LinearMPC's exactness against an interior-point solver "
        "is checked in test/unit/test_qp_exact.py.)",
        "",
        "Soft CV limits binding (the same scenario in closed loop with T_top <= -1.2 K and "
        "T_bottom <= 0.9 K, soft; LinearMPC's moves applied). With the L1 weight 1e4 times "
        "the CV weights the slack QP is nearly a linear program, slow for ADMM: the "
        "controller first solves without the soft limits, then with them as hard rows "
        "(exact when feasible and no multiplier exceeds the L1 weight), then with slacks; "
        f"OSQP gets {SOFT_STAGE_ADMM_ITERATIONS} iterations in the last two stages before "
        "DAQP solves the same QP. "
        "'Limit missed' counts steps where a linear program (HiGHS, from the model's own "
        "A, B) finds a plan within the hard limits that meets the soft limits but the "
        "controller's plan violates them by more than 1e-7 of the scale; 'forced' counts "
        "steps where no plan can meet them.",
        "",
        "| tuning | failed solves (of 50) | limit missed | forced | median / max iterations "
        "| median / max step [ms] | solved by |",
        "|---|---|---|---|---|---|---|",
    ]
    for c in soft:
        by = ", ".join(f"{k}: {v}" for k, v in sorted(c["solvers"].items()))
        lines.append(
            f"| {c['name']} | {c['fails']} | {c['missed']} | {c['forced']} | "
            f"{np.median(c['its']):.0f} / {int(c['its'].max())} | "
            f"{np.median(c['times']) * ms:.3f} / {c['times'].max() * ms:.2f} | {by} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    start = os.getloadavg()
    data = run()
    soft = soft_limit_cases()
    text = report(data, soft, (start, os.getloadavg()))
    if args.write_docs:
        write_section("linear_mpc", text)
    print(text)


if __name__ == "__main__":
    main()
