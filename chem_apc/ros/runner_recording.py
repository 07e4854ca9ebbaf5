"""Recording for the scenario runner: the recorder matched before the plant starts, the
plant's steps all in the bag, the reports written from it."""

from __future__ import annotations

import re
import sys
import time
from pathlib import Path

from chem_apc.ros.recorder import Recording
from chem_apc.ros.runner_processes import NodeProcess, StopRequest
from chem_apc.ros.runner_scenario import Scenario

MATCH_TIMEOUT_S = 60.0
_DURATION_REACHED = re.compile(r"duration reached after (\d+) steps")


def wait_until_recorded(recording: Recording, procs: list[NodeProcess], stop: StopRequest) -> None:
    """Hold the plant back until the recorder is matched with every topic the nodes
    started so far publish, so the bag misses nothing of the run (the plant itself waits
    for its readers, the recorder among them)."""
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    missing: list[str] = []
    while time.monotonic() < deadline and not stop.event.is_set():
        missing = [
            topic
            for p in procs
            for topic in recording.node.unrecorded_topics(p.spec.executable, p.spec.namespace)
        ]
        if not missing or any(not p.running for p in procs):
            return
        time.sleep(0.05)
    if missing:
        print(f"WARNING: the recorder is not matched with {missing}; recording anyway", flush=True)


def _plant_steps(procs: list[NodeProcess]) -> dict[str, int]:
    """Per plant namespace, the steps its log says it ran to the end (absent if it did not)."""
    steps = {}
    for p in procs:
        if p.spec.executable != "plant_sim_node" or not p.log_path.exists():
            continue
        found = _DURATION_REACHED.findall(p.log_path.read_text(errors="replace"))
        if found:
            steps[p.spec.namespace] = int(found[-1])
    return steps


def missed_steps(recording: Recording, procs: list[NodeProcess]) -> list[str]:
    """A plant that ran to the end published steps + 1 measurements: all must be in the bag."""
    problems = []
    for ns, steps in _plant_steps(procs).items():
        topic = f"{ns.rstrip('/')}/measurements"
        got = recording.count(topic)
        if got != steps + 1:
            problems.append(
                f"{topic}: the plant published {steps + 1} measurements, "
                f"the recorder received {got}: the recording stopped early or lost messages"
            )
    return problems


def write_reports(bag_path: Path, out_dir: Path, scenario: Scenario) -> None:
    from chem_apc.bags.reader import BagError
    from chem_apc.bags.report import write_report

    for ns in scenario.namespaces:
        try:
            rep = write_report(
                bag_path,
                out_dir / f"report{ns.rstrip('/').replace('/', '_')}",
                namespace=ns,
                title=f"{scenario.path.stem} {ns}",
                scenario=scenario.path,
            )
        except BagError as exc:
            print(f"no report for {ns}: {exc}", file=sys.stderr, flush=True)
            continue
        print(f"report for {ns}: {rep.markdown} ({rep.png.name})", flush=True)
