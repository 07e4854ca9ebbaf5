"""A localhost run keeps DDS on the loopback, discovery meets late joiners, and
concurrent runs get distinct domains.

Every ROS test here runs in the test harness's environment, which is the default of the
scenario runner too (``chem_apc.ros.isolation.default_env``: the loopback profile).
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import time

import pytest

from chem_apc.errors import ConfigError
from chem_apc.ros import isolation
from chem_apc.ros.isolation import DomainLease, default_env, udp_sockets_of

pytestmark = pytest.mark.ros

from rosharness import REPO, processes_with, write_yaml  # noqa: E402

if str(REPO) not in sys.path:  # benchmarks/ is a folder of the repository, not installed
    sys.path.insert(0, str(REPO))
from benchmarks.bench_discovery import run_round  # noqa: E402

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


def _wait_for_sockets(pid: int, timeout: float = 20.0) -> list[tuple[str, int]]:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        sockets = udp_sockets_of(pid)
        if len(sockets) >= 3:
            time.sleep(1.0)  # let the participant finish creating its transports
            return udp_sockets_of(pid)
        time.sleep(0.2)
    return udp_sockets_of(pid)


def _off_loopback(sockets: list[tuple[str, int]]) -> list[tuple[str, int]]:
    return [(a, p) for a, p in sockets if a != "127.0.0.1"]


def test_the_harness_runs_on_the_loopback_profile():
    assert os.environ["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(isolation.loopback_profile_path())
    assert os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"


def test_localhost_run_binds_every_dds_socket_to_the_loopback_and_closes_the_loop(
    tmp_path, launch, probe
):
    path = write_yaml(tmp_path / "loop.yaml", LOOP)
    mpc = launch("mpc_node", path, namespace="/column")
    plant = launch("plant_sim_node", path, namespace="/column")
    seen = {"test process": udp_sockets_of(os.getpid())}
    for name, proc in (("mpc_node", mpc), ("plant_sim_node", plant)):
        seen[name] = _wait_for_sockets(proc.proc.pid)
        assert seen[name], proc.output()
    assert seen["test process"], "the probe's participant opened no socket"
    elsewhere = {name: _off_loopback(s) for name, s in seen.items() if _off_loopback(s)}
    assert not elsewhere, f"sockets off the loopback: {elsewhere}"
    # The plant in lockstep only finishes if the controller answered every step over DDS.
    assert plant.wait(90.0) == 0, plant.output()
    assert "duration reached" in plant.output()


def test_late_joiners_all_meet_under_the_default_profile(tmp_path):
    """8 participants, each started 0.3 s after the last: every one hears every other
    (more than Fast DDS's default initial-peers range of 4 reaches), in 3 rounds."""
    with DomainLease(env={}) as lease:  # a domain of their own: no other participant on it
        env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain))
        results = [
            run_round(env, peers=8, gap_s=0.3, deadline_s=8.0, folder=tmp_path / f"r{k}")
            for k in range(3)
        ]
    for k, result in enumerate(results):
        assert not result.not_ready, f"round {k}: peers {result.not_ready} never started"
        assert not result.misses, f"round {k}: (listener, talker) never heard: {result.misses}"


def test_with_the_default_initial_peers_range_late_joiners_miss_each_other(tmp_path):
    """The check above can fail: with Fast DDS's default range (4) participants 4 and 5 of
    a domain never meet (unicast discovery reaches participant ids 0..3 only)."""
    profile = tmp_path / "range4.xml"
    profile.write_text(isolation.loopback_profile_text(max_participants=4))
    env = dict(os.environ, FASTRTPS_DEFAULT_PROFILES_FILE=str(profile))
    env["FASTDDS_DEFAULT_PROFILES_FILE"] = str(profile)
    with DomainLease(env={}) as lease:  # participant ids 0..5 are these six peers
        env["ROS_DOMAIN_ID"] = str(lease.domain)
        result = run_round(env, peers=6, gap_s=0.3, deadline_s=4.0, folder=tmp_path / "r")
    assert (4, 5) in result.misses and (5, 4) in result.misses, result.misses


