"""Training determinism, export fidelity, and the shipped policies on evaluation seeds.

Training budgets here are tiny; the real training is a command (see docs/learning.md).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch

from chem_apc.learning.evaluate import EVALUATION_SEEDS
from chem_apc.learning.policy import SHIPPED, LearnedPolicy, shipped_path
from chem_apc.learning.train import RECIPES, train

TINY = {"batch_dqn": 1_000, "cstr_ppo": 256}
SMALL = {"batch_dqn": {}, "cstr_ppo": {"n_steps": 32, "batch_size": 64}}  # 8 x 32 per rollout


@pytest.mark.parametrize("name", sorted(RECIPES))
def test_training_with_one_seed_gives_identical_weights(name, tmp_path):
    def run(seed: int, out: str):
        return train(name, seed, TINY[name], tmp_path / out, False, hyper=SMALL[name])

    runs = [run(3, f"{name}_{i}") for i in range(2)]
    a, b = (torch.load(stem.with_suffix(".pt"), weights_only=True) for _, stem, _ in runs)
    assert a.keys() == b.keys()
    for key in a:
        assert torch.equal(a[key], b[key]), key
    c = torch.load(run(4, "other")[1].with_suffix(".pt"), weights_only=True)
    assert any(not torch.equal(a[k], c[k]) for k in a)
    # the exported torch network acts as stable-baselines3's policy does
    model, stem, _ = runs[0]
    policy = LearnedPolicy.load(stem)
    rng = np.random.default_rng(0)
    for _ in range(20):
        obs = rng.uniform(-1.5, 1.5, model.observation_space.shape).astype(np.float32)
        expected, _ = model.predict(obs, deterministic=True)
        got = policy.action(obs)
        if policy.discrete:
            assert int(got) == int(expected)
        else:
            np.testing.assert_allclose(got, np.clip(expected, -1, 1), rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("name", SHIPPED)
def test_shipped_artifacts_are_small_and_self_describing(name):
    stem = shipped_path(name)
    assert stem.with_suffix(".pt").stat().st_size < 1_000_000
    config = json.loads(stem.with_suffix(".json").read_text())
    for key in ("model", "sample_time", "observation_scaling", "action", "network", "training"):
        assert key in config
    assert config["training"]["seed"] not in EVALUATION_SEEDS


EVALUATE = textwrap.dedent(
    """
    import json, sys
    sys.modules["stable_baselines3"] = None  # importing it now raises ImportError
    import numpy as np
    from chem_apc.learning.evaluate import evaluate_batch, evaluate_cstr
    from chem_apc.learning.policy import LearnedPolicy
    batch = evaluate_batch(LearnedPolicy.load("batch_dqn"))
    cstr = evaluate_cstr(LearnedPolicy.load("cstr_ppo"))
    assert "stable_baselines3" not in {m for m, v in sys.modules.items() if v is not None}
    keep = lambda rows: [{k: v for k, v in r.items() if "times" not in k} for r in rows]
    print("RESULT" + json.dumps({"batch": keep(batch), "cstr": keep(cstr)}))
    """
)


@pytest.fixture(scope="module")
def evaluation():
    """Both shipped policies on the 10 evaluation seeds, in a process without SB3."""
    out = subprocess.run(
        [sys.executable, "-c", EVALUATE],
        capture_output=True,
        text=True,
        timeout=600,
        env=dict(os.environ),
        check=False,
    )
    assert out.returncode == 0, out.stderr[-3000:]
    line = next(x for x in out.stdout.splitlines() if x.startswith("RESULT"))
    return json.loads(line[len("RESULT") :])


def test_shipped_dqn_is_within_5_percent_of_the_oracle_without_violations(evaluation):
    rows = evaluation["batch"]
    assert len(rows) >= 10
    gaps = np.array([r["gap"] for r in rows])
    assert gaps.mean() <= 0.05 and gaps.max() <= 0.05, gaps
    assert sum(r["violations"] for r in rows) == 0
    assert all(r["oracle_C_B"] <= r["relaxed_bound"] + 1e-6 for r in rows)


def test_shipped_ppo_tracks_within_1_5_times_the_mpc_without_violations(evaluation):
    rows = evaluation["cstr"]
    assert len(rows) >= 10
    ratio = np.mean([r["policy_iae"] for r in rows]) / np.mean([r["mpc_iae"] for r in rows])
    assert ratio <= 1.5, ratio
    assert sum(r["violations"] for r in rows) == 0
    assert sum(r["mpc_violations"] for r in rows) == 0
    assert all(r["steps"] == 120 for r in rows)
