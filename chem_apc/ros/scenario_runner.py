"""scenario_runner: run a scenario's nodes as separate processes, record a bag, report.

``scenario_runner config/cstr_nmpc.yaml --out runs/cstr_nmpc``

Each top-level key of the scenario YAML that names a chem_apc node (``/cstr/mpc_node``)
is started as that installed executable, in that namespace, with the same YAML as its
``--params-file``, on a ROS domain of its own with DDS on the loopback (see below). The runner
records the units' topics into a bag (sim-time stamps), waits until the plant finishes,
stops the other nodes with SIGINT, judges the controllers from what they published
(:class:`~chem_apc.ros.runner_verdict.ControlJudge`), writes a plot and KPIs, and exits
non-zero if a node failed, the recording lost messages or control failed (the bag's
``chem_apc.run_status`` says the same). An optional ``scenario_runner: {ros__parameters:
{...}}`` block holds runner settings (``runner_scenario.RUNNER_SETTINGS``). ``--out`` must
be new or empty (exit 2 otherwise).

SIGINT and SIGTERM to the runner cut the run short the same orderly way: the plant is
stopped, the controllers may answer its last step, the other nodes are stopped, the bag is
closed with its metadata (``custom_data`` ``chem_apc.run_status`` says why it ended), the
report is written and marked, and the runner exits 128 + the signal number. Every node is
started with ``PR_SET_PDEATHSIG`` = SIGTERM (Linux), so a runner killed with SIGKILL
leaves no node behind; its MCAP bag lacks metadata.yaml and is rebuilt with
``chem_apc_bag recover``. Exit codes: see ``EXIT_CODES``.

Isolation (:mod:`chem_apc.ros.isolation`): the domain is ``--domain``, else the caller's
``ROS_DOMAIN_ID``, else one in 1..101 that no other chem_apc run on the host holds; it is
locked in every case (an ``flock`` held for the run, freed when it ends or dies), and a
domain another run holds is refused (exit 2) unless both share it with ``--share-domain``
(then a foreign publisher on a recorded topic fails the run, exit 6); every node, and the runner's
recorder, runs on the Fast DDS loopback profile (``isolation.loopback_env``: every socket
on 127.0.0.1, discovery by unicast over the loopback), unless the caller names a Fast DDS
profile file of their own (it wins) or sets ``CHEM_APC_DDS_LOOPBACK=0`` (discovery range
LOCALHOST, sockets on every interface; see ``isolation.default_env``). A ``/**`` block
holds parameters for every node, as in ROS parameter files (each node reads it from the
same ``--params-file``).
"""

import argparse
import os
import sys
import time
from pathlib import Path

from chem_apc.errors import ConfigError
from chem_apc.ros.isolation import DomainLease
from chem_apc.ros.recorder import Recording
from chem_apc.ros.runner_lifecycle import bring_up
from chem_apc.ros.runner_processes import (
    ISOLATION_KEYS,
    LAST_ANSWER_TIMEOUT_S,
    STOP_GRACE_S,
    NodeProcess,
    StopRequest,
    executable_path,
    isolated_env,
    stop_nodes,
    wait_for_plant,
)
from chem_apc.ros.runner_recording import (
    MATCH_TIMEOUT_S,
    missed_steps,
    write_reports,
)
from chem_apc.ros.runner_scenario import (
    NODE_EXECUTABLES,
    NODE_ROLES,
    START_ORDER,
    NodeSpec,
    Scenario,
    is_plant,
    measurement_readers,
    parse_scenario,
)
from chem_apc.ros.runner_verdict import (
    EXIT_CODES,
    EXIT_CONFIG_ERROR,
    EXIT_CONTROL_FAILED,
    EXIT_FOREIGN_PUBLISHER,
    EXIT_NODE_FAILED,
    EXIT_OK,
    EXIT_RECORDING_INCOMPLETE,
    EXIT_SIGNAL_BASE,
    EXIT_TIMEOUT,
    Outcome,
    control_judge,
)

