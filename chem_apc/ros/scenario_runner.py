"""scenario_runner: run a scenario's nodes as separate processes, record a bag, report.

``scenario_runner config/cstr_nmpc.yaml --out runs/cstr_nmpc``

Each top-level key of the scenario YAML that names a chem_apc node (``/cstr/mpc_node``)
is started as that installed executable, in that namespace, with the same YAML as its
``--params-file``, on a ROS domain of its own with DDS on the loopback (see below). The runner
records the units' topics into a bag (sim-time stamps), waits until the plant finishes,
stops the other nodes with SIGINT, writes a plot and KPIs, and exits non-zero if any node
failed. An optional ``scenario_runner: {ros__parameters: {...}}`` block holds runner
settings (``timeout_s``, ``storage``).

SIGINT and SIGTERM to the runner cut the run short the same orderly way: the plant is
stopped, the controllers may answer its last step, the other nodes are stopped, the bag is
closed with its metadata (``custom_data`` ``chem_apc.run_status`` says why it ended), the
report is written and marked, and the runner exits 128 + the signal number. Every node is
started with ``PR_SET_PDEATHSIG`` = SIGTERM (Linux), so a runner killed with SIGKILL
leaves no node behind; its MCAP bag lacks metadata.yaml and is rebuilt with
``chem_apc_bag recover``. Exit codes: see ``EXIT_CODES``.

Isolation (:mod:`chem_apc.ros.isolation`): the domain is ``--domain``, else the caller's
``ROS_DOMAIN_ID``, else one in 1..101 that no other chem_apc run on the host holds (an
``flock`` held for the run, freed when it ends or dies); every node, and the runner's
recorder, runs on the Fast DDS loopback profile (``isolation.loopback_env``: every socket
on 127.0.0.1, discovery by unicast over the loopback), unless the caller names a Fast DDS
profile file of their own (it wins) or sets ``CHEM_APC_DDS_LOOPBACK=0`` (discovery range
LOCALHOST, sockets on every interface; see ``isolation.default_env``). A ``/**`` block
holds parameters for every node, as in ROS parameter files (each node reads it from the
same ``--params-file``).
"""

from __future__ import annotations

import argparse
import ctypes
import os
import re
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from chem_apc.config.yaml_names import check_yaml_names
from chem_apc.errors import ConfigError
from chem_apc.ros.isolation import DomainLease, default_env
from chem_apc.ros.recorder import Recording

NODE_ROLES = {
    "setpoint_node": "targets",
    "rto_node": "targets",
    "mpc_node": "controller",
    "rl_policy_node": "controller",
    "pid_node": "regulatory",
    "plant_sim_node": "plant",
}
"""The chem_apc nodes a scenario may name, by role; started in the order of START_ORDER
(targets, controllers, the regulatory layer between them and the plant, the plant)."""
NODE_EXECUTABLES = tuple(NODE_ROLES)
START_ORDER = {"targets": 0, "controller": 1, "regulatory": 2, "plant": 3}
STOP_GRACE_S = 15.0
MATCH_TIMEOUT_S = 60.0
LAST_ANSWER_TIMEOUT_S = 3.0
"""After a cut-short plant stops, how long the controllers may take to answer its last step."""

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_CONFIG_ERROR = 2
EXIT_RECORDING_INCOMPLETE = 3
EXIT_TIMEOUT = 4
EXIT_SIGNAL_BASE = 128
EXIT_CODES = {
    EXIT_OK: "the plant finished, every node ended cleanly, the bag holds every message",
    EXIT_NODE_FAILED: "a node failed or exited early (its log in <out>/logs says why)",
    EXIT_CONFIG_ERROR: "the scenario or a command-line option is invalid",
    EXIT_RECORDING_INCOMPLETE: "the recording lost or missed messages (the message says which)",
    EXIT_TIMEOUT: "cut short: the plant did not finish within the wall-clock timeout",
    EXIT_SIGNAL_BASE + signal.SIGINT: "cut short by SIGINT (Ctrl-C)",
    EXIT_SIGNAL_BASE + signal.SIGTERM: "cut short by SIGTERM",
}
PR_SET_PDEATHSIG = 1
_DURATION_REACHED = re.compile(r"duration reached after (\d+) steps")


