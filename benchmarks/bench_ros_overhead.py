"""ROS overhead: lockstep closed-loop steps per second over ROS against the bare loop.

For each scenario YAML, in this run, interleaved, ``--repeats`` times each:

* bare: the core loop (PlantSimulator + controller.step, no ROS, no bag) playing the same
  setpoints the ROS run sees: the plant's ``setpoint_schedule`` where the scenario has
  one, else the setpoint_node's setpoints, else the controller's;
* ROS: the installed nodes in separate processes through the scenario runner (lockstep,
  no bag); the rate counts from the plant's first step to its last, read from its log's
  wall-clock stamps; once per executor (``CHEM_APC_EXECUTOR``: ``single``, ``events``)
  and, with ``--baseline TREE``, once for another checkout with its own colcon install
  (``git worktree add ../base e2c51b7`` and ``colcon build`` there), its own YAML of the
  same scenario, its own default executor;
* floor: a raw rclpy request/answer ping-pong between two processes
  (``chem_apc.ros.pingpong``, the same message type, QoS and isolated environment), the
  least a lockstep step over ROS can cost, per executor.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_ros_overhead [--repeats 5]
[--baseline ../base] [--write-docs]`` (the figures go into docs/benchmarks.md only with
``--write-docs``).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks.report import machine_line, write_section
from chem_apc.config.schema import flatten
from chem_apc.control import controller_from_config
from chem_apc.control.config import controller_values
from chem_apc.ros.executors import EXECUTORS
from chem_apc.ros.isolation import DomainLease
from chem_apc.ros.scenario_runner import isolated_env
from chem_apc.sim.config import (
    SetpointSchedule,
    model_from_config,
    plant_schema_for,
    simulator_from_config,
)

REPO = Path(__file__).resolve().parents[1]
STEPS = 300
PINGS = 300
SCENARIOS = ("distillation_mpc", "cstr_nmpc")
STAMP = re.compile(r"\[(\d+\.\d+)\]")


def _blocks(doc: dict) -> tuple[dict, dict, dict]:
    """Flattened parameters of the plant, the mpc_node and the setpoint_node (or {})."""

    def block(suffix: str) -> dict:
        key = next((k for k in doc if k.endswith(suffix)), None)
        return flatten(doc[key]["ros__parameters"]) if key else {}

    return block("plant_sim_node"), block("mpc_node"), block("setpoint_node")


class SetpointPlayer:
    """The setpoints in force at plant time t, as the ROS run delivers them."""

    def __init__(self, plant_values: dict, setpoint_values: dict, cv_names, default) -> None:
        self.cv_names, self.default = list(cv_names), np.array(default, float)
        self.schedule = SetpointSchedule.from_config(plant_values)
        self.fixed = dict(
            zip(setpoint_values.get("names", ()), setpoint_values.get("setpoints", ()))
        )

    def at(self, t: float) -> np.ndarray:
        sp = self.default.copy()
        given = self.fixed
        if self.schedule is not None:
            given = dict(zip(self.schedule.names, self.schedule.at(t)))
        for name, value in given.items():
            if name in self.cv_names:
                sp[self.cv_names.index(name)] = value
        return sp


def bare_rate(doc: dict) -> float:
    """Closed-loop steps per second of the core loop, the ROS run's setpoints played."""
    plant_values, mpc_values, sp_values = _blocks(doc)
    _, values, model = plant_schema_for(plant_values)
    sim = simulator_from_config(model, values)
    ctrl = controller_from_config(model, controller_values(mpc_values))
    player = SetpointPlayer(values, sp_values, ctrl.settings.cv_names, ctrl.settings.setpoints)
    y, u = sim.measure(), sim.u.copy()
    start = time.perf_counter()
    for _ in range(STEPS):
        result = ctrl.step(y, player.at(sim.t), u)
        step = sim.step(result.u)
        y, u = step.y, step.u_applied
    return STEPS / (time.perf_counter() - start)


