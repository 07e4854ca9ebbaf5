"""Parts of :mod:`benchmarks.bench_nmpc` for the globalised real-time iteration: a module
that the benchmark imports, not one to run (``python -m benchmarks.bench_nmpc
--only-globalised`` runs these parts).

- :func:`fast_path_against`: the default's median whole step on the chapter CSTR
  (:mod:`benchmarks.nmpc_fastpath`) in child processes, the working tree's and a
  revision's (``git archive``) in turn, in the same run;
- :func:`user_plant_sweep`: the user plants of ``test/unit/user_plants`` over 3 noise
  seeds under the default and under IPOPT to convergence: failed steps, closed-loop cost
  ratio, the first move at the cold start and at the target jump against the converged
  NLP's, and the time of globalised and of failing steps.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import tarfile
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]


def _child(tree: Path) -> dict:
    env = {**os.environ, "PYTHONPATH": str(tree)}
    script = REPO / "benchmarks" / "nmpc_fastpath.py"
    out = subprocess.run(
        [sys.executable, str(script)], env=env, capture_output=True, text=True, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def fast_path_against(revision: str, repeats: int) -> dict:
    """Per-repeat median steps [ms] of the working tree and of ``revision``, alternated."""
    with tempfile.TemporaryDirectory() as tmp:
        archive = Path(tmp) / "rev.tar"
        subprocess.run(
            ["git", "archive", "-o", str(archive), revision, "chem_apc"], cwd=REPO, check=True
        )
        with tarfile.open(archive) as tar:
            tar.extractall(Path(tmp) / "tree", filter="data")
        old_tree = Path(tmp) / "tree"
        now, old, counts = [], [], {}
        for _ in range(repeats):
            for tree, log in ((REPO, now), (old_tree, old)):
                run = _child(tree)
                log.append((float(np.median(run["step_s"])) * 1e3, run["failed"]))
                if tree is REPO:
                    counts = run.get("counts", {})  # (the same every repeat: one seed)
    return {"revision": revision, "now": now, "old": old, "counts": counts}


def user_plant_sweep(seeds=(0, 1, 2)) -> list[dict]:
    """One row per (plant, seed); see the module docstring."""
    sys.path.insert(0, str(REPO / "test" / "unit" / "user_plants"))
    import scenarios as plants

    rows = []
    cases = [(name, sc, {}) for name, sc in plants.SCENARIOS.items()]
    washout = plants.SCENARIOS["washout_chemostat"]
    for measure in ("gaps", "newton"):  # the other residuals, where they differ
        extra = {"rti_residual": measure}
        cases.append((f"washout_chemostat, rti_residual {measure}", washout, extra))
    for name, sc, extra in cases:
        for seed in seeds:
            ref = plants.run(sc, seed, nlp_solver="ipopt", nlp_solver_options="{tol: 1.0e-10}")
            t0 = time.perf_counter()
            run = plants.run(sc, seed, **extra)
            wall = time.perf_counter() - t0
            mpc = run["mpc"]
            span = np.asarray(mpc.settings.mv_upper) - np.asarray(mpc.settings.mv_lower)
            moves = {}
            for k in (0, sc.jump):
                best = plants.converged_first_move(mpc, run["problems"][k])
                moves[k] = float(np.max(np.abs(run["u"][k] - best) / span))
            steps = [r.timing.step for r in run["results"]]
            glob = [
                r.timing.step for r in run["results"] if r.solver_status.startswith("globalised")
            ]
            failed = [r.timing.step for r in run["results"] if not r.success]
            rows.append(
                {
                    "plant": name,
                    "seed": seed,
                    "failed": plants.failed_steps(run),
                    "ref_failed": plants.failed_steps(ref),
                    "cost_ratio": plants.closed_loop_cost(run) / plants.closed_loop_cost(ref),
                    "move_cold": moves[0],
                    "move_jump": moves[sc.jump],
                    "counts": dict(mpc.globaliser.counts),
                    "step_med_ms": float(np.median(steps)) * 1e3,
                    "glob_max_ms": max(glob, default=0.0) * 1e3,
                    "failed_max_ms": max(failed, default=0.0) * 1e3,
                    "wall_s": wall,
                }
            )
    return rows


def failing_steps(steps: int = 20) -> dict:
    """Step times [ms] where the solve fails, on the user van de Vusse reactor from its
    start-up: ``max_iterations: 1`` (every solve fails: the globalising IPOPT and the
    backend's own iterations both stop after one iteration), and ``qp_max_iterations: 1``
    (DAQP stops after one iteration: the real-time iteration fails where its warm active
    set is not the optimum, and the step is restarted by IPOPT)."""
    sys.path.insert(0, str(REPO / "test" / "unit" / "user_plants"))
    import scenarios as plants

    sc = plants.SCENARIOS["van_de_vusse"]
    out = {}
    for label, extra in (("max_iterations 1", {"max_iterations": 1}),
                         ("qp_max_iterations 1", {"qp_max_iterations": 1})):  # fmt: skip
        run = plants.run(sc, 0, steps=steps, **extra)
        res = run["results"]
        fail = [r.timing.step * 1e3 for r in res if not r.success]
        restart = [
            r.timing.step * 1e3 for r in res if r.solver_status.startswith("globalised (restart)")
        ]
        out[label] = {"failed": fail, "restarted": restart, "steps": len(res)}
    return out


def markdown(fast: dict | None, rows: list[dict] | None, failing: dict | None = None) -> str:
    lines = []
    if fast:
        now = [m for m, _ in fast["now"]]
        old = [m for m, _ in fast["old"]]
        ratio = np.median(now) / np.median(old)
        lines += [
            "### Fast path against the branch point",
            "",
            f"The default (`rti_condensed`, globalised) on the chapter CSTR scenario "
            f"(`benchmarks/nmpc_fastpath.py`, 100 steps), in child processes alternated with "
            f"`{fast['revision']}`'s tree, {len(now)} repeats in the same run: median of the "
            f"per-repeat median whole step {np.median(now):.3f} ms now against "
            f"{np.median(old):.3f} ms at `{fast['revision']}` (ratio {ratio:.3f}; per-repeat "
            f"now {', '.join(f'{m:.3f}' for m in now)}; then "
            f"{', '.join(f'{m:.3f}' for m in old)}); failed steps now "
            f"{sum(f for _, f in fast['now'])}, then {sum(f for _, f in fast['old'])}. "
            f"Globalised solves now (each run of 100 steps): "
            f"{', '.join(f'{k} {v}' for k, v in sorted(fast.get('counts', {}).items()))}.",
            "",
        ]
    if rows:
        lines += [
            "### User plants: globalised real-time iteration against IPOPT to convergence",
            "",
            "The plants of `test/unit/user_plants/` (loaded as user plants), 3 noise seeds, "
            "the default settings against `nlp_solver: ipopt` (tol 1e-10) in the same "
            "scenario. Cost: the true closed-loop cost (`scenarios.closed_loop_cost`). "
            "First move: largest |u - u*| / (mv_upper - mv_lower) against the same NLP "
            "solved to convergence from a cold start by an independent IPOPT.",
            "",
            "| plant | seed | failed steps (IPOPT's) | cost / IPOPT's | first move, cold start "
            "| first move, target jump | globalised solves | median step [ms] "
            "| slowest globalised step [ms] | slowest failed step [ms] |",
            "|---|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            counts = ", ".join(f"{k} {v}" for k, v in sorted(r["counts"].items()))
            lines.append(
                f"| {r['plant']} | {r['seed']} | {r['failed']} ({r['ref_failed']}) "
                f"| {r['cost_ratio']:.4f} | {r['move_cold']:.1e} | {r['move_jump']:.1e} "
                f"| {counts} | {r['step_med_ms']:.2f} | {r['glob_max_ms']:.1f} "
                f"| {r['failed_max_ms']:.1f} |"
            )
    if failing:
        lines += [
            "",
            "### Failing steps",
            "",
            "The user van de Vusse reactor from start-up, 20 steps, made to fail "
            "(`benchmarks/nmpc_globalised.py`, `failing_steps`):",
            "",
            "| settings | failed steps | their median / max time [ms] "
            "| steps restarted by IPOPT | their median / max time [ms] |",
            "|---|---|---|---|---|",
        ]
        for label, f in failing.items():

            def stat(v):
                return f"{np.median(v):.1f} / {np.max(v):.1f}" if v else "-"

            lines.append(
                f"| `{label}` | {len(f['failed'])} of {f['steps']} | {stat(f['failed'])} "
                f"| {len(f['restarted'])} | {stat(f['restarted'])} |"
            )
    return "\n".join(lines)
