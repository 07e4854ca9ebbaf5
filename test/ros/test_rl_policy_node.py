"""rl_policy_node in its own process: closed loops with plant_sim_node through the scenario
runner (and mpc_node on the same plant), holds on NaN, stale and out-of-range data."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from rosharness import CONFIG, diag_values, run_scenario, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros


def run(scenario: str, out) -> None:
    """The shipped scenario through the scenario runner; it must succeed and leave a bag."""
    proc = run_scenario(CONFIG / f"{scenario}.yaml", out, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (out / "bag").is_dir()


@pytest.fixture(scope="module")
def cstr_runs(tmp_path_factory):
    """The same plant block driven by rl_policy_node, then by mpc_node."""
    out = {}
    for scenario in ("cstr_rl", "cstr_rl_mpc"):
        folder = tmp_path_factory.mktemp(scenario)
        run(scenario, folder)
        out[scenario] = (folder, read_bag(folder / "bag"))
    return out


def _plant_block(name: str) -> dict:
    return yaml.safe_load((CONFIG / f"{name}.yaml").read_text())["/cstr/plant_sim_node"]


def _iae(data) -> float:
    meas, sp = data["/cstr/measurements"], data["/cstr/targets/schedule"]
    t = meas.t_s / 60.0
    target = np.where(t >= 30.0, 4.5, 5.0)
    assert sp.values[0][0] == 5.0 and sp.values[-1][0] == 4.5
    return float(np.sum(np.abs(meas.column("C")[1:] - target[:-1])) * 0.5)


def test_policy_and_mpc_drive_the_same_scenario_plant(cstr_runs):
    assert _plant_block("cstr_rl") == _plant_block("cstr_rl_mpc")
    iae = {}
    for name, (folder, data) in cstr_runs.items():
        meas, mv = data["/cstr/measurements"], data["/cstr/mv"]
        assert len(meas) == 121 and len(mv) == 121
        assert np.all(mv.column("T") <= 375.0 + 1e-9)  # the CV limit (T_measured = T)
        moves = np.abs(np.diff(mv.column("T")))
        assert np.all(moves <= 5.0 + 1e-9)  # rate limit, 10 K/min x 0.5 min
        assert np.all((mv.column("F") >= 0.05 - 1e-12) & (mv.column("F") <= 0.15 + 1e-12))
        iae[name] = _iae(data)
        assert (folder / "report_cstr").is_dir()
    # the measured-C IAE includes the sensor noise (0.05 mol/L) for both controllers alike
    assert iae["cstr_rl"] <= 1.5 * iae["cstr_rl_mpc"], iae
    policy = [s for s in cstr_runs["cstr_rl"][1].diagnostics if s.name.endswith(": policy")]
    assert policy and all(float(s.values["inference_ms"]) > 0 for s in policy[5:])
    assert {s.values["status"] for s in policy[5:]} == {"optimal"}


def test_batch_policy_runs_the_chapter_batch(tmp_path):
    run("batch_rl", tmp_path)
    data = read_bag(tmp_path / "bag")
    meas, mv = data["/reactor/measurements"], data["/reactor/mv"]
    assert len(meas) == 121
    T = mv.column("T")
    assert np.all(T <= 375.0) and set(np.round(np.diff(T), 9)) <= {-2.0, 0.0, 2.0}
    from chem_apc.learning.oracles import batch_oracle

    oracle = batch_oracle(340.0, 10.0).discrete_value
    final_cb = meas.column("C_B")[-1]  # measured, noise 0.02 mol/L
    assert final_cb >= 0.95 * oracle - 0.06, (final_cb, oracle)


POLICY = """
/cstr/rl_policy_node:
  ros__parameters:
    model: rl_cstr
    policy: cstr_ppo
    setpoints: [5.0]
    trigger: timer
    initial_move: [0.1, 360.0]
"""
OUTPUTS, INPUTS = ("C", "T_measured"), ("F", "T")


def test_nan_stale_and_out_of_range_measurements_hold_with_a_diagnostic(tmp_path, launch, probe):
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    node = launch(
        "rl_policy_node",
        write_yaml(tmp_path / "policy.yaml", POLICY),
        extra=["-p", "use_sim_time:=true"],
    )
    clock = probe.node.create_publisher(Clock, "/clock", qos.CLOCK)
    meas = probe.node.create_publisher(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    back = probe.node.create_publisher(Float64MultiArray, "/cstr/mv_applied", qos.MOVES)
    mv = probe.subscribe(Float64MultiArray, "/cstr/mv", qos.MOVES)
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    # every endpoint matched, both ways (in a long suite discovery of one lags the others)
    assert probe.spin_until(
        lambda: (
            meas.get_subscription_count() > 0
            and back.get_subscription_count() > 0
            and clock.get_subscription_count() > 0
            and probe.node.count_publishers("/diagnostics") > 0
        ),
        30.0,
    )
    probe.spin_for(0.3)

    def statuses():
        return [s for m in diag for s in m.status if s.name.endswith(": policy")]

    def tick(k: int, y=None):
        clock.publish(Clock(clock=Time(sec=30 * k)))
        probe.spin_for(0.1)
        if y is not None:
            back.publish(named_array(INPUTS, [0.1, 360.0]))
            meas.publish(named_array(OUTPUTS, y))
        probe.spin_for(0.3)

    for k in range(3):
        tick(k, [6.0, 360.0])
    assert probe.spin_until(
        lambda: any(s.values and diag_values(s)["status"] == "optimal" for s in statuses()), 10.0
    )
    solved = [s for s in statuses() if diag_values(s)["status"] == "optimal"][-1]
    assert float(diag_values(solved)["inference_ms"]) > 0
    assert "safety_interventions" in diag_values(solved)

    n = len(mv)
    tick(3, [math.nan, 360.0])
    assert probe.spin_until(lambda: any("not finite" in s.message for s in statuses()), 10.0)
    assert len(mv) > n and np.allclose(mv[-1].data, [0.1, 360.0])  # held

    tick(4, [15.0, 360.0])  # C error of 10 mol/L: far outside the training range
    tick(5)  # the timer acts on it at the next interval
    assert probe.spin_until(lambda: any("training range" in s.message for s in statuses()), 10.0)
    held = [s for s in statuses() if "training range" in s.message][-1]
    assert diag_values(held)["status"] == "not_solved"

    for k in range(6, 13):  # the clock runs on, the measurements stop
        tick(k)
    assert probe.spin_until(lambda: any("stale" in s.message for s in statuses()), 10.0)
    stale = [s for s in statuses() if "stale" in s.message][-1]
    assert diag_values(stale)["status"] == "not_solved"
    assert np.allclose(mv[-1].data, [0.1, 360.0])
    assert node.signal(signal.SIGINT) == 0


def test_wrong_model_for_the_policy_exits_with_a_clear_error(tmp_path, launch):
    text = POLICY.replace("model: rl_cstr", "model: batch_reactor")
    node = launch("rl_policy_node", write_yaml(tmp_path / "bad.yaml", text))
    assert node.wait(60.0) == 2
    assert "trained on model 'rl_cstr'" in node.output()
