"""Replay a golden bag's plant side into the controller under test, in lockstep.

``python -m chem_apc.ros.replay test/data/bags/cstr_nmpc [--scenario changed.yaml]``

The controller nodes of the scenario YAML (``mpc_node`` now, any node of role
'controller' in the runner's ``NODE_ROLES`` later) are started as the installed
executables with that YAML, on sim time. For each recorded step the replay publishes what
the plant side published at that step, in the plant's order (``/clock``, targets and
readbacks, then ``measurements`` a moment later; what the plant side published after the
measurement, such as an RTO's new targets, only once the controller has answered), each
with the QoS its recorder saw offered (latched targets latched); it waits for as many
answers as the golden bag holds for the step (``mv``, ``mpc/prediction``, the
controller's ``/diagnostics``) and stamps them with the step's time;
:func:`chem_apc.bags.regression.compare_answers` compares them with the recorded ones.
Exit code of the command: 0 same answers, 1 different, 2 bad input.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from chem_apc.bags.regression import (
    CONTROLLER_SIDE,
    GoldenBag,
    RawMessage,
    RegressionResult,
    check_golden_dir,
    compare_answers,
    controller_status,
    is_plant_side,
    load_golden,
    unit_topic,
)
from chem_apc.errors import ChemApcError, ConfigError
from chem_apc.ros.recorder import message_class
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


def _profile(offered: list) -> QoSProfile:
    latched = bool(offered) and all(q.durability.name == "TRANSIENT_LOCAL" for q in offered)
    best_effort = any(q.reliability.name == "BEST_EFFORT" for q in offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=1 if latched else 100,
        reliability=ReliabilityPolicy.BEST_EFFORT if best_effort else ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _group_steps(golden: GoldenBag, namespaces: list[str]) -> list[list[RawMessage]]:
    """Plant-side messages per step; a step starts at each /clock (messages stamped before
    the first clock, such as latched targets, go first)."""
    steps: list[list[RawMessage]] = [[]]
    for m in golden.messages:
        if not any(is_plant_side(m.topic, ns) for ns in namespaces):
            continue
        if m.topic == "/clock" and any(x.topic == "/clock" for x in steps[-1]):
            steps.append([])
        steps[-1].append(m)
    return steps


class _Replayer:
    """The replay's rclpy node in a context of its own."""

    def __init__(self, golden: GoldenBag, namespaces: list[str], fqns: list[str]) -> None:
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
            if any(is_plant_side(topic, ns) for ns in namespaces)
        }
        self.answer_topics = [unit_topic(ns, name) for ns in namespaces for name in CONTROLLER_SIDE]
        deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        self.subs = {}
        for topic in [*self.answer_topics, "/diagnostics"]:
            msgtype = types.get(topic, "std_msgs/msg/Float64MultiArray")
            self.subs[topic] = self.node.create_subscription(
                message_class(msgtype), topic, self._keep(topic, msgtype), deep, raw=True
            )

    def _keep(self, topic: str, msgtype: str):
        def keep(raw: bytes) -> None:
            if topic == "/diagnostics" and not self._from_controller(raw):
                return
            self.answers.append(RawMessage(topic, msgtype, self.stamp, bytes(raw)))

        return keep

    def _from_controller(self, raw: bytes) -> bool:
        from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, typestore

        msg = typestore().deserialize_cdr(bytes(raw), DIAGNOSTIC_ARRAY)
        return any(controller_status(s.name, self.fqns) for s in msg.status)

    def spin_until(self, predicate, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return predicate()

    def matched(self, namespaces: list[str]) -> bool:
        meas = [unit_topic(ns, "measurements") for ns in namespaces]
        mv = [unit_topic(ns, "mv") for ns in namespaces]
        return all(
            self.publishers[t].get_subscription_count() >= 1 for t in meas if t in self.publishers
        ) and all(self.subs[t].get_publisher_count() >= 1 for t in mv)

    def publish(self, step: list[RawMessage]) -> list[RawMessage]:
        """The step's plant side up to its measurements; returns what the plant side
        published after them (a target computed from this step's measurement, say), which
        goes out once the controller has answered, as it did in the recorded run."""
        cut = max((i for i, m in enumerate(step) if m.topic.endswith("/measurements")), default=-1)
        upto, after = step[: cut + 1], step[cut + 1 :]
        first = [m for m in upto if not m.topic.endswith("/measurements")]
        last = [m for m in upto if m.topic.endswith("/measurements")]
        self.send(first)
        if first and last:
            # Give the step's inputs a head start, as the plant's own publishing order does.
            # (wait_for_all_acked is no use here: Fast DDS acknowledges on its 3 s heartbeat.)
            time.sleep(INPUT_LEAD_S)
        self.send(last)
        return after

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


def _expected_per_step(golden: GoldenBag, steps: list[list[RawMessage]], fqns, namespaces):
    """Per step, how many answers the golden bag holds on each answer topic."""
    from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, typestore

    stamps = [next((m.stamp for m in s if m.topic == "/clock"), 0) for s in steps]
    answer_topics = {unit_topic(ns, n) for ns in namespaces for n in CONTROLLER_SIDE}
    counts = [dict.fromkeys([*answer_topics, "/diagnostics"], 0) for _ in steps]
    index = {stamp: i for i, stamp in enumerate(stamps)}
    for m in golden.messages:
        i = index.get(m.stamp)
        if i is None:
            continue
        if m.topic in answer_topics:
            counts[i][m.topic] += 1
        elif m.topic == "/diagnostics":
            msg = typestore().deserialize_cdr(m.data, DIAGNOSTIC_ARRAY)
            if any(controller_status(s.name, fqns) for s in msg.status):
                counts[i]["/diagnostics"] += 1
    return counts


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
    controllers = [n for n in spec.nodes if NODE_ROLES[n.executable] == "controller"]
    if not controllers:
        raise ConfigError(f"{spec.path}: no controller node to replay into")
    namespaces = sorted({n.namespace for n in controllers})
    fqns = [f"{n.namespace.rstrip('/')}/{n.executable}" for n in controllers]
    golden = load_golden(bag_path)
    steps = _group_steps(golden, namespaces)
    expected = _expected_per_step(golden, steps, fqns, namespaces)
    logs = Path(log_dir or tempfile.mkdtemp(prefix="chem_apc_replay_"))
    logs.mkdir(parents=True, exist_ok=True)
    replayer = _Replayer(golden, namespaces, fqns)
    procs = [NodeProcess(n, spec.path.resolve(), logs, dict(os.environ)) for n in controllers]
    outcome = ReplayOutcome(RegressionResult(), logs=[p.log_path for p in procs])
    try:
        if not replayer.spin_until(lambda: replayer.matched(namespaces), MATCH_TIMEOUT_S):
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
    if outcome.result.passed:
        kept = {*replayer.answer_topics, "/diagnostics"}
        golden_answers = [m for m in golden.messages if m.topic in kept]
        outcome.result = _compare_all(golden_answers, outcome.answers, namespaces, fqns)
    return outcome


def _compare_all(golden, new, namespaces, fqns) -> RegressionResult:
    total = RegressionResult()
    for ns in namespaces:
        mine = [f for f in fqns if f.startswith(ns.rstrip("/") + "/")]
        part = compare_answers(golden, new, ns, mine)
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
    for k, (step, want) in enumerate(zip(steps, expected)):
        after = replayer.publish(step)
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
    return 0 if outcome.result.passed else 1


if __name__ == "__main__":
    raise SystemExit(main())