_measurement_readers = measurement_readers  # the name the tests knew
__all__ = [
    "EXIT_CODES",
    "EXIT_CONFIG_ERROR",
    "EXIT_CONTROL_FAILED",
    "EXIT_FOREIGN_PUBLISHER",
    "EXIT_NODE_FAILED",
    "EXIT_OK",
    "EXIT_RECORDING_INCOMPLETE",
    "EXIT_SIGNAL_BASE",
    "EXIT_TIMEOUT",
    "ISOLATION_KEYS",
    "LAST_ANSWER_TIMEOUT_S",
    "MATCH_TIMEOUT_S",
    "NODE_EXECUTABLES",
    "NODE_ROLES",
    "START_ORDER",
    "STOP_GRACE_S",
    "NodeProcess",
    "NodeSpec",
    "Outcome",
    "Scenario",
    "executable_path",
    "isolated_env",
    "main",
    "parse_scenario",
    "run_scenario",
]


def run_scenario(
    path: Path,
    out_dir: Path,
    storage: str | None = None,
    timeout_s: float | None = None,
    domain: int | None = None,
    report: bool = True,
    share_domain: bool = False,
) -> int:
    """Run the scenario; return an exit code of ``EXIT_CODES`` (0: complete and clean).

    Raises:
        ConfigError: a bad scenario or option, an ``out_dir`` that holds files already, or
            a domain another chem_apc run holds (exit 2 in :func:`main`).
    """
    scenario = parse_scenario(path)
    storage = storage or scenario.settings["storage"]
    timeout_s = float(timeout_s or scenario.settings["timeout_s"])
    _check_out_dir(out_dir)
    lease = DomainLease(domain, share=share_domain)
    env = isolated_env(lease.acquire())  # ConfigError (exit 2): a held, unsafe or no domain
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "logs").mkdir(exist_ok=True)
        bag_path = out_dir / "bag"
        for key in ISOLATION_KEYS:  # the recorder in this process joins the same graph
            if key in env:
                os.environ[key] = env[key]
            else:
                os.environ.pop(key, None)
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        shared = " (shared: foreign publishers fail the run)" if share_domain else ""
        print(
            f"scenario {path} on ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}{shared}, output {out_dir}",
            flush=True,
        )
        stop = StopRequest()
        stop.install()
        try:
            run = _Run(scenario, path, out_dir, bag_path, storage, env, share_domain)
            outcome = run.execute(timeout_s, stop)
        finally:
            stop.restore()
    finally:
        lease.release()
    for text in outcome.failures + outcome.foreign + outcome.recording:
        print(f"FAILED: {text}", file=sys.stderr, flush=True)
    for text in outcome.control:
        print(f"FAILED: control: {text}", file=sys.stderr, flush=True)
    if outcome.cut_short:
        print(f"CUT SHORT: {outcome.cut_short}", file=sys.stderr, flush=True)
    if storage != "none" and report and bag_path.exists():
        write_reports(bag_path, out_dir, scenario)
    print(f"exit code {outcome.code}: {EXIT_CODES.get(outcome.code, '')}", flush=True)
    return outcome.code


def _check_out_dir(out_dir: Path) -> None:
    """A run never writes into the folder of another: ``out_dir`` must be new or empty."""
    if out_dir.exists() and (not out_dir.is_dir() or any(out_dir.iterdir())):
        raise ConfigError(
            f"--out {out_dir} exists and is not empty: a run never overwrites another "
            "run's bag, logs and report; choose a new folder or delete this one"
        )


