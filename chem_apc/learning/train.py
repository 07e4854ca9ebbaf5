"""Train the chapter's two policies with stable-baselines3, one command each.

    python -m chem_apc.learning.train batch_dqn [--timesteps N] [--seed S] [--out STEM]
    python -m chem_apc.learning.train cstr_ppo  [--timesteps N] [--seed S] [--out STEM]

Seeded and reproducible on one machine: stable-baselines3's ``seed`` (Python, numpy, torch
and the action spaces), vectorised environments seeded ``seed, seed+1, ...``
(``DummyVecEnv``: in one process, so the result does not depend on process scheduling) and
one torch thread. A progress bar (tqdm + rich) shows while it trains. The result is
exported as a torch-only artifact (see :mod:`chem_apc.learning.policy`).
Training seeds draw scenarios from the environments' random generators seeded
``seed..seed+n_envs-1``; evaluation uses seeds from ``EVALUATION_SEEDS`` (1000 and up).
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from chem_apc.learning.envs import (
    BatchEnvConfig,
    BatchReactorEnv,
    CSTREnvConfig,
    CSTRTrackingEnv,
)
from chem_apc.learning.export import export_policy
from chem_apc.learning.policy import shipped_path


@dataclass(frozen=True)
class Recipe:
    """One policy's algorithm, environment and hyperparameters."""

    algorithm: str
    make_env: type
    timesteps: int
    n_envs: int
    hyperparameters: dict = field(default_factory=dict)
    net_arch: tuple[int, ...] = (64, 64)
    env_config: dict = field(default_factory=dict)
    select_every: int = 0
    """Every this many steps score the greedy policy on :data:`VALIDATION_SEEDS` and
    export the best one seen (0: export the last)."""

    def env(self, **overrides):
        """A fresh environment with the recipe's (and ``overrides``') settings."""
        config_cls = BatchEnvConfig if self.make_env is BatchReactorEnv else CSTREnvConfig
        return self.make_env(config_cls(**{**self.env_config, **overrides}))


RECIPES = {
    "batch_dqn": Recipe(
        "DQN",
        BatchReactorEnv,
        timesteps=300_000,
        n_envs=4,
        hyperparameters={
            "learning_rate": 5e-4,
            "buffer_size": 100_000,
            "learning_starts": 2_000,
            "batch_size": 128,
            "gamma": 1.0,
            "train_freq": 4,
            "gradient_steps": 2,
            "target_update_interval": 2_000,
            "n_steps": 8,
            "exploration_fraction": 0.5,
            "exploration_final_eps": 0.02,
        },
        env_config={"reward_scale": 10.0},
        select_every=10_000,
    ),
    "cstr_ppo": Recipe(
        "PPO",
        CSTRTrackingEnv,
        timesteps=400_000,
        n_envs=8,
        hyperparameters={
            "learning_rate": 3e-4,
            "n_steps": 256,
            "batch_size": 256,
            "n_epochs": 10,
            "gamma": 0.98,
            "gae_lambda": 0.95,
            "clip_range": 0.2,
            "ent_coef": 0.0,
        },
    ),
}


VALIDATION_SEEDS = tuple(range(500, 505))
"""Seeds of the episodes that select the best checkpoint (neither training nor evaluation)."""


def validation_score(model, env) -> float:
    """Mean episode score of the greedy policy on :data:`VALIDATION_SEEDS`: final C_B
    (batch) or -IAE (tracking), minus 10 per CV-violating step."""
    scores = []
    for seed in VALIDATION_SEEDS:
        obs, _ = env.reset(seed=seed)
        score, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            score -= 10.0 * info["violation"] + info.get("abs_error", 0.0) * env.sim.dt
        scores.append(score + info.get("C_B", 0.0))
    return float(np.mean(scores))


def _best_keeper(recipe: Recipe, env):
    """A callback keeping the policy weights of the best validation score."""
    from stable_baselines3.common.callbacks import BaseCallback

    class BestKeeper(BaseCallback):
        def _on_training_start(self) -> None:
            self.best, self.best_state, self.best_step = -np.inf, None, 0
            self.next = recipe.select_every

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                self.next += recipe.select_every
                score = validation_score(self.model, env)
                print(f"  validation score at {self.num_timesteps}: {score:.4f}", flush=True)
                if score > self.best:
                    self.best, self.best_step = score, self.num_timesteps
                    self.best_state = copy.deepcopy(self.model.policy.state_dict())
            return True

    return BestKeeper()


def _progress_log(total: int, every: float = 0.1):
    """A callback printing timesteps, wall time and mean episode return (for log files)."""
    from stable_baselines3.common.callbacks import BaseCallback

    class ProgressLog(BaseCallback):
        def _on_training_start(self) -> None:
            self.start, self.next = time.perf_counter(), every * total

        def _on_step(self) -> bool:
            if self.num_timesteps >= self.next:
                infos = self.model.ep_info_buffer
                ret = np.mean([e["r"] for e in infos]) if infos else float("nan")
                print(
                    f"{self.num_timesteps}/{total} steps, "
                    f"{time.perf_counter() - self.start:.0f} s, mean return {ret:.3f}",
                    flush=True,
                )
                self.next += every * total
            return True

    return ProgressLog()


