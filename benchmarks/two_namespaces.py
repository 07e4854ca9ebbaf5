"""Two "hosts" on one machine: network namespaces joined by a veth pair with multicast
off, DDS between them by static peers
(:func:`chem_apc.ros.dds_profiles.static_peers_profile_text`); used by
``benchmarks/bench_gateway.py --two-namespaces`` and ``test/ros/test_opcua_two_hosts.py``.
Needs root (``ip netns``)."""

from __future__ import annotations

import contextlib
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path

from chem_apc.ros.dds_profiles import static_peers_profile_text


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, text=True)


@contextlib.contextmanager
def two_hosts(tmp: Path, env: dict) -> Iterator[dict[str, dict]]:
    """``{"dcs": {...}, "apc": {...}}``, each with ``ns``, ``addr``, ``env`` (its Fast DDS
    profile) and ``prefix`` (the command prefix that runs in it); removed on exit."""
    if os.geteuid() != 0:
        raise PermissionError("two network namespaces need root (ip netns)")
    tag = f"{os.getpid() % 100000}"
    net = f"10.78.{os.getpid() % 250}"
    hosts = {
        "dcs": {"ns": f"bgd{tag}", "veth": f"bvd{tag}", "addr": f"{net}.1"},
        "apc": {"ns": f"bga{tag}", "veth": f"bva{tag}", "addr": f"{net}.2"},
    }
    namespaces = [h["ns"] for h in hosts.values()]
    try:
        for ns in namespaces:
            _ip("netns", "add", ns)
        _ip("link", "add", hosts["dcs"]["veth"], "type", "veth", "peer", hosts["apc"]["veth"])
        for name, h in hosts.items():
            other = hosts["apc" if name == "dcs" else "dcs"]
            _ip("link", "set", h["veth"], "netns", h["ns"])
            _ip("-n", h["ns"], "addr", "add", f"{h['addr']}/24", "dev", h["veth"])
            _ip("-n", h["ns"], "link", "set", h["veth"], "up", "multicast", "off")
            _ip("-n", h["ns"], "link", "set", "lo", "up")
            profile = tmp / f"{name}.xml"
            profile.write_text(static_peers_profile_text(h["addr"], [other["addr"]]))
            h["env"] = {
                **{k: v for k, v in env.items() if k != "CHEM_APC_DDS_LOOPBACK"},
                "FASTRTPS_DEFAULT_PROFILES_FILE": str(profile),
                "ROS_AUTOMATIC_DISCOVERY_RANGE": "SUBNET",
            }
            h["prefix"] = ["ip", "netns", "exec", h["ns"]]
        yield hosts
    finally:
        for ns in namespaces:  # the caller may have added entries of its own to ``hosts``
            subprocess.run(["ip", "netns", "del", ns], capture_output=True)
