"""The DCS host's probe in the two-namespace test (run inside that namespace): waits for
the loop, cuts the veth link, reads the DCS's shed, restores the link, and prints what
it saw as one JSON line (the test asserts on it).

    python two_host_probe.py ENDPOINT VETH RATE_F
"""

from __future__ import annotations

import asyncio
import json
import subprocess
import sys
import time

import rclpy
from asyncua import Client
from diagnostic_msgs.msg import DiagnosticArray

from chem_apc.ros import qos


def main() -> int:
    endpoint, veth = sys.argv[1], sys.argv[2]
    rclpy.init()
    node = rclpy.create_node("two_host_probe")
    statuses: list[dict] = []

    def on_diag(msg):
        for s in msg.status:
            if s.name.endswith(": gateway"):
                statuses.append({kv.key: kv.value for kv in s.values})

    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, qos.DIAGNOSTICS)
    loop = asyncio.new_event_loop()
    deadline = time.monotonic() + 60.0
    while True:  # the DCS starts with this probe
        client = Client(endpoint, timeout=5)
        try:
            loop.run_until_complete(client.connect())
            break
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)

    def read(tag):
        return loop.run_until_complete(client.get_node(f"ns=2;s={tag}").read_value())

    def spin_until(pred, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
            if pred():
                return True
        return False

    def engaged(start):
        return any(
            s["apc_status"] == "on" and s["written"].startswith("F:") for s in statuses[start:]
        )

    out: dict = {}
    if not spin_until(lambda: engaged(0), 150.0):
        print(json.dumps({"error": "loop never engaged", "last": statuses[-3:]}), flush=True)
        return 1
    sheds = read("APC.SHED_COUNT")
    subprocess.run(["ip", "link", "set", veth, "down"], check=True)
    deadline = time.monotonic() + 30.0
    while read("APC.SHED_COUNT") == sheds and time.monotonic() < deadline:
        time.sleep(0.05)
    out["shed_count"] = read("APC.SHED_COUNT") - sheds
    out["shed_after_scans"] = read("APC.SHED_AFTER_SCANS")
    out["reason"] = read("APC.REASON")
    out["modes_after_shed"] = [read("FIC101.MODE"), read("QIC101.MODE")]
    time.sleep(1.0)
    beat = read("APC.HEARTBEAT")
    subprocess.run(["ip", "link", "set", veth, "up", "multicast", "off"], check=True)
    start = len(statuses)
    beats = []  # the heartbeats the DCS receives from the link's return to APC on
    deadline = time.monotonic() + 60.0
    while read("APC.STATUS") != 1 and time.monotonic() < deadline:
        value = read("APC.HEARTBEAT")
        if value != beat and value not in beats:
            beats.append(value)
        time.sleep(0.02)
    value = read("APC.HEARTBEAT")  # the one that came with the request, granted at once
    if value != beat and value not in beats:
        beats.append(value)
    out["heartbeats_before_on"] = len(beats)  # the request goes with the N-th good one
    if not spin_until(lambda: engaged(start), 60.0):
        out["error"] = "no return after the link came back"
    after = statuses[start:]
    first = next((s for s in after if s["written"].startswith("F:")), None)
    if first is not None:
        start_sp, _, value = first["written"].split()[0][2:].partition("->")
        out["first_write"] = [float(start_sp), float(value)]
    print(json.dumps(out), flush=True)
    loop.run_until_complete(client.disconnect())
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
