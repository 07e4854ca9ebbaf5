"""The replay's tolerances for nodes whose arithmetic is not float64: learned policies.

A float32 policy network may answer differently on another CPU by up to the bound that
:func:`chem_apc.learning.float_error.policy_disagreement` derives from its weights; the
replay passes that bound to :func:`chem_apc.bags.regression.compare_answers` for the
policy's moves and for the diagnostics that carry its action and moves.
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

from chem_apc.bags.regression import DEFAULT_TOLERANCE, AnswerTolerances, Tolerance

POLICY_VALUES_IN_MV_UNITS = ("u", "u_proposed")
"""rl_policy_node's diagnostic values that are moves [input units], one per MV."""


def policy_tolerances(policy_name: str, scenario_dir: Path) -> AnswerTolerances:
    """Tolerances of a rl_policy_node running ``policy_name`` (a shipped name or a path,
    relative to the working directory or to the scenario's folder)."""
    from chem_apc.learning.float_error import policy_disagreement
    from chem_apc.learning.policy import SHIPPED, LearnedPolicy

    name = policy_name
    if name not in SHIPPED and not Path(name).expanduser().with_suffix(".json").exists():
        name = str(scenario_dir / name)
    bound = policy_disagreement(LearnedPolicy.load(name))
    action = Tolerance(rtol=0.0, atol=tuple(bound["action"]))
    topics, diagnostics = {}, {"action": action}
    if "u" in bound:
        moves = Tolerance(DEFAULT_TOLERANCE.rtol, tuple(DEFAULT_TOLERANCE.atol + bound["u"]))
        topics["mv"] = moves
        diagnostics.update(dict.fromkeys(POLICY_VALUES_IN_MV_UNITS, moves))
    return AnswerTolerances(
        topics, diagnostics, reason=f"float32 policy {policy_name}: worst-case kernel bound"
    )


def node_tolerances(nodes: Iterable, scenario_dir: Path) -> dict[str, AnswerTolerances]:
    """Per node name (``/ns/executable``), the tolerances of the scenario's policy nodes."""
    out = {}
    for node in nodes:
        policy = node.parameters.get("policy")
        if node.executable == "rl_policy_node" and isinstance(policy, str) and policy:
            out[f"{node.namespace.rstrip('/')}/{node.executable}"] = policy_tolerances(
                policy, scenario_dir
            )
    return out
