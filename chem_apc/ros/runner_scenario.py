"""Scenario parsing for the scenario runner: which nodes a scenario YAML names, in which
namespaces, in which start order, and the runner's own settings (no rclpy here)."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from chem_apc.errors import ConfigError

NODE_ROLES = {
    "setpoint_node": "targets",
    "rto_node": "targets",
    "mpc_node": "controller",
    "rl_policy_node": "controller",
    "pid_node": "regulatory",
    "plant_sim_node": "plant",
}
"""The chem_apc nodes a scenario may name, by role; started in the order of START_ORDER
(targets, controllers, the regulatory layer between them and the plant, the plant)."""
NODE_EXECUTABLES = tuple(NODE_ROLES)
START_ORDER = {"targets": 0, "controller": 1, "regulatory": 2, "plant": 3}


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

    @property
    def namespaces(self) -> list[str]:
        return sorted({n.namespace for n in self.nodes})


def parse_scenario(path: Path) -> Scenario:
    """The nodes of a scenario YAML and the runner's own settings."""
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"scenario '{path}' cannot be read: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"scenario '{path}' must map node names to ros__parameters")
    nodes, settings = [], {}
    for key, block in doc.items():
        if key == "/**":  # parameters for every node: each reads them from the same file
            if not isinstance(block, dict) or "ros__parameters" not in block:
                raise ConfigError(f"scenario '{path}': '/**' must contain 'ros__parameters'")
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
    if not any(n.executable == "plant_sim_node" for n in nodes):
        raise ConfigError(f"scenario '{path}' has no plant_sim_node: nothing would end the run")
    unknown = set(settings) - {"timeout_s", "storage"}
    if unknown:
        raise ConfigError(
            f"scenario_runner: unknown setting(s) {sorted(unknown)}; known: timeout_s, storage"
        )
    nodes.sort(key=lambda n: START_ORDER[NODE_ROLES[n.executable]])
    return Scenario(path, nodes, settings)


def measurement_readers(scenario: Scenario, namespace: str) -> int:
    """How many of the scenario's nodes subscribe to ``<namespace>/measurements``."""
    return sum(n.reads_measurements_of() == namespace for n in scenario.nodes)
