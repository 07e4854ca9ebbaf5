"""Nonlinear MPC of the chapter's CSTR (section 3.5): chem_apc's NLP solvers against do-mpc.

Every variant runs the same closed loop in this process, all loops advanced one step in
turn (so that load changes on a shared machine hit all alike), repeated: the chapter
scenario (100 steps of 0.5 min from C=2, T=350 K, u=(0.1, 0); setpoint C=5, T=360 K;
C_in 10 -> 12 at t=20 min), the chapter's noise std (0.05, 0.5) on the plant state and
again on the sensors, the same seed, the same plant (CVODES).

Variants: chem_apc as it was (block-ordered NLP, IPOPT, EKF and steady-state target every
step); the stage-ordered NLP solved to convergence by IPOPT (the reference: target every
step); the fast default (the condensed real-time iteration ``rti_condensed``: one
Gauss-Newton SQP step per sample with the states condensed out, the dense QP by DAQP; the
target solved again only when its inputs move, the EKF as one buffered call); the sparse
real-time iteration (``rti``: the same Gauss-Newton step on the sparse QP by HPIPM, the
previous default), named explicitly; the other solvers measured (qpOASES, OSQP, DAQP as
the RTI's QP solver, CasADi's sqpmethod with one step, fatrop, compiled QP data); do-mpc with
its default and with chem_apc's IPOPT options, behind the fast default's estimator and cached
target. Then
a binding soft limit (T <= 358 K while the setpoint asks 360 K), 50 steps with the default
settings (and the sparse RTI with HPIPM): fallbacks counted, and the exact-penalty property checked
at every step against the same NLP with the limit hard.

With ``--only-globalised``: the default's fast path against a revision (``--against``,
default ``e2c51b7``, the branch point of the globalisation) in the same run, and the user
plants of ``test/unit/user_plants`` over 3 seeds (:mod:`benchmarks.nmpc_globalised`).

Run:  .venv/bin/python -m benchmarks.bench_nmpc [--repeats 5] [--no-write] [--only-globalised]
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import time
import warnings
from collections.abc import Callable

import casadi as ca
import numpy as np

from benchmarks.nmpc_before import NonlinearMPCBefore
from benchmarks.nmpc_globalised import (
    failing_steps,
    fast_path_against,
    user_plant_sweep,
)
from benchmarks.nmpc_globalised import markdown as globalised_markdown
from benchmarks.report import machine_line, write_section
from chem_apc.blas import limit_blas_threads
from chem_apc.control.config import resolve_settings
from chem_apc.control.nlp_backends import NLPBackendSettings, build_nlp_backend
from chem_apc.control.nmpc import NonlinearMPC, TargetCache
from chem_apc.control.nmpc_target import SQPSteadyStateTarget
from chem_apc.estimation.factory import nonlinear_estimator
from chem_apc.models import create_model
from chem_apc.optimization import SteadyStateTarget
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

STEPS, NP, NC_CHAPTER, DT = 100, 20, 10, 0.5
SOFT_STEPS, T_LIMIT = 50, 358.0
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
}  # as set in chem_apc/control/nlp_backends.py (and nmpc.py)


def settings(model, nc: int, **extra):
    return resolve_settings(
        model,
        {
            **extra,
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


# ---------------------------------------------------------------------- chem_apc
Maker = Callable[[object, object], object]


def _log() -> dict:
    keys = ("step_s", "solve_s", "opt_s", "est_s", "tgt_s", "iters", "ok", "soft", "x", "u", "d")
    keys += ("qp_stage",)
    return {k: [] for k in keys}


def _advance(sim: PlantSimulator, u: np.ndarray, log: dict) -> np.ndarray:
    """Apply ``u`` for one interval; log it; return the new measurement."""
    step = sim.step(u)
    log["x"].append(step.x)
    log["u"].append(u)
    log["d"].append(step.d)
    return step.y


def run_ours(model, make: Maker, nc: int = NP, steps: int = STEPS, check=None, **extra):
    """The closed loop as a generator: one step per ``next``; returns the log."""
    s = settings(model, nc, **extra)
    mpc = make(model, s)
    sim = plant(model)
    y, u = sim.measure(), U0.copy()
    mpc.initialize(y, u)
    log = _log()
    for _ in range(steps):
        yield
        r = mpc.step(y, s.setpoints, u)
        t = r.timing
        log["step_s"].append(t.step)
        log["solve_s"].append(r.solve_time_s)
        log["opt_s"].append(t.optimisation)
        log["est_s"].append(t.estimator)
        log["tgt_s"].append(t.target)
        log["iters"].append(r.iterations)
        log["ok"].append(r.success)
        log["soft"].append(r.soft_violation)
        log["qp_stage"].append(getattr(getattr(mpc, "solver", None), "qp_stage", ""))
        if check is not None:
            check(mpc, r)
        u = r.u
        y = _advance(sim, u, log)
    log["size"] = _size_of(mpc)
    log["target_solves"] = getattr(getattr(mpc, "target_cache", None), "solves", steps)
    return log


def round_robin(loops: dict) -> dict[str, dict]:
    """Advance every closed loop one step in turn, so load changes on this shared machine
    hit every variant alike; the logs by name."""
    logs: dict[str, dict] = {}
    while loops:
        for name in list(loops):
            try:
                next(loops[name])
            except StopIteration as done:
                logs[name] = done.value
                del loops[name]
    return logs


def finish(loop) -> dict:
    return round_robin({"one": loop})["one"]


def _size_of(obj) -> str:
    """Variables x constraints (equalities) of a controller's NLP or an nlpsol."""
    size = getattr(obj, "nlp_size", None)
    if size is not None:
        text = f"{size.variables} x {size.constraints} ({size.equalities} eq.)"
        qp = getattr(obj.solver, "qp_size", None)
        if qp is not None:  # the condensed RTI's dense QP
            text += f"; dense QP {qp[0]} x {qp[1]} rows + {qp[0]} bounds"
        return text
    if isinstance(obj, NonlinearMPCBefore):
        eq = obj.problem.g.slices["dyn"].stop
        return f"{obj.problem.w.size} x {obj.problem.g.size} ({eq} eq.)"
    return f"{obj.size1_in('x0')} x {obj.size1_in('lbg')}"


