"""Policy artifacts: the setpoint range they were trained on, the rule for artifacts that
predate it, and every unusable artifact refused at load with a message naming the file."""

from __future__ import annotations

import json
import math
import shutil

import numpy as np
import pytest
import torch

from chem_apc.control import create_controller
from chem_apc.errors import ConfigError
from chem_apc.learning.artifact import FORMAT
from chem_apc.learning.controller import PolicySettings
from chem_apc.learning.envs import BatchReactorEnv, CSTREnvConfig, CSTRTrackingEnv
from chem_apc.learning.policy import LearnedPolicy, shipped_path
from chem_apc.models import create_model

U0 = [0.1, 360.0]


def test_shipped_artifacts_record_the_setpoints_they_were_trained_on():
    ppo = LearnedPolicy.load("cstr_ppo")
    trained = json.loads(shipped_path("cstr_ppo").with_suffix(".json").read_text())
    assert trained["training"]["environment"] == {}  # the defaults of CSTREnvConfig
    assert ppo.setpoint_range == {"C": CSTREnvConfig().setpoint_range} == {"C": (4.5, 6.5)}
    assert ppo.setpoint_range_source == "artifact"
    assert CSTRTrackingEnv().setpoint_ranges() == {"C": (4.5, 6.5)}  # what export writes
    batch = LearnedPolicy.load("batch_dqn")
    assert batch.setpoint_range == {} == BatchReactorEnv().setpoint_ranges()


@pytest.mark.parametrize(
    "setpoint, refused", [(4.3, True), (4.5, False), (5.0, False), (6.5, False), (6.7, True)]
)
def test_a_setpoint_outside_the_trained_range_is_refused_bounds_inclusive(setpoint, refused):
    """4.3 and 6.7 lie inside the setpoint feature's range (4.0-7.0) but outside the
    trained setpoints: refused; the bounds themselves (the golden bags' 4.5) are valid."""
    policy = LearnedPolicy.load("cstr_ppo")
    lo, hi = policy.scaling.training_range()
    assert (lo[1], hi[1]) == pytest.approx((4.0, 7.0))
    step = policy.act([setpoint, 360.0], U0, setpoint)
    assert (step.out_of_range == ["C_setpoint"]) is refused
    ctrl = create_controller("learned_policy", create_model("rl_cstr"), PolicySettings("cstr_ppo"))
    ctrl.initialize([setpoint, 360.0], U0)
    r = ctrl.step([setpoint, 360.0], [setpoint], U0)
    assert (r.status.value == "not_solved") is refused
    if refused:
        assert "trained on [4.5, 6.5]" in r.message and np.array_equal(r.u, U0)


def _copy(tmp_path, name="cstr_ppo"):
    stem = tmp_path / name
    for ext in (".json", ".pt"):
        shutil.copy(shipped_path(name).with_suffix(ext), stem.with_suffix(ext))
    return stem


def _edit(stem, change):
    path = stem.with_suffix(".json")
    config = json.loads(path.read_text())
    change(config)
    path.write_text(json.dumps(config))


def test_a_format_1_artifact_loads_with_its_feature_range_as_setpoint_range(tmp_path):
    stem = _copy(tmp_path)

    def old(c):
        c["format"] = "chem_apc.learned_policy/1"
        del c["setpoint_range"]

    _edit(stem, old)
    policy = LearnedPolicy.load(stem)
    assert policy.setpoint_range_source == "observation_scaling"
    lo, hi = policy.setpoint_range["C"]
    assert (lo, hi) == pytest.approx((4.0, 7.0))
    assert policy.act([6.7, 360.0], U0, 6.7).out_of_range == []
    assert policy.act([7.2, 360.0], U0, 7.2).out_of_range == ["C_setpoint"]


def _set(path, value):
    def change(c):
        *head, last = path
        target = c
        for key in head:
            target = target[key]
        if value is KeyError:
            del target[last]
        else:
            target[last] = value

    return change


def _write(ext, content):
    def corrupt(stem):
        target = stem.with_suffix(ext)
        target.unlink()
        if content == "dir":
            target.mkdir()
        elif content is not None:
            target.write_bytes(content)

    return corrupt


def _truncate(stem):
    pt = stem.with_suffix(".pt")
    pt.write_bytes(pt.read_bytes()[:2000])


def _torch_save(obj):
    return lambda stem: torch.save(obj, stem.with_suffix(".pt"))


def _nan_weights(stem):
    state = torch.load(stem.with_suffix(".pt"), weights_only=True)
    next(iter(state.values()))[0] = math.nan
    torch.save(state, stem.with_suffix(".pt"))


