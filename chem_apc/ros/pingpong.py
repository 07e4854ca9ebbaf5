"""Raw rclpy request/answer ping-pong between two processes: the floor of a lockstep step.

A lockstep closed loop over ROS costs at least one round trip per step (the plant's
measurement out, the controller's move back). This measures that round trip with nothing
else in it: the same message type and QoS as ``measurements``/``mv``, two processes, one
executor each (``CHEM_APC_EXECUTOR``, :mod:`chem_apc.ros.executors`)::

    python -m chem_apc.ros.pingpong echo                  # answers each ping (until SIGINT)
    python -m chem_apc.ros.pingpong ping --count 300      # prints the round trips as JSON

``ping`` waits until the echo is matched both ways, sends a message, spins until its
answer is back, and repeats; it prints ``{"rtt_s": [...]}`` (warm-up round trips left out).
"""

from __future__ import annotations

import argparse
import json
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.executors import make_executor
from chem_apc.ros.messages import named_array

PING, PONG = "pingpong/ping", "pingpong/pong"
MATCH_TIMEOUT_S = 30.0
ANSWER_TIMEOUT_S = 5.0
SPIN_S = 0.5


def echo() -> int:
    rclpy.init()
    node = rclpy.create_node("pingpong_echo")
    pub = node.create_publisher(Float64MultiArray, PONG, qos.MOVES)
    node.create_subscription(Float64MultiArray, PING, pub.publish, qos.MEASUREMENTS)
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok():  # spin_once, as run_node spins the nodes
            executor.spin_once(timeout_sec=SPIN_S)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def ping(count: int, warmup: int) -> int:
    rclpy.init()
    node = rclpy.create_node("pingpong_ping")
    answers: list[float] = []
    pub = node.create_publisher(Float64MultiArray, PING, qos.MEASUREMENTS)
    sub = node.create_subscription(
        Float64MultiArray, PONG, lambda msg: answers.append(msg.data[0]), qos.MOVES
    )
    executor = make_executor()
    executor.add_node(node)
    try:
        deadline = time.monotonic() + MATCH_TIMEOUT_S
        while pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1:
            executor.spin_once(timeout_sec=0.05)
            if time.monotonic() > deadline:
                print("[FATAL] the echo did not match within 30 s", file=sys.stderr)
                return 1
        rtt = []
        for k in range(count + warmup):
            answers.clear()
            start = time.perf_counter()
            pub.publish(named_array(["C", "T"], [float(k), 350.0]))
            while not answers and time.perf_counter() - start < ANSWER_TIMEOUT_S:
                executor.spin_once(timeout_sec=SPIN_S)
            if not answers:
                print(f"[FATAL] no answer to ping {k} within 5 s", file=sys.stderr)
                return 1
            if k >= warmup:
                rtt.append(time.perf_counter() - start)
        print(json.dumps({"rtt_s": rtt}), flush=True)
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("role", choices=("echo", "ping"))
    parser.add_argument("--count", type=int, default=300)
    parser.add_argument("--warmup", type=int, default=20)
    args = parser.parse_args(argv)
    return echo() if args.role == "echo" else ping(args.count, args.warmup)


if __name__ == "__main__":
    sys.exit(main())
