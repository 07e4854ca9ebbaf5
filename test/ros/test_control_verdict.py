"""A run's exit code says whether control worked (issue 18, deliverable 1), and the bag's
run status says what the exit code says (issue 22, deliverable 2).

The user's heated tank (examples/user_plant) under mpc_node with a user
``controller_module`` (faulty_controllers.py) that raises, holds, or drives the level
past the model's 3 m bound while reporting every step solved: each run exits 5 with
one line naming the node, the count and the first message, in the bag's status and in
the report's header. The linear MPC on the same plant exits 0 with status ``complete``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from rosharness import REPO, run_scenario, write_yaml

from chem_apc.bags.reader import read_bag
from chem_apc.ros.scenario_runner import EXIT_CONTROL_FAILED, EXIT_OK

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
SCENARIO = """
/tank/plant_sim_node:
  ros__parameters:
    model: heated_tank
    model_module: {plant}
    mode: lockstep
    duration: 16.0                 # min: 16 steps of 1 min
    initial_state: [2.5, 330.0]
    measurement_noise_std: [0.002, 0.1]
/tank/mpc_node:
  ros__parameters:
    model: heated_tank
    model_module: {plant}
    controller: {controller}
    controller_module: {controllers}
    prediction_horizon: 10
    control_horizon: 3
    setpoints: [2.5, 330.0]
"""


def _scenario(tmp_path: Path, controller: str) -> Path:
    plant = tmp_path / "heated_tank.py"
    shutil.copy(REPO / "examples" / "user_plant" / "heated_tank.py", plant)
    module = '""' if controller == "linear" else HERE / "faulty_controllers.py"
    text = SCENARIO.format(plant=plant, controller=controller, controllers=module)
    return write_yaml(tmp_path / f"{controller}.yaml", text)


def _failed_lines(stderr: str) -> list[str]:
    return [line for line in stderr.splitlines() if line.startswith("FAILED: control: ")]


@pytest.mark.parametrize(
    ("controller", "expected"),
    [
        ("raising", "/tank/mpc_node: 15 of 17 steps held, fell back or raised, 15 of them raised"),
        ("holding", "/tank/mpc_node: 17 of 17 steps held, fell back or raised"),
        ("diverging", "/tank/mpc_node: CV h outside the model's bounds [0.05, 3]"),
    ],
)
def test_a_broken_controller_fails_the_run_with_its_own_code(tmp_path, controller, expected):
    out = tmp_path / "out"
    proc = run_scenario(_scenario(tmp_path, controller), out)
    assert proc.returncode == EXIT_CONTROL_FAILED, proc.stdout + proc.stderr
    lines = _failed_lines(proc.stderr)
    assert len(lines) == 1 and expected in lines[0], proc.stderr
    assert "FAILED: " + lines[0][len("FAILED: ") :] in proc.stderr
    status = read_bag(out / "bag").run_status
    assert status == "control failed: " + lines[0][len("FAILED: control: ") :]
    report = (out / "report_tank" / "report.md").read_text()
    assert f"**Control failed**: {status}." in report
    if controller == "raising":
        assert "first: controller step raised ValueError('shape mismatch in step 3')" in status
        log = (out / "logs" / "tank_mpc_node.log").read_text()
        assert log.count("Traceback (most recent call last)") == 1, log  # once, not 15 times
        assert "faulty_controllers.py" in log
        errors = [
            r
            for r in read_bag(out / "bag").diagnostics
            if r.name.startswith("/tank/mpc_node") and r.level == 2
        ]
        assert len(errors) == 15
    if controller == "holding":
        assert "first: no feasible move found; holding" in status
    if controller == "diverging":
        assert "by more than 0.006" in status and "first: h = 3.0" in status


def test_a_good_controller_still_exits_0_and_its_bag_says_complete(tmp_path):
    out = tmp_path / "out"
    proc = run_scenario(_scenario(tmp_path, "linear"), out, "--no-report")
    assert proc.returncode == EXIT_OK, proc.stdout + proc.stderr
    assert read_bag(out / "bag").run_status == "complete"
    info = subprocess.run(
        [sys.executable, "-m", "chem_apc.bags.cli", "info", str(out / "bag")],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert info.stdout.splitlines()[0] == "run status: complete", info.stdout


def test_the_thresholds_are_scenario_keys(tmp_path):
    """With max_bad_step_share 1 the holding controller passes; a bad value is refused."""
    path = _scenario(tmp_path, "holding")
    text = path.read_text() + "scenario_runner:\n  ros__parameters:\n    max_bad_step_share: 1.0\n"
    proc = run_scenario(write_yaml(path, text), tmp_path / "out", "--no-report")
    assert proc.returncode == EXIT_OK, proc.stdout + proc.stderr
    bad = text.replace("max_bad_step_share: 1.0", "max_bad_step_share: 2.0")
    proc = run_scenario(write_yaml(tmp_path / "bad.yaml", bad), tmp_path / "out2")
    assert proc.returncode == 2 and "max_bad_step_share = 2.0 is invalid" in proc.stderr


def test_the_replay_judges_its_controllers(tmp_path):
    """The golden column's plant side replayed into the holding controller: its steps are
    judged as the runner judges a run (python -m chem_apc.ros.replay exits 5 on them)."""
    from chem_apc.bags.golden import golden_dir
    from chem_apc.ros.replay import replay

    golden = golden_dir("distillation_mpc")
    text = (golden / "scenario.yaml").read_text()
    module = HERE / "faulty_controllers.py"
    text = text.replace(
        "    controller: linear\n", f"    controller: holding\n    controller_module: {module}\n"
    )
    outcome = replay(golden, write_yaml(tmp_path / "holding.yaml", text), tmp_path, 5.0)
    assert len(outcome.control) == 1, outcome.control
    assert outcome.control[0].startswith("/column/mpc_node: ")
    assert outcome.control[0].endswith("first: no feasible move found; holding")
