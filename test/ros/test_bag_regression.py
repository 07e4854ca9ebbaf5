"""Golden-bag regression, as users guard a controller: each golden bag's plant side is
replayed into the controller node under test (started from the installed executable with
the scenario's YAML) in lockstep, and its answers must match the recorded ones within the
documented per-topic tolerances. The test of the test: a changed weight or horizon fails
it, with a message naming the topic, the time and the size of the difference.

Regenerate the golden bags on purpose with ``python -m chem_apc.bags.golden regenerate``
(see README, "Bags and reports").
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from chem_apc.bags.golden import GOLDEN_SCENARIOS, golden_dir
from chem_apc.bags.reader import read_bag
from chem_apc.ros.replay import replay
from chem_apc.ros.scenario_runner import NODE_ROLES, parse_scenario

pytestmark = pytest.mark.ros
DIFFERENCE = re.compile(r"^/\w+/mv at t=[0-9.e+]+ s: \w+ is \S+, golden \S+: differs by (\S+)")


@pytest.mark.parametrize("scenario", GOLDEN_SCENARIOS)
def test_controller_matches_its_golden_bag(scenario, tmp_path):
    outcome = replay(golden_dir(scenario), log_dir=tmp_path)
    assert outcome.result.passed, outcome.result.summary()
    golden = read_bag(golden_dir(scenario) / "bag")
    assert outcome.steps == len(golden.clock)  # every recorded step replayed
    for ns in _controller_units(scenario):
        assert outcome.result.compared[f"{ns}/mv"] == len(golden[f"{ns}/mv"]) > 0


def _controller_units(scenario: str) -> list[str]:
    spec = parse_scenario(golden_dir(scenario) / "scenario.yaml")
    return sorted({n.namespace for n in spec.nodes if NODE_ROLES[n.executable] == "controller"})


def _changed(tmp_path: Path, scenario: str, key: str, value) -> Path:
    doc = yaml.safe_load((golden_dir(scenario) / "scenario.yaml").read_text())
    block = next(v for k, v in doc.items() if k.endswith("/mpc_node"))["ros__parameters"]
    assert key in block
    block[key] = value
    path = tmp_path / f"{scenario}_{key}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


@pytest.mark.parametrize(
    ("key", "value"),
    [("cv_weights", [10.0, 4.0]), ("prediction_horizon", 8)],
    ids=["weight", "horizon"],
)
def test_a_changed_controller_fails_the_regression(key, value, tmp_path):
    scenario = "distillation_mpc"
    changed = _changed(tmp_path, scenario, key, value)
    outcome = replay(golden_dir(scenario), scenario=changed, log_dir=tmp_path)
    assert not outcome.result.passed
    first = outcome.result.problems[0]
    match = DIFFERENCE.match(first)
    assert match, outcome.result.summary()
    assert float(match.group(1)) > 1e-6
    assert "tolerance" in first


HIERARCHY = "reactor_column_hierarchy_short"
RTO_DIFFERENCE = re.compile(
    r"^/unit/(targets/rto|rto/economics) at t=([0-9.e+]+) s: \w+ is \S+, golden \S+: "
    r"differs by (\S+)"
)


def _changed_node(tmp_path: Path, scenario: str, node: str, key: str, value) -> Path:
    doc = yaml.safe_load((golden_dir(scenario) / "scenario.yaml").read_text())
    block = next(v for k, v in doc.items() if k.endswith(f"/{node}"))["ros__parameters"]
    block[key] = value
    path = tmp_path / f"{scenario}_{node}_{key}.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    return path


def test_the_hierarchy_replay_runs_the_rto_and_the_mpc_together():
    """The hierarchy's golden replay compares the RTO's answers as well as the MPC's."""
    golden = read_bag(golden_dir(HIERARCHY) / "bag")
    assert golden.topics["/unit/rto/ack"].count == len(golden.clock)
    assert len(golden["/unit/targets/rto"]) == 6  # 5 periodic + 1 on the measured feed step


def test_a_changed_rto_price_fails_the_hierarchy_regression(tmp_path):
    changed = _changed_node(tmp_path, HIERARCHY, "rto_node", "model_parameters.steam_price", 30.0)
    outcome = replay(golden_dir(HIERARCHY), scenario=changed, log_dir=tmp_path)
    assert not outcome.result.passed
    rto = [m for p in outcome.result.problems if (m := RTO_DIFFERENCE.match(p))]
    assert rto, outcome.result.summary()
    assert float(rto[0].group(2)) == 0.0  # the first execution already differs
    assert float(rto[0].group(3)) > 1e-3


def test_a_changed_mpc_weight_fails_the_hierarchy_regression(tmp_path):
    changed = _changed_node(tmp_path, HIERARCHY, "mpc_node", "cv_weights", [4.0, 1.0])
    outcome = replay(golden_dir(HIERARCHY), scenario=changed, log_dir=tmp_path)
    assert not outcome.result.passed
    first = outcome.result.problems[0]
    match = DIFFERENCE.match(first)
    assert match, outcome.result.summary()
    assert float(match.group(1)) > 1e-6
    # the RTO under it is unchanged: none of its answers differ
    assert not any(RTO_DIFFERENCE.match(p) for p in outcome.result.problems)


def test_a_changed_policy_file_fails_the_rl_regression(tmp_path):
    """The float32 policy's tolerance (its worst-case kernel bound, ~1e-3 of the action) still
    catches an edited network: the output layer's bias moved by 0.01 (one percent of the
    action range) fails the replay on the moves."""
    import shutil

    import torch

    from chem_apc.learning.policy import shipped_path

    stem = shipped_path("cstr_ppo")
    changed = tmp_path / "cstr_ppo_changed"
    shutil.copy(stem.with_suffix(".json"), changed.with_suffix(".json"))
    state = torch.load(stem.with_suffix(".pt"), weights_only=True)
    last_bias = [k for k in state if k.endswith("bias")][-1]
    state[last_bias] = state[last_bias] + 0.01
    torch.save(state, changed.with_suffix(".pt"))
    doc = yaml.safe_load((golden_dir("cstr_rl") / "scenario.yaml").read_text())
    block = next(v for k, v in doc.items() if k.endswith("/rl_policy_node"))["ros__parameters"]
    block["policy"] = str(changed)
    path = tmp_path / "cstr_rl_changed.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    outcome = replay(golden_dir("cstr_rl"), scenario=path, log_dir=tmp_path)
    assert not outcome.result.passed
    text = outcome.result.summary()
    assert "/cstr/mv at t=" in text and "tolerance" in text, text


def test_the_kernel_path_is_the_one_the_pass_asks_for():
    """The second pass of scripts/test.sh forces torch's portable kernels: the replayed nodes
    inherit the environment, and so does this process, which checks torch took it."""
    import os

    import torch

    forced = os.environ.get("ATEN_CPU_CAPABILITY")
    capability = torch.backends.cpu.get_cpu_capability()
    if forced:
        assert capability == forced.upper(), capability
    else:
        assert capability in ("DEFAULT", "AVX2", "AVX512", "ZVECTOR", "NEON", "SVE256")
