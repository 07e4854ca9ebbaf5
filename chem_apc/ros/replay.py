"""Replay a golden bag's plant side into the controller under test, in lockstep.

``python -m chem_apc.ros.replay test/data/bags/cstr_nmpc [--scenario changed.yaml]``

The nodes under test of the scenario YAML (every node of role 'controller' in the
runner's ``NODE_ROLES``, and rto_node: a hierarchy RTO -> MPC -> plant is replayed as a
whole) are started as the installed executables with that YAML, on sim time. For each
recorded step the replay publishes what the plant side published at that step, in the
plant's order, each with the QoS its recorder saw offered (latched targets latched). A
step has one phase per measurement topic the plant published in it: with the RTO's
handshake, ``rto/measurements`` (after ``/clock``, readbacks and disturbances), then
``measurements``. Each phase's inputs go first, its measurement a moment later, and the
replay waits for as many answers as the golden bag holds up to the next phase
(``targets/rto``, ``rto/economics``, ``rto/ack`` and the RTO's ``rto_node/status``; then
``mv``, ``mpc/prediction`` and the controller's ``<node>/status``); what the plant side
published after the last measurement goes once that is answered. Answers are stamped with the step's
time; :func:`chem_apc.bags.regression.compare_answers` compares them with the recorded
ones, so a changed RTO price and a changed MPC weight both fail with the topic and time.
The controllers' statuses are judged as the scenario runner judges a run
(:class:`chem_apc.ros.runner_verdict.ControlJudge`, the scenario's ``max_bad_step_share``;
the CV bounds are not judged: the measurements are the recording's, not the controllers'
doing). Exit code of the command: 0 same answers, 1 different, 2 bad input, 5 control
failed (a controller raised, held or fell back too often; whatever the comparison).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, FLOAT64_MULTI_ARRAY
from chem_apc.bags.regression import (
    GoldenBag,
    RawMessage,
    RegressionResult,
    answers_of,
    check_golden_dir,
    compare_answers,
    is_plant_side,
    load_golden,
    status_topics,
    unit_topic,
)
from chem_apc.errors import ChemApcError, ConfigError
from chem_apc.ros.recorder import message_class
from chem_apc.ros.replay_tolerances import node_tolerances
from chem_apc.ros.runner_verdict import EXIT_CONTROL_FAILED, control_judge
from chem_apc.ros.scenario_runner import NODE_ROLES, NodeProcess, parse_scenario

STEP_TIMEOUT_S = 30.0
MATCH_TIMEOUT_S = 60.0
SETTLE_S = 0.5
INPUT_LEAD_S = 0.002


@dataclass
class ReplayOutcome:
    """The replay's answers, the comparison, and where the controllers' logs are."""

    result: RegressionResult
    answers: list[RawMessage] = field(default_factory=list)
    logs: list[Path] = field(default_factory=list)
    steps: int = 0
    control: list[str] = field(default_factory=list)
    """The control verdict of the replayed controllers (empty: they controlled)."""


def _profile(offered: list) -> QoSProfile:
    latched = bool(offered) and all(q.durability.name == "TRANSIENT_LOCAL" for q in offered)
    best_effort = any(q.reliability.name == "BEST_EFFORT" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if latched else 100,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


Answered = dict[str, tuple[str, ...]]
"""Per unit namespace, the topics (relative) its nodes under test answer on."""


def _plant_side(topic: str, answered: Answered) -> bool:
    return any(is_plant_side(topic, ns, names) for ns, names in answered.items())


def _is_trigger(m: RawMessage) -> bool:
    """A measurement: what the nodes under test answer (the plant's or the RTO's copy)."""
    return m.topic.endswith("measurements")


def _group_steps(golden: GoldenBag, answered: Answered) -> list[list[RawMessage]]:
    """Plant-side messages per step; a step starts at each /clock (messages stamped before
    the first clock, such as latched targets, go first)."""
    steps: list[list[RawMessage]] = [[]]
    for m in golden.messages:
        if not _plant_side(m.topic, answered):
            continue
        if m.topic == "/clock" and any(x.topic == "/clock" for x in steps[-1]):
            steps.append([])
        steps[-1].append(m)
    return steps


class _Replayer:
    """The replay's rclpy node in a context of its own."""

    def __init__(self, golden: GoldenBag, answered: Answered, fqns: list[str]) -> None:
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        self.context = Context()
        rclpy.init(args=[], context=self.context)
        self.node = Node(f"golden_replay_{os.getpid()}", context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)
        self.fqns = fqns
        self.stamp = 0
        self.answers: list[RawMessage] = []
        types = {m.topic: m.msgtype for m in golden.messages}
        self.publishers = {
            topic: self.node.create_publisher(
                message_class(msgtype), topic, _profile(golden.offered_qos.get(topic, []))
            )
            for topic, msgtype in types.items()
            if _plant_side(topic, answered)
        }
        self.answer_topics = [unit_topic(ns, n) for ns, names in answered.items() for n in names]
        self.status_topics = status_topics(fqns)
        self.recorded_answers = [
            t for t in [*self.answer_topics, *self.status_topics] if t in types
        ]
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = {}
        for topic in [*self.answer_topics, *self.status_topics]:
            default = DIAGNOSTIC_ARRAY if topic in self.status_topics else FLOAT64_MULTI_ARRAY
            msgtype = types.get(topic, default)
            self.subs[topic] = self.node.create_subscription(
                message_class(msgtype), topic, self._keep(topic, msgtype), deep, raw=True
            )

    def _keep(self, topic: str, msgtype: str):
        def keep(raw: bytes) -> None:
            self.answers.append(RawMessage(topic, msgtype, self.stamp, bytes(raw)))

        return keep

    def spin_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def matched(self) -> bool:
        """Every measurement topic has a reader and every recorded answer topic a writer."""
        readers = all(
            pub.get_subscription_count() >= 1
            for topic, pub in self.publishers.items()
            if topic.endswith("measurements")
        )
        return readers and all(
            self.subs[t].get_publisher_count() >= 1 for t in self.recorded_answers
        )

    def publish_phase(self, phase: list[RawMessage]) -> None:
        """One phase of a step: its inputs, then (a moment later) its measurement."""
        first = [m for m in phase if not _is_trigger(m)]
        last = [m for m in phase if _is_trigger(m)]
        self.send(first)
        if first and last:
            # Give the step's inputs a head start, as the plant's own publishing order does.
            # (wait_for_all_acked is no use here: Fast DDS acknowledges on its 3 s heartbeat.)
            time.sleep(INPUT_LEAD_S)
        self.send(last)

    def send(self, messages: list[RawMessage]) -> None:
        for m in messages:
            if m.topic == "/clock":
                self.stamp = m.stamp
            self.publishers[m.topic].publish(m.data)

    def close(self) -> None:
        import rclpy

        self.executor.shutdown(timeout_sec=1.0)
        self.node.destroy_node()
        rclpy.try_shutdown(context=self.context)


