"""CI fails, never skips, when the ROS stack or a required solver cannot be imported.

These imports are the ones the nodes, the recorder and the controllers need; each is a
plain import, so a broken environment is a test failure. A scan of the test tree keeps
anyone from bringing skips on missing dependencies back.
"""

from __future__ import annotations

import importlib
import re
import subprocess
import sys
from pathlib import Path

import pytest

TEST_ROOT = Path(__file__).resolve().parents[1]
REQUIRED = (
    "rclpy",
    "rclpy.executors",
    "std_msgs.msg",
    "diagnostic_msgs.msg",
    "rosgraph_msgs.msg",
    "builtin_interfaces.msg",
    "ament_index_python.packages",
    "osqp",
    "daqp",
    "casadi",
    "rosbags.rosbag2",
    "mcap_ros2.decoder",
)
SKIP_PATTERNS = re.compile(r"importorskip|pytest\.skip\(|mark\.skip|skipif")


@pytest.mark.parametrize("module", REQUIRED)
def test_required_module_imports(module):
    importlib.import_module(module)


def test_rclpy_initialises_and_makes_a_node():
    import rclpy
    from rclpy.context import Context
    from rclpy.node import Node

    context = Context()
    rclpy.init(args=[], context=context)
    try:
        node = Node("stack_check", context=context)
        assert node.get_fully_qualified_name() == "/stack_check"
        node.destroy_node()
    finally:
        rclpy.try_shutdown(context=context)


def test_required_solvers_are_present():
    import casadi
    import osqp

    assert casadi.has_nlpsol("ipopt"), "CasADi lacks IPOPT: the nonlinear MPC cannot run"
    assert casadi.has_conic("qrqp"), "CasADi lacks qrqp: the NMPC's SQP target cannot run"
    assert hasattr(osqp, "OSQP")


def test_a_missing_rclpy_fails_the_ros_harness(tmp_path):
    """With rclpy hidden, importing the ROS test harness raises (it does not skip)."""
    blocker = tmp_path / "rclpy"
    blocker.mkdir()
    (blocker / "__init__.py").write_text("raise ImportError('rclpy hidden by the test')\n")
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); sys.path.insert(0, sys.argv[2]); "
        "import rosharness"
    )
    proc = subprocess.run(
        [sys.executable, "-c", code, str(TEST_ROOT / "ros"), str(tmp_path)],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode != 0
    assert "ImportError" in proc.stderr and "Skipped" not in proc.stderr


def test_no_test_skips_on_missing_dependencies():
    offenders = [
        f"{path.relative_to(TEST_ROOT)}:{n}: {line.strip()}"
        for path in sorted(TEST_ROOT.rglob("*.py"))
        if path.name != Path(__file__).name
        for n, line in enumerate(path.read_text().splitlines(), 1)
        if SKIP_PATTERNS.search(line)
    ]
    assert not offenders, "tests must fail, not skip:\n" + "\n".join(offenders)
