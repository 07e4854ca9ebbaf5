"""Signals and crashes lose nothing silently (issue 7, point 1).

SIGTERM and SIGINT to the scenario runner stop the run in order (plant, the controller's
last answer, the other nodes, the bag with its metadata, the report) and exit 128 + the
signal; SIGKILL leaves no orphan node (PR_SET_PDEATHSIG) and an MCAP file that
``chem_apc_bag recover`` rebuilds; a recording that fails part-way exits 3, never 0.
"""

from __future__ import annotations

import os
import resource
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosharness import CONFIG, REPO, processes_with

from chem_apc.bags.reader import BagError, read_bag
from chem_apc.ros.scenario_runner import EXIT_RECORDING_INCOMPLETE, EXIT_SIGNAL_BASE

pytestmark = pytest.mark.ros
LONG_RUN = REPO / "test" / "data" / "scenarios" / "long_column.yaml"


def _start(
    tmp_path: Path, scenario: Path = LONG_RUN, preexec=None
) -> tuple[subprocess.Popen, Path]:
    # The nodes' command lines name this copy of the scenario: that finds orphans.
    copy = tmp_path / f"scenario_{time.monotonic_ns()}.yaml"
    copy.write_text(scenario.read_text())
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(copy), "--out", str(out)]
    cmd += ["--domain", os.environ["ROS_DOMAIN_ID"]]
    proc = subprocess.Popen(
        cmd,
        cwd=REPO,
        env=dict(os.environ),
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        preexec_fn=preexec,
    )
    return proc, out


def _wait_until_stepping(proc: subprocess.Popen, out: Path, timeout_s: float = 90.0) -> None:
    log = out / "logs" / "column_plant_sim_node.log"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if log.exists() and "stepping from" in log.read_text():
            time.sleep(1.0)  # some steps into the run
            return
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    proc.kill()
    pytest.fail(f"the plant never started stepping:\n{proc.communicate()}")


def _no_orphans(tag: str, timeout_s: float = 15.0) -> list[int]:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and processes_with(tag):
        time.sleep(0.1)
    return processes_with(tag)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_cuts_the_run_short_in_order(sig, tmp_path):
    proc, out = _start(tmp_path)
    _wait_until_stepping(proc, out)
    proc.send_signal(sig)
    stdout, stderr = proc.communicate(timeout=90)
    assert proc.returncode == EXIT_SIGNAL_BASE + sig, stdout + stderr
    name = signal.Signals(sig).name
    assert f"CUT SHORT: cut short by {name}" in stderr
    assert "FAILED" not in stderr  # no node failed, the recording lost nothing
    assert _no_orphans(str(tmp_path / "scenario_")) == []
    data = read_bag(out / "bag")  # metadata written, counts and digest check out
    assert data.run_status == f"cut short by {name}"
    steps = len(data["/column/measurements"])
    assert 2 <= steps < 100_001
    mv = data["/column/mv"]
    assert len(mv) == steps  # one answer per step, the last step's included
    assert np.array_equal(mv.t_ns, data["/column/measurements"].t_ns)
    # the plant may have been stopped after applying a move (its readback and the next
    # step's /clock out) but before the next step's measurement
    assert steps <= len(data["/column/mv_applied"]) <= steps + 1
    assert steps <= len(data.clock) <= steps + 1
    report = (out / "report_column" / "report.md").read_text()
    assert f"**Cut short**: cut short by {name}" in report


def test_sigkill_leaves_no_orphans_and_a_recoverable_bag(tmp_path):
    proc, out = _start(tmp_path)
    _wait_until_stepping(proc, out)
    time.sleep(1.0)  # past a checkpoint of the bag writer (0.5 s)
    proc.send_signal(signal.SIGKILL)
    proc.communicate(timeout=30)
    assert proc.returncode == -signal.SIGKILL
    assert _no_orphans(str(tmp_path / "scenario_")) == []
    bag = out / "bag"
    assert not (bag / "metadata.yaml").exists()
    with pytest.raises(BagError):
        read_bag(bag)
    cli = subprocess.run(
        [sys.executable, "-m", "chem_apc.bags.cli", "recover", str(bag)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert cli.returncode == 0, cli.stdout + cli.stderr
    data = read_bag(out / "bag-recovered")
    assert data.run_status.startswith("recovered from bag.mcap")
    steps = len(data["/column/measurements"])
    assert steps >= 10
    # the bag is cut at the kill: the recorder may have written step k's move before its
    # measurement (two readers, one executor), so either can be the last one kept
    assert abs(len(data["/column/mv"]) - steps) <= 1
    assert abs(len(data.clock) - steps) <= 1
    assert data.offered_qos["/column/setpoints"][0].durability.name == "TRANSIENT_LOCAL"


def _limit_file_size() -> None:
    # Python ignores SIGXFSZ, so a write past the limit fails with EFBIG instead.
    resource.setrlimit(resource.RLIMIT_FSIZE, (40_000, 40_000))


def test_a_recording_that_fails_part_way_exits_non_zero(tmp_path):
    proc, out = _start(tmp_path, CONFIG / "distillation_mpc.yaml", preexec=_limit_file_size)
    stdout, stderr = proc.communicate(timeout=180)
    assert proc.returncode == EXIT_RECORDING_INCOMPLETE, stdout + stderr
    assert "FAILED: " in stderr and "recording failed" in stderr
    assert _no_orphans(str(tmp_path / "scenario_")) == []
