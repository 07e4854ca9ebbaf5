"""Two hosts: network namespaces joined by a veth pair (multicast off), the virtual DCS
and the gateway on one, mpc_node (and rto_node) on the other, DDS between them by static
peers (chem_apc.ros.dds_profiles). Message latency across the link (ping-pong); the link
cut: the DCS sheds after exactly its watchdog, counted in its scans; the link back: the
APC returns only after the configured good cycles, bumplessly; the RTO hierarchy across
the link ends the DCS's plant at its own optimum; every socket of each namespace on
127.0.0.1 or that namespace's veth address. Needs root (as CI has)."""

from __future__ import annotations

import json
import os
import socket
import struct
import subprocess
import sys
import time

import numpy as np
import pytest
import yaml
from cstr_rto_plant import plant_optimum, plant_profit
from rosharness import CONFIG, REPO, executable, write_yaml

from benchmarks.two_namespaces import two_hosts

pytestmark = pytest.mark.ros

WATCHDOG_SCANS = 30
REENGAGE_AFTER = 4
RATE_F = 0.02
PORT = 48420
GATEWAY = f"""
/cstr/opcua_gateway_node:
  ros__parameters:
    model: nonlinear_cstr
    tag_map: {CONFIG / "tagmap_cstr.yaml"}
    endpoint: opc.tcp://127.0.0.1:{PORT}/chem_apc/dcs
    allow_insecure_connection: true   # security is tested in test_opcua_security.py
    reengage: auto
    reengage_after_good_cycles: {REENGAGE_AFTER}
    mv_rate: [{RATE_F}, 500.0]
    use_sim_time: true
"""


@pytest.fixture(scope="module")
def hosts(tmp_path_factory):
    if os.geteuid() != 0:
        pytest.fail("the two-host test needs root (ip netns); CI runs as root")
    tmp = tmp_path_factory.mktemp("hosts")
    procs: list[subprocess.Popen] = []
    with two_hosts(tmp, dict(os.environ)) as hosts:

        def start(host: str, cmd: list[str], log: str) -> subprocess.Popen:
            h = hosts[host]
            proc = subprocess.Popen(
                [*h["prefix"], *cmd],
                stdout=(tmp / log).open("w"),
                stderr=subprocess.STDOUT,
                env=h["env"],
                cwd=REPO,
            )
            procs.append(proc)
            return proc

        def stop_all() -> None:
            while procs:
                proc = procs.pop()
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()

        hosts["start"], hosts["stop_all"], hosts["tmp"] = start, stop_all, tmp
        try:
            yield hosts
        finally:
            stop_all()


@pytest.fixture
def net(hosts):
    """The two hosts, with every process a test started there killed after it (the tests
    share the namespace /cstr: one test's gateway must not feed the next one's MPC)."""
    yield hosts
    hosts["stop_all"]()


def test_message_latency_across_the_link(net):
    echo = net["start"]("dcs", [sys.executable, "-m", "chem_apc.ros.pingpong", "echo"], "e.log")
    ping = subprocess.run(
        ["ip", "netns", "exec", net["apc"]["ns"], sys.executable, "-m",
         "chem_apc.ros.pingpong", "ping", "--count", "200"],
        env=net["apc"]["env"], capture_output=True, text=True, timeout=120, cwd=REPO,
    )  # fmt: skip
    echo.kill()
    assert ping.returncode == 0, ping.stderr[-2000:]
    rtt = np.array(json.loads(ping.stdout.strip().splitlines()[-1])["rtt_s"]) * 1e3
    assert len(rtt) >= 150
    print(f"round trip across the veth [ms]: p50 {np.median(rtt):.3f}, p99 "
          f"{np.percentile(rtt, 99):.3f}, n {len(rtt)}")  # fmt: skip


