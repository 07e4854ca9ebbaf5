"""Nonlinear MPC of the chapter's CSTR (section 3.5): chem_apc against do-mpc.

Both controllers run the same closed loop, one after the other in this process: the
chapter scenario (100 steps of 0.5 min from C=2, T=350 K, u=(0.1, 0); setpoint C=5, T=360 K;
C_in 10 -> 12 at t=20 min), the chapter's noise std (0.05, 0.5) added to the plant state and
the same again to the sensors, the same seed, the same plant (CVODES). Both sit behind the
same estimator and target: chem_apc's EKF (C_in as a random walk) and steady-state target;
the controllers differ only in their NLP. Also timed, for the record: the chapter's own
controller (odeint prediction + L-BFGS-B, true state, its own cost) on a few steps.

Run:  .venv/bin/python benchmarks/bench_nmpc.py [--repeats 3] [--no-write]
"""

from __future__ import annotations

import argparse
import time
import warnings

import casadi as ca
import numpy as np

from benchmarks.report import machine_line, write_section
from chem_apc.control.config import resolve_settings
from chem_apc.control.nmpc import NonlinearMPC
from chem_apc.estimation.ekf import ExtendedKalmanFilter
from chem_apc.models import create_model
from chem_apc.optimization import SteadyStateTarget
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

STEPS, NP, NC_CHAPTER, DT = 100, 20, 10, 0.5
NOISE = (0.05, 0.5)
CV_W = np.array([1.0, 78.125])  # of (C/20)^2, (T/250)^2 = the chapter's diag(10, 5)/4000
DU_W = np.array([0.01, 0.25])  # of (dF/0.18)^2, (dQ/1e4)^2
X_SCALE, U_SCALE = np.array([20.0, 250.0]), np.array([0.18, 1.0e4])
X0, U0, SETPOINT = np.array([2.0, 350.0]), np.array([0.1, 0.0]), np.array([5.0, 360.0])
OUR_IPOPT = {
    "mu_strategy": "adaptive",
    "mu_init": 1e-3,
    "warm_start_init_point": "yes",
    "warm_start_bound_push": 1e-9,
    "warm_start_mult_bound_push": 1e-9,
    "warm_start_slack_bound_push": 1e-9,
}  # as set in chem_apc/control/nmpc.py


def settings(model, nc: int):
    return resolve_settings(
        model,
        {
            "model": "nonlinear_cstr",
            "controller": "nonlinear",
            "prediction_horizon": NP,
            "control_horizon": nc,
            "estimated_disturbances": ["C_in"],
            "setpoints": SETPOINT.tolist(),
            "cv_weights": CV_W.tolist(),
            "move_weights": DU_W.tolist(),
            "process_noise": list(NOISE),
            "measurement_noise": list(NOISE),
            "disturbance_noise": [0.3],
        },
    )


def plant(model) -> PlantSimulator:
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "C_in", "time": 20.0, "kind": "step", "value": 12.0}]
    )
    return PlantSimulator(
        model,
        x0=X0,
        u0=U0,
        measurement_noise_std=NOISE,
        process_noise_std=NOISE,
        schedule=schedule,
        seed=0,
    )


# ---------------------------------------------------------------------- chem_apc
def run_ours(model, nc: int) -> dict:
    s = settings(model, nc)
    mpc = NonlinearMPC(model, s)
    sim = plant(model)
    y, u = sim.measure(), U0.copy()
    mpc.initialize(y, u)
    log = _log()
    for _ in range(STEPS):
        t0 = time.perf_counter()
        r = mpc.step(y, s.setpoints, u)
        log["step_s"].append(time.perf_counter() - t0)
        log["solve_s"].append(r.solve_time_s)
        log["iters"].append(r.iterations)
        log["ok"].append(r.success)
        log["rate_active"].append(any(n.endswith(":rate") for n in r.active_constraints))
        u = r.u
        y = _advance(sim, u, log)
    return log


# ---------------------------------------------------------------------- do-mpc
class _TimedSolver:
    """Wraps do-mpc's nlpsol object to time exactly the solver call."""

    def __init__(self, solver: ca.Function) -> None:
        self.solver, self.times = solver, []

    def __call__(self, **kwargs):
        t0 = time.perf_counter()
        out = self.solver(**kwargs)
        self.times.append(time.perf_counter() - t0)
        return out

    def stats(self):
        return self.solver.stats()