def _phases(step: list[RawMessage]) -> tuple[list[list[RawMessage]], list[RawMessage]]:
    """A step's plant side cut after each measurement: the phases, and what follows the
    last measurement (sent once the step is answered)."""
    phases, current = [], []
    for m in step:
        current.append(m)
        if _is_trigger(m):
            phases.append(current)
            current = []
    if not phases:  # no measurement in this step: one phase of inputs only
        return [current], []
    return phases, current


def _expected_per_phase(golden: GoldenBag, answered: Answered, fqns) -> list[list[dict]]:
    """Per step and phase, how many answers the golden bag holds on each answer topic up
    to the end of that phase (cumulative within the step), by the bag's order: an answer
    belongs to the phase of the last measurement before it (answers before a step's first
    measurement to its first phase)."""
    topics = [unit_topic(ns, n) for ns, names in answered.items() for n in names]
    topics += status_topics(fqns)
    keys = topics
    steps: list[list[dict]] = [[dict.fromkeys(keys, 0)]]
    seen_clock = seen_trigger = False
    for m in golden.messages:
        plant = _plant_side(m.topic, answered)
        if plant and m.topic == "/clock":
            if seen_clock:
                steps.append([dict.fromkeys(keys, 0)])
                seen_trigger = False
            seen_clock = True
        elif plant and _is_trigger(m):
            if seen_trigger:
                steps[-1].append(dict(steps[-1][-1]))  # cumulative: start from the last
            seen_trigger = True
        elif m.topic in topics:
            steps[-1][-1][m.topic] += 1
    return steps


