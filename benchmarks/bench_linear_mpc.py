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
"""

from __future__ import annotations

import time

import numpy as np
from scipy.optimize import NonlinearConstraint, minimize

from benchmarks.report import machine_line, write_section
from chem_apc.control.config import resolve_settings
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.models.registry import create_model

REPEATS = 5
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
    """Time both controllers over the recorded states, each in its own pass (so that one
    does not run with the other's caches), and score both plans at every state."""
    chapter = ChapterDistillationMPC()
    states = record_states(chapter)
    t_chapter, t_step, t_qp, iters = [], [], [], []
    plans_c, results = [], []
    for rep in range(REPEATS):
        for x, r, u_prev in states:
            t0 = time.perf_counter()
            plan_c = chapter.solve_plan(x, r, u_prev)
            t_chapter.append(time.perf_counter() - t0)
            if rep == 0:
                plans_c.append(plan_c)
        mpc = build_linear_mpc()
        mpc.initialize(states[0][0], states[0][2])
        for x, r, u_prev in states:
            t0 = time.perf_counter()
            res = mpc.step(x, r[0], u_prev, setpoint_trajectory=r)
            t_step.append(time.perf_counter() - t0)
            t_qp.append(res.solve_time_s)
            iters.append(res.iterations)
            if rep == 0:
                assert res.success, res.message
                results.append(res)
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
        "step": np.array(t_step),
        "qp": np.array(t_qp),
        "iters": np.array(iters),
        "rows": np.array(rows),
        "n": len(states),
    }


def soft_limit_iterations() -> list[tuple]:
    """OSQP iterations of the chapter scenario with binding soft CV limits (finding)."""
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
        its, fails = [], 0
        for k in range(T_SIM):
            r = setpoint_rows(k, 10)
            res = mpc.step(x, r[0], u, setpoint_trajectory=r)
            its.append(res.iterations)
            fails += not res.success
            u = res.u
            x = a @ x + b @ u + rng.standard_normal(2) * 0.05
        out.append((name, float(np.median(its)), int(max(its)), fails))
    return out


def report(data: dict, soft: list[tuple]) -> str:
    ms = 1e3
    rows = data["rows"]
    diff = rows[:, 1] - rows[:, 0]
    rel = diff / np.maximum(np.abs(rows[:, 0]), 1e-12)
    med_c, p90_c = np.median(data["chapter"]), np.percentile(data["chapter"], 90)
    med_s, p90_s = np.median(data["step"]), np.percentile(data["step"], 90)
    med_q, p90_q = np.median(data["qp"]), np.percentile(data["qp"], 90)
    lines = [
        "## Linear MPC: chem_apc LinearMPC (OSQP) against the chapter's SLSQP controller "
        "(distillation column, chapter section 3.4)",
        "",
        f"Machine: {machine_line()}. Script: `benchmarks/bench_linear_mpc.py`, "
        f"{REPEATS} passes over the {data['n']} states, times pooled.",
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
        "are then equal term by term. LinearMPC runs the loop in order, warm-started; the "
        "whole step() is timed (estimator, steady-state target, QP, result with "
        "diagnostics) and, separately, its OSQP update + solve call (solve_time_s). Each "
        "controller makes its own pass over the states (perf_counter around each call). "
        "Both plans are scored with the chapter's own mpc_objective.",
        "",
        "| controller | median [ms] | p90 [ms] | speed-up (median) |",
        "|---|---|---|---|",
        f"| chapter: SciPy SLSQP solve() | {med_c * ms:.2f} | {p90_c * ms:.2f} | 1x |",
        f"| LinearMPC.step(), whole step | {med_s * ms:.3f} | {p90_s * ms:.3f} | "
        f"{med_c / med_s:.0f}x |",
        f"| LinearMPC OSQP update + solve call | {med_q * ms:.3f} | {p90_q * ms:.3f} | "
        f"{med_c / med_q:.0f}x |",
        "",
        f"OSQP iterations per step: median {np.median(data['iters']):.0f}, "
        f"max {int(data['iters'].max())} (eps_abs = eps_rel = 1e-5, warm start).",
        "",
        "Chapter objective at the same states (LinearMPC minus SLSQP): max "
        f"{diff.max():+.3g} (relative {rel.max():+.2e}), min {diff.min():+.3g}; LinearMPC "
        f"lower at {int((diff < 0).sum())} of {len(diff)} states. Largest difference of the "
        f"applied first move: {rows[:, 4].max():.3g}. Largest violation of MV or rate "
        f"limits by the plans: SLSQP {rows[:, 2].max():.2e}, LinearMPC "
        f"{rows[:, 3].max():.2e}.",
        "",
        "Soft CV limits binding (the same scenario with T_top <= -1.2 K and "
        "T_bottom <= 0.9 K, soft): OSQP iterations of the steps, which then also solve the "
        "sparse QP with slacks. With the L1 weight 1e4 times the CV weights the QP is "
        "nearly a linear program and ADMM slows down; a failed solve falls back (WARN).",
        "",
        "| tuning | median iterations | max iterations | failed solves (of 50) |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n} | {m:.0f} | {mx} | {f} |" for n, m, mx, f in soft]
    return "\n".join(lines) + "\n"


def main() -> None:
    data = run()
    soft = soft_limit_iterations()
    text = report(data, soft)
    write_section("linear_mpc", text)
    print(text)


if __name__ == "__main__":
    main()
