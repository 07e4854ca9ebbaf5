"""The controller host's probe in the two-namespace RTO test (run inside that namespace):
records the RTO's economics and targets and the plant's measurements and applied inputs as
the gateway publishes them across the link, until the RTO has executed ``EXECUTIONS`` times
and ``AFTER`` more control intervals have passed; prints what it saw as one JSON line.

    python rto_host_probe.py EXECUTIONS AFTER TIMEOUT_S
"""

from __future__ import annotations

import json
import sys
import time

import rclpy
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import names_of


def main() -> int:
    executions, after, timeout_s = int(sys.argv[1]), int(sys.argv[2]), float(sys.argv[3])
    rclpy.init()
    node = rclpy.create_node("rto_host_probe")
    seen: dict[str, list[dict[str, float]]] = {
        "economics": [], "targets": [], "measurements": [], "mv_applied": []
    }  # fmt: skip
    latched = qos.for_recording(qos.SETPOINTS)  # transient local, a deep reader history
    topics = {
        "economics": ("/cstr/rto/economics", latched),
        "targets": ("/cstr/targets/rto", latched),
        "measurements": ("/cstr/measurements", qos.MEASUREMENTS),
        "mv_applied": ("/cstr/mv_applied", qos.MOVES),
    }
    for key, (topic, profile) in topics.items():

        def keep(msg, key=key):
            seen[key].append(dict(zip(names_of(msg), msg.data)))

        node.create_subscription(Float64MultiArray, topic, keep, profile)

    def executed() -> float:
        return max((e["executions"] for e in seen["economics"]), default=0.0)

    deadline = time.monotonic() + timeout_s
    mark = None
    while time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.05)
        if mark is None and executed() >= executions:
            mark = len(seen["mv_applied"])
        if mark is not None and len(seen["mv_applied"]) >= mark + after:
            break
    out = {
        "done": mark is not None and len(seen["mv_applied"]) >= mark + after,
        "economics": seen["economics"],
        "targets": seen["targets"][-1:],
        "measurements": seen["measurements"][-10:],
        "mv_applied": seen["mv_applied"][-10:],
        "intervals": len(seen["mv_applied"]),
    }
    print(json.dumps(out), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
