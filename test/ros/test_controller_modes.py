"""Per-variable modes and a user's own controller on the controller node base, each node in
its own process: a CV out of the objective and back, an MV out of service, in a closed
loop with the plant; a toy controller from a temporary folder behind the safety filter."""

from __future__ import annotations

import shutil
import signal
from pathlib import Path

import numpy as np
import pytest
from rosharness import diag_values, write_yaml
from std_msgs.msg import Float64MultiArray
from test_mpc_node import INPUTS, MPC, FakePlant, set_param

from chem_apc.ros import qos

pytestmark = pytest.mark.ros

RATE = np.array([0.5, 1.0])  # the column's rate limits per interval
TOY = Path(__file__).resolve().parents[1] / "unit" / "toy_controller.py"

LOOP = """
/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: lockstep
    lockstep_timeout_s: 2.0
    duration: 100000.0
    seed: 3
"""


def string_array(probe, node, name, values):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterType, ParameterValue
    from rcl_interfaces.srv import SetParameters

    client = probe.node.create_client(SetParameters, f"{node}/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    pv = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=values)
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
    return probe.call(client.call_async(req)).results[0]


class Loop:
    """The probe's view of the running loop: moves and the controller's statuses."""

    def __init__(self, probe):
        self.probe = probe
        self.mv = probe.subscribe(Float64MultiArray, "/column/mv", qos.MOVES)
        self.diag = probe.subscribe_status("/column/mpc_node")  # every step's status

    def mpc(self, start=0):
        return [
            diag_values(s) for m in self.diag[start:] for s in m.status if s.name.endswith(": mpc")
        ]

    def run(self, steps: int) -> int:
        """Spin until ``steps`` more moves arrived; the index of the first of them."""
        k = len(self.mv)
        assert self.probe.spin_until(lambda: len(self.mv) >= k + steps, 60.0)
        return k


@pytest.fixture
def loop(tmp_path, launch, probe):
    scenario = write_yaml(
        tmp_path / "loop.yaml", LOOP + MPC.format(trigger="measurement", enabled="true")
    )
    sim = ["-p", "use_sim_time:=true"]
    nodes = [launch("mpc_node", scenario, namespace="/column", extra=sim)]
    view = Loop(probe)
    nodes.append(launch("plant_sim_node", scenario, namespace="/column"))
    assert probe.spin_until(lambda: len(view.mv) >= 5, 30.0), nodes[0].output()
    yield view
    for node in nodes:
        assert node.signal(signal.SIGINT) == 0, node.output()


def moves(loop, start=0):
    return np.array([m.data for m in loop.mv[start:]])


def test_cv_out_and_back_and_mv_out_of_service_in_closed_loop(loop, probe):
    node = "/column/mpc_node"
    # T_bottom out of the objective, then a setpoint step on both CVs
    assert string_array(probe, node, "cv_out_of_objective", ["T_bottom"]).successful
    assert set_param(probe, node, "setpoints", [-1.5, 1.0]).successful
    d0 = len(loop.diag)
    loop.run(25)
    out = loop.mpc(d0)[-1]
    assert out["cv_out_of_objective"] == "T_bottom"
    top_target, bottom_target = (float(v) for v in out["y_target"].split(","))
    assert abs(top_target + 1.5) < 1e-6  # T_top is tracked...
    assert abs(bottom_target - 1.0) > 0.1  # ...T_bottom's setpoint is ignored
    # put back: its setpoint is tracked again
    assert string_array(probe, node, "cv_out_of_objective", []).successful
    d1 = len(loop.diag)
    loop.run(25)
    back = loop.mpc(d1)[-1]
    assert back["cv_out_of_objective"] == ""
    assert [float(v) for v in back["y_target"].split(",")] == pytest.approx([-1.5, 1.0], abs=1e-6)
    # reflux_flow out of service while the top setpoint steps: it does not move at all
    assert string_array(probe, node, "mv_out_of_service", ["reflux_flow"]).successful
    assert set_param(probe, node, "setpoints", [-0.5, 1.0]).successful
    d2, k2 = len(loop.diag), loop.run(20)
    statuses = loop.mpc(d2)
    held = float(statuses[-1]["held"].split("=")[1])
    after = moves(loop, k2 + 1)  # the first may have been in flight before the change
    assert np.all(after[:, 1] == after[0, 1]) and after[0, 1] == pytest.approx(held, abs=1e-6)
    assert np.ptp(after[:, 0]) > 0.05  # reflux_ratio does the work alone
    # bumpless throughout: within the rate limits, and the controller never needed the
    # safety filter to get there
    all_moves = moves(loop)
    assert np.all(np.abs(np.diff(all_moves, axis=0)) <= RATE + 1e-9)
    every = loop.mpc()
    assert all(s["status"] == "optimal" for s in every)
    assert all(s["safety_interventions"] == "0" for s in every)


def test_unknown_mode_names_are_refused_with_the_reason(tmp_path, launch, probe):
    node = launch(
        "mpc_node",
        write_yaml(tmp_path / "m.yaml", MPC.format(trigger="measurement", enabled="true")),
        namespace="/column",
    )
    FakePlant(probe).connect()
    bad = string_array(probe, "/column/mpc_node", "cv_out_of_objective", ["pressure"])
    assert not bad.successful and "unknown CV" in bad.reason
    every = string_array(probe, "/column/mpc_node", "mv_out_of_service", list(INPUTS))
    assert not every.successful and "enabled" in every.reason
    assert node.signal(signal.SIGINT) == 0


def test_toy_controller_from_a_folder_runs_behind_the_safety_filter(tmp_path, launch, probe):
    module = shutil.copy(TOY, tmp_path / "toy.py")
    text = MPC.format(trigger="measurement", enabled="true").replace(
        "controller: linear", f"controller: toy_proportional\n    controller_module: {module}"
    )
    node = launch("mpc_node", write_yaml(tmp_path / "toy.yaml", text), namespace="/column")
    plant = FakePlant(probe)
    plant.connect()
    u = plant.send([0.4, -0.3], [0.0, 0.0])  # the toy asks for moves of hundreds
    assert np.all(np.abs(u) <= RATE + 1e-12) and np.any(np.abs(u) > 0.4)
    for _ in range(6):
        u_next = plant.send([0.4, -0.3], u)
        assert np.all(np.abs(u_next - u) <= RATE + 1e-12)
        assert np.all(np.abs(u_next) <= np.array([2.0, 5.0]))  # the column's MV limits
        u = u_next
    assert np.any(np.abs(u) == np.array([2.0, 5.0]))  # it is pushed onto a limit
    assert probe.spin_until(lambda: len(plant.mpc_status()) >= 7, 10.0)
    last = diag_values(plant.mpc_status()[-1])
    assert last["status"] == "optimal" and int(last["safety_interventions"]) >= 1
    assert int(last["safety_total"]) >= 7
    assert node.proc.poll() is None
    assert node.signal(signal.SIGINT) == 0
