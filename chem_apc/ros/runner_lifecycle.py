"""The scenario runner's bring-up: every node configured in start order, then activated
in that order, the plant last once the recorder reads every topic of every node."""

from __future__ import annotations

from chem_apc.ros.lifecycle_driver import LifecycleDriver
from chem_apc.ros.recorder import Recording
from chem_apc.ros.runner_processes import NodeProcess, StopRequest
from chem_apc.ros.runner_recording import wait_until_recorded
from chem_apc.ros.runner_scenario import is_plant


def bring_up(procs: list[NodeProcess], recording: Recording | None, stop: StopRequest) -> list[str]:
    """Drive every node from unconfigured to active; the failures ([] when all are up).

    Each node's ``transition_event`` is in the bag from its first transition on: before a
    node is configured the recorder is matched with the topics it publishes already.
    """
    by_fqn = {p.fqn: p for p in procs}
    driver = LifecycleDriver(lambda fqn: by_fqn[fqn].running)
    try:
        for p in procs:
            if why := driver.wait_for_node(p.fqn, stop.event):
                return _failure(p, why, stop)
        if recording is not None:
            wait_until_recorded(recording, procs, stop)
        for p in procs:
            if why := driver.transition(p.fqn, "configure", stop.event):
                return _failure(p, why, stop)
        if recording is not None:  # the plant's measurements included: nothing missed
            wait_until_recorded(recording, procs, stop)
        for p in sorted(procs, key=lambda p: is_plant(p.spec)):  # start order, plant last
            if why := driver.transition(p.fqn, "activate", stop.event):
                return _failure(p, why, stop)
        return []
    finally:
        driver.close()


def _failure(p: NodeProcess, why: str, stop: StopRequest) -> list[str]:
    """One line: the node, what failed, the reason its log gives."""
    if why == "stopped" or stop.event.is_set():
        return []
    marker = "configure failed, still unconfigured: "
    logged = [line.split(marker, 1)[1] for line in p.log_lines(marker)]
    reason = logged[-1] if logged else p.fatal_line().lstrip(": ")
    return [f"{p.spec.label} {why}{': ' + reason if reason else ''} (see {p.log_path})"]