def build_dompc(model, ipopt_overrides: dict):
    import do_mpc

    mod = do_mpc.model.Model("continuous", "SX")
    x = ca.vertcat(mod.set_variable("_x", "C"), mod.set_variable("_x", "T"))
    u = ca.vertcat(mod.set_variable("_u", "F"), mod.set_variable("_u", "Q"))
    c_in = mod.set_variable("_tvp", "C_in")
    for name in ("C_t", "T_t"):  # the targets, as time-varying parameters
        mod.set_variable("_tvp", name)
    rhs = model.f(x, u, ca.vertcat(c_in, model.nominal_disturbance()[1]))
    mod.set_rhs("C", rhs[0])
    mod.set_rhs("T", rhs[1])
    mod.setup()
    mpc = do_mpc.controller.MPC(mod)
    st = mpc.settings
    st.n_horizon, st.t_step, st.n_robust = NP, DT, 0
    st.state_discretization, st.collocation_type = "collocation", "radau"
    st.collocation_deg, st.collocation_ni = 3, 1
    st.store_full_solution = False
    st.supress_ipopt_output()
    st.nlpsol_opts.update(
        {"ipopt.max_iter": 4000, **{f"ipopt.{k}": v for k, v in ipopt_overrides.items()}}
    )
    # after setup the objective must use the model's own symbols
    xs = ca.vertcat(mod.x["C"], mod.x["T"])
    yts = ca.vertcat(mod.tvp["C_t"], mod.tvp["T_t"])
    stage = (
        CV_W[0] * ((xs[0] - yts[0]) / X_SCALE[0]) ** 2
        + CV_W[1] * ((xs[1] - yts[1]) / X_SCALE[1]) ** 2
    )
    mpc.set_objective(lterm=stage, mterm=stage)
    mpc.set_rterm(F=DU_W[0], Q=DU_W[1])  # on u / scaling: the same scaled move weights
    for i, name in enumerate(("F", "Q")):
        mpc.scaling["_u", name] = U_SCALE[i]
        mpc.bounds["lower", "_u", name] = model.inputs[i].lower
        mpc.bounds["upper", "_u", name] = model.inputs[i].upper
    for i, name in enumerate(("C", "T")):
        mpc.scaling["_x", name] = X_SCALE[i]
        mpc.bounds["lower", "_x", name] = model.states[i].lower
        mpc.bounds["upper", "_x", name] = model.states[i].upper
    template, current = mpc.get_tvp_template(), {"p": np.array([10.0, *SETPOINT])}

    def tvp(_t):
        for k in range(NP + 1):
            template["_tvp", k] = current["p"]
        return template

    mpc.set_tvp_fun(tvp)
    mpc.setup()
    timed = _TimedSolver(mpc.S)
    mpc.S = timed
    return mpc, current, timed