CORRUPTIONS = {
    "truncated_pt": (_truncate, ".pt", "not a readable torch state dict"),
    "empty_pt": (_write(".pt", b""), ".pt", "not a readable torch state dict"),
    "pt_is_a_directory": (_write(".pt", "dir"), ".pt", "is a directory"),
    "json_is_a_directory": (_write(".json", "dir"), ".json", "is a directory"),
    "missing_pt": (_write(".pt", None), ".pt", "not found"),
    "missing_json": (_write(".json", None), ".json", "not found"),
    "json_not_json": (_write(".json", b"{not json"), ".json", "not valid JSON"),
    "json_binary": (_write(".json", b"\xff\xfe\x00\x01"), ".json", "cannot read it"),
    "json_a_list": (_write(".json", b"[1, 2]"), ".json", "must be an object"),
    "pt_a_tensor": (_torch_save(torch.zeros(3)), ".pt", "state dict"),
    "pt_a_list": (_torch_save({"x": [1, 2]}), ".pt", "state dict"),
    "nan_weights": (_nan_weights, ".pt", "non-finite"),
    "missing_model": (_set(["model"], KeyError), ".json", "'model' is missing"),
    "unknown_format": (_set(["format"], "x/9"), ".json", "'format'"),
    "unknown_model": (_set(["model"], "no_such_model"), ".json", "no_such_model"),
    "nan_clip": (_set(["observation_scaling", "clip"], math.nan), ".json", "clip"),
    "nan_scale": (_set(["observation_scaling", "scale", 0], math.nan), ".json", "scale.0"),
    "inf_center": (_set(["observation_scaling", "center", 4], math.inf), ".json", "center.4"),
    "nan_sample_time": (_set(["sample_time"], math.nan), ".json", "sample_time"),
    "nan_action": (_set(["action", "half", 1], math.nan), ".json", "action.half.1"),
    "missing_clip": (_set(["observation_scaling", "clip"], KeyError), ".json", "clip"),
    "wrong_layers": (_set(["network", "layers"], [5, 32, 32, 2]), ".pt", "do not fit"),
    "layers_for_other_features": (_set(["network", "layers"], [4, 64, 64, 2]), ".json", "fit"),
    "unknown_activation": (_set(["network", "activation"], "gelu"), ".json", "activation"),
    "feature_names": (_set(["observation_scaling", "names", 0], "x"), ".json", "features"),
    "unknown_cv": (_set(["feature_options", "cv"], "X"), ".json", "X"),
    "no_setpoint_range": (_set(["setpoint_range"], KeyError), ".json", "setpoint_range"),
    "reversed_range": (_set(["setpoint_range", "C"], [6.5, 4.5]), ".json", "[low, high]"),
    "range_past_features": (_set(["setpoint_range", "C"], [3.0, 6.5]), ".json", "outside"),
}


@pytest.mark.parametrize("case", sorted(CORRUPTIONS))
def test_every_unusable_artifact_is_refused_naming_the_file_and_policy(tmp_path, case):
    corrupt, ext, needle = CORRUPTIONS[case]
    stem = _copy(tmp_path)
    if corrupt.__name__ == "change":
        _edit(stem, corrupt)
    else:
        corrupt(stem)
    with pytest.raises(ConfigError) as err:
        create_controller("learned_policy", create_model("rl_cstr"), PolicySettings(str(stem)))
    text = str(err.value)
    assert f"'policy' '{stem}'" in text, text
    assert str(stem.with_suffix(ext)) in text, text
    assert needle in text, text
    assert "\n" not in text


@pytest.mark.parametrize("given", ["", "  ", ".", "/", "folder"])
def test_an_empty_or_directory_policy_name_says_what_to_give(given, tmp_path):
    if given == "folder":
        given = str(_copy(tmp_path).parent)
    with pytest.raises(ConfigError, match="'policy'") as err:
        create_controller("learned_policy", create_model("rl_cstr"), PolicySettings(given))
    assert "shipped" in str(err.value) or "is a directory" in str(err.value)
    if given == str(tmp_path):
        assert "['cstr_ppo']" in str(err.value)


def test_a_stem_with_a_dot_keeps_it(tmp_path):
    stem = tmp_path / "cstr_ppo.v2"
    for ext in (".json", ".pt"):
        shutil.copy(shipped_path("cstr_ppo").with_suffix(ext), f"{stem}{ext}")
    assert LearnedPolicy.load(stem).setpoint_range == {"C": (4.5, 6.5)}
    assert LearnedPolicy.load(f"{stem}.json").setpoint_range == {"C": (4.5, 6.5)}


def test_the_current_format_is_what_the_shipped_artifacts_carry():
    for name in ("cstr_ppo", "batch_dqn"):
        assert json.loads(shipped_path(name).with_suffix(".json").read_text())["format"] == FORMAT
