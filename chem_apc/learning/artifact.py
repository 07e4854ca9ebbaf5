"""Reading and checking a policy artifact (``<stem>.json`` + ``<stem>.pt``) before use.

Every way an artifact can be unusable -- a missing or unreadable file, a directory, a
JSON that is not JSON or not an object, a missing or mistyped key, a non-finite number
(NaN clip, scale, weight), a truncated or foreign ``.pt``, weights that do not fit the
network -- is one :class:`PolicyArtifactError` (a :class:`ConfigError`) naming the file,
so that a node refuses to start with one line instead of holding at every step.

Formats:

* ``chem_apc.learned_policy/2`` (written by :mod:`chem_apc.learning.export`): carries
  ``setpoint_range``, the setpoint interval per CV the policy was trained on (``{}`` for a
  policy without setpoints, the batch DQN).
* ``chem_apc.learned_policy/1`` (earlier exports): no ``setpoint_range``. The rule: a
  tracking policy's setpoint range is then its setpoint feature's training range (the
  observation scaling's interval, wider than the trained setpoints); the policy says so in
  ``setpoint_range_source`` and the node logs it, so a user knows to re-export.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch

from chem_apc.errors import ConfigError

FORMAT = "chem_apc.learned_policy/2"
"""The format :mod:`chem_apc.learning.export` writes."""
FORMATS = ("chem_apc.learned_policy/1", FORMAT)
"""Formats :func:`read_artifact` reads."""
REQUIRED_KEYS = {
    "model": str,
    "sample_time": (int, float),
    "features": str,
    "feature_options": dict,
    "observation_scaling": dict,
    "action": dict,
    "network": dict,
}
"""Keys every artifact JSON must hold, with their JSON types."""
SCALING_KEYS = ("names", "center", "scale", "clip")
NETWORK_KEYS = {"layers": list, "activation": str, "output": str}
NETWORK_OUTPUTS = ("q_values", "action_mean")
FIX = "re-export it (chem_apc.learning.export) or train it again (chem_apc_train)"


class PolicyArtifactError(ConfigError):
    """A policy artifact that cannot be used; the message names the file."""


def _fail(path: Path, reason: str) -> PolicyArtifactError:
    return PolicyArtifactError(f"policy artifact {path}: {reason}; {FIX}")


def _non_finite(value: Any, where: str = "") -> str | None:
    """The JSON path of the first non-finite number in ``value``, or None."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        return where or "value" if not math.isfinite(value) else None
    if isinstance(value, Mapping):
        items = value.items()
    elif isinstance(value, (list, tuple)):
        items = enumerate(value)
    else:
        return None
    for key, item in items:
        found = _non_finite(item, f"{where}.{key}" if where else str(key))
        if found:
            return found
    return None


def _check_types(path: Path, config: Any) -> None:
    if not isinstance(config, dict):
        raise _fail(path, f"the JSON must be an object, got a {type(config).__name__}")
    fmt = config.get("format")
    if fmt not in FORMATS:
        raise _fail(path, f"'format' must be one of {list(FORMATS)}, got {fmt!r}")
    for key, kind in REQUIRED_KEYS.items():
        if key not in config:
            raise _fail(path, f"key '{key}' is missing")
        if isinstance(config[key], bool) or not isinstance(config[key], kind):
            raise _fail(path, f"'{key}' has the wrong type ({type(config[key]).__name__})")
    scaling = config["observation_scaling"]
    for key in SCALING_KEYS:
        if key not in scaling:
            raise _fail(path, f"'observation_scaling.{key}' is missing")
    net = config["network"]
    for key, kind in NETWORK_KEYS.items():
        if not isinstance(net.get(key), kind):
            raise _fail(path, f"'network.{key}' is missing or not a {kind.__name__}")
    if net["output"] not in NETWORK_OUTPUTS:
        raise _fail(path, f"'network.output' must be one of {list(NETWORK_OUTPUTS)}")
    layers = net["layers"]
    if len(layers) < 2 or not all(isinstance(n, int) and n > 0 for n in layers):
        raise _fail(path, f"'network.layers' must be two or more positive integers, got {layers}")
    if not config["sample_time"] > 0:
        raise _fail(path, f"'sample_time' must be > 0, got {config['sample_time']}")
    if fmt == FORMAT and not isinstance(config.get("setpoint_range"), dict):
        raise _fail(path, f"format {FORMAT} needs 'setpoint_range' (a mapping CV -> [low, high])")
    where = _non_finite({k: v for k, v in config.items() if k != "training"})
    if where:
        raise _fail(path, f"'{where}' is not a finite number")