def write_steps_scenario(doc: dict, name: str, folder: Path) -> Path:
    """``doc`` with the plant's duration set to ``STEPS`` steps, written into ``folder``."""
    plant_key = next(k for k in doc if k.endswith("plant_sim_node"))
    params = doc[plant_key]["ros__parameters"]
    dt = params.get("sample_time") or model_from_config(flatten(params)).sample_time
    params["duration"] = float(STEPS * dt)
    path = folder / f"{name}.yaml"
    path.write_text(yaml.safe_dump(doc))
    return path


def ros_rate(doc: dict, name: str, variant: Variant) -> float:
    """Closed-loop steps per second over ROS (lockstep), from the plant's log."""
    with tempfile.TemporaryDirectory() as tmp:
        path = write_steps_scenario(doc, name, Path(tmp))
        out = Path(tmp) / "run"
        cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(path)]
        subprocess.run(
            [*cmd, "--out", str(out), "--storage", "none"],
            check=True,
            cwd=variant.tree,
            env=variant.env(),
            capture_output=True,
        )
        log = next((out / "logs").glob("*plant_sim_node.log")).read_text().splitlines()
    first = next(line for line in log if "stepping from" in line)
    last = next(line for line in log if "duration reached" in line)
    elapsed = float(STAMP.search(last).group(1)) - float(STAMP.search(first).group(1))
    return STEPS / elapsed


class Variant:
    """One way of running the ROS loop: a source tree with its install, an executor."""

    def __init__(self, label: str, tree: Path, executor: str | None) -> None:
        self.label, self.tree, self.executor = label, tree, executor

    def env(self) -> dict:
        env = dict(os.environ)
        if self.executor is None:
            env.pop("CHEM_APC_EXECUTOR", None)
        else:
            env["CHEM_APC_EXECUTOR"] = self.executor
        if self.tree != REPO:  # the other tree's own install, found as ros2 run finds it
            prefix = self.tree / "install" / "chem_apc"
            if not (prefix / "lib" / "chem_apc" / "plant_sim_node").is_file():
                raise SystemExit(f"{prefix}: no colcon install; run colcon build in {self.tree}")
            rest = [p for p in env.get("AMENT_PREFIX_PATH", "").split(":") if "chem_apc" not in p]
            env["AMENT_PREFIX_PATH"] = ":".join([str(prefix), *rest])
            own = [str(p) for p in (prefix / "lib").glob("python3*/site-packages")]
            others = [p for p in env.get("PYTHONPATH", "").split(":") if p and str(REPO) not in p]
            env["PYTHONPATH"] = ":".join([*own, str(self.tree), *others])
        return env

    def scenario(self, name: str) -> str:
        return (self.tree / "config" / f"{name}.yaml").read_text()


def ping_pong(executor: str) -> np.ndarray:
    """Round trips [s] of a raw rclpy ping-pong between two processes, on a domain of
    their own (leased as the runner leases its domains), both on ``executor``."""
    with DomainLease(env={}) as lease:
        env = isolated_env(lease.domain)
        env["CHEM_APC_EXECUTOR"] = executor
        return _ping_pong(env)


def _ping_pong(env: dict) -> np.ndarray:
    cmd = [sys.executable, "-m", "chem_apc.ros.pingpong"]
    echo = subprocess.Popen([*cmd, "echo"], env=env, cwd=REPO)
    try:
        run = subprocess.run(
            [*cmd, "ping", "--count", str(PINGS)],
            env=env,
            cwd=REPO,
            capture_output=True,
            text=True,
            timeout=120,
            check=True,
        )
    finally:
        echo.send_signal(signal.SIGINT)
        echo.wait(timeout=30)
    return np.array(json.loads(run.stdout.strip().splitlines()[-1])["rtt_s"])


def _spread(values) -> str:
    v = np.asarray(values, float)
    return f"{np.median(v):.0f} ({v.min():.0f}-{v.max():.0f})"


