"""Process supervision for the scenario runner: one process per node (own process group,
dies with the runner), the scenario's environment, the stop request of a signal, waiting
for the plant and stopping the nodes in order."""

from __future__ import annotations

import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from chem_apc.errors import ConfigError
from chem_apc.ros.isolation import default_env
from chem_apc.ros.recorder import Recording
from chem_apc.ros.runner_scenario import NODE_ROLES, NodeSpec, Scenario, is_plant

STOP_GRACE_S = 15.0
LAST_ANSWER_TIMEOUT_S = 3.0
"""After a cut-short plant stops, how long the controllers may take to answer its last step."""
PR_SET_PDEATHSIG = 1


def executable_path(name: str) -> Path:
    """``<prefix>/lib/chem_apc/<name>`` of the installed package, found through ament_index."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix("chem_apc"))
    except PackageNotFoundError as exc:
        raise ConfigError(
            "package chem_apc is not installed: run 'colcon build' and "
            "'source install/setup.bash' (scripts/setup.sh does both)"
        ) from exc
    exe = prefix / "lib" / "chem_apc" / name
    if not exe.is_file():
        raise ConfigError(f"{exe} does not exist: rebuild with 'colcon build'")
    return exe


def _libc_prctl():
    try:
        return ctypes.CDLL(None, use_errno=True).prctl
    except (OSError, AttributeError):  # not Linux: no parent-death signal
        return None


_PRCTL = _libc_prctl()


def _die_with_parent(parent_pid: int):
    """A ``preexec_fn``: the child gets SIGTERM when the runner dies, even by SIGKILL
    (``prctl(PR_SET_PDEATHSIG)``, kept across exec); if the runner died before that call,
    the child exits at once. Built in the parent, so the child only makes system calls."""

    def preexec() -> None:
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent_pid:
            os._exit(1)

    return preexec


class NodeProcess:
    """One node of the scenario in its own process, with its log in ``log_dir``; with
    ``autostart`` false (the runner's) it waits unconfigured for its lifecycle driver.

    The node is in a process group of its own (a Ctrl-C in the terminal reaches only the
    runner, which stops the nodes in order) and dies with the runner (PR_SET_PDEATHSIG).
    """

    def __init__(
        self,
        spec: NodeSpec,
        scenario: Path,
        log_dir: Path,
        env: dict,
        min_subscribers: int = 0,
        autostart: bool = False,
    ) -> None:
        self.spec = spec
        self.log_path = log_dir / f"{spec.label}.log"
        self._log = self.log_path.open("w")
        cmd = [
            str(executable_path(spec.executable)),
            "--ros-args",
            "-r",
            f"__ns:={spec.namespace}",
            "--params-file",
            str(scenario),
            "-p",
            # false: the runner drives the lifecycle (runner_lifecycle)
            f"autostart:={str(autostart).lower()}",
        ]
        if not is_plant(spec):
            cmd += ["-p", "use_sim_time:=true"]
        elif spec.executable == "plant_sim_node" and min_subscribers:
            cmd += ["-p", f"min_subscribers:={min_subscribers}"]
        self.proc = subprocess.Popen(
            cmd,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=env,
            stdin=subprocess.DEVNULL,
            process_group=0,
            preexec_fn=_die_with_parent(os.getpid()),
        )

    @property
    def running(self) -> bool:
        return self.proc.poll() is None

    def wait_exit(self, timeout_s: float) -> bool:
        try:
            self.proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            return False
        return True

    @property
    def fqn(self) -> str:
        """The node's full name (``/cstr/mpc_node``)."""
        return f"{self.spec.namespace.rstrip('/')}/{self.spec.executable}"

    def log_lines(self, needle: str) -> list[str]:
        """The lines of the node's log that hold ``needle``."""
        self._log.flush()
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return []
        return [line.strip() for line in lines if needle in line]

    def fatal_line(self) -> str:
        """': <the last [FATAL] line of the node's log>', or ''."""
        fatal = self.log_lines("[FATAL]")
        return f": {fatal[-1]}" if fatal else ""

    def interrupt(self) -> None:
        if self.running:
            self.proc.send_signal(signal.SIGINT)

    def stop(self) -> int:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(STOP_GRACE_S)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        self._log.close()
        return self.proc.returncode


ISOLATION_KEYS = (
    "ROS_DOMAIN_ID",
    "ROS_AUTOMATIC_DISCOVERY_RANGE",
    "FASTRTPS_DEFAULT_PROFILES_FILE",
    "FASTDDS_DEFAULT_PROFILES_FILE",
)
"""What the runner's own process (its recorder) takes from the scenario's environment."""


def isolated_env(domain: int) -> dict:
    """The environment for the scenario: its domain, DDS on the loopback (see isolation)."""
    env = default_env(dict(os.environ))
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class StopRequest:
    """SIGINT and SIGTERM handled alike: the first one asks for an orderly stop."""

    def __init__(self) -> None:
        self.signum: int | None = None
        self.event = threading.Event()
        self._previous = {}

    def install(self) -> None:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self._previous[sig] = signal.signal(sig, self._handle)

    def restore(self) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, _frame) -> None:
        if self.signum is None:
            self.signum = signum
            print(
                f"{signal.Signals(signum).name} received: stopping the run "
                "(plant, last answers, other nodes, bag, report)",
                file=sys.stderr,
                flush=True,
            )
        self.event.set()

    @property
    def reason(self) -> str | None:
        if self.signum is None:
            return None
        return f"cut short by {signal.Signals(self.signum).name}"


def wait_for_plant(procs: list[NodeProcess], timeout_s: float, stop: StopRequest) -> list[str]:
    """Wait for the plant(s) to exit; return the reasons of failure seen meanwhile."""
    deadline = time.monotonic() + timeout_s
    plants = [p for p in procs if is_plant(p.spec)]
    while time.monotonic() < deadline and not stop.event.is_set():
        if all(not p.running for p in plants):
            return []
        early = [p for p in procs if not is_plant(p.spec) and not p.running]
        if early:
            return [
                f"{p.spec.label} exited early with code {p.proc.returncode}"
                f"{p.fatal_line()} (see {p.log_path})"
                for p in early
            ]
        stop.event.wait(0.1)
    return []


def _answered(recording: Recording | None, scenario: Scenario) -> bool:
    """Every controller has answered the last measurement it was sent."""
    if recording is None:
        return True
    for n in scenario.nodes:
        if NODE_ROLES[n.executable] != "controller":
            continue
        prefix = n.namespace.rstrip("/")
        if recording.count(f"{prefix}/mv") < recording.count(f"{prefix}/measurements"):
            return False
    return True


def stop_nodes(
    procs: list[NodeProcess],
    scenario: Scenario,
    recording: Recording | None,
    cut_short: bool,
    reported: list[str],
) -> list[str]:
    """Plant first; then (when cut short) the controllers' last answers; then the rest.
    Returns one line per failed node not in ``reported`` already."""
    failures = []
    plants = [p for p in procs if is_plant(p.spec)]
    for p in plants:
        p.interrupt()
    for p in plants:
        if not p.wait_exit(STOP_GRACE_S):
            p.proc.kill()
    if cut_short:
        deadline = time.monotonic() + LAST_ANSWER_TIMEOUT_S
        while time.monotonic() < deadline and not _answered(recording, scenario):
            time.sleep(0.05)
    for p in reversed(procs):
        code = p.stop()
        if any(text.startswith(f"{p.spec.label} ") for text in reported):
            continue
        if code != 0 and not (cut_short and is_plant(p.spec) and code < 0):
            failures.append(f"{p.spec.label} exited with code {code} (see {p.log_path})")
    return failures
