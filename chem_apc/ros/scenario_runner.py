"""scenario_runner: run a scenario's nodes as separate processes, record a bag, report.

``scenario_runner config/cstr_nmpc.yaml --out runs/cstr_nmpc``

Each top-level key of the scenario YAML that names a chem_apc node (``/cstr/mpc_node``)
is started as that installed executable, in that namespace, with the same YAML as its
``--params-file``, on a ROS domain of its own with localhost-only discovery. The runner
records the units' topics into a bag (sim-time stamps), waits until the plant finishes,
stops the other nodes with SIGINT, writes a plot and KPIs, and exits non-zero if any node
failed. An optional ``scenario_runner: {ros__parameters: {...}}`` block holds runner
settings (``timeout_s``, ``storage``).
"""

from __future__ import annotations

import argparse
import os
import random
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from chem_apc.errors import ConfigError

NODE_EXECUTABLES = ("plant_sim_node", "mpc_node", "setpoint_node")
START_ORDER = {"setpoint_node": 0, "mpc_node": 1, "plant_sim_node": 2}
STOP_GRACE_S = 15.0
MATCH_TIMEOUT_S = 60.0


@dataclass
class NodeSpec:
    executable: str
    namespace: str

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
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise ConfigError(f"scenario '{path}' cannot be read: {exc}") from exc
    if not isinstance(doc, dict):
        raise ConfigError(f"scenario '{path}' must map node names to ros__parameters")
    nodes, settings = [], {}
    for key, block in doc.items():
        namespace, _, name = str(key).rpartition("/")
        namespace = namespace or "/"
        if name == "scenario_runner":
            settings = (block or {}).get("ros__parameters", {}) or {}
            continue
        if name not in NODE_EXECUTABLES:
            raise ConfigError(
                f"scenario '{path}': '{key}' is not a chem_apc node; "
                f"nodes are {list(NODE_EXECUTABLES)}"
            )
        nodes.append(NodeSpec(name, namespace if namespace.startswith("/") else f"/{namespace}"))
    if not any(n.executable == "plant_sim_node" for n in nodes):
        raise ConfigError(f"scenario '{path}' has no plant_sim_node: nothing would end the run")
    unknown = set(settings) - {"timeout_s", "storage"}
    if unknown:
        raise ConfigError(
            f"scenario_runner: unknown setting(s) {sorted(unknown)}; known: timeout_s, storage"
        )
    nodes.sort(key=lambda n: START_ORDER[n.executable])
    return Scenario(path, nodes, settings)


def _measurement_readers(scenario: Scenario, namespace: str) -> int:
    """How many of the scenario's nodes subscribe to ``<namespace>/measurements``."""
    return sum(n.executable == "mpc_node" and n.namespace == namespace for n in scenario.nodes)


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


class NodeProcess:
    """One node of the scenario in its own process, with its log in ``log_dir``."""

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
            cmd, stdout=self._log, stderr=subprocess.STDOUT, env=env, stdin=subprocess.DEVNULL
        )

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


def isolated_env(domain: int | None) -> dict:
    """The environment for the scenario: own domain, localhost-only discovery."""
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(domain if domain is not None else random.randint(30, 99))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _start_recorder(scenario: Scenario, bag_path: Path, storage: str):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from chem_apc.ros.recorder import BagRecorder

    rclpy.init(args=[])
    recorder = BagRecorder(bag_path, scenario.namespaces, storage)
    executor = SingleThreadedExecutor()
    executor.add_node(recorder)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    return recorder, executor, thread


def _stop_recorder(recorder, executor, thread) -> None:
    import rclpy

    executor.shutdown(timeout_sec=2.0)
    thread.join(timeout=5.0)
    recorder.close()
    recorder.destroy_node()
    rclpy.try_shutdown()


def _wait_until_recorded(recorder, scenario: Scenario, procs: list[NodeProcess]) -> None:
    """Hold the plant back until the recorder is matched with the controllers' outputs,
    so the bag misses nothing of the run (the plant itself waits for its readers)."""
    topics = [f"{n.namespace.rstrip('/')}/mv" for n in scenario.nodes if n.executable == "mpc_node"]
    topics += [
        f"{n.namespace.rstrip('/')}/setpoints"
        for n in scenario.nodes
        if n.executable == "setpoint_node"
    ]
    deadline = time.monotonic() + MATCH_TIMEOUT_S
    while time.monotonic() < deadline:
        missing = [t for t in topics if recorder.matched_publishers(t) < 1]
        if not missing or any(p.proc.poll() is not None for p in procs):
            return
        time.sleep(0.05)
    print(f"WARNING: the recorder is not matched with {missing}; recording anyway", flush=True)


def _wait_for_plant(procs: list[NodeProcess], timeout_s: float) -> list[str]:
    """Wait for the plant(s) to exit; return the reasons of failure seen meanwhile."""
    deadline = time.monotonic() + timeout_s
    plants = [p for p in procs if p.spec.executable == "plant_sim_node"]
    while time.monotonic() < deadline:
        if all(p.proc.poll() is not None for p in plants):
            return []
        early = [
            p for p in procs if p.spec.executable != "plant_sim_node" and p.proc.poll() is not None
        ]
        if early:
            return [
                f"{p.spec.label} exited early with code {p.proc.returncode} (see {p.log_path})"
                for p in early
            ]
        time.sleep(0.1)
    return [f"the plant did not finish within {timeout_s:g} s"]


def run_scenario(
    path: Path,
    out_dir: Path,
    storage: str | None = None,
    timeout_s: float | None = None,
    domain: int | None = None,
    report: bool = True,
) -> int:
    """Run the scenario; return 0 if every node ended cleanly, 1 otherwise."""
    scenario = parse_scenario(path)
    storage = storage or scenario.settings.get("storage", "mcap")
    timeout_s = float(timeout_s or scenario.settings.get("timeout_s", 600.0))
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "logs").mkdir(exist_ok=True)
    bag_path = out_dir / "bag"
    env = isolated_env(domain)
    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    os.environ.pop("ROS_LOCALHOST_ONLY", None)
    print(f"scenario {path} on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, output {out_dir}", flush=True)
    recorder = _start_recorder(scenario, bag_path, storage) if storage != "none" else None
    procs: list[NodeProcess] = []
    failures: list[str] = []
    try:
        for spec in scenario.nodes:
            if spec.executable == "plant_sim_node" and recorder is not None:
                _wait_until_recorded(recorder[0], scenario, procs)
            readers = _measurement_readers(scenario, spec.namespace) + (recorder is not None)
            procs.append(NodeProcess(spec, path.resolve(), out_dir / "logs", env, readers))
        failures = _wait_for_plant(procs, timeout_s)
    finally:
        for p in reversed(procs):
            code = p.stop()
            if code != 0:
                failures.append(f"{p.spec.label} exited with code {code} (see {p.log_path})")
        if recorder is not None:
            _stop_recorder(*recorder)
    for text in failures:
        print(f"FAILED: {text}", file=sys.stderr, flush=True)
    if recorder is not None and report:
        _write_reports(bag_path, out_dir, scenario)
    return 1 if failures else 0


def _write_reports(bag_path: Path, out_dir: Path, scenario: Scenario) -> None:
    from chem_apc.bags.report import write_report

    for ns in scenario.namespaces:
        rep = write_report(
            bag_path,
            out_dir / f"report{ns.rstrip('/').replace('/', '_')}",
            namespace=ns,
            title=f"{scenario.path.stem} {ns}",
        )
        print(f"report for {ns}: {rep.markdown} ({rep.png.name})", flush=True)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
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
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
