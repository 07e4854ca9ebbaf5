"""A monitor started beside a recorded run (an operator view, a probe) subscribes to the
plant's measurements too: the plant must still wait for the runner's recorder, not for any
reader, or the bag misses the first steps (seen as exit 3 with the operator view)."""

from __future__ import annotations

import pytest
from rosharness import run_scenario, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.ros import qos

pytestmark = pytest.mark.ros

SCENARIO = """
/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: free_running
    real_time_factor: 600.0             # a 1 min step every 0.1 s of wall time
    duration: 20.0
    seed: 2

/column/mpc_node:
  ros__parameters:
    model: distillation_column
    controller: linear
    prediction_horizon: 10
    control_horizon: 5
    setpoints: [0.0, 0.0]

scenario_runner:
  ros__parameters:
    timeout_s: 120.0
"""


def test_a_monitor_beside_the_run_does_not_start_the_plant_before_the_recorder(tmp_path, probe):
    probe.subscribe(Float64MultiArray, "/column/measurements", qos.MEASUREMENTS)
    run = run_scenario(write_yaml(tmp_path / "s.yaml", SCENARIO), tmp_path / "run")
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    bag = read_bag(tmp_path / "run" / "bag")
    assert len(bag["/column/measurements"]) == 21  # 20 steps + the initial measurement
