"""Scenario parsing for the scenario runner: which nodes a scenario YAML names, in which
namespaces, in which start order, and the runner's own settings (no rclpy here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from chem_apc.config.yaml_names import check_yaml_names
from chem_apc.errors import ConfigError

NODE_ROLES = {
    "setpoint_node": "targets",
    "rto_node": "targets",
    "mpc_node": "controller",
    "rl_policy_node": "controller",
    "step_test_node": "controller",
    "pid_node": "regulatory",
    "plant_sim_node": "plant",
    "opcua_gateway_node": "plant",
}
"""The chem_apc nodes a scenario may name, by role; started in the order of START_ORDER
(targets, controllers, the regulatory layer between them and the plant, the plant)."""
NODE_EXECUTABLES = tuple(NODE_ROLES)
START_ORDER = {"targets": 0, "controller": 1, "regulatory": 2, "plant": 3}


def is_plant(spec: NodeSpec) -> bool:
    """The node plays the plant role (plant_sim_node, or opcua_gateway_node before a DCS):
    it ends the run (at its ``duration``) and is stopped first."""
    return NODE_ROLES[spec.executable] == "plant"


@dataclass
class NodeSpec:
    executable: str
    namespace: str
    parameters: dict = field(default_factory=dict)
    """The node's ``ros__parameters`` block as written in the scenario (unvalidated)."""

    def reads_measurements_of(self) -> str | None:
        """The namespace whose ``measurements`` this node subscribes to, if any."""
        role = NODE_ROLES[self.executable]
        if role == "controller":
            return self.namespace
        if self.executable == "setpoint_node":  # publishes setpoints, reads nothing
            return None
        if role == "targets":  # rto_node, unless a regulatory layer relays to it
            topic = str(self.parameters.get("measurement_topic", "measurements"))
            return self.namespace if topic == "measurements" else None
        if role == "regulatory":  # pid_node reads its plant under ``plant_prefix``
            prefix = str(self.parameters.get("plant_prefix", "plant/")).strip("/")
            return f"{self.namespace.rstrip('/')}/{prefix}" if prefix else self.namespace
        return None

    @property
    def label(self) -> str:
        return f"{self.namespace.strip('/').replace('/', '_') or 'root'}_{self.executable}"


@dataclass
class Scenario:
    path: Path
    nodes: list[NodeSpec]
    settings: dict = field(default_factory=dict)
    shared: dict = field(default_factory=dict)
    """The ``/**`` block's ``ros__parameters`` (every node reads them too)."""

    def parameters_of(self, node: NodeSpec) -> dict:
        """What ``node`` reads from the file: the ``/**`` block, its own block over it."""
        return {**self.shared, **node.parameters}

    @property
    def namespaces(self) -> list[str]:
        return sorted({n.namespace for n in self.nodes})


def parse_scenario(path: Path) -> Scenario:
    """The nodes of a scenario YAML and the runner's own settings."""
    try:
        doc = yaml.safe_load(check_yaml_names(path.read_text(), str(path)))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"scenario '{path}' cannot be read: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"scenario '{path}' must map node names to ros__parameters")
    nodes, settings, shared = [], {}, {}
    for key, block in doc.items():
        if key == "/**":  # parameters for every node: each reads them from the same file
            if not isinstance(block, dict) or "ros__parameters" not in block:
                raise ConfigError(f"scenario '{path}': '/**' must contain 'ros__parameters'")
            shared = dict(block["ros__parameters"] or {})
            continue
        namespace, _, name = str(key).rpartition("/")
        namespace = namespace or "/"
        if "*" in namespace:
            raise ConfigError(
                f"scenario '{path}': '{key}': the runner starts each node in one namespace; "
                f"name it as '/<namespace>/{name}' (a '/**' block may hold shared parameters)"
            )
        if name == "scenario_runner":
            settings = (block or {}).get("ros__parameters", {}) or {}
            continue
        if name not in NODE_EXECUTABLES:
            raise ConfigError(
                f"scenario '{path}': '{key}' is not a chem_apc node; "
                f"nodes are {list(NODE_EXECUTABLES)}"
            )
        given = (block or {}).get("ros__parameters", {}) if isinstance(block, dict) else {}
        nodes.append(
            NodeSpec(
                name,
                namespace if namespace.startswith("/") else f"/{namespace}",
                dict(given or {}),
            )
        )
    if not any(is_plant(n) for n in nodes):
        raise ConfigError(
            f"scenario '{path}' has no plant (plant_sim_node or opcua_gateway_node): "
            "nothing would end the run"
        )
    nodes.sort(key=lambda n: START_ORDER[NODE_ROLES[n.executable]])
    return Scenario(path, nodes, runner_settings(settings, path), shared)


RUNNER_SETTINGS = {
    "timeout_s": (600.0, "wall-clock limit of the run [s] (> 0); --timeout overrides it"),
    "storage": ("mcap", "bag storage: mcap, sqlite3 or none; --storage overrides it"),
    "judge_control": (True, "judge the controllers from what they published (exit 5)"),
    "max_bad_step_share": (
        0.1,
        "share of a controller's steps (0..1) that may raise, hold or fall back before the "
        "run fails; holds while it waits for its first setpoint or measurement do not count",
    ),
    "cv_bound_noise_factor": (
        3.0,
        "a CV may leave the plant model's bounds by this many measurement-noise standard "
        "deviations (plant_sim_node's measurement_noise_std) before the run fails (>= 0)",
    ),
}
"""The keys of a scenario's ``scenario_runner: {ros__parameters: ...}`` block: default and
meaning (docs/scenario_runner.md shows this table)."""


def runner_settings(given: dict, path: Path) -> dict:
    """The runner's settings: ``given`` checked, with the defaults of ``RUNNER_SETTINGS``.

    Raises:
        ConfigError: an unknown key or a value of the wrong type or range.
    """
    unknown = set(given) - set(RUNNER_SETTINGS)
    if unknown:
        raise ConfigError(
            f"scenario '{path}': scenario_runner: unknown setting(s) {sorted(unknown)}; "
            f"known: {', '.join(RUNNER_SETTINGS)}"
        )
    values = {key: default for key, (default, _) in RUNNER_SETTINGS.items()}
    values.update(given)
    checks = {
        "timeout_s": lambda v: _number(v) and v > 0,
        "storage": lambda v: v in ("mcap", "sqlite3", "none"),
        "judge_control": lambda v: isinstance(v, bool),
        "max_bad_step_share": lambda v: _number(v) and 0.0 <= v <= 1.0,
        "cv_bound_noise_factor": lambda v: _number(v) and 0.0 <= v < float("inf"),
    }
    for key, ok in checks.items():
        if not ok(values[key]):
            raise ConfigError(
                f"scenario '{path}': scenario_runner: {key} = {values[key]!r} is invalid: "
                f"{RUNNER_SETTINGS[key][1]}"
            )
    return values


def _number(value: object) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and value == value


def measurement_readers(scenario: Scenario, namespace: str) -> int:
    """How many of the scenario's nodes subscribe to ``<namespace>/measurements``."""
    return sum(n.reads_measurements_of() == namespace for n in scenario.nodes)


def settings_table() -> str:
    """The markdown table of ``RUNNER_SETTINGS`` that docs/runner.md shows."""
    rows = ["| key | default | meaning |", "|---|---|---|"]
    for key, (default, text) in RUNNER_SETTINGS.items():
        shown = str(default).lower() if isinstance(default, bool) else default
        rows.append(f"| `{key}` | `{shown}` | {text} |")
    return "\n".join(rows)