class _Run:
    """One run of a scenario: its nodes, its recording and its verdict."""

    def __init__(
        self,
        scenario: Scenario,
        path: Path,
        out_dir: Path,
        bag_path: Path,
        storage: str,
        env: dict,
        share_domain: bool,
    ) -> None:
        self.scenario, self.path, self.out_dir, self.env = scenario, path, out_dir, env
        self.judge = control_judge(scenario) if storage != "none" else None
        self.recording = (
            Recording(
                bag_path,
                scenario.namespaces,
                storage,
                scenario.path,
                taps=self.judge.taps() if self.judge is not None else None,
            )
            if storage != "none"
            else None
        )
        if share_domain and self.recording is not None:
            own = {(n.namespace, n.executable) for n in scenario.nodes}
            self.recording.node.watch_foreign_publishers(own)
        self.procs: list[NodeProcess] = []
        self.outcome = Outcome()

    def execute(self, timeout_s: float, stop: StopRequest) -> Outcome:
        """Start the nodes, wait for the plant, stop them, close the bag; the outcome."""
        outcome, procs, recording = self.outcome, self.procs, self.recording
        timed_out = False
        try:
            self._start_nodes(stop)
            started = time.monotonic()
            if not stop.event.is_set() and not outcome.failures:
                outcome.failures = wait_for_plant(procs, timeout_s, stop)
            plants = [p for p in procs if is_plant(p.spec)]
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
            outcome.failures += stop_nodes(procs, self.scenario, recording, cut, outcome.failures)
            if recording is not None:
                self._judge(recording)
        outcome.decide(stop, timed_out)
        if recording is not None:
            outcome.recording += recording.close(outcome.run_status)
            outcome.decide(stop, timed_out)  # a close that failed: exit 3 all the same
        return outcome

    def _start_nodes(self, stop: StopRequest) -> None:
        """Start every node's process (unconfigured, ``autostart: false``), then drive
        their lifecycles: configure all in start order, activate all in that order, the
        plant last once the recorder reads every topic (:func:`bring_up`)."""
        for spec in self.scenario.nodes:
            if stop.event.is_set():
                return
            readers = measurement_readers(self.scenario, spec.namespace)
            readers += self.recording is not None
            logs = self.out_dir / "logs"
            self.procs.append(NodeProcess(spec, self.path.resolve(), logs, self.env, readers))
        self.outcome.failures += bring_up(self.procs, self.recording, stop)

    def _judge(self, recording: Recording) -> None:
        """What the recording lost, foreign publishers, and the control verdict."""
        outcome = self.outcome
        outcome.recording += recording.stop()
        if not outcome.cut_short and not outcome.failures:
            outcome.recording[:0] = missed_steps(recording, self.procs)
        outcome.foreign = [
            f"foreign node {name} published on {topic} (not a node of this scenario; "
            "the domain is shared, so its messages may be in the bag)"
            for name, topic in sorted(recording.node.foreign.items())
        ]
        if self.judge is not None:
            outcome.control = self.judge.failures()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="exit codes: " + "; ".join(f"{c} {t}" for c, t in EXIT_CODES.items()),
    )
    parser.add_argument("scenario", type=Path, help="scenario YAML (config/<scenario>.yaml)")
    parser.add_argument(
        "--out", type=Path, default=None, help="output folder, new or empty (runs/<name>)"
    )
    parser.add_argument("--storage", choices=("mcap", "sqlite3", "none"), default=None)
    parser.add_argument("--timeout", type=float, default=None, help="wall-clock limit [s]")
    parser.add_argument("--domain", type=int, default=None, help="ROS_DOMAIN_ID to use")
    parser.add_argument(
        "--share-domain",
        action="store_true",
        help="use a domain other runs or nodes may use too; the run fails if a node "
        "outside the scenario publishes on its recorded topics",
    )
    parser.add_argument("--no-report", action="store_true", help="skip the plot and KPIs")
    args = parser.parse_args(argv)
    out = args.out or Path("runs") / args.scenario.stem
    try:
        return run_scenario(
            args.scenario,
            out,
            args.storage,
            args.timeout,
            args.domain,
            not args.no_report,
            args.share_domain,
        )
    except ConfigError as exc:
        print(f"[FATAL] {exc}", file=sys.stderr)
        return EXIT_CONFIG_ERROR


if __name__ == "__main__":
    raise SystemExit(main())