def _sockets(ns: str) -> set[str]:
    """Local IPv4 addresses of every UDP and TCP socket in the namespace."""
    found = set()
    for table in ("udp", "tcp"):
        text = subprocess.run(
            ["ip", "netns", "exec", ns, "cat", f"/proc/net/{table}"],
            capture_output=True, text=True, check=True,
        ).stdout  # fmt: skip
        for line in text.splitlines()[1:]:
            local = line.split()[1].split(":")[0]
            found.add(socket.inet_ntoa(struct.pack("<I", int(local, 16))))
    return found


def test_link_cut_sheds_in_scans_and_the_apc_returns_as_configured(net):
    hosts = net
    start, tmp = hosts["start"], hosts["tmp"]
    gw_yaml = write_yaml(tmp / "gateway.yaml", GATEWAY)
    ros = ["--ros-args", "-r", "__ns:=/cstr", "--params-file"]
    start("apc", [str(executable("mpc_node")), *ros, str(CONFIG / "cstr_opcua.yaml")], "mpc.log")
    start("dcs", [str(executable("opcua_gateway_node")), *ros, str(gw_yaml)], "gateway.log")
    time.sleep(5.0)  # the nodes' start-up; the unstable reactor starts with the DCS
    endpoint = f"opc.tcp://127.0.0.1:{PORT}/chem_apc/dcs"
    dcs_cmd = [sys.executable, "-m", "chem_apc.plant_io.virtual_dcs", "--config",
               str(CONFIG / "virtual_dcs_cstr.yaml"), "--endpoint", endpoint,
               "--real-time-factor", "60", "--scan-s", "2", "--watchdog-scans",
               str(WATCHDOG_SCANS), "--allow-insecure-connection"]  # fmt: skip
    start("dcs", dcs_cmd, "dcs.log")
    probe = subprocess.run(
        ["ip", "netns", "exec", hosts["dcs"]["ns"], sys.executable,
         str(REPO / "test" / "ros" / "two_host_probe.py"), endpoint, hosts["dcs"]["veth"]],
        env=hosts["dcs"]["env"], capture_output=True, text=True, timeout=240, cwd=REPO,
    )  # fmt: skip
    logs = {n: (tmp / n).read_text()[-1500:] for n in ("gateway.log", "mpc.log", "dcs.log")}
    assert probe.returncode == 0, (probe.stdout[-2000:], probe.stderr[-2000:], logs)
    seen = json.loads(probe.stdout.strip().splitlines()[-1])
    assert "error" not in seen, (seen, logs)
    assert seen["shed_count"] == 1 and seen["shed_after_scans"] == WATCHDOG_SCANS, seen
    assert "heartbeat lost" in seen["reason"] and seen["modes_after_shed"] == [1, 1]
    assert seen["heartbeats_before_on"] >= REENGAGE_AFTER, json.dumps(seen)
    sp, first = seen["first_write"]
    assert abs(first - sp) <= RATE_F * (1 + 1e-9), seen
    for name in ("dcs", "apc"):
        local = _sockets(hosts[name]["ns"])
        assert local and local <= {"127.0.0.1", hosts[name]["addr"]}, (name, local)


RTO_PORT = PORT + 1
RTO_EXECUTIONS = 3  # the first on the model as written, then two adapted ones
RTO_AFTER = 20  # control intervals after the last counted execution


def _rto_apc_yaml(tmp) -> str:
    """config/cstr_rto_opcua.yaml for the test: its endpoint, no encryption, the APC back
    on by itself, a tag map sampled fast enough for the DCS's scaled time."""
    tagmap = yaml.safe_load((CONFIG / "tagmap_cstr_rto.yaml").read_text())
    tagmap["sampling_interval_ms"] = 10  # 1 simulated minute at the factor below
    doc = yaml.safe_load((CONFIG / "cstr_rto_opcua.yaml").read_text())
    doc["/cstr/opcua_gateway_node"]["ros__parameters"].update(
        tag_map=str(write_yaml(tmp / "tagmap_cstr_rto.yaml", yaml.safe_dump(tagmap))),
        endpoint=f"opc.tcp://127.0.0.1:{RTO_PORT}/chem_apc/dcs",
        allow_insecure_connection=True,
        reengage="auto",
        reengage_after_good_cycles=3,
    )
    return str(write_yaml(tmp / "cstr_rto_opcua.yaml", yaml.safe_dump(doc)))