def staged(solver: NLPBackendSettings | None = None, target_tolerance=None) -> Maker:
    """NonlinearMPC with ``solver`` (default: the settings') and ``target_tolerance``."""

    def make(model, s):
        if target_tolerance is not None:
            s = dataclasses.replace(s, target_tolerance=target_tolerance)
        return NonlinearMPC(model, s, solver=solver)

    return make


def rti(qp: str, **kw) -> NLPBackendSettings:
    return NLPBackendSettings("rti", qp_solver=qp, max_iterations=20, **kw)


CONDENSED = NLPBackendSettings("rti_condensed", qp_solver="daqp", max_iterations=50)
"""The condensed RTI (the default), by name (the cold start capped as the default's)."""
SPARSE = NLPBackendSettings("rti", qp_solver="hpipm", max_iterations=50)
"""The sparse RTI with HPIPM (the previous default), by name, capped alike."""


VARIANTS: dict[str, tuple[Maker, int]] = {
    "before: block NLP, IPOPT, target every step": (lambda m, s: NonlinearMPCBefore(m, s), NP),
    "full NLP: stage NLP, IPOPT (tol 1e-8), target every step": (
        staged(NLPBackendSettings("ipopt"), target_tolerance=0.0),
        NP,
    ),
    "fast default: condensed RTI, DAQP": (staged(), NP),
    "fast default, Nc=10 (chapter)": (staged(), NC_CHAPTER),
    "sparse RTI: HPIPM (the previous default)": (staged(SPARSE), NP),
    "RTI, HPIPM, compiled QP data": (staged(rti("hpipm", compile=True)), NP),
    "condensed RTI, compiled functions": (
        staged(dataclasses.replace(CONDENSED, compile=True)),
        NP,
    ),
    "RTI, qpOASES": (staged(rti("qpoases")), NP),
    "RTI, DAQP": (staged(rti("daqp")), NP),
    "RTI, OSQP": (staged(rti("osqp")), NP),
    "sqpmethod, 1 step, HPIPM, exact Hessian": (
        staged(NLPBackendSettings("sqp_rti", qp_solver="hpipm")),
        NP,
    ),
    "fatrop (converged), cached target": (staged(NLPBackendSettings("fatrop")), NP),
    "IPOPT (converged), cached target": (staged(NLPBackendSettings("ipopt")), NP),
}
FULL, FAST, BEFORE = list(VARIANTS)[1], list(VARIANTS)[2], list(VARIANTS)[0]
SPARSE_RTI = "sparse RTI: HPIPM (the previous default)"
COMPILED = "condensed RTI, compiled functions"
KEY = (BEFORE, FULL, FAST, "fast default, Nc=10 (chapter)", SPARSE_RTI, COMPILED)
"""Group 1, with do-mpc: the comparison the targets are about. Group 2: the other solvers,
with the fast default again as the yardstick (each group round-robin on its own, so the
slow variants do not crowd the key comparison's steps)."""
OTHERS = (FAST, *(n for n in VARIANTS if n not in KEY))
DOMPC = ("do-mpc, default IPOPT options", "do-mpc, chem_apc's IPOPT options")
STAGE_SIZE = ""


