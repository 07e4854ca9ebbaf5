"""A dead RTO never slows the loop (issue 22, point 4): the hierarchy of
config/cstr_rto_hierarchy.yaml started by hand (rto_node, mpc_node, plant_sim_node in
lockstep with the RTO handshake), rto_node killed mid-run with SIGKILL.

Once DDS has dropped the dead participant (its lease shortened to 4 s here), the plant
warns and steps at full speed again (before the fix each step waited the whole
rto_ack_timeout_s of 20 s, forever); a new rto_node is waited for again. The speed is
compared in steps per wall second over a few seconds before and after, with bounds far
wider than the machine's noise that still fail when a step waits 20 s.
"""

from __future__ import annotations

import os
import time

import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rosgraph_msgs.msg import Clock
from rosharness import CONFIG, diag_values, write_yaml

from chem_apc.ros import qos
from chem_apc.ros.isolation import PROFILE_VARIABLES, loopback_profile_text

pytestmark = pytest.mark.ros

WINDOW_S = 3.0
LEASE_S = 4


def _config(tmp_path):
    doc = yaml.safe_load((CONFIG / "cstr_rto_hierarchy.yaml").read_text())
    doc["/cstr/plant_sim_node"]["ros__parameters"]["duration"] = 4000.0  # 16000 steps
    return write_yaml(tmp_path / "hierarchy.yaml", yaml.safe_dump(doc))


def _steps_per_second(probe, clocks) -> tuple[int, float]:
    start, t0 = len(clocks), time.monotonic()
    probe.spin_for(WINDOW_S)
    return len(clocks) - start, (len(clocks) - start) / (time.monotonic() - t0)


def _short_lease_env(tmp_path) -> dict[str, str]:
    """The harness's loopback profile with a 4 s lease instead of Fast DDS's 20 s: the
    killed RTO is dropped 4 s after its last announcement (the test waits less; what it
    checks does not depend on how long DDS takes to notice)."""
    profile = tmp_path / "short_lease.xml"
    profile.write_text(loopback_profile_text(lease_s=LEASE_S))
    return {**os.environ, **{key: str(profile) for key in PROFILE_VARIABLES}}


def test_rto_killed_mid_run_the_plant_keeps_its_speed(tmp_path, launch, probe):
    clocks = probe.subscribe(Clock, "/clock", qos.CLOCK)
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    path = _config(tmp_path)
    rto = launch("rto_node", path, env=_short_lease_env(tmp_path))
    mpc = launch("mpc_node", path)
    plant = launch("plant_sim_node", path)

    def output() -> str:
        return "\n".join(f"--- {p.log.name}\n{p.output()}" for p in (rto, mpc, plant))

    def plant_status(text: str = ""):
        return [
            s
            for m in diags
            for s in m.status
            if s.name.endswith("plant_sim_node: plant") and text in s.message
        ]

    assert probe.spin_until(lambda: len(clocks) >= 30, 90.0), output()
    n_before, before = _steps_per_second(probe, clocks)
    acked = int(diag_values(plant_status()[-1])["rto_acknowledged"])
    assert acked >= 30, output()  # the RTO answered every step so far

    rto.proc.kill()  # no clean exit: DDS notices when the participant's lease ends
    rto.proc.wait()
    killed = time.monotonic()
    gone = "no RTO on /cstr/rto/measurements / /cstr/rto/ack"
    assert probe.spin_until(lambda: plant_status(gone), 60.0), output()
    print(f"the plant noticed {time.monotonic() - killed:.1f} s after the kill (lease {LEASE_S} s)")
    n_after, after = _steps_per_second(probe, clocks)
    print(f"steps per wall second: {before:.1f} before, {after:.1f} after the kill")
    # a step that waited 20 s would give at most 1 step per window
    assert n_after >= 20 and after >= 0.2 * before, (n_before, before, n_after, after)
    # every step sent since the plant noticed was released without waiting; counted from
    # the plant's own diagnostics (its last status may lag the last /clock by a step)
    first, last = diag_values(plant_status(gone)[0]), diag_values(plant_status()[-1])
    sent = int(last["rto_sent"]) - int(first["rto_sent"])
    absent = int(last["rto_absent_steps"]) - int(first["rto_absent_steps"])
    assert sent >= 20 and absent == sent and last["rto_present"] == "0", (first, last)
    assert plant.proc.poll() is None and mpc.proc.poll() is None, output()

    rto = launch("rto_node", path)  # back: the steps wait for its answer again
    back = "the RTO is back"
    assert probe.spin_until(lambda: plant_status(back), 60.0), output()
    acked = int(diag_values(plant_status()[-1])["rto_acknowledged"])
    probe.spin_until(lambda: False, 3.0)
    last = diag_values(plant_status()[-1])
    assert int(last["rto_acknowledged"]) > acked and last["rto_present"] == "1", last