def test_rto_and_mpc_on_the_apc_host_drive_the_dcs_plant_to_its_optimum(net):
    """config/cstr_rto_opcua.yaml across the link: rto_node and mpc_node on the APC host,
    the gateway and the virtual DCS (its kinetics off the model's) on the other. The RTO,
    free-running on the gateway's measurements, adapts at its steady states and the DCS's
    plant ends at its own optimum, found here independently (cstr_rto_plant)."""
    f_star, p_star = plant_optimum()
    hosts = net
    start, tmp = hosts["start"], hosts["tmp"]
    path = _rto_apc_yaml(tmp)
    ros = ["--ros-args", "-r", "__ns:=/cstr", "--params-file", path]
    start("apc", [str(executable("rto_node")), *ros], "rto.log")
    start("apc", [str(executable("mpc_node")), *ros], "rto_mpc.log")
    start("dcs", [str(executable("opcua_gateway_node")), *ros], "rto_gateway.log")
    dcs_cmd = [sys.executable, "-m", "chem_apc.plant_io.virtual_dcs", "--config",
               str(CONFIG / "virtual_dcs_cstr_rto.yaml"), "--endpoint",
               f"opc.tcp://127.0.0.1:{RTO_PORT}/chem_apc/dcs", "--real-time-factor", "6000",
               "--scan-s", "60", "--watchdog-scans", "90",
               "--allow-insecure-connection"]  # fmt: skip
    start("dcs", dcs_cmd, "rto_dcs.log")
    probe = subprocess.run(
        ["ip", "netns", "exec", hosts["apc"]["ns"], sys.executable,
         str(REPO / "test" / "ros" / "rto_host_probe.py"), str(RTO_EXECUTIONS),
         str(RTO_AFTER), "150"],
        env=hosts["apc"]["env"], capture_output=True, text=True, timeout=240, cwd=REPO,
    )  # fmt: skip
    logs = {
        n: (tmp / n).read_text()[-1500:]
        for n in ("rto.log", "rto_mpc.log", "rto_gateway.log", "rto_dcs.log")
    }
    assert probe.returncode == 0, (probe.stdout[-2000:], probe.stderr[-2000:], logs)
    seen = json.loads(probe.stdout.strip().splitlines()[-1])
    assert seen["done"], ({k: seen[k] for k in ("economics", "intervals")}, logs)
    econ = seen["economics"]
    assert all(e["status"] == 0.0 and e["steady"] == 1.0 for e in econ), econ
    target = seen["targets"][-1]
    assert target["T"] == pytest.approx(380.0, abs=1e-6), target
    assert target["F"] == pytest.approx(f_star, rel=0.01), (target, f_star)
    assert econ[-1]["profit"] == pytest.approx(p_star, rel=0.03), (econ[-1], p_star)
    # the plant (the DCS's loops' PVs and its analysers) at the end: within 1 % of its own
    # optimum profit, and feasible
    T_end, F_end = np.mean([[m["T"], m["F"]] for m in seen["mv_applied"]], axis=0)
    profit_end, conversion_end = plant_profit(T_end, F_end)
    assert (p_star - profit_end) / p_star < 0.01, (T_end, F_end, profit_end, p_star)
    measured = np.mean([m["conversion"] for m in seen["measurements"]])
    assert measured >= 0.85 - 0.002 and conversion_end >= 0.85 - 0.002, (measured, conversion_end)
    print(f"RTO across the link: {len(econ)} executions, F {F_end:.4f} m3/h at {T_end:.2f} K "
          f"(plant optimum {f_star:.4f}), profit {profit_end:.1f} $/h ({p_star:.1f})")  # fmt: skip