def test_default_env_applies_the_profile_unless_the_user_has_one_or_opts_out(tmp_path):
    mine = default_env({"PATH": "/bin"})
    assert mine["FASTRTPS_DEFAULT_PROFILES_FILE"] == str(isolation.loopback_profile_path())
    assert mine["FASTDDS_DEFAULT_PROFILES_FILE"] == mine["FASTRTPS_DEFAULT_PROFILES_FILE"]
    assert mine["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SYSTEM_DEFAULT"
    assert default_env(mine) == mine  # idempotent: a runner started by the harness
    users = str(tmp_path / "users.xml")
    for key in isolation.PROFILE_VARIABLES:
        theirs = default_env({key: users, "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
        assert theirs[key] == users and theirs["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"
        assert default_env({key: users})["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    out = default_env(dict(mine, CHEM_APC_DDS_LOOPBACK="0", ROS_LOCALHOST_ONLY="1"))
    assert not set(isolation.PROFILE_VARIABLES) & set(out)
    assert out["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
    assert "ROS_LOCALHOST_ONLY" not in out
    across = default_env({"CHEM_APC_DDS_LOOPBACK": "0", "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET"})
    assert across["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "SUBNET"  # nodes on other hosts


def test_the_profile_is_loopback_only():
    text = isolation.LOOPBACK_PROFILE
    assert "<useBuiltinTransports>false</useBuiltinTransports>" in text
    assert f"<maxInitialPeersRange>{isolation.MAX_PARTICIPANTS}</maxInitialPeersRange>" in text
    addresses = set(re.findall(r"<address>([^<]+)</address>", text))
    assert addresses == {"127.0.0.1"}
    assert "ulticast" not in text  # no multicast locator: lo carries none


def test_domain_lease_respects_the_callers_domain():
    with DomainLease(env={"ROS_DOMAIN_ID": "42"}) as lease:
        assert lease.domain == 42 and not lease.owned
    with pytest.raises(ConfigError, match="outside 0..101"):
        DomainLease(requested=150, env={}).acquire()
    with pytest.raises(ConfigError, match="must be an integer"):
        DomainLease(env={"ROS_DOMAIN_ID": "x"}).acquire()


def test_a_given_domain_is_locked_and_shared_only_knowingly():
    with DomainLease(env={}) as free:
        domain = free.domain
    code = (
        "import sys, time; from chem_apc.ros.isolation import DomainLease\n"
        f"lease = DomainLease({domain}, env={{}}, share=sys.argv[1] == 'share')\n"
        "print(lease.acquire(), flush=True); time.sleep(30)\n"
    )
    for how in ("own", "share"):
        other = subprocess.Popen(
            [sys.executable, "-c", code, how],
            stdout=subprocess.PIPE,
            text=True,
            env=dict(os.environ),
        )
        try:
            assert int(other.stdout.readline()) == domain
            with pytest.raises(ConfigError, match=f"ROS domain {domain} is held by another"):
                DomainLease(env={"ROS_DOMAIN_ID": str(domain)}).acquire()  # inherited ID
            shared = DomainLease(domain, env={}, share=True)
            if how == "own":
                with pytest.raises(ConfigError, match="is owned by another chem_apc run"):
                    shared.acquire()
            else:
                assert shared.acquire() == domain  # two sharing runs: both hold it
                shared.release()
        finally:
            other.kill()
            other.wait()
    with DomainLease(env={"ROS_DOMAIN_ID": str(domain)}) as mine:  # free again
        assert mine.domain == domain and mine.inherited is None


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


def test_two_concurrent_runs_get_different_domains_and_stay_on_the_loopback(tmp_path):
    """Two runner processes started at once without a domain: each leases its own; every
    process of both runs (runners with their recorders, nodes) binds DDS to 127.0.0.1."""
    path = write_yaml(tmp_path / "short.yaml", LOOP.replace("duration: 30.0", "duration: 10.0"))
    env = {k: v for k, v in os.environ.items() if k != "ROS_DOMAIN_ID"}
    runs = [
        subprocess.Popen(
            [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(path)]
            + ["--out", str(tmp_path / f"run{i}"), "--no-report"],  # records: a participant
            cwd=REPO,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        for i in range(2)
    ]
    sockets: dict[int, list[tuple[str, int]]] = {}
    while any(run.poll() is None for run in runs):  # sample while the runs live
        for pid in processes_with(str(path)):
            try:
                sockets[pid] = sorted(set(sockets.get(pid, [])) | set(udp_sockets_of(pid)))
            except OSError:
                pass  # it just exited
        time.sleep(0.2)
    outputs = [run.communicate(timeout=240)[0] for run in runs]
    for run, out in zip(runs, outputs):
        assert run.returncode == 0, out
    domains = [int(re.search(r"ROS_DOMAIN_ID=(\d+)", out).group(1)) for out in outputs]
    assert domains[0] != domains[1], outputs
    assert all(1 <= d <= 101 for d in domains)
    with_sockets = [pid for pid, s in sockets.items() if s]
    assert len(with_sockets) >= 6, sockets  # 2 x (runner, mpc_node, plant_sim_node)
    elsewhere = {pid: _off_loopback(s) for pid, s in sockets.items() if _off_loopback(s)}
    assert not elsewhere, f"sockets off the loopback: {elsewhere}"


def test_a_state_folder_others_may_write_to_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("XDG_RUNTIME_DIR", str(tmp_path))
    folder = tmp_path / f"chem_apc-{os.getuid()}"
    folder.mkdir()
    folder.chmod(0o777)  # another user could swap the profile Fast DDS reads
    with pytest.raises(ConfigError, match="no one else may write"):
        isolation.loopback_profile_path()
    folder.chmod(0o700)
    assert isolation.loopback_profile_path().read_text() == isolation.LOOPBACK_PROFILE