def _read_json(path: Path) -> dict:
    try:
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise _fail(path, f"cannot read it ({type(exc).__name__}: {exc})") from exc
    try:
        config = json.loads(text)
    except json.JSONDecodeError as exc:
        raise _fail(path, f"not valid JSON ({exc})") from exc
    _check_types(path, config)
    return config


def _read_weights(path: Path) -> dict:
    try:
        state = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - torch raises many kinds for a bad file
        raise _fail(
            path,
            f"not a readable torch state dict (truncated or foreign: {type(exc).__name__}: {exc})",
        ) from exc
    if not isinstance(state, dict) or not all(
        isinstance(k, str) and isinstance(v, torch.Tensor) for k, v in state.items()
    ):
        raise _fail(path, "must hold a state dict (parameter name -> tensor)")
    for key, tensor in state.items():
        if not bool(torch.isfinite(tensor).all()):
            raise _fail(path, f"weights '{key}' hold non-finite numbers")
    return state


def artifact_files(stem: Path) -> tuple[Path, Path]:
    """``(<stem>.json, <stem>.pt)``; a dot inside the stem's name stays (``a.v2.json``)."""
    stem = Path(stem)
    return stem.parent / f"{stem.name}.json", stem.parent / f"{stem.name}.pt"


def read_artifact(stem: Path) -> tuple[dict, dict]:
    """``(config, state_dict)`` of the artifact ``<stem>.json`` + ``<stem>.pt``, checked.

    Raises:
        PolicyArtifactError: naming the file and what is wrong with it.
    """
    cfg_path, pt_path = artifact_files(stem)
    for p in (cfg_path, pt_path):
        if p.is_dir():
            raise _fail(p, "is a directory, not a file")
        if not p.is_file():
            raise _fail(p, "not found (an artifact is a <stem>.json and <stem>.pt pair)")
    return _read_json(cfg_path), _read_weights(pt_path)


def setpoint_ranges(
    path: Path, config: dict, cv_names: tuple[str, ...], feature_range: dict
) -> tuple[dict[str, tuple[float, float]], str]:
    """``({cv: (low, high)}, source)``: the setpoints the policy was trained on.

    ``feature_range`` maps each CV to its setpoint feature's training range, the rule for
    a format-1 artifact without ``setpoint_range`` (source ``'observation_scaling'``;
    else ``'artifact'``).
    """
    given = config.get("setpoint_range")
    if given is None:
        return {cv: feature_range[cv] for cv in cv_names}, "observation_scaling"
    if sorted(given) != sorted(cv_names):
        raise _fail(path, f"'setpoint_range' must name the CVs {list(cv_names)}, got {list(given)}")
    out = {}
    for cv in cv_names:
        pair = given[cv]
        if not (isinstance(pair, list) and len(pair) == 2 and pair[0] <= pair[1]):
            raise _fail(path, f"'setpoint_range.{cv}' must be [low, high], got {pair!r}")
        lo, hi = feature_range[cv]
        if pair[0] < lo or pair[1] > hi:
            raise _fail(
                path,
                f"'setpoint_range.{cv}' {pair} lies outside the setpoint feature's range "
                f"[{lo:g}, {hi:g}] of 'observation_scaling'",
            )
        out[cv] = (float(pair[0]), float(pair[1]))
    return out, "artifact"


def check_layout(path: Path, n_features: int, n_actions: int, layers: list[int]) -> None:
    """The network's input and output sizes must fit the features and the action map."""
    if layers[0] != n_features or layers[-1] != n_actions:
        raise _fail(
            path,
            f"'network.layers' {layers} does not fit {n_features} observation features and "
            f"{n_actions} action outputs",
        )
