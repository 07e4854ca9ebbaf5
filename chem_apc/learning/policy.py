"""Deployed learned policies: torch only (no stable-baselines3 at run time).

An artifact is two files with one stem: ``<stem>.pt``, the network's state dict (tensors
only, loaded with ``weights_only=True``), and ``<stem>.json``, everything needed around it:
model name, sample time, feature builder and its options, observation scaling (whose clip
range is the training range of each feature), the setpoint range it was trained on
(``setpoint_range``), action map, network layout, and how it was trained. Reading and
checking the files: :mod:`chem_apc.learning.artifact`.

``LearnedPolicy.act(y, u_prev, setpoint, t)`` builds the observation exactly as the
training environment did, runs the network and maps the action to MVs [input units].
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path

import numpy as np
import torch
from torch import nn

from chem_apc.errors import ConfigError
from chem_apc.learning.artifact import (
    PolicyArtifactError,
    artifact_files,
    check_layout,
    read_artifact,
    setpoint_ranges,
)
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
    if not str(name_or_path).strip():
        raise ConfigError(
            f"no policy named: give a shipped name {list(SHIPPED)} or the path of an "
            "exported artifact (<stem>, <stem>.json or <stem>.pt)"
        )
    p = Path(name_or_path)
    if not p.name or p.name in (".", "..") or p.is_dir():
        stems = sorted(q.stem for q in p.glob("*.json"))[:3] if p.is_dir() else []
        hint = f" (it holds {stems})" if stems else ""
        raise ConfigError(
            f"'{name_or_path}' is a directory{hint}, not an artifact: give the <stem> of its "
            "<stem>.json/<stem>.pt pair"
        )
    return p.with_suffix("") if p.suffix in (".json", ".pt") else p


def _shape_problem(network: nn.Module, state_dict: dict) -> str:
    """Why ``state_dict`` does not fit ``network`` (names and shapes), or ''."""
    expected = {k: tuple(v.shape) for k, v in network.state_dict().items()}
    given = {k: tuple(v.shape) for k, v in state_dict.items()}
    if sorted(expected) != sorted(given):
        return f"weights {sorted(given)}, the network has {sorted(expected)}"
    wrong = [k for k in expected if expected[k] != given[k]]
    if wrong:
        k = wrong[0]
        return f"'{k}' has shape {list(given[k])}, the network needs {list(expected[k])}"
    return ""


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

    def __init__(self, config: dict, state_dict: dict, source: Path | None = None) -> None:
        """Build from an artifact's ``config`` and ``state_dict`` (``source``: its stem,
        named in errors). Raises PolicyArtifactError for anything that does not fit."""
        where, pt = artifact_files(Path(source)) if source else (Path("<artifact>"),) * 2
        self.config = config
        try:
            self._build(config, where)
        except PolicyArtifactError:
            raise
        except (ConfigError, KeyError, TypeError, ValueError, IndexError) as exc:
            text = f"missing key {exc}" if isinstance(exc, KeyError) else str(exc)
            raise PolicyArtifactError(
                f"policy artifact {where}: {text}; re-export it or train it again"
            ) from exc
        problem = _shape_problem(self.network, state_dict)
        if problem:
            raise PolicyArtifactError(
                f"policy artifact {pt}: the weights do not fit the network layout "
                f"{config['network']['layers']} of {where}: {problem}; re-export it"
            )
        self.network.load_state_dict(state_dict)
        self.network.eval()

    def _build(self, config: dict, where: Path) -> None:
        self.model = create_model(config["model"])
        self.sample_time = float(config["sample_time"])
        self.features = FeatureBuilder(config["features"], self.model, config["feature_options"])
        self.scaling = ObservationScaling.from_dict(config["observation_scaling"])
        if tuple(self.scaling.names) != self.features.names:
            raise PolicyArtifactError(
                f"policy artifact {where}: 'observation_scaling.names' "
                f"{list(self.scaling.names)} are not the features {list(self.features.names)}"
            )
        self.actions = ActionMap(config["action"], self.model)
        net = config["network"]
        self.discrete = net["output"] == "q_values"
        check_layout(where, len(self.scaling.names), self.actions.n, net["layers"])
        self.network = build_network(net["layers"], net["activation"])
        cvs = (str(self.features.options["cv"]),) if self.features.kind == "tracking" else ()
        lo, hi = self.scaling.training_range()
        feature = {cv: (float(lo[1]), float(hi[1])) for cv in cvs}  # '<cv>_setpoint'
        self.setpoint_range, self.setpoint_range_source = setpoint_ranges(
            where, config, cvs, feature
        )
        self._setpoint_units = {
            cv: self.model.outputs[self.model.index("outputs", cv)].unit for cv in cvs
        }

    @classmethod
    def load(cls, name_or_path: str | Path) -> LearnedPolicy:
        """Load ``<stem>.json`` + ``<stem>.pt`` (or a shipped name), checked.

        Raises:
            ConfigError: (a PolicyArtifactError) naming the file and what is wrong.
        """
        stem = resolve_artifact(str(name_or_path))
        config, state = read_artifact(stem)
        return cls(config, state, stem)

    def setpoint_problem(self, setpoint: float) -> str | None:
        """Why ``setpoint`` [CV unit] is outside the range the policy was trained on
        (bounds inclusive), or None. Always None for a policy without setpoints."""
        for cv, (lo, hi) in self.setpoint_range.items():
            if not lo <= setpoint <= hi:
                unit = self._setpoint_units[cv]
                return (
                    f"setpoint {cv} = {setpoint:g} {unit} is outside the range the policy "
                    f"was trained on [{lo:g}, {hi:g}] {unit}"
                )
        return None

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
        training range are listed in ``out_of_range`` (the caller decides to hold), the
        setpoint feature also when the setpoint is outside :attr:`setpoint_range`.
        """
        start = time.perf_counter()
        raw = self.features.build(y, u_prev, setpoint, t)
        bad = self.scaling.out_of_range(raw)
        if self.setpoint_range and self.setpoint_problem(setpoint):
            name = self.scaling.names[1]  # '<cv>_setpoint' of the 'tracking' features
            bad += [] if name in bad else [name]
        action = self.action(self.scaling.apply(np.nan_to_num(raw)))
        u = self.actions.apply(action, u_prev)
        return PolicyStep(u, action, raw, bad, time.perf_counter() - start)
