"""A localhost run keeps DDS on the loopback, and concurrent runs get distinct domains."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import pytest

from chem_apc.errors import ConfigError
from chem_apc.ros.isolation import DomainLease, loopback_env, udp_sockets_of

pytestmark = pytest.mark.ros

from rosharness import write_yaml  # noqa: E402

LOOP = """/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: lockstep
    duration: 30.0
    startup_timeout_s: 60.0
/column/mpc_node:
  ros__parameters:
    model: distillation_column
    controller: linear
    prediction_horizon: 10
    control_horizon: 5
    setpoints: [-1.0, 0.5]
"""

MULTICAST_GROUP = "239.255.0.1"
"""Fast DDS's discovery multicast group: the documented exception (bound to the group
address, joined on the loopback only)."""


def _wait_for_sockets(pid: int, timeout: float = 20.0) -> list[tuple[str, int]]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sockets = udp_sockets_of(pid)
        if len(sockets) >= 3:
            time.sleep(1.0)  # let the participant finish creating its transports
            return udp_sockets_of(pid)
        time.sleep(0.2)
    return udp_sockets_of(pid)


def test_localhost_run_binds_dds_to_the_loopback_and_still_closes_the_loop(
    tmp_path, launch, monkeypatch
):
    for key, value in loopback_env().items():
        monkeypatch.setenv(key, value)
    path = write_yaml(tmp_path / "loop.yaml", LOOP)
    mpc = launch("mpc_node", path, namespace="/column")
    plant = launch("plant_sim_node", path, namespace="/column")
    for proc in (mpc, plant):
        sockets = _wait_for_sockets(proc.proc.pid)
        assert sockets, proc.output()
        elsewhere = [(a, p) for a, p in sockets if a not in ("127.0.0.1", MULTICAST_GROUP)]
        assert not elsewhere, f"sockets off the loopback: {elsewhere}"
    # The plant in lockstep only finishes if the controller answered every step over DDS.
    assert plant.wait(90.0) == 0, plant.output()
    assert "duration reached" in plant.output()


def test_domain_lease_respects_the_callers_domain():
    with DomainLease(env={"ROS_DOMAIN_ID": "42"}) as lease:
        assert lease.domain == 42 and not lease.owned
    with pytest.raises(ConfigError, match="outside 0..101"):
        DomainLease(requested=150, env={}).acquire()
    with pytest.raises(ConfigError, match="must be an integer"):
        DomainLease(env={"ROS_DOMAIN_ID": "x"}).acquire()


def test_concurrent_leases_get_distinct_domains_and_release_them():
    held = [DomainLease(env={}) for _ in range(5)]
    domains = [lease.acquire() for lease in held]
    assert len(set(domains)) == 5 and all(1 <= d <= 101 for d in domains)
    for lease in held:
        lease.release()
    again = DomainLease(env={})
    assert again.acquire() == domains[0]  # the same start point, now free again
    again.release()


def test_a_domain_held_by_another_process_is_not_taken():
    code = (
        "import sys, time; from chem_apc.ros.isolation import DomainLease\n"
        "lease = DomainLease(env={}); print(lease.acquire(), flush=True)\n"
        "time.sleep(30)\n"
    )
    other = subprocess.Popen(
        [sys.executable, "-c", code], stdout=subprocess.PIPE, text=True, env=dict(os.environ)
    )
    try:
        theirs = int(other.stdout.readline())
        held = [DomainLease(env={}) for _ in range(3)]
        mine = [lease.acquire() for lease in held]
        assert theirs not in mine
        for lease in held:
            lease.release()
    finally:
        other.kill()
        other.wait()
    # Killed: its flock is gone with it, so its domain is free again.
    probe = DomainLease(requested=None, env={})
    probe._try_lock(theirs)
    assert probe._fh is not None
    probe.release()


def test_two_concurrent_runs_get_different_domains(tmp_path):
    """Two runner processes started at once without a domain: each leases its own."""
    import re

    from rosharness import REPO

    path = write_yaml(tmp_path / "short.yaml", LOOP.replace("duration: 30.0", "duration: 10.0"))
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(path)]
            + ["--out", str(tmp_path / f"run{i}"), "--storage", "none", "--no-report"],
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    outputs = [run.communicate(timeout=240)[0] for run in runs]
    for run, out in zip(runs, outputs):
        assert run.returncode == 0, out
    domains = [int(re.search(r"ROS_DOMAIN_ID=(\d+)", out).group(1)) for out in outputs]
    assert domains[0] != domains[1], outputs
    assert all(1 <= d <= 101 for d in domains)