@dataclass
class NodeSpec:
    executable: str
    namespace: str
    parameters: dict = field(default_factory=dict)
    """The node's ``ros__parameters`` block as written in the scenario (unvalidated)."""

    def reads_measurements_of(self) -> str | None:
        """The namespace whose ``measurements`` this node subscribes to, if any."""
        role = NODE_ROLES[self.executable]
        if role == "controller":
            return self.namespace
        if role == "targets":  # rto_node, unless a regulatory layer relays to it
            topic = str(self.parameters.get("measurement_topic", "measurements"))
            return self.namespace if topic == "measurements" else None
        if role == "regulatory":  # pid_node reads its plant under ``plant_prefix``
            prefix = str(self.parameters.get("plant_prefix", "plant/")).strip("/")
            return f"{self.namespace.rstrip('/')}/{prefix}" if prefix else self.namespace
        return None

    @property
    def label(self) -> str:
        return f"{self.namespace.strip('/').replace('/', '_') or 'root'}_{self.executable}"


@dataclass
class Scenario:
    path: Path
    nodes: list[NodeSpec]
    settings: dict = field(default_factory=dict)

    @property
    def namespaces(self) -> list[str]:
        return sorted({n.namespace for n in self.nodes})


def parse_scenario(path: Path) -> Scenario:
    """The nodes of a scenario YAML and the runner's own settings."""
    try:
        doc = yaml.safe_load(check_yaml_names(path.read_text(), str(path)))
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"scenario '{path}' cannot be read: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"scenario '{path}' must map node names to ros__parameters")
    nodes, settings = [], {}
    for key, block in doc.items():
        if key == "/**":  # parameters for every node: each reads them from the same file
            if not isinstance(block, dict) or "ros__parameters" not in block:
                raise ConfigError(f"scenario '{path}': '/**' must contain 'ros__parameters'")
            continue
        namespace, _, name = str(key).rpartition("/")
        namespace = namespace or "/"
        if "*" in namespace:
            raise ConfigError(
                f"scenario '{path}': '{key}': the runner starts each node in one namespace; "
                f"name it as '/<namespace>/{name}' (a '/**' block may hold shared parameters)"
            )
        if name == "scenario_runner":
            settings = (block or {}).get("ros__parameters", {}) or {}
            continue
        if name not in NODE_EXECUTABLES:
            raise ConfigError(
                f"scenario '{path}': '{key}' is not a chem_apc node; "
                f"nodes are {list(NODE_EXECUTABLES)}"
            )
        given = (block or {}).get("ros__parameters", {}) if isinstance(block, dict) else {}
        nodes.append(
            NodeSpec(
                name,
                namespace if namespace.startswith("/") else f"/{namespace}",
                dict(given or {}),
            )
        )
    if not any(n.executable == "plant_sim_node" for n in nodes):
        raise ConfigError(f"scenario '{path}' has no plant_sim_node: nothing would end the run")
    unknown = set(settings) - {"timeout_s", "storage"}
    if unknown:
        raise ConfigError(
            f"scenario_runner: unknown setting(s) {sorted(unknown)}; known: timeout_s, storage"
        )
    nodes.sort(key=lambda n: START_ORDER[NODE_ROLES[n.executable]])
    return Scenario(path, nodes, settings)


def _measurement_readers(scenario: Scenario, namespace: str) -> int:
    """How many of the scenario's nodes subscribe to ``<namespace>/measurements``."""
    return sum(n.reads_measurements_of() == namespace for n in scenario.nodes)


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
    """One node of the scenario in its own process, with its log in ``log_dir``.

    The node is in a process group of its own (a Ctrl-C in the terminal reaches only the
    runner, which stops the nodes in order) and dies with the runner (PR_SET_PDEATHSIG).
    """

    def __init__(
        self, spec: NodeSpec, scenario: Path, log_dir: Path, env: dict, min_subscribers: int = 0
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
        ]
        if spec.executable != "plant_sim_node":
            cmd += ["-p", "use_sim_time:=true"]
        elif min_subscribers:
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

    def fatal_line(self) -> str:
        """': <the last [FATAL] line of the node's log>', or ''."""
        self._log.flush()
        try:
            lines = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        fatal = [line.strip() for line in lines if "[FATAL]" in line]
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


