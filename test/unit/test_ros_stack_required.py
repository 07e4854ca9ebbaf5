"""CI fails, never skips, when the ROS stack or a required solver cannot be imported.

These imports are the ones the nodes, the recorder and the controllers need; each is a
plain import, so a broken environment is a test failure. A scan of the test tree keeps
anyone from bringing skips on missing dependencies back, and at run time
``test/skip_guard.py`` (loaded by ``test/conftest.py``) fails any test that skips anyway
(a skip raised by a dependency, say).
"""

from __future__ import annotations

import importlib
import os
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


SKIPPING_TEST = """
import pytest

def test_skips():
    pytest.skip("a dependency is missing")

def test_skips_on_import():
    pytest.importorskip("a_module_that_is_not_installed")
"""


@pytest.mark.parametrize("guarded", [False, True])
def test_a_skip_fails_the_run_under_the_guard(tmp_path, guarded):
    """The suite's guard (test/skip_guard.py, loaded by test/conftest.py) turns every skip
    into a failure; without it the same file would pass with two skips."""
    (tmp_path / "test_skipping.py").write_text(SKIPPING_TEST)
    cmd = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "test_skipping.py"]
    if guarded:
        cmd[3:3] = ["-p", "skip_guard"]
    path = os.pathsep.join([str(TEST_ROOT), os.environ.get("PYTHONPATH", "")])
    env = {**os.environ, "PYTHONPATH": path}
    proc = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=120)
    if guarded:
        assert proc.returncode == 1, proc.stdout
        assert "2 failed" in proc.stdout and "tests must not skip" in proc.stdout, proc.stdout
    else:
        assert proc.returncode == 0 and "2 skipped" in proc.stdout, proc.stdout