def replay(
    golden_dir: str | Path,
    scenario: str | Path | None = None,
    log_dir: str | Path | None = None,
    step_timeout_s: float = STEP_TIMEOUT_S,
) -> ReplayOutcome:
    """Replay ``golden_dir`` (``bag/`` + ``scenario.yaml``) into the scenario's controllers.

    Args:
        golden_dir: a golden directory (see :func:`chem_apc.bags.regression.check_golden_dir`).
        scenario: a scenario YAML to run the controllers with instead of the golden one
            (a changed weight or horizon: what a regression test guards against).
        log_dir: where the controllers' logs go (default: a temporary folder).
    """
    import tempfile

    bag_path, golden_scenario = check_golden_dir(Path(golden_dir))
    spec = parse_scenario(Path(scenario or golden_scenario))
    nodes = [n for n in spec.nodes if answers_of(n.executable, NODE_ROLES[n.executable])]
    if not any(NODE_ROLES[n.executable] == "controller" for n in nodes):
        raise ConfigError(f"{spec.path}: no controller node to replay into")
    answered: Answered = {}
    for n in nodes:
        names = answers_of(n.executable, NODE_ROLES[n.executable])
        answered[n.namespace] = answered.get(n.namespace, ()) + names
    fqns = [f"{n.namespace.rstrip('/')}/{n.executable}" for n in nodes]
    golden = load_golden(bag_path)
    steps = _group_steps(golden, answered)
    expected = _expected_per_phase(golden, answered, fqns)
    logs = Path(log_dir or tempfile.mkdtemp(prefix="chem_apc_replay_"))
    logs.mkdir(parents=True, exist_ok=True)
    replayer = _Replayer(golden, answered, fqns)
    env = dict(os.environ)
    procs = [NodeProcess(n, spec.path.resolve(), logs, env, autostart=True) for n in nodes]
    outcome = ReplayOutcome(RegressionResult(), logs=[p.log_path for p in procs])
    try:
        if not replayer.spin_until(replayer.matched, MATCH_TIMEOUT_S):
            outcome.result.add(f"the controllers {fqns} never connected (logs: {logs})")
            return outcome
        replayer.spin_until(lambda: False, SETTLE_S)
        _run_steps(replayer, steps, expected, step_timeout_s, outcome)
        replayer.spin_until(lambda: False, 0.2)
    finally:
        for p in procs:
            p.stop()
        replayer.close()
    outcome.answers = replayer.answers
    judge = control_judge(spec, bounds=False)
    if judge is not None:
        taps = judge.taps()
        for answer in outcome.answers:
            if answer.topic in taps:
                taps[answer.topic](answer.topic, answer.data)
        outcome.control = judge.failures()
    if outcome.result.passed:
        kept = {*replayer.answer_topics, *replayer.status_topics}
        golden_answers = [m for m in golden.messages if m.topic in kept]
        tolerances = node_tolerances(nodes, spec.path.resolve().parent)
        outcome.result = _compare_all(golden_answers, outcome.answers, answered, fqns, tolerances)
    return outcome


def _compare_all(golden, new, answered: Answered, fqns, tolerances) -> RegressionResult:
    total = RegressionResult()
    for ns, names in sorted(answered.items()):
        mine = [f for f in fqns if f.startswith(ns.rstrip("/") + "/")]
        part = compare_answers(golden, new, ns, mine, names, tolerances)
        total.compared.update(part.compared)
        for text in part.problems:
            total.add(text)
    return total


def _answered(replayer: _Replayer, want: dict[str, int]) -> bool:
    """The answers stamped with the current step reach the golden bag's counts."""
    got = dict.fromkeys(want, 0)
    for a in reversed(replayer.answers):
        if a.stamp != replayer.stamp:
            break
        if a.topic in got:
            got[a.topic] += 1
    return all(got[t] >= n for t, n in want.items())


def _run_steps(
    replayer: _Replayer, steps, expected, timeout_s: float, outcome: ReplayOutcome
) -> None:
    for k, (step, wants) in enumerate(zip(steps, expected)):
        phases, after = _phases(step)
        for phase, want in zip(phases, wants + [wants[-1]] * (len(phases) - len(wants))):
            replayer.publish_phase(phase)
            if not replayer.spin_until(lambda w=want: _answered(replayer, w), timeout_s):
                outcome.result.add(
                    f"step {k} (t={replayer.stamp * 1e-9:g} s): no full answer within "
                    f"{timeout_s:g} s (expected {want}); see the logs {outcome.logs}"
                )
                return
        if after:
            replayer.send(after)
            time.sleep(INPUT_LEAD_S)
        outcome.steps = k + 1


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("golden", type=Path, help="golden directory (bag/ + scenario.yaml)")
    parser.add_argument("--scenario", type=Path, default=None, help="controllers' YAML")
    parser.add_argument("--logs", type=Path, default=None, help="folder for the node logs")
    args = parser.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    try:
        outcome = replay(args.golden, args.scenario, args.logs)
    except ChemApcError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr)
        return 2
    print(f"{outcome.steps} steps replayed; {outcome.result.summary()}")
    for text in outcome.control:
        print(f"FAILED: control: {text}", file=sys.stderr)
    if outcome.control:
        return EXIT_CONTROL_FAILED
    return 0 if outcome.result.passed else 1


if __name__ == "__main__":
    raise SystemExit(main())
