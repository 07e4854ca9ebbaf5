"""Learned policies against their oracles on the evaluation seeds, and inference time.

    python -m benchmarks.bench_policies [--seeds N] [--no-write]

Runs, in one process: the shipped DQN (batch reactor) against the bracketed optimum
(relaxed OCP + rounding, chem_apc.learning.oracles) per seed; the shipped PPO (CSTR)
against the package's NMPC on the same scenario and noise seeds; then times one inference
step of each policy (``LearnedPolicy.act``: features, network, action map) and of the
NMPC's ``step`` on the same machine. Writes its section of docs/benchmarks.md and
docs/learning_results.json (per-seed figures).
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np
import torch

from benchmarks.report import machine_line, write_section
from chem_apc.learning.evaluate import EVALUATION_SEEDS, evaluate_batch, evaluate_cstr, summary
from chem_apc.learning.policy import LearnedPolicy

RESULTS = Path(__file__).resolve().parents[1] / "docs" / "learning_results.json"


def _time_policy(policy: LearnedPolicy, y, u, sp, repeats: int = 2000):
    """Wall and thread-CPU time of ``act`` [ms] (CPU time leaves out preemption)."""
    for _ in range(50):
        policy.act(y, u, sp, 0.0)
    wall, cpu = np.empty(repeats), np.empty(repeats)
    for i in range(repeats):
        c0, start = time.thread_time(), time.perf_counter()
        policy.act(y, u, sp, 0.0)
        wall[i], cpu[i] = time.perf_counter() - start, time.thread_time() - c0
    return wall * 1e3, cpu * 1e3


def _stats(ms: np.ndarray) -> str:
    under = 100.0 * np.mean(ms < 1.0)
    return f"{np.median(ms):.3f} / {np.percentile(ms, 99):.3f} / {ms.max():.3f} | {under:.1f} %"


def _fmt(s: dict, scale: float = 1.0, digits: int = 3) -> str:
    return (
        f"{s['mean'] * scale:.{digits}f} ± {s['std'] * scale:.{digits}f} "
        f"({s['min'] * scale:.{digits}f} .. {s['max'] * scale:.{digits}f})"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=len(EVALUATION_SEEDS))
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    seeds = tuple(range(EVALUATION_SEEDS[0], EVALUATION_SEEDS[0] + args.seeds))
    torch.set_num_threads(1)
    load0 = os.getloadavg()[0]
    dqn, ppo = LearnedPolicy.load("batch_dqn"), LearnedPolicy.load("cstr_ppo")
    t0 = time.perf_counter()
    batch = evaluate_batch(dqn, seeds)
    cstr = evaluate_cstr(ppo, seeds)
    eval_s = time.perf_counter() - t0
    t_dqn, c_dqn = _time_policy(dqn, [10.0, 0.5, 0.0, 340.0], [340.0], 0.0)
    t_ppo, c_ppo = _time_policy(ppo, [5.2, 360.0], [0.1, 360.0], 5.0)
    t_mpc = np.concatenate([r["mpc_step_times_s"] for r in cstr]) * 1e3
    t_ppo_loop = np.concatenate([r["step_times_s"] for r in cstr]) * 1e3
    t_dqn_loop = np.concatenate([r["step_times_s"] for r in batch]) * 1e3
    load1 = os.getloadavg()[0]
    gap, ratio = summary(batch, "gap"), summary(cstr, "ratio")
    iae_p, iae_m = summary(cstr, "policy_iae"), summary(cstr, "mpc_iae")
    cb_p, cb_o = summary(batch, "policy_C_B"), summary(batch, "oracle_C_B")
    bound_gap = summary([{"g": 1 - r["oracle_C_B"] / r["relaxed_bound"]} for r in batch], "g")
    train = {
        n: "{timesteps} steps, seed {seed}, {wall_time_s:.0f} s wall".format(**p.config["training"])
        for n, p in (("batch_dqn", dqn), ("cstr_ppo", ppo))
    }
    viol_b = sum(r["violations"] for r in batch)
    viol_c = f"{sum(r['violations'] for r in cstr)} / {sum(r['mpc_violations'] for r in cstr)}"
    md = f"""## Learned policies against their oracles (chapter sections 3.6 and 3.7)

`python -m benchmarks.bench_policies`: {machine_line()}; load average {load0:.1f} at the
start, {load1:.1f} at the end (2 cores shared with other jobs). {len(seeds)} evaluation
seeds ({seeds[0]}-{seeds[-1]}), none used in training; evaluation took {eval_s:.0f} s.
Mean ± standard deviation over seeds (min .. max).

| batch reactor, DQN (`batch_dqn`) | value |
|---|---|
| final C_B, policy [mol/L] | {_fmt(cb_p, digits=4)} |
| final C_B, oracle (relaxed OCP rounded to the moves) [mol/L] | {_fmt(cb_o, digits=4)} |
| optimality gap 1 - C_B(policy)/C_B(oracle) [%] | {_fmt(gap, 100, 2)} |
| oracle below the relaxed bound [%] | {_fmt(bound_gap, 100, 2)} |
| CV-limit violations (T > 375 K), steps over all seeds | {viol_b} |
| trained | {train["batch_dqn"]} |

| CSTR, PPO (`cstr_ppo`) against the NMPC | value |
|---|---|
| IAE of C, policy [mol/L min] | {_fmt(iae_p)} |
| IAE of C, NMPC [mol/L min] | {_fmt(iae_m)} |
| ratio IAE(policy) / IAE(NMPC), per seed | {_fmt(ratio)} |
| ratio of the mean IAEs | {iae_p["mean"] / iae_m["mean"]:.3f} |
| CV-limit violations (T > 375 K), policy / NMPC | {viol_c} |
| trained | {train["cstr_ppo"]} |

Time per control step [ms], median / p99 / max, and the share of steps under 1 ms (one
torch thread). Wall time includes preemption by the other jobs on the 2 cores; thread CPU
time (`time.thread_time`) leaves it out.

| step | time [ms] | under 1 ms |
|---|---|---|
| DQN `act` (features + network + action map), 2000 calls, wall | {_stats(t_dqn)} |
| DQN `act`, same calls, thread CPU time | {_stats(c_dqn)} |
| PPO `act`, 2000 calls, wall | {_stats(t_ppo)} |
| PPO `act`, same calls, thread CPU time | {_stats(c_ppo)} |
| DQN in the evaluation loops | {_stats(t_dqn_loop)} |
| PPO in the evaluation loops | {_stats(t_ppo_loop)} |
| NMPC `step` (CasADi + IPOPT, EKF, target) in the same loops | {_stats(t_mpc)} |
"""
    print(md)
    if args.write_docs:
        write_section("bench_policies", md)
        strip = lambda rows: [{k: v for k, v in r.items() if "times" not in k} for r in rows]  # noqa: E731
        RESULTS.write_text(
            json.dumps({"batch": strip(batch), "cstr": strip(cstr)}, indent=1) + "\n"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