def _wait_until_recorded(recording: Recording, procs: list[NodeProcess], stop: StopRequest) -> None:
    """Hold the plant back until the recorder is matched with every topic the nodes
    started so far publish, so the bag misses nothing of the run (the plant itself waits
    for its readers, the recorder among them)."""
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    missing: list[str] = []
    while time.monotonic() < deadline and not stop.event.is_set():
        missing = [
            topic
            for p in procs
            for topic in recording.node.unrecorded_topics(p.spec.executable, p.spec.namespace)
        ]
        if not missing or any(not p.running for p in procs):
            return
        time.sleep(0.05)
    if missing:
        print(f"WARNING: the recorder is not matched with {missing}; recording anyway", flush=True)


def _wait_for_plant(procs: list[NodeProcess], timeout_s: float, stop: StopRequest) -> list[str]:
    """Wait for the plant(s) to exit; return the reasons of failure seen meanwhile."""
    deadline = time.monotonic() + timeout_s
    plants = [p for p in procs if p.spec.executable == "plant_sim_node"]
    while time.monotonic() < deadline and not stop.event.is_set():
        if all(not p.running for p in plants):
            return []
        early = [p for p in procs if p.spec.executable != "plant_sim_node" and not p.running]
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


def _stop_nodes(
    procs: list[NodeProcess],
    scenario: Scenario,
    recording: Recording | None,
    cut_short: bool,
    reported: list[str],
) -> list[str]:
    """Plant first; then (when cut short) the controllers' last answers; then the rest.
    Returns one line per failed node not in ``reported`` already."""
    failures = []
    plants = [p for p in procs if p.spec.executable == "plant_sim_node"]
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
        if code != 0 and not (cut_short and p.spec.executable == "plant_sim_node" and code < 0):
            failures.append(f"{p.spec.label} exited with code {code} (see {p.log_path})")
    return failures


def _plant_steps(procs: list[NodeProcess]) -> dict[str, int]:
    """Per plant namespace, the steps its log says it ran to the end (absent if it did not)."""
    steps = {}
    for p in procs:
        if p.spec.executable != "plant_sim_node" or not p.log_path.exists():
            continue
        found = _DURATION_REACHED.findall(p.log_path.read_text(errors="replace"))
        if found:
            steps[p.spec.namespace] = int(found[-1])
    return steps


def _missed_steps(recording: Recording, procs: list[NodeProcess]) -> list[str]:
    """A plant that ran to the end published steps + 1 measurements: all must be in the bag."""
    problems = []
    for ns, steps in _plant_steps(procs).items():
        topic = f"{ns.rstrip('/')}/measurements"
        got = recording.count(topic)
        if got != steps + 1:
            problems.append(
                f"{topic}: the plant published {steps + 1} measurements, "
                f"the recorder received {got}: the recording stopped early or lost messages"
            )
    return problems


@dataclass
class Outcome:
    """Why a run ended, and its exit code."""

    failures: list[str] = field(default_factory=list)
    recording: list[str] = field(default_factory=list)
    cut_short: str | None = None
    code: int = EXIT_OK

    def decide(self, stop: StopRequest, timed_out: bool) -> None:
        if stop.signum is not None:
            self.code = EXIT_SIGNAL_BASE + stop.signum
        elif timed_out:
            self.code = EXIT_TIMEOUT
        elif self.failures:
            self.code = EXIT_NODE_FAILED
        elif self.recording:
            self.code = EXIT_RECORDING_INCOMPLETE

    @property
    def run_status(self) -> str:
        return self.cut_short or ("complete" if not self.failures else "failed")