def markdown(bare: dict, ros: dict, floors: dict, repeats: int, load: str) -> str:
    """The section: per scenario the bare loop and each variant over ROS; the floors."""
    floor_med = {ex: float(np.median(np.concatenate(f)) * 1e3) for ex, f in floors.items()}
    rows = []
    for name, rates in bare.items():
        b = np.array(rates)
        rows.append(f"| {name} | bare loop | {_spread(b)} | - | - |")
        for label, r in ros[name].items():
            r = np.array(r)
            overhead = 1e3 / np.median(r) - 1e3 / np.median(b)
            ex = label.rsplit(" ", 1)[-1]
            ratio = f"{overhead / floor_med[ex]:.1f}" if ex in floor_med else "-"
            rows.append(f"| {name} | {label} | {_spread(r)} | {overhead:.2f} | {ratio} |")
    floor_lines = [
        f"- `{ex}`: median {m:.3f} ms (repeat medians "
        f"{min(np.median(f) for f in floors[ex]) * 1e3:.3f}-"
        f"{max(np.median(f) for f in floors[ex]) * 1e3:.3f} ms), p90 "
        f"{np.percentile(np.concatenate(floors[ex]), 90) * 1e3:.3f} ms"
        for ex, m in floor_med.items()
    ]
    return "\n".join(
        [
            "## ROS overhead: lockstep closed loop over ROS against the bare loop",
            "",
            f"`benchmarks/bench_ros_overhead.py`, {machine_line()}; load average {load} at "
            f"the start. {repeats} repeats of each variant, interleaved; median (lowest-"
            "highest repeat).",
            "",
            f"Method: {STEPS} closed-loop steps of each scenario YAML. Bare: PlantSimulator "
            "and the controller called in one Python loop, playing the setpoints the ROS run "
            "sees. ROS: the installed plant_sim_node (lockstep), mpc_node and setpoint_node "
            "in separate processes via the scenario runner, no bag, once per executor "
            "(`CHEM_APC_EXECUTOR`) and for the baseline tree (its own install and YAML, its "
            "own executor); rate from the plant's first to last step (its log's wall-clock "
            "stamps). Overhead per step = 1/median ROS rate - 1/median bare rate; its ratio "
            "to the floor of the same executor. Floor: a raw rclpy ping-pong between two "
            "processes (`chem_apc.ros.pingpong`, Float64MultiArray, the measurement/move QoS, "
            f"the runner's isolated environment), {PINGS} round trips per repeat.",
            "",
            "| scenario | variant | steps/s | overhead [ms/step] | overhead / floor |",
            "|---|---|---|---|---|",
            *rows,
            "",
            "Floor, raw rclpy round trip between two processes:",
            "",
            *floor_lines,
        ]
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument(
        "--baseline",
        type=Path,
        default=None,
        help="another checkout with its own colcon install (e.g. a worktree of e2c51b7)",
    )
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args()
    load = " ".join(f"{v:.1f}" for v in os.getloadavg())
    variants = [Variant(f"this tree, {ex}", REPO, ex) for ex in EXECUTORS]
    if args.baseline is not None:
        base = args.baseline.resolve()
        commit = subprocess.run(
            ["git", "-C", str(base), "rev-parse", "--short", "HEAD"],
            capture_output=True,
            text=True,
        ).stdout.strip()
        variants.insert(0, Variant(f"{commit or base.name}, single", base, None))
    bare = {n: [] for n in SCENARIOS}
    ros = {n: {v.label: [] for v in variants} for n in SCENARIOS}
    floors = {ex: [] for ex in EXECUTORS}
    for rep in range(args.repeats):
        for ex in EXECUTORS:
            floors[ex].append(ping_pong(ex))
        for name in SCENARIOS:
            bare[name].append(bare_rate(yaml.safe_load(variants[-1].scenario(name))))
            for v in variants:
                ros[name][v.label].append(ros_rate(yaml.safe_load(v.scenario(name)), name, v))
        print(f"repeat {rep + 1}: bare {bare} ros {ros}", flush=True)
    md = markdown(bare, ros, floors, args.repeats, load)
    print(md)
    if args.write_docs:
        write_section("ros_overhead", md)


if __name__ == "__main__":
    main()
