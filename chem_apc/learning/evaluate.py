"""Closed-loop evaluation of learned policies against their oracles, seed by seed.

Evaluation seeds (:data:`EVALUATION_SEEDS`, 1000-1009) are disjoint from the training
seeds (0 up to the number of vectorised environments, and what their generators draw).

* Batch: each seed draws the start (T0, C_A0) and the measurement noise; the policy runs
  on the measured outputs; the oracle (:func:`~chem_apc.learning.oracles.batch_oracle`)
  is solved for the same start and its move sequence is replayed on the same simulator.
  Gap = 1 - C_B(policy) / C_B(oracle) at the batch end (true concentrations).
* CSTR: one scenario (:data:`CSTR_EVALUATION_SCENARIO`: setpoint 5.0 -> 4.5 mol/L at
  30 min, C_in 8.0 -> 8.5 mol/L at 45 min, 60 min), each seed its own measurement noise;
  the policy and the NMPC (:func:`cstr_mpc`) run it with the same seeds.
  IAE = sum |C - C_sp| dt [mol/L min] on the true C.

Violations count steps whose true CV left ``model.cv_limits``.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from chem_apc.learning.envs import BatchEnvConfig, BatchReactorEnv, CSTREnvConfig, CSTRTrackingEnv
from chem_apc.learning.oracles import batch_oracle
from chem_apc.learning.policy import LearnedPolicy

EVALUATION_SEEDS = tuple(range(1000, 1010))
CSTR_EVALUATION_SCENARIO = {
    "setpoint": 5.0,
    "setpoint_step_time": 30.0,
    "setpoint_after": 4.5,
    "inlet_step_time": 45.0,
    "inlet_after": 8.5,
    "C0": 6.78,
    "T0": 350.0,
    "F0": 0.1,
}
CSTR_MPC_CONFIG = {
    "model": "rl_cstr",
    "controller": "nonlinear",
    "nlp_solver": "ipopt",
    "prediction_horizon": 20,
    "control_horizon": 10,
    "cv_names": ["C", "T_measured"],
    "setpoints": [5.0, 368.0],
    "cv_weights": [1.0, 0.0],
    "estimated_disturbances": ["C_in"],
    "measurement_noise": [0.05, 0.5],
    "move_weights": [0.1, 0.1],
    "mv_upper": [0.15, 375.0],
}
"""The NMPC oracle (IPOPT to convergence every step, not the real-time iteration): tracks
C, estimates C_in with its EKF; T_measured equals the T move, so the CV limit of 375 K is
a hard MV limit for it. T_measured is a second CV with weight 0: it changes nothing but
the predictions published (its setpoint has no effect), and keeps the shipped figures and
the golden bag ``cstr_rl_mpc`` as measured. The NMPC with C as its only CV builds and gives
the same moves (``test_learning_fallback.py`` checks it)."""


@dataclass
class Episode:
    """One evaluation run."""

    seed: int
    value: float
    violations: int
    step_times_s: list[float] = field(default_factory=list)
    extra: dict = field(default_factory=dict)


def _run_batch(env: BatchReactorEnv, seed: int, decide) -> Episode:
    """``decide(env, y)``: the action from the measured outputs ``y`` (``info['y']``)."""
    _, info = env.reset(seed=seed)
    violations, times, done = 0, [], False
    while not done:
        start = time.perf_counter()
        action = decide(env, info["y"])
        times.append(time.perf_counter() - start)
        _, _, terminated, truncated, info = env.step(action)
        violations += int(info["violation"])
        done = terminated or truncated
    return Episode(seed, float(env.sim.x[1]), violations, times)


def evaluate_batch(policy: LearnedPolicy, seeds=EVALUATION_SEEDS) -> list[dict]:
    """Per seed: the policy's and the oracle's final C_B, the gap, violations, timing."""
    env = BatchReactorEnv(BatchEnvConfig(terminate_on_violation=False))
    oracles: dict[float, object] = {}
    rows = []
    for seed in seeds:
        policy.reset()
        ep = _run_batch(env, seed, lambda e, y: int(policy.act(y, e.sim.u, 0.0, e.sim.t).action))
        _, start = env.reset(seed=seed)
        # the kinetics are linear in the concentrations, so the optimal path does not
        # depend on the charge C_A0 and its value scales with it: one oracle per T0
        if start["T"] not in oracles:
            oracles[start["T"]] = batch_oracle(start["T"], 10.0, env.config.batch_end_time)
        oracle = oracles[start["T"]]
        moves = iter(oracle.discrete_moves)
        replay = _run_batch(env, seed, lambda e, y, m=moves: next(m))
        rows.append(
            {
                "seed": seed,
                "T0": start["T"],
                "C_A0": start["C_A0"],
                "policy_C_B": ep.value,
                "oracle_C_B": replay.value,
                "relaxed_bound": oracle.relaxed_bound * start["C_A0"] / 10.0,
                "gap": 1.0 - ep.value / replay.value,
                "violations": ep.violations,
                "oracle_violations": replay.violations,
                "step_times_s": ep.step_times_s,
            }
        )
    return rows


def cstr_mpc():
    """The package's NMPC for the CSTR evaluation (:data:`CSTR_MPC_CONFIG`)."""
    from chem_apc.control import controller_from_config
    from chem_apc.models import create_model

    return controller_from_config(create_model("rl_cstr"), CSTR_MPC_CONFIG)


