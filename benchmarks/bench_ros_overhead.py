"""ROS overhead: lockstep closed-loop steps per second over ROS against the bare loop.

Both variants run the same scenario YAML in this process's run: first the core loop
(PlantSimulator + controller.step, no ROS, no bag), then the installed nodes in separate
processes through the scenario runner (no bag). The ROS rate counts from the plant's
first step to its last, read from its log's wall-clock stamps.

Run after ``. scripts/env.sh``: ``python -m benchmarks.bench_ros_overhead``.
"""

from __future__ import annotations

import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

from benchmarks.report import machine_line, write_section
from chem_apc.config.schema import flatten
from chem_apc.control import controller_from_config
from chem_apc.control.config import controller_values
from chem_apc.sim.config import plant_schema_for, simulator_from_config

REPO = Path(__file__).resolve().parents[1]
STEPS = 300
STAMP = re.compile(r"\[(\d+\.\d+)\]")


def _blocks(scenario: Path) -> tuple[dict, dict, str]:
    doc = yaml.safe_load(scenario.read_text())
    plant_key = next(k for k in doc if k.endswith("plant_sim_node"))
    mpc_key = next(k for k in doc if k.endswith("mpc_node"))
    return (
        flatten(doc[plant_key]["ros__parameters"]),
        flatten(doc[mpc_key]["ros__parameters"]),
        plant_key.rpartition("/")[0],
    )


def bare_rate(scenario: Path) -> float:
    """Closed-loop steps per second of the core loop, with a long enough run."""
    plant_values, mpc_values, _ = _blocks(scenario)
    _, values, model = plant_schema_for(plant_values)
    sim = simulator_from_config(model, values)
    ctrl = controller_from_config(
        model,
        controller_values(mpc_values),
    )
    setpoints = ctrl.settings.setpoints
    y, u = sim.measure(), sim.u.copy()
    start = time.perf_counter()
    for _ in range(STEPS):
        result = ctrl.step(y, setpoints, u)
        step = sim.step(result.u)
        y, u = step.y, step.u_applied
    return STEPS / (time.perf_counter() - start)


def ros_rate(scenario: Path) -> float:
    """Closed-loop steps per second over ROS (lockstep), from the plant's log."""
    doc = yaml.safe_load(scenario.read_text())
    plant_key = next(k for k in doc if k.endswith("plant_sim_node"))
    dt = doc[plant_key]["ros__parameters"].get("sample_time") or None
    from chem_apc.sim.config import model_from_config

    model = model_from_config(flatten(doc[plant_key]["ros__parameters"]))
    doc[plant_key]["ros__parameters"]["duration"] = float(STEPS * (dt or model.sample_time))
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / scenario.name
        path.write_text(yaml.safe_dump(doc))
        out = Path(tmp) / "run"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "chem_apc.ros.scenario_runner",
                str(path),
                "--out",
                str(out),
                "--storage",
                "none",
            ],
            check=True,
            cwd=REPO,
            capture_output=True,
        )
        log = next((out / "logs").glob("*plant_sim_node.log")).read_text().splitlines()
    first = next(line for line in log if "stepping from" in line)
    last = next(line for line in log if "duration reached" in line)
    elapsed = float(STAMP.search(last).group(1)) - float(STAMP.search(first).group(1))
    return STEPS / elapsed


def main() -> None:
    rows = []
    for name in ("distillation_mpc", "cstr_nmpc"):
        scenario = REPO / "config" / f"{name}.yaml"
        bare, ros = bare_rate(scenario), ros_rate(scenario)
        rows.append(f"| {name} | {bare:.0f} | {ros:.0f} | {1e3 / ros - 1e3 / bare:.2f} |")
        print(rows[-1], flush=True)
    write_section(
        "ros_overhead",
        "\n".join(
            [
                "## ROS overhead: lockstep closed loop over ROS against the bare loop",
                "",
                f"`benchmarks/bench_ros_overhead.py`, {machine_line()}.",
                "",
                f"Method: {STEPS} closed-loop steps of each scenario YAML. "
                "Bare: PlantSimulator and "
                "the controller called in one Python loop. ROS: the installed plant_sim_node "
                "(lockstep), mpc_node and setpoint_node in separate processes via the scenario "
                "runner, no bag; rate from the plant's first to last step (its log's wall-clock "
                "stamps). Overhead per step = 1/ROS rate - 1/bare rate.",
                "",
                "| scenario | bare loop [steps/s] | over ROS, lockstep [steps/s] "
                "| overhead [ms/step] |",
                "|---|---|---|---|",
                *rows,
            ]
        ),
    )


if __name__ == "__main__":
    main()
