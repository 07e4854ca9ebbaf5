"""step_test_node over ROS keeps a CV inside its limits: reactor_column's T_reactor, given
limits 366-374 K (cv_lower/cv_upper) while a +-0.6 K jacket test would swing it +-4.8 K,
is backed off within 10 % of that range (0.8 K) of each limit and never leaves it; the
node says so (WARN, 'backing off jacket_offset', backoffs counted in /diagnostics)."""

from __future__ import annotations

import numpy as np
import pytest
from rosharness import run_scenario, write_yaml

from chem_apc.bags.reader import read_bag

pytestmark = pytest.mark.ros

SCENARIO = """
/unit/plant_sim_node:
  ros__parameters:
    model: reactor_column
    mode: lockstep
    duration: 200.0
    measurement_noise_std: [0.02, 0.002, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    seed: 3
/unit/step_test_node:
  ros__parameters:
    model: reactor_column
    test_mvs: [jacket_offset]
    amplitudes: [0.6]
    switching_time: 20.0
    duration: 200.0
    seed: 4
    watch_cvs: [T_reactor]
    cv_lower: [366.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]
    cv_upper: [374.0, 5.0, 1.0, 1.0, 100.0, 1000.0, 100.0, 1000.0]
"""


def test_step_test_node_backs_off_and_keeps_the_cv_inside_its_limits(tmp_path):
    path = write_yaml(tmp_path / "step.yaml", SCENARIO)
    proc = run_scenario(path, tmp_path / "out", "--no-report")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = read_bag(tmp_path / "out" / "bag")
    temp = data["/unit/measurements"].column("T_reactor")
    assert temp.min() >= 366.0 and temp.max() <= 374.0, (temp.min(), temp.max())
    moves = data["/unit/mv_applied"].column("jacket_offset")
    assert set(np.round(moves, 9)) <= {-0.6, 0.0, 0.6} and np.ptp(moves) > 0  # it tested
    statuses = [r for r in data.diagnostics if r.name.endswith("step_test_node: step_test")]
    warned = [r for r in statuses if r.level == 1 and "backing off jacket_offset" in r.message]
    assert warned and "T_reactor" in warned[0].message
    assert int(statuses[-1].values["backoffs"]) >= 2