def _run_cstr(env: CSTRTrackingEnv, seed: int, controller) -> Episode:
    """One episode of the policy or the NMPC, both on the measurement ``info['y']``."""
    _, info = env.reset(seed=seed)
    iae, violations, times, done = 0.0, 0, [], False
    is_policy = isinstance(controller, LearnedPolicy)
    if is_policy:
        controller.reset()
    else:
        controller.initialize(info["y"], env.sim.u.copy())
    while not done:
        sp = env.setpoint(env.sim.t)
        start = time.perf_counter()
        if is_policy:
            step = controller.act(info["y"], env.sim.u, sp, env.sim.t)
            times.append(time.perf_counter() - start)
            result = env.step(step.action)
        else:
            u = controller.step(info["y"], [sp, 368.0], env.sim.u.copy()).u
            times.append(time.perf_counter() - start)
            result = env.step_mv(u)
        _, _, terminated, truncated, info = result
        iae += info["abs_error"] * env.sim.dt
        violations += int(info["violation"])
        done = terminated or truncated
    return Episode(seed, iae, violations, times, {"steps": env.sim.k})


def evaluate_cstr(policy: LearnedPolicy, seeds=EVALUATION_SEEDS, mpc=None) -> list[dict]:
    """Per seed: the policy's and the NMPC's IAE, their ratio, violations, timing."""
    env = CSTRTrackingEnv(
        CSTREnvConfig(fixed_scenario=dict(CSTR_EVALUATION_SCENARIO), terminate_on_violation=False)
    )
    mpc = mpc or cstr_mpc()
    rows = []
    for seed in seeds:
        ep = _run_cstr(env, seed, policy)
        ref = _run_cstr(env, seed, mpc)
        rows.append(
            {
                "seed": seed,
                "policy_iae": ep.value,
                "mpc_iae": ref.value,
                "ratio": ep.value / ref.value,
                "violations": ep.violations,
                "mpc_violations": ref.violations,
                "steps": ep.extra["steps"],
                "step_times_s": ep.step_times_s,
                "mpc_step_times_s": ref.step_times_s,
            }
        )
    return rows


def summary(rows: list[dict], key: str) -> dict:
    """Mean, std, min, max of ``key`` over the rows."""
    v = np.array([r[key] for r in rows], float)
    return {
        "mean": v.mean(),
        "std": v.std(ddof=1) if len(v) > 1 else 0.0,
        "min": v.min(),
        "max": v.max(),
    }
