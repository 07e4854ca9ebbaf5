"""A user's own plant (examples/user_plant, loaded from a temporary folder) closed loop
under mpc_node, with the linear and the nonlinear MPC, through the scenario runner.

The physical check is independent of the controller: at the steady state it reaches, the
outflow balances the inflow (F = c_v sqrt(h)) and the heater balances the inlet's cooling
(P = F rho cp (T - T_in) / 60), computed from the model's constants by hand.
"""

from __future__ import annotations

import math
import shutil

import pytest
from rosharness import REPO, run_scenario, write_yaml

from chem_apc.bags.reader import read_bag

pytestmark = pytest.mark.ros

SCENARIO = """
/tank/plant_sim_node:
  ros__parameters:
    model: heated_tank
    model_module: {module}
    mode: lockstep
    duration: 40.0                 # min: 40 steps of 1 min
    initial_state: [0.8, 310.0]
/tank/mpc_node:
  ros__parameters:
    model: heated_tank
    model_module: {module}
    controller: {controller}
    prediction_horizon: 15
    control_horizon: 5
    setpoints: [1.2, 330.0]
    cv_weights: [10.0, 10.0]
    move_weights: [0.1, 0.1]
"""

C_V, RHO, CP, T_IN = 0.2, 1000.0, 4.18, 300.0  # heated_tank.py's constants


@pytest.mark.parametrize("controller", ["linear", "nonlinear"])
def test_user_plant_closed_loop_reaches_its_balanced_steady_state(tmp_path, controller):
    module = tmp_path / "my_plant" / "heated_tank.py"
    module.parent.mkdir()
    shutil.copy(REPO / "examples" / "user_plant" / "heated_tank.py", module)
    path = write_yaml(tmp_path / "tank.yaml", SCENARIO.format(module=module, controller=controller))
    proc = run_scenario(path, tmp_path / "out", "--no-report")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = read_bag(tmp_path / "out" / "bag")
    meas, applied = data["/tank/measurements"], data["/tank/mv_applied"]
    h, temp = meas.column("h")[-1], meas.column("T")[-1]
    flow, power = applied.column("F")[-1], applied.column("P")[-1]
    assert h == pytest.approx(1.2, abs=0.02) and temp == pytest.approx(330.0, abs=0.5)
    assert flow == pytest.approx(C_V * math.sqrt(h), rel=0.02)
    assert power == pytest.approx(flow * RHO * CP * (temp - T_IN) / 60.0, rel=0.03)
