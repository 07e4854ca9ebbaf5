"""Deployed learned policies: torch only (no stable-baselines3 at run time).

An artifact is two files with one stem: ``<stem>.pt``, the network's state dict (tensors
only, loaded with ``weights_only=True``), and ``<stem>.json``, everything needed around it:
model name, sample time, feature builder and its options, observation scaling (whose clip
range is the training range), action map, network layout, and how it was trained.

``LearnedPolicy.act(y, u_prev, setpoint, t)`` builds the observation exactly as the
training environment did, runs the network and maps the action to MVs [input units].
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import torch
from torch import nn

from chem_apc.errors import ConfigError
from chem_apc.learning.features import ActionMap, FeatureBuilder, ObservationScaling
from chem_apc.models import create_model

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh}
SHIPPED = ("batch_dqn", "cstr_ppo")
"""Artifacts shipped in ``chem_apc/learning/policies/``."""


def build_network(layers: list[int], activation: str) -> nn.Sequential:
    """An MLP ``layers[0] -> ... -> layers[-1]`` with ``activation`` between layers."""
    if activation not in ACTIVATIONS:
        raise ConfigError(f"network activation must be one of {sorted(ACTIVATIONS)}")
    mods: list[nn.Module] = []
    for i, (a, b) in enumerate(zip(layers[:-1], layers[1:])):
        mods.append(nn.Linear(a, b))
        if i < len(layers) - 2:
            mods.append(ACTIVATIONS[activation]())
    return nn.Sequential(*mods)


def shipped_path(name: str) -> Path:
    """Stem path of a shipped artifact ('batch_dqn' or 'cstr_ppo')."""
    if name not in SHIPPED:
        raise ConfigError(f"no shipped policy '{name}'; shipped: {list(SHIPPED)}")
    return Path(str(resources.files("chem_apc.learning") / "policies" / name))


def resolve_artifact(name_or_path: str) -> Path:
    """A shipped name, or a path to ``<stem>``, ``<stem>.json`` or ``<stem>.pt``."""
    if name_or_path in SHIPPED:
        return shipped_path(name_or_path)
    p = Path(name_or_path)
    return p.with_suffix("") if p.suffix in (".json", ".pt") else p


@dataclass
class PolicyStep:
    """One inference: the move, the raw action, the observation and the timing."""

    u: np.ndarray
    action: np.ndarray
    raw_observation: np.ndarray
    out_of_range: list[str] = field(default_factory=list)
    inference_time_s: float = 0.0


class LearnedPolicy:
    """A loaded artifact: observation features, network, action map."""

    def __init__(self, config: dict, state_dict: dict) -> None:
        self.config = config
        self.model = create_model(config["model"])
        self.sample_time = float(config["sample_time"])
        self.features = FeatureBuilder(config["features"], self.model, config["feature_options"])
        self.scaling = ObservationScaling.from_dict(config["observation_scaling"])
        self.actions = ActionMap(config["action"], self.model)
        net = config["network"]
        self.discrete = net["output"] == "q_values"
        self.network = build_network(net["layers"], net["activation"])
        try:
            self.network.load_state_dict(state_dict)
        except RuntimeError as exc:
            raise ConfigError(f"policy weights do not match the network layout: {exc}") from exc
        self.network.eval()

    @classmethod
    def load(cls, name_or_path: str | Path) -> LearnedPolicy:
        """Load ``<stem>.json`` + ``<stem>.pt`` (or a shipped name)."""
        stem = resolve_artifact(str(name_or_path))
        cfg_path, pt_path = stem.with_suffix(".json"), stem.with_suffix(".pt")
        for p in (cfg_path, pt_path):
            if not p.is_file():
                raise ConfigError(
                    f"policy artifact file {p} not found; give a shipped name "
                    f"{list(SHIPPED)} or the path of an exported <stem>.json/.pt pair"
                )
        config = json.loads(cfg_path.read_text())
        state = torch.load(pt_path, map_location="cpu", weights_only=True)
        return cls(config, state)

    def reset(self) -> None:
        """Forget the features' memory (integrated error) at a (re)start."""
        self.features.reset()

    def action(self, observation: np.ndarray) -> np.ndarray:
        """The deterministic action for a scaled observation (argmax Q, or the mean)."""
        with torch.inference_mode():
            out = self.network(torch.as_tensor(observation, dtype=torch.float32)[None])[0]
        if self.discrete:
            return np.array(int(torch.argmax(out)))
        return np.clip(out.numpy().astype(float), -1.0, 1.0)

    def act(self, y, u_prev, setpoint: float = 0.0, t: float = 0.0) -> PolicyStep:
        """The next MVs from measured outputs ``y``, the last move and the setpoint.

        ``t`` is the time since the start (batch) [model time unit]. Features outside the
        training range are listed in ``out_of_range`` (the caller decides to hold).
        """
        start = time.perf_counter()
        raw = self.features.build(y, u_prev, setpoint, t)
        bad = self.scaling.out_of_range(raw)
        action = self.action(self.scaling.apply(np.nan_to_num(raw)))
        u = self.actions.apply(action, u_prev)
        return PolicyStep(u, action, raw, bad, time.perf_counter() - start)
