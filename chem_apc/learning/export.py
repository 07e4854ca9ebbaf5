"""Export a trained stable-baselines3 policy to a torch-only artifact (training time only).

The JSON (format :data:`~chem_apc.learning.artifact.FORMAT`) records, beside what inference
needs, the setpoint range per CV the environment drew its setpoints from
(``env.setpoint_ranges()``): the deployed policy refuses a setpoint outside it.

DQN: the online Q-network (``q_net.q_net``). PPO: the actor (``mlp_extractor.policy_net``
followed by ``action_net``; the deterministic action is the Gaussian mean, clipped to
[-1, 1] as stable-baselines3's ``predict`` clips it). The value network is not shipped.
"""

from __future__ import annotations

import json
from pathlib import Path

import torch
from torch import nn

from chem_apc.learning.artifact import FORMAT, artifact_files
from chem_apc.learning.policy import build_network


def _linears(module: nn.Module) -> list[nn.Linear]:
    return [m for m in module.modules() if isinstance(m, nn.Linear)]


def _copy(linears: list[nn.Linear], activation: str) -> nn.Sequential:
    layers = [linears[0].in_features] + [m.out_features for m in linears]
    net = build_network(layers, activation)
    for dst, src in zip(_linears(net), linears):
        dst.weight.data.copy_(src.weight.data)
        dst.bias.data.copy_(src.bias.data)
    return net


def actor_network(sb3_model) -> tuple[nn.Sequential, str, str]:
    """(network, activation, output kind) of a DQN or PPO model, as plain torch."""
    name = type(sb3_model).__name__
    if name == "DQN":
        act = "relu" if isinstance(sb3_model.policy.activation_fn(), nn.ReLU) else "tanh"
        return _copy(_linears(sb3_model.q_net.q_net), act), act, "q_values"
    if name == "PPO":
        policy = sb3_model.policy
        act = "tanh" if isinstance(policy.activation_fn(), nn.Tanh) else "relu"
        linears = _linears(policy.mlp_extractor.policy_net) + [policy.action_net]
        return _copy(linears, act), act, "action_mean"
    raise TypeError(f"cannot export a {name}; only DQN and PPO")


def export_policy(sb3_model, env, stem: Path, training: dict) -> Path:
    """Write ``<stem>.pt`` and ``<stem>.json`` for ``sb3_model`` trained on ``env``."""
    net, activation, output = actor_network(sb3_model)
    layers = [_linears(net)[0].in_features] + [m.out_features for m in _linears(net)]
    config = {
        "format": FORMAT,
        "model": env.model.name,
        "sample_time": env.model.sample_time,
        "features": env.features.kind,
        "feature_options": env.features.options,
        "observation_scaling": env.scaling.to_dict(),
        "action": env.actions.spec,
        "network": {"layers": layers, "activation": activation, "output": output},
        "cv_limits": {k: list(v) for k, v in env.model.cv_limits.items()},
        "setpoint_range": {k: list(v) for k, v in env.setpoint_ranges().items()},
        "training": training,
    }
    stem = Path(stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    json_path, pt_path = artifact_files(stem)
    torch.save(net.state_dict(), pt_path)
    json_path.write_text(json.dumps(config, indent=2) + "\n")
    return stem