def build_model(
    name: str,
    seed: int,
    timesteps: int | None = None,
    hyper: dict | None = None,
    env_overrides: dict | None = None,
):
    """The stable-baselines3 model of recipe ``name`` on its vectorised, seeded envs.

    ``hyper`` and ``env_overrides`` replace recipe hyperparameters / environment settings
    (for studies; the shipped policies use the recipes as they are).
    """
    from stable_baselines3 import DQN, PPO
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv

    recipe = RECIPES[name]
    torch.set_num_threads(1)
    kwargs = {**recipe.hyperparameters, **(hyper or {})}
    env_settings = {**recipe.env_config, **(env_overrides or {})}
    if recipe.make_env is BatchReactorEnv:
        env_settings.setdefault("discount", kwargs["gamma"])
    if recipe.algorithm == "DQN" and timesteps is not None and timesteps < 20_000:
        kwargs["learning_starts"] = min(kwargs["learning_starts"], timesteps // 4)
    venv = make_vec_env(
        lambda: recipe.env(**env_settings),
        n_envs=recipe.n_envs,
        seed=seed,
        vec_env_cls=DummyVecEnv,
    )
    algo = {"DQN": DQN, "PPO": PPO}[recipe.algorithm]
    model = algo(
        "MlpPolicy",
        venv,
        seed=seed,
        device="cpu",
        verbose=0,
        policy_kwargs={"net_arch": list(recipe.net_arch)},
        **kwargs,
    )
    return model, kwargs, env_settings


def train(
    name: str,
    seed: int = 0,
    timesteps: int | None = None,
    out: Path | None = None,
    progress_bar: bool = True,
    hyper: dict | None = None,
    env_overrides: dict | None = None,
):
    """Train recipe ``name``; export to ``out`` (default: the shipped artifact) and return
    ``(sb3 model, artifact stem, wall time [s])``."""
    import gymnasium
    import stable_baselines3

    recipe = RECIPES[name]
    steps = int(timesteps or recipe.timesteps)
    model, kwargs, env_settings = build_model(name, seed, steps, hyper, env_overrides)
    callbacks = [_progress_log(steps)]
    keeper = None
    if recipe.select_every and steps >= 2 * recipe.select_every:
        keeper = _best_keeper(recipe, recipe.env(**env_settings))
        callbacks.append(keeper)
    start, cpu_start = time.perf_counter(), time.process_time()
    model.learn(total_timesteps=steps, progress_bar=progress_bar, callback=callbacks)
    wall, cpu = time.perf_counter() - start, time.process_time() - cpu_start
    selection = {"select_every": recipe.select_every, "validation_seeds": list(VALIDATION_SEEDS)}
    if keeper is not None:
        selection["last_score"] = validation_score(model, recipe.env(**env_settings))
        if keeper.best_state is not None and keeper.best > selection["last_score"]:
            model.policy.load_state_dict(keeper.best_state)
            selection.update(best_score=keeper.best, best_step=keeper.best_step)
        else:
            selection.update(best_score=selection["last_score"], best_step=steps)
    training = {
        "recipe": name,
        "algorithm": recipe.algorithm,
        "seed": seed,
        "timesteps": steps,
        "n_envs": recipe.n_envs,
        "hyperparameters": kwargs,
        "environment": env_settings,
        "net_arch": list(recipe.net_arch),
        "checkpoint_selection": selection,
        "wall_time_s": round(wall, 1),
        "cpu_time_s": round(cpu, 1),
        "cpu_load_1min_at_end": round(os.getloadavg()[0], 2),
        "gymnasium": gymnasium.__version__,
        "stable_baselines3": stable_baselines3.__version__,
        "torch": torch.__version__,
    }
    stem = Path(out) if out else shipped_path(name)
    stem = export_policy(model, recipe.env(**env_settings), stem, training)
    return model, stem, wall


def _values(pairs: list[str]) -> dict:
    """``key=value`` pairs, values parsed as JSON (numbers, lists) where they parse."""
    out = {}
    for pair in pairs:
        key, _, text = pair.partition("=")
        try:
            out[key] = json.loads(text)
        except json.JSONDecodeError:
            out[key] = text
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("policy", choices=sorted(RECIPES))
    parser.add_argument("--timesteps", type=int, default=None)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=None, help="artifact stem (no suffix)")
    parser.add_argument("--no-progress-bar", action="store_true")
    parser.add_argument("--hyper", nargs="*", default=[], help="key=value overrides")
    parser.add_argument("--env", nargs="*", default=[], help="key=value env settings")
    args = parser.parse_args(argv)
    _, stem, wall = train(
        args.policy,
        args.seed,
        args.timesteps,
        args.out,
        not args.no_progress_bar,
        _values(args.hyper),
        _values(args.env),
    )
    print(f"{args.policy}: trained in {wall:.0f} s; artifact {stem}.json/.pt")
    return 0


if __name__ == "__main__":
    sys.exit(main())
