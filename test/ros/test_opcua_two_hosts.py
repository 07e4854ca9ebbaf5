"""Two hosts: network namespaces joined by a veth pair (multicast off), the virtual DCS
and the gateway on one, mpc_node on the other, DDS between them by static peers
(chem_apc.ros.dds_profiles). Message latency across the link (ping-pong); the link cut:
the DCS sheds after exactly its watchdog, counted in its scans; the link back: the APC
returns only after the configured good cycles, bumplessly; every socket of each
namespace on 127.0.0.1 or that namespace's veth address. Needs root (as CI has)."""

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

        hosts["start"], hosts["tmp"] = start, tmp
        try:
            yield hosts
        finally:
            for proc in procs:
                if proc.poll() is None:
                    proc.kill()
                    proc.wait()


def test_message_latency_across_the_link(hosts):
    echo = hosts["start"]("dcs", [sys.executable, "-m", "chem_apc.ros.pingpong", "echo"], "e.log")
    ping = subprocess.run(
        ["ip", "netns", "exec", hosts["apc"]["ns"], sys.executable, "-m",
         "chem_apc.ros.pingpong", "ping", "--count", "200"],
        env=hosts["apc"]["env"], capture_output=True, text=True, timeout=120, cwd=REPO,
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


def test_link_cut_sheds_in_scans_and_the_apc_returns_as_configured(hosts):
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