def run_scenario(
    path: Path,
    out_dir: Path,
    storage: str | None = None,
    timeout_s: float | None = None,
    domain: int | None = None,
    report: bool = True,
) -> int:
    """Run the scenario; return an exit code of ``EXIT_CODES`` (0: complete and clean)."""
    scenario = parse_scenario(path)
    storage = storage or scenario.settings.get("storage", "mcap")
    timeout_s = float(timeout_s or scenario.settings.get("timeout_s", 600.0))
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "logs").mkdir(exist_ok=True)
    bag_path = out_dir / "bag"
    lease = DomainLease(domain)
    env = isolated_env(lease.acquire())  # ConfigError (exit 2): no free or an unsafe domain
    for key in ISOLATION_KEYS:  # the recorder in this process joins the same graph
        if key in env:
            os.environ[key] = env[key]
        else:
            os.environ.pop(key, None)
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    print(f"scenario {path} on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, output {out_dir}", flush=True)
    stop = StopRequest()
    stop.install()
    try:
        outcome = _run(scenario, path, out_dir, bag_path, storage, timeout_s, env, stop)
    finally:
        stop.restore()
        lease.release()
    for text in outcome.failures + outcome.recording:
        print(f"FAILED: {text}", file=sys.stderr, flush=True)
    if outcome.cut_short:
        print(f"CUT SHORT: {outcome.cut_short}", file=sys.stderr, flush=True)
    if storage != "none" and report and bag_path.exists():
        _write_reports(bag_path, out_dir, scenario)
    print(f"exit code {outcome.code}: {EXIT_CODES.get(outcome.code, '')}", flush=True)
    return outcome.code


def _run(
    scenario: Scenario,
    path: Path,
    out_dir: Path,
    bag_path: Path,
    storage: str,
    timeout_s: float,
    env: dict,
    stop: StopRequest,
) -> Outcome:
    recording = (
        Recording(bag_path, scenario.namespaces, storage, scenario.path)
        if storage != "none"
        else None
    )
    procs: list[NodeProcess] = []
    outcome = Outcome()
    timed_out = False
    try:
        for spec in scenario.nodes:
            if stop.event.is_set():
                break
            if spec.executable == "plant_sim_node" and recording is not None:
                _wait_until_recorded(recording, procs, stop)
            readers = _measurement_readers(scenario, spec.namespace) + (recording is not None)
            procs.append(NodeProcess(spec, path.resolve(), out_dir / "logs", env, readers))
        started = time.monotonic()
        if not stop.event.is_set():
            outcome.failures = _wait_for_plant(procs, timeout_s, stop)
        plants = [p for p in procs if p.spec.executable == "plant_sim_node"]
        timed_out = (
            not stop.event.is_set()
            and any(p.running for p in plants)
            and time.monotonic() - started >= timeout_s
        )
        if stop.reason:
            outcome.cut_short = stop.reason
        elif timed_out:
            outcome.cut_short = f"cut short: the plant did not finish within {timeout_s:g} s"
    finally:
        cut = outcome.cut_short is not None or bool(outcome.failures)
        outcome.failures += _stop_nodes(procs, scenario, recording, cut, outcome.failures)
        if recording is not None:
            if not outcome.cut_short and not outcome.failures:
                outcome.recording += _missed_steps(recording, procs)
            outcome.recording += recording.close(outcome.run_status)
    outcome.decide(stop, timed_out)
    return outcome


def _write_reports(bag_path: Path, out_dir: Path, scenario: Scenario) -> None:
    from chem_apc.bags.reader import BagError
    from chem_apc.bags.report import write_report

    for ns in scenario.namespaces:
        try:
            rep = write_report(
                bag_path,
                out_dir / f"report{ns.rstrip('/').replace('/', '_')}",
                namespace=ns,
                title=f"{scenario.path.stem} {ns}",
                scenario=scenario.path,
            )
        except BagError as exc:
            print(f"no report for {ns}: {exc}", file=sys.stderr, flush=True)
            continue
        print(f"report for {ns}: {rep.markdown} ({rep.png.name})", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="exit codes: " + "; ".join(f"{c} {t}" for c, t in EXIT_CODES.items()),
    )
    parser.add_argument("scenario", type=Path, help="scenario YAML (config/<scenario>.yaml)")
    parser.add_argument("--out", type=Path, default=None, help="output folder (runs/<name>)")
    parser.add_argument("--storage", choices=("mcap", "sqlite3", "none"), default=None)
    parser.add_argument("--timeout", type=float, default=None, help="wall-clock limit [s]")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument("--no-report", action="store_true", help="skip the plot and KPIs")
    args = parser.parse_args(argv)
    out = args.out or Path("runs") / args.scenario.stem
    try:
        return run_scenario(
            args.scenario, out, args.storage, args.timeout, args.domain, not args.no_report
        )
    except ConfigError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
