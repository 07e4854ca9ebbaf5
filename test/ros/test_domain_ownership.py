"""A domain is owned by one run (issue 22, deliverable 1), and the bag's status says what
the exit code says (deliverable 2).

Two runs with the same inherited ROS_DOMAIN_ID: the second is refused with one line and
exit 2, before it starts a node or writes a bag. With ``--share-domain`` the run may use a
domain others use, and fails (exit 6) naming a node outside the scenario that publishes on
its recorded topics. A message the bag cannot hold fails the run with exit 3, and the
bag says so (``lost messages``), never ``complete``.
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rosharness import REPO, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.ros import qos
from chem_apc.ros.isolation import DomainLease
from chem_apc.ros.scenario_runner import EXIT_FOREIGN_PUBLISHER, EXIT_RECORDING_INCOMPLETE

pytestmark = pytest.mark.ros

COLUMN = """/**:
  ros__parameters:
    model: distillation_column
/column/plant_sim_node:
  ros__parameters:
    mode: lockstep
    duration: {duration}
/column/mpc_node:
  ros__parameters:
    controller: linear
    setpoints: [-1.0, 0.5]
"""


def _runner(scenario: Path, out: Path, env: dict, *args: str) -> subprocess.Popen:
    cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(scenario), "--out", str(out)]
    return subprocess.Popen(
        [*cmd, "--no-report", *args],
        cwd=REPO,
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def test_a_second_run_on_the_same_inherited_domain_is_refused(tmp_path):
    with DomainLease(env={}) as probe:  # a domain no chem_apc run holds now
        domain = probe.domain
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain))
    path = write_yaml(tmp_path / "column.yaml", COLUMN.format(duration=20.0))
    first = _runner(path, tmp_path / "first", env)
    try:
        line = first.stdout.readline()  # printed once the domain is leased
        assert f"ROS_DOMAIN_ID={domain}," in line, line + first.communicate()[1]
        second = _runner(path, tmp_path / "second", env)
        stdout, stderr = second.communicate(timeout=60)
        assert second.returncode == 2, stdout + stderr
        assert stderr.count("\n") == 1 and stderr.startswith("[FATAL] ROS domain "), stderr
        assert f"domain {domain} is held by another chem_apc run (pid {first.pid})" in stderr
        assert "--share-domain" in stderr
        assert not (tmp_path / "second").exists()  # no node started, no bag written
        stdout, stderr = first.communicate(timeout=120)
        assert first.returncode == 0, stdout + stderr
    finally:
        if first.poll() is None:
            first.kill()
            first.communicate()
    assert read_bag(tmp_path / "first" / "bag").run_status == "complete"


def _publish_while(run: subprocess.Popen, probe, publish) -> tuple[str, str]:
    deadline = time.monotonic() + 120.0
    while run.poll() is None and time.monotonic() < deadline:
        publish()
        probe.spin_for(0.1)
    return run.communicate(timeout=60)


def test_a_foreign_publisher_on_a_shared_domain_fails_the_run_naming_it(tmp_path, probe):
    status = DiagnosticStatus(name="intruder: status", level=DiagnosticStatus.OK, message="hi")
    pub = probe.node.create_publisher(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    path = write_yaml(tmp_path / "column.yaml", COLUMN.format(duration=5.0))
    run = _runner(path, tmp_path / "out", dict(os.environ), "--share-domain")
    stdout, stderr = _publish_while(
        run, probe, lambda: pub.publish(DiagnosticArray(status=[status]))
    )
    assert run.returncode == EXIT_FOREIGN_PUBLISHER, stdout + stderr
    name = f"/{probe.node.get_name()}"
    failed = [line for line in stderr.splitlines() if line.startswith("FAILED: ")]
    assert failed == [
        f"FAILED: foreign node {name} published on /diagnostics (not a node of this scenario; "
        "the domain is shared, so its messages may be in the bag)"
    ], stderr
    assert "(shared: foreign publishers fail the run)" in stdout
    status_text = read_bag(tmp_path / "out" / "bag").run_status
    assert status_text == "foreign publisher: " + failed[0][len("FAILED: ") :]


def test_a_message_the_bag_cannot_hold_exits_3_and_the_bag_says_so(tmp_path, probe):
    junk = probe.node.create_publisher(Float64MultiArray, "/column/junk", qos.MEASUREMENTS)
    path = write_yaml(tmp_path / "column.yaml", COLUMN.format(duration=5.0))
    run = _runner(path, tmp_path / "out", dict(os.environ))
    garbage = b"\x00\x01\x00\x00\xff\xff\xff\x7f"  # CDR header, then a sequence too long
    stdout, stderr = _publish_while(run, probe, lambda: junk.publish(garbage))
    assert run.returncode == EXIT_RECORDING_INCOMPLETE, stdout + stderr
    assert "FAILED: /column/junk: " in stderr
    data = read_bag(tmp_path / "out" / "bag")
    assert data.run_status.startswith("lost messages: /column/junk: "), data.run_status
    assert data.cut_short  # not complete
    info = subprocess.run(
        [sys.executable, "-m", "chem_apc.bags.cli", "info", str(tmp_path / "out" / "bag")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert info.stdout.splitlines()[0] == f"run status: {data.run_status}", info.stdout
