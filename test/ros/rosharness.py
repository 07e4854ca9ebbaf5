"""Harness for multi-process ROS tests: installed executables in their own processes, a
probe node in the test process, and a ROS domain of this test run's own."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"

from chem_apc.ros.isolation import DomainLease, default_env  # noqa: E402 - no rclpy in it

# One domain for this pytest run, fixed before rclpy initialises: the caller's
# ROS_DOMAIN_ID, else one in 1..101 that no other chem_apc run on the host holds (locked
# until this process ends); DDS on the loopback, as the scenario runner does (the user's
# own Fast DDS profile wins; CHEM_APC_DDS_LOOPBACK=0 for discovery range LOCALHOST:
# chem_apc.ros.isolation.default_env).
DOMAIN_LEASE = DomainLease()
os.environ["ROS_DOMAIN_ID"] = str(DOMAIN_LEASE.acquire())
_ENV = default_env()
for _key in set(os.environ) - set(_ENV):  # what default_env removed (e.g. a profile file)
    del os.environ[_key]
os.environ.update(_ENV)

# A plain import: without rclpy the ROS tests must fail, never be skipped (CI stays red).
import rclpy  # noqa: E402


def executable(name: str) -> Path:
    """The installed node executable, found through ament_index as ``ros2 run`` does."""
    from ament_index_python.packages import get_package_prefix

    exe = Path(get_package_prefix("chem_apc")) / "lib" / "chem_apc" / name
    if not exe.is_file():
        pytest.fail(f"{exe} missing: run scripts/setup.sh (colcon build) first")
    return exe


class NodeProc:
    """A node in its own process; its output is kept for assertions."""

    def __init__(
        self,
        name: str,
        params: Path | None,
        namespace: str = "/cstr",
        extra: list[str] = (),
        log_dir: Path | None = None,
        env: dict[str, str] | None = None,
    ) -> None:
        cmd = [str(executable(name)), "--ros-args", "-r", f"__ns:={namespace}"]
        if params is not None:
            cmd += ["--params-file", str(params)]
        cmd += list(extra)
        self.log = (log_dir or Path("/tmp")) / f"{name}-{time.monotonic_ns()}.log"
        self._fh = self.log.open("w")
        self.proc = subprocess.Popen(
            cmd,
            stdout=self._fh,
            stderr=subprocess.STDOUT,
            stdin=subprocess.DEVNULL,
            env=dict(os.environ if env is None else env),
        )

    def output(self) -> str:
        self._fh.flush()
        return self.log.read_text()

    def wait(self, timeout: float = 60.0) -> int:
        try:
            return self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
            pytest.fail(f"process did not exit within {timeout} s:\n{self.output()}")

    def signal(self, sig: int = signal.SIGINT, timeout: float = 20.0) -> int:
        self.proc.send_signal(sig)
        return self.wait(timeout)

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()
        self._fh.close()


@pytest.fixture
def launch(tmp_path):
    """Start nodes; every one still running at the end of the test is killed."""
    started: list[NodeProc] = []

    def _launch(name: str, params: Path | None = None, **kwargs) -> NodeProc:
        proc = NodeProc(name, params, log_dir=tmp_path, **kwargs)
        started.append(proc)
        return proc

    yield _launch
    for proc in started:
        proc.close()


class Probe:
    """An rclpy node in the test process that subscribes, publishes and calls services."""

    def __init__(self) -> None:
        from rclpy.node import Node

        self.node = Node(f"probe_{os.getpid()}_{time.monotonic_ns()}")
        self.received: dict[str, list] = {}

    def subscribe(self, msgtype, topic: str, qos) -> list:
        box = self.received.setdefault(topic, [])
        self.node.create_subscription(msgtype, topic, box.append, qos)
        return box

    def subscribe_status(self, *nodes: str) -> list:
        """Every status of ``nodes`` (full names, '/cstr/mpc_node'), from each node's own
        ``<node>/status`` topic, in one list of DiagnosticArray messages (/diagnostics has
        a node's status at a bounded rate only)."""
        from diagnostic_msgs.msg import DiagnosticArray

        from chem_apc.ros import qos

        box: list = []
        for fqn in nodes:
            self.node.create_subscription(
                DiagnosticArray, f"{fqn}/status", box.append, qos.MEASUREMENTS
            )
        return box

    def spin_until(self, predicate: Callable[[], bool], timeout: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            rclpy.spin_once(self.node, timeout_sec=0.05)
            if predicate():
                return True
        return False

    def spin_for(self, seconds: float) -> None:
        self.spin_until(lambda: False, seconds)

    def call(self, future, timeout: float = 20.0):
        if not self.spin_until(future.done, timeout):
            pytest.fail("service call timed out")
        return future.result()


@pytest.fixture
def probe():
    rclpy.init(args=[])
    p = Probe()
    yield p
    p.node.destroy_node()
    rclpy.try_shutdown()


COLUMN_MPC_YAML = """
/column/mpc_node:
  ros__parameters:
    model: distillation_column
    controller: linear
    prediction_horizon: 10
    control_horizon: 5
    setpoints: [0.0, 0.0]
"""
"""A linear MPC of the distillation column in /column: the lifecycle and service tests'."""


def write_yaml(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def diagnostics_text(msgs, name_part: str) -> list[str]:
    """Messages of the DiagnosticStatus entries whose name contains ``name_part``."""
    return [s.message for m in msgs for s in m.status if name_part in s.name]


def diag_values(status) -> dict[str, str]:
    return {kv.key: kv.value for kv in status.values}


def get_parameter(probe: Probe, node: str, name: str):
    """A double or double-array parameter of ``node``, read over its GetParameters service."""
    from rcl_interfaces.msg import ParameterType
    from rcl_interfaces.srv import GetParameters

    client = probe.node.create_client(GetParameters, f"{node}/get_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    value = probe.call(client.call_async(GetParameters.Request(names=[name]))).values[0]
    probe.node.destroy_client(client)
    if value.type == ParameterType.PARAMETER_DOUBLE_ARRAY:
        return list(value.double_array_value)
    return value.double_value


def run_scenario(scenario: Path, out: Path, *args: str, timeout: float = 300.0):
    """``python -m chem_apc.ros.scenario_runner`` on this test run's ROS domain; the
    completed process (stdout, stderr, returncode)."""
    cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(scenario)]
    cmd += ["--out", str(out), "--domain", os.environ["ROS_DOMAIN_ID"], *args]
    return subprocess.run(
        cmd, cwd=REPO, env=dict(os.environ), capture_output=True, text=True, timeout=timeout
    )


def processes_with(text: str) -> list[int]:
    """Pids of the live processes whose command line contains ``text`` (e.g. a tmp path)."""
    pids = []
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
            state = (entry / "stat").read_text().split()[2]
        except OSError:
            continue
        if text in cmdline and state != "Z":
            pids.append(int(entry.name))
    return pids