# ---------------------------------------------------------------------- do-mpc
def run_dompc(model, ipopt_overrides: dict) -> dict:
    """do-mpc's NLP behind the fast default's estimator (fused EKF) and cached target."""
    s = settings(model, NP)
    mpc, current, timed = build_dompc(model, ipopt_overrides)
    ekf = nonlinear_estimator(model, s)
    target = SQPSteadyStateTarget(model, s.cv_index)
    cache = TargetCache(s.target_tolerance)
    key_scale = np.concatenate(
        [[v.scale for v in model.disturbances], [v.scale for v in model.outputs], X_SCALE]
    )
    sim = plant(model)
    y, u = sim.measure(), U0.copy()
    ekf.initialize(y, u)
    ekf.update(y, u)  # as NonlinearMPC.initialize
    mpc.x0, mpc.u0 = ekf.x_hat, u
    mpc.set_initial_guess()
    log = _log()
    for k in range(STEPS):
        yield
        t0 = time.perf_counter()
        if k:  # the first sample is the one initialize() took
            ekf.step(y, u)
        t1 = time.perf_counter()
        key = np.concatenate([ekf.disturbances(), ekf.output_bias(), s.setpoints]) / key_scale
        tg = cache.lookup(key, ())
        if tg is None:
            cold = not target.has_guess
            tg = target.solve(
                ekf.disturbances(),
                s.setpoints,
                s.cv_weights,
                s.mv_lower,
                s.mv_upper,
                y_bias=ekf.output_bias(),
                u_ref=model.nominal_input(),
                x_guess=ekf.x_hat if cold else None,
                u_guess=u if cold else None,
            )
            cache.store(key, (), tg)
        yt = tg.y_cv if tg.success else s.setpoints
        current["p"] = np.array([ekf.disturbances()[0], *yt])
        t2 = time.perf_counter()
        u = np.asarray(mpc.make_step(ekf.x_hat), float).ravel()
        t3 = time.perf_counter()
        log["step_s"].append(t3 - t0)
        log["est_s"].append(t1 - t0)
        log["tgt_s"].append(t2 - t1)
        log["opt_s"].append(t3 - t2)
        log["solve_s"].append(timed.times[-1])
        stats = mpc.solver_stats
        log["iters"].append(int(stats["iter_count"]))
        log["ok"].append(
            stats["return_status"] in ("Solve_Succeeded", "Solved_To_Acceptable_Level")
        )
        log["soft"].append(0.0)
        y = _advance(sim, u, log)
    log["size"] = _size_of(timed.solver)
    log["target_solves"] = cache.solves
    return log


# ---------------------------------------------------------------------- binding soft limit
class ExactPenaltyCheck:
    """At every step, the same NLP (parameters, bounds) with the soft limits made hard
    (slacks fixed at 0), solved by IPOPT: where that is feasible, the controller's plan must
    meet the limits too (``soft_violation`` <= ``tol``)."""

    def __init__(self, tol: float = 1e-4) -> None:
        self.tol, self.hard = tol, None
        self.feasible = self.violated_when_feasible = self.steps = 0
        self.max_violation_when_feasible = 0.0

    def __call__(self, mpc, result) -> None:
        self.steps += 1
        if not hasattr(mpc, "last_problem"):
            return
        nlp = mpc.nlp
        if self.hard is None:
            self.hard = build_nlp_backend(
                "hard", dict(nlp.nlp), NLPBackendSettings("ipopt", options={"tol": 1e-9})
            )
        p, lbx, ubx, lbg, ubg = mpc.last_problem
        ubx = ubx.copy()
        ubx[mpc.problem.w.rows("s")] = 0.0
        ubx[mpc.problem.w.rows("sigma")] = 0.0
        w0 = np.clip(mpc._warm[0], lbx, ubx)
        sol = self.hard.solve(w0, np.zeros_like(w0), np.zeros(len(lbg)), p, lbx, ubx, lbg, ubg)
        if sol.success:
            self.feasible += 1
            self.max_violation_when_feasible = max(
                self.max_violation_when_feasible, result.soft_violation
            )
            self.violated_when_feasible += result.soft_violation > self.tol


