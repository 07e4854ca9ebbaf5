"""node_main.shutting_down: an executor error counts as a clean shutdown only when rclpy's
context is (being) shut down, as a signal does it, from another thread, a moment after
the error; each case in a process of its own (it shuts the default context down)."""

from __future__ import annotations

import subprocess
import sys

import pytest
from rosharness import REPO

pytestmark = pytest.mark.ros

SCRIPT = """
import sys, threading, time
import rclpy
from chem_apc.ros.node_main import shutting_down
rclpy.init()
delay = float(sys.argv[1])
if delay >= 0:  # the context shut down from another thread, as rclpy's signal thread does
    threading.Timer(delay, rclpy.shutdown).start()
start = time.monotonic()
print(shutting_down(grace_s=float(sys.argv[2])), round(time.monotonic() - start, 2))
"""


def _run(delay: float, grace: float) -> tuple[bool, float]:
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT, str(delay), str(grace)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
        check=True,
    ).stdout.split()
    return out[0] == "True", float(out[1])


def test_a_shutdown_that_lands_within_the_grace_counts():
    verdict, _ = _run(delay=0.2, grace=30.0)
    assert verdict


def test_a_live_context_is_an_error_after_the_grace():
    verdict, waited = _run(delay=-1, grace=0.3)
    assert not verdict and waited >= 0.3