def run_dompc(model, ipopt_overrides: dict) -> dict:
    s = settings(model, NP)
    mpc, current, timed = build_dompc(model, ipopt_overrides)
    ekf = ExtendedKalmanFilter.from_settings(model, s)
    target = SteadyStateTarget(model, s.cv_index)
    sim = plant(model)
    y, u = sim.measure(), U0.copy()
    ekf.initialize(y, u)
    mpc.x0, mpc.u0 = ekf.x_hat, u
    mpc.set_initial_guess()
    log = _log()
    for _ in range(STEPS):
        t0 = time.perf_counter()
        ekf.step(y, u)  # as NonlinearMPC.step after initialize()
        cold = not target.has_guess
        tg = target.solve(
            ekf.disturbances(),
            s.setpoints,
            s.cv_weights,
            s.mv_lower,
            s.mv_upper,
            u_ref=u,
            x_guess=ekf.x_hat if cold else None,
            u_guess=u if cold else None,
        )
        yt = tg.y_cv if tg.success else s.setpoints
        current["p"] = np.array([ekf.disturbances()[0], *yt])
        u = np.asarray(mpc.make_step(ekf.x_hat), float).ravel()
        log["step_s"].append(time.perf_counter() - t0)
        log["solve_s"].append(timed.times[-1])
        stats = mpc.solver_stats
        log["iters"].append(int(stats["iter_count"]))
        log["ok"].append(
            stats["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        )
        log["rate_active"].append(False)
        y = _advance(sim, u, log)
    return log


# ---------------------------------------------------------------------- shared
def _log() -> dict:
    return {k: [] for k in ("step_s", "solve_s", "iters", "ok", "rate_active", "x", "u", "d")}


def _advance(sim: PlantSimulator, u: np.ndarray, log: dict) -> np.ndarray:
    """Apply ``u`` for one interval; log it; return the new measurement."""
    step = sim.step(u)
    log["x"].append(step.x)
    log["u"].append(u)
    log["d"].append(step.d)
    return step.y


def closed_loop_cost(model, log: dict) -> float:
    """Sum over the run of the stage cost at the TRUE state, against the true best target."""
    tgt = SteadyStateTarget(model)
    ref = {}
    for c_in in (10.0, 12.0):
        r = tgt.solve(
            [c_in, 300.0],
            SETPOINT,
            CV_W,
            [0.02, -5000.0],
            [0.2, 5000.0],
            x_guess=SETPOINT,
            u_guess=[0.13, 0.0],
        )
        ref[c_in] = r.x
    x, u, d = np.array(log["x"]), np.array(log["u"]), np.array(log["d"])
    targets = np.array([ref[12.0] if di[0] > 11.0 else ref[10.0] for di in d])
    du = np.diff(np.vstack([U0, u]), axis=0)
    track = np.sum(CV_W * ((x - targets) / X_SCALE) ** 2)
    moves = np.sum(DU_W * (du / U_SCALE) ** 2)
    return float(track + moves)


# ---------------------------------------------------------------------- the chapter's
def chapter_controller_times(model, steps: int = 5) -> list[float]:
    """The chapter's odeint + L-BFGS-B NMPC, re-implemented from its description."""
    from scipy.integrate import odeint
    from scipy.optimize import minimize

    p, c_in, t_in = model.p, 10.0, 300.0

    def rhs(x, _t, u):  # the chapter's balances, plain numpy
        r = p["k0"] * np.exp(-p["Ea"] / (p["R"] * x[1])) * x[0]
        return [
            u[0] / p["V"] * (c_in - x[0]) - r,
            u[0] / p["V"] * (t_in - x[1])
            - p["dH"] * r / (p["rho"] * p["cp"])
            + u[1] / (p["V"] * p["rho"] * p["cp"]),
        ]

    def predict(x0, seq):
        traj, x = [], x0
        for k in range(NP):
            x = odeint(rhs, x, [0.0, DT], args=(seq[min(k, NC_CHAPTER - 1)],))[-1]
            traj.append(x)
        return np.array(traj)

    def cost(flat, x0):
        seq = flat.reshape(NC_CHAPTER, 2)
        err = predict(x0, seq) - SETPOINT
        du = np.diff(seq, axis=0)  # the first move is not penalised in the text
        return np.sum(err**2 @ np.diag([10.0, 5.0])) + np.sum(du**2 @ np.diag([100.0, 0.01]))

    bounds = [(0.02, 0.2), (-5000.0, 5000.0)] * NC_CHAPTER
    x, u, times = X0.copy(), U0.copy(), []
    for _ in range(steps):
        t0 = time.perf_counter()
        res = minimize(
            cost,
            np.tile(u, NC_CHAPTER),
            args=(x,),
            method="L-BFGS-B",
            bounds=bounds,
            options={"ftol": 1e-3, "maxiter": 50},
        )
        times.append(time.perf_counter() - t0)
        u = res.x[:2]
        x = odeint(rhs, x, [0.0, DT], args=(u,))[-1]
    return times


# ---------------------------------------------------------------------- report
def summarize(name: str, logs: list[dict], cost: float) -> dict:
    solve = np.concatenate([lg["solve_s"] for lg in logs]) * 1e3
    step = np.concatenate([lg["step_s"] for lg in logs]) * 1e3
    x = np.array(logs[0]["x"])
    return {
        "name": name,
        "med": np.median(solve),
        "p90": np.percentile(solve, 90),
        "step_med": np.median(step),
        "iters": np.median(logs[0]["iters"]),
        "fails": int(np.sum(~np.array(logs[0]["ok"]))),
        "cost": cost,
        "t_max": x[:, 1].max(),
        "end": x[-20:].mean(axis=0),
        "rate": int(np.sum(logs[0]["rate_active"])),
    }


def markdown(
    rows: list[dict],
    chapter: list[float],
    repeats: int,
    ratio_default: float,
    ratio_same: float,
    cost_gap: float,
    du_max: np.ndarray,
) -> str:
    lines = [
        "## Nonlinear MPC: chem_apc against do-mpc (CSTR, chapter section 3.5)",
        "",
        f"Machine: {machine_line()}. Script: `benchmarks/bench_nmpc.py`, "
        f"{repeats} repeat(s) of each closed loop, times pooled.",
        "",
        "Scenario: the chapter's, 100 steps of 0.5 min from C=2 kmol/m3, T=350 K, "
        "u=(0.1 m3/min, 0 kJ/min); setpoint C=5, T=360 K (the open-loop-unstable middle "
        "steady state); C_in 10 -> 12 kmol/m3 at t=20 min; noise std (0.05, 0.5) on the plant "
        "state each step (as in the chapter) and again on the sensors; seed 0; plant "
        "integrated by CVODES. Both controllers sit behind the same estimator and target "
        "(chem_apc's EKF with C_in as a random walk, and its steady-state target): they "
        "differ only in the NLP. Np=20, dt=0.5 min, weights on scaled variables: "
        "(C/20)^2 x 1, (T/250)^2 x 78.125, (dF/0.18)^2 x 0.01, (dQ/1e4)^2 x 0.25 (first move "
        "included), F in [0.02, 0.2], Q in [-5000, 5000].",
        "",
        "- chem_apc: multiple shooting, 2 RK4 substeps per interval, SX, IPOPT (MUMPS), "
        "warm start from the shifted previous primal and dual solution, adaptive mu. "
        "Hard rate limits (0.1 m3/min, 10000 kJ/min per interval) and "
        "soft CV limits with slacks are in the NLP.",
        "- do-mpc 5.1.2: orthogonal collocation (Radau, degree 3, 1 element per interval), SX, "
        "IPOPT (MUMPS), its own warm start (previous solution, not shifted). No control "
        "horizon and no rate limits in do-mpc, so the like-for-like comparison is chem_apc "
        "with Nc=Np=20; the chapter's Nc=10 is shown too. State bounds are hard in do-mpc, "
        "soft in chem_apc (inactive in both).",
        "- Time per solve: wall time of the IPOPT call only (do-mpc's solver object wrapped). "
        "Step: the whole controller step (EKF + target + NLP, do-mpc's make_step included).",
        "- Closed-loop cost: sum over the run of the stage cost at the true plant state "
        "against the true best reachable steady state (C=5, T=360 before the step; "
        "C=6.286, T=360.119 at Q=-5000 after), plus the move terms.",
        "",
        "| controller | median solve [ms] | p90 solve [ms] | median step [ms] | median iters "
        "| failed solves | closed-loop cost | max T [K] | mean C, T last 10 min |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['name']} | {r['med']:.2f} | {r['p90']:.2f} | {r['step_med']:.2f} | "
            f"{r['iters']:.0f} | {r['fails']} | {r['cost']:.4f} | {r['t_max']:.2f} | "
            f"{r['end'][0]:.3f}, {r['end'][1]:.2f} |"
        )
    lines += [
        "",
        f"Speed-up of chem_apc (Nc=20) over do-mpc in median solve time: {ratio_default:.1f}x "
        f"with do-mpc's default IPOPT options, {ratio_same:.1f}x with chem_apc's IPOPT "
        f"options given to do-mpc too. Closed-loop cost, chem_apc (Nc=20) against do-mpc "
        f"(default options): {cost_gap:+.4f} %; the largest difference between their applied "
        f"moves over the run: {du_max[0]:.2e} m3/min in F, {du_max[1]:.2e} kJ/min in Q. "
        f"chem_apc's rate limits were active at {rows[0]['rate']} of {STEPS} steps.",
        "",
        f"The chapter's controller (odeint prediction + L-BFGS-B, finite differences, cold "
        f"start, true state), {len(chapter)} steps from the initial state: median "
        f"{np.median(chapter) * 1e3:.0f} ms per solve (max {np.max(chapter) * 1e3:.0f} ms).",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="print only")
    args = parser.parse_args()
    warnings.filterwarnings("ignore")  # do-mpc warns about optional features
    model = create_model("nonlinear_cstr")
    variants = {
        "chem_apc, Nc=20": lambda: run_ours(model, NP),
        f"chem_apc, Nc={NC_CHAPTER} (chapter)": lambda: run_ours(model, NC_CHAPTER),
        "do-mpc, default IPOPT options": lambda: run_dompc(model, {}),
        "do-mpc, chem_apc's IPOPT options": lambda: run_dompc(model, OUR_IPOPT),
    }
    logs: dict[str, list[dict]] = {k: [] for k in variants}
    for _ in range(args.repeats):  # interleaved, so drift hits all alike
        for name, run in variants.items():
            logs[name].append(run())
    rows = [summarize(n, lg, closed_loop_cost(model, lg[0])) for n, lg in logs.items()]
    chapter = chapter_controller_times(model)
    ours, dflt, same = rows[0], rows[2], rows[3]
    names = list(logs)
    du_max = np.max(
        np.abs(np.array(logs[names[0]][0]["u"]) - np.array(logs[names[2]][0]["u"])), axis=0
    )
    md = markdown(
        rows,
        chapter,
        args.repeats,
        dflt["med"] / ours["med"],
        same["med"] / ours["med"],
        100 * (ours["cost"] / dflt["cost"] - 1),
        du_max,
    )
    print(md)
    if not args.no_write:
        write_section("nmpc", md)


if __name__ == "__main__":
    main()