SOFT_VARIANTS = (BEFORE, FULL, FAST, SPARSE_RTI)


def soft_limit_case(model) -> list[dict]:
    rows = []
    for name in SOFT_VARIANTS:
        make, nc = VARIANTS[name]
        check = ExactPenaltyCheck()
        log = finish(run_ours(model, make, nc, SOFT_STEPS, check, cv_upper=[20.0, T_LIMIT]))
        x = np.array(log["x"])
        fails = int(np.sum(~np.array(log["ok"])))
        rows.append(
            {
                "name": name,
                "fails": fails,
                "feasible": check.feasible if name != BEFORE else None,
                "violated": check.violated_when_feasible,
                "max_soft": check.max_violation_when_feasible,
                "t_mean_end": x[-15:, 1].mean(),
                "step_med": np.median(log["step_s"]) * 1e3,
            }
        )
    return rows


# ---------------------------------------------------------------------- report
def summarize(name: str, logs: list[dict], ref_cost: float | None, model) -> dict:
    def pooled(key, scale=1e3):
        return np.concatenate([np.asarray(lg[key], float) for lg in logs]) * scale

    solve, step, opt = pooled("solve_s"), pooled("step_s"), pooled("opt_s")
    iters = pooled("iters", 1)
    ok = np.concatenate([np.asarray(lg["ok"], bool) for lg in logs])
    cost = closed_loop_cost(model, logs[0])
    per_rep = [np.median(lg["step_s"]) * 1e3 for lg in logs]
    per_rep_opt = [np.median(lg["opt_s"]) * 1e3 for lg in logs]
    return {
        "name": name,
        "size": logs[0]["size"],
        "solve": np.median(solve),
        "solve_p90": np.percentile(solve, 90),
        "opt": np.median(opt),
        "opt_spread": (min(per_rep_opt), max(per_rep_opt)),
        "est": np.median(pooled("est_s")),
        "tgt": np.median(pooled("tgt_s")),
        "tgt_mean": np.mean(pooled("tgt_s")),
        "step": np.median(step),
        "step_p90": np.percentile(step, 90),
        "step_mean": np.mean(step),
        "step_spread": (min(per_rep), max(per_rep)),
        "step_per_repeat": per_rep,
        "iters": (np.median(iters), int(np.max(iters))),
        "fails": (int(np.sum(~ok)), ok.size),
        "cost": cost,
        "gap": None if ref_cost is None else 100 * (cost / ref_cost - 1),
        "target_solves": logs[0]["target_solves"],
        "qp_stages": _stages(logs),
    }


def _paired(slow: dict, fast: dict) -> str:
    """The lowest and highest ratio of per-repeat median steps, repeat by repeat (the two
    ran round-robin in the same repeat)."""
    ratios = [s / f for s, f in zip(slow["step_per_repeat"], fast["step_per_repeat"])]
    return f"{min(ratios):.1f}x-{max(ratios):.1f}x"


def _stages(logs: list[dict]) -> dict[str, int]:
    """How many of the condensed RTI's QPs each stage settled (pooled)."""
    out: dict[str, int] = {}
    for lg in logs:
        for st in lg["qp_stage"]:
            if st:
                out[st] = out.get(st, 0) + 1
    return out


def _table(rows: list[dict]) -> list[str]:
    lines = [
        "| variant | NLP: variables x constraints | median solve [ms] "
        "| median optimisation [ms] (spread) "
        "| median step [ms] (spread) | p90 / mean step [ms] | iterations median (max) "
        "| failed solves | target solves per run | closed-loop cost (gap) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        gap = "" if r["gap"] is None else f" ({r['gap']:+.3f} %)"
        lines.append(
            f"| {r['name']} | {r['size']} | {r['solve']:.3f} | {r['opt']:.3f} "
            f"({r['opt_spread'][0]:.3f}-{r['opt_spread'][1]:.3f}) | {r['step']:.3f} "
            f"({r['step_spread'][0]:.3f}-{r['step_spread'][1]:.3f}) | "
            f"{r['step_p90']:.2f} / {r['step_mean']:.2f} | {r['iters'][0]:.0f} "
            f"({r['iters'][1]}) | {r['fails'][0]} of {r['fails'][1]} | "
            f"{r['target_solves']} | {r['cost']:.5f}{gap} |"
        )
    return lines


def _targets_line(fast: dict, sparse: dict, compiled: dict, before: dict, d_same: dict) -> str:
    """The issue's two speed targets, as measured here, met or not."""

    def verdict(ratio: float) -> str:
        return f"{ratio:.1f}x ({'met' if ratio >= 5.0 else 'not met'})"

    parts = [
        f"{name}: whole step {verdict(before['step'] / r['step'])}, optimisation "
        f"{verdict(d_same['opt'] / r['opt'])}"
        for name, r in (
            ("fast default (condensed RTI)", fast),
            ("sparse RTI (HPIPM)", sparse),
            ("condensed RTI with compile: true", compiled),
        )
    ]
    return (
        "Against the issue's targets (median whole step at least 5x chem_apc before; median "
        "optimisation at least 5x do-mpc given chem_apc's IPOPT options; both with no "
        "failed solve and the closed-loop cost within 1 % of the full NLP's), this run: "
        + "; ".join(parts)
        + "."
    )


def markdown(rows, others, soft, chapter, repeats, load, probe) -> str:
    by = {r["name"]: r for r in rows}
    fast, before, sparse = by[FAST], by[BEFORE], by[SPARSE_RTI]
    d_same = by["do-mpc, chem_apc's IPOPT options"]
    d_dflt = by["do-mpc, default IPOPT options"]
    lines = [
        "## Nonlinear MPC: chem_apc's NLP solvers against do-mpc (CSTR, chapter section 3.5)",
        "",
        f"Machine: {machine_line()}; load average {load} (the machine is "
        f"shared: compare only ratios within this table). Script: `benchmarks/bench_nmpc.py`, "
        f"{repeats} repeats of every closed loop; within a group all loops advance one step in "
        "turn; times, iterations and failures pooled over all repeats; spread = the lowest "
        "and highest per-repeat median.",
        "",
        "Scenario: the chapter's, 100 steps of 0.5 min from C=2 kmol/m3, T=350 K, "
        "u=(0.1 m3/min, 0 kJ/min); setpoint C=5, T=360 K (the open-loop-unstable middle "
        "steady state); C_in 10 -> 12 kmol/m3 at t=20 min; noise std (0.05, 0.5) on the plant "
        "state each step and again on the sensors; seed 0; plant integrated by CVODES. "
        "Np=20, Nc=20 (do-mpc has no control horizon) unless stated, dt=0.5 min, 2 RK4 "
        "substeps per interval, weights on scaled variables (C/20)^2 x 1, (T/250)^2 x 78.125, "
        "(dF/0.18)^2 x 0.01, (dQ/1e4)^2 x 0.25; F in [0.02, 0.2], Q in [-5000, 5000]; "
        "chem_apc's NLPs also hold the rate limits and soft CV limits with slacks. BLAS "
        "limited to one thread per library for the whole process, every variant alike, as "
        "in every chem_apc node (`chem_apc/blas.py`).",
        "",
        "- solve: the solver call only (for RTI: QP data + QP + objective). optimisation: "
        "the whole optimisation part of the step (bounds, parameters, warm start, solver, "
        "result; do-mpc: its `make_step`). step: estimator + target + optimisation.",
        "- The fast default (`nlp_solver: rti_condensed`, `qp_solver: daqp`): the "
        "stage-ordered NLP (`chem_apc/control/nmpc_nlp.py`), one Gauss-Newton SQP step per "
        "sample (from a cold start iterated to convergence) with the states condensed out "
        "(`chem_apc/control/rti_condensed.py`: forward substitution on the structural "
        "non-zeros, built once as CasADi expressions, evaluated in one call through a "
        "zero-copy buffer), the dense QP in the moves, slacks and fixed initial stage solved "
        "exactly (`rti_condensed_qp.py`: the warm active set, when it has at most 3 rows, "
        "checked by its KKT conditions, else DAQP from the same warm start with the slacks "
        "held at zero, else DAQP on the whole QP); the "
        "steady-state target solved again only when the estimated disturbances, bias, "
        "setpoints or MV references move by more than 0.3 % of their scale (one target "
        "repeated over the horizon when there is no setpoint preview), and the EKF as one "
        "CasADi call through a zero-copy buffer (`ExtendedKalmanFilter.step`).",
        "- The sparse RTI (`nlp_solver: rti`, `qp_solver: hpipm`, the previous default, "
        "named explicitly): the same NLP and Gauss-Newton step, the sparse QP in every "
        "variable solved by HPIPM (`chem_apc/control/nlp_backends.py`), the same estimator "
        "and cached target.",
        "- do-mpc 5.1.2: orthogonal collocation (Radau, degree 3), IPOPT (MUMPS), behind the "
        "fast default's estimator and cached target.",
        "- Closed-loop cost: sum over the run of the stage cost at the true plant state "
        "against the true best reachable steady state, plus the move terms; gap: against "
        "the full NLP solved to convergence.",
        "",
        f"Group 1 (round-robin among these {len(rows)}):",
        "",
        *_table(rows),
        "",
        "Group 2, the other solvers measured (round-robin among these, the fast default "
        "again as the yardstick):",
        "",
        *_table(others),
    ]
    lines += [
        "",
        f"Fast default against do-mpc given chem_apc's IPOPT options, median optimisation "
        f"part: {d_same['opt'] / fast['opt']:.1f}x (solver call alone: "
        f"{d_same['solve'] / fast['solve']:.1f}x); against do-mpc's defaults "
        f"{d_dflt['opt'] / fast['opt']:.1f}x. Whole step, fast default against chem_apc "
        f"before: {before['step'] / fast['step']:.1f}x median "
        f"({before['step_mean'] / fast['step_mean']:.1f}x mean); parts of the fast step "
        f"(medians): estimator {fast['est']:.3f} ms, target {fast['tgt']:.3f} ms (mean "
        f"{fast['tgt_mean']:.3f} ms: it is solved at {fast['target_solves']} of {STEPS} "
        f"steps), optimisation {fast['opt']:.3f} ms; before: estimator {before['est']:.3f}, "
        f"target {before['tgt']:.3f}, optimisation {before['opt']:.3f} ms. Closed-loop "
        f"cost of the fast default against the full NLP: {fast['gap']:+.3f} %.",
        "",
        f"Fast default against chem_apc before, whole step: "
        f"{before['step'] / fast['step']:.1f}x median "
        f"({before['step_mean'] / fast['step_mean']:.1f}x mean; per-repeat medians "
        f"{fast['step_spread'][0]:.3f}-{fast['step_spread'][1]:.3f} ms against "
        f"{before['step_spread'][0]:.3f}-{before['step_spread'][1]:.3f} ms; the ratio "
        f"within each repeat {_paired(before, fast)}); the backend "
        f"alone {fast['solve']:.3f} ms of its {fast['opt']:.3f} ms optimisation; its QPs, by "
        "the stage that settled them (pooled): "
        + ", ".join(f"{k} {v}" for k, v in fast["qp_stages"].items())
        + ". Sparse RTI (HPIPM) against chem_apc before, whole step: "
        f"{before['step'] / sparse['step']:.1f}x median "
        f"({before['step_mean'] / sparse['step_mean']:.1f}x mean); against do-mpc given "
        f"chem_apc's IPOPT options, median optimisation part: "
        f"{d_same['opt'] / sparse['opt']:.1f}x; the fast default against it: step "
        f"{sparse['step'] / fast['step']:.2f}x, solve {sparse['solve'] / fast['solve']:.2f}x; "
        f"its parts (medians): estimator {sparse['est']:.3f} ms, target "
        f"{sparse['tgt']:.3f} ms, optimisation {sparse['opt']:.3f} ms. Closed-loop cost "
        f"against the full NLP: {sparse['gap']:+.3f} %.",
        "",
        _targets_line(fast, sparse, by[COMPILED], before, d_same),
        "",
        probe,
        "",
        f"The stage-ordered NLP in full: {STAGE_SIZE}. The RTI's QP has the same variables "
        "and constraints, its Hessian the Gauss-Newton one (diagonal here: the CVs are "
        "states) plus 1e-6 I.",
        "",
        f"Binding soft limit: the same scenario, {SOFT_STEPS} steps, soft limit T <= "
        f"{T_LIMIT:.0f} K (the setpoint asks 360 K), default settings (soft_limit_weight "
        "1e4). Exact-penalty check: at every step the same NLP with the limit hard (slacks "
        "fixed at 0) is solved by IPOPT; where that is feasible the plan must meet the limit "
        "(largest slack <= 1e-4 of the CV's scale).",
        "",
        "| variant | failed solves (fallbacks) | steps where the hard limit is feasible "
        "| of those, plan violates the limit | largest slack there | mean T last 15 "
        "steps [K] | median step [ms] |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in soft:
        feas = "n/a (block NLP)" if r["feasible"] is None else str(r["feasible"])
        viol = "n/a" if r["feasible"] is None else str(r["violated"])
        mx = "n/a" if r["feasible"] is None else f"{r['max_soft']:.1e}"
        lines.append(
            f"| {r['name']} | {r['fails']} of {SOFT_STEPS} | {feas} | {viol} | {mx} | "
            f"{r['t_mean_end']:.2f} | {r['step_med']:.3f} |"
        )
    lines += [
        "",
        f"The chapter's controller (odeint prediction + L-BFGS-B, finite differences, cold "
        f"start, true state), {len(chapter)} steps from the initial state: median "
        f"{np.median(chapter) * 1e3:.0f} ms per solve (max {np.max(chapter) * 1e3:.0f} ms).",
    ]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    parser.add_argument(
        "--against",
        default="e2c51b7",
        help="revision whose default fast path is timed in turn with the working tree's",
    )
    parser.add_argument(
        "--only-globalised",
        action="store_true",
        help="only the fast path against --against and the user-plant sweep (section "
        "nmpc_globalised of docs/benchmarks.md)",
    )
    args = parser.parse_args()
    if args.only_globalised:
        limit_blas_threads(1)
        fast = fast_path_against(args.against, args.repeats)
        md = "## Nonlinear MPC: globalised real-time iteration\n\n" + machine_line()
        md += "\n\n" + globalised_markdown(fast, user_plant_sweep(), failing_steps())
        print(md)
        if args.write_docs:
            write_section("nmpc_globalised", md)
        return
    warnings.filterwarnings("ignore")  # do-mpc warns about optional features
    limit_blas_threads(1)  # as every chem_apc node does; the same for every variant
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    model = create_model("nonlinear_cstr")
    soft = soft_limit_case(model)
    runs: dict[str, Callable] = {
        name: (lambda mk=make, nc=nc: run_ours(model, mk, nc))
        for name, (make, nc) in VARIANTS.items()
    }
    runs[DOMPC[0]] = lambda: run_dompc(model, {})
    runs[DOMPC[1]] = lambda: run_dompc(model, OUR_IPOPT)
    groups = ((*KEY, *DOMPC), OTHERS)
    logs: list[dict[str, list[dict]]] = [{k: [] for k in g} for g in groups]
    for rep in range(args.repeats):
        for group, group_logs in zip(groups, logs):
            done = round_robin({name: runs[name]() for name in group})
            for name in group:
                group_logs[name].append(done[name])
        print(f"repeat {rep + 1} of {args.repeats} done", flush=True)
    ref = closed_loop_cost(model, logs[0][FULL][0])
    rows = [summarize(n, lg, ref, model) for n, lg in logs[0].items()]
    others = [summarize(n, lg, ref, model) for n, lg in logs[1].items()]
    global STAGE_SIZE
    STAGE_SIZE = NonlinearMPC(model, settings(model, NP)).nlp_size.as_text()
    chapter = chapter_controller_times(model)
    from benchmarks.nmpc_probe import hpipm_probe

    probe = hpipm_probe(model)
    end = " ".join(f"{v:.1f}" for v in os.getloadavg())
    load = f"{load} at the start, {end} at the end (1, 5, 15 min)"
    md = markdown(rows, others, soft, chapter, args.repeats, load, probe)
    print(md)
    if args.write_docs:
        write_section("nmpc", md)


if __name__ == "__main__":
    main()
