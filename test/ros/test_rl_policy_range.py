"""rl_policy_node outside the policy's training range (real nodes in their own processes):
a setpoint it was not trained on is refused and escalated to ERROR; with a fallback NMPC
in the YAML that controller takes over and hands back; every unusable artifact stops the
node at start with one [FATAL] line naming the file and 'policy'."""

from __future__ import annotations

import json
import math
import shutil
import signal

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosharness import CONFIG, diag_values, run_scenario, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.bags.reader import read_bag
from chem_apc.learning.policy import shipped_path
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

OUTPUTS, INPUTS = ("C", "T_measured"), ("F", "T")
NODE = """
/cstr/rl_policy_node:
  ros__parameters:
    model: rl_cstr
    policy: {policy}
    setpoints: [6.7]
    max_consecutive_holds: 2
    initial_move: [0.1, 360.0]
"""


def _set_setpoints(probe, values: list[float]):
    client = probe.node.create_client(SetParameters, "/cstr/rl_policy_node/set_parameters")
    assert client.wait_for_service(timeout_sec=30.0)
    pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=values)
    req = SetParameters.Request(parameters=[ParameterMsg(name="setpoints", value=pv)])
    return probe.call(client.call_async(req)).results[0]


def test_a_setpoint_outside_the_trained_range_is_held_then_reported_at_error(
    tmp_path, launch, probe
):
    """6.7 mol/L lies inside the setpoint feature's range (4.0-7.0) but outside the
    setpoints the policy was trained on (4.5-6.5): refused, ERROR from the 2nd hold;
    the edge 6.5 is accepted."""
    node = launch("rl_policy_node", write_yaml(tmp_path / "p.yaml", NODE.format(policy="cstr_ppo")))
    meas = probe.node.create_publisher(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    back = probe.node.create_publisher(Float64MultiArray, "/cstr/mv_applied", qos.MOVES)
    diag = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    # every endpoint matched, both ways (in a long suite discovery of one lags the others)
    assert probe.spin_until(
        lambda: (
            meas.get_subscription_count() > 0
            and back.get_subscription_count() > 0
            and probe.node.count_publishers("/diagnostics") > 0
        ),
        60.0,
    ), node.output()
    probe.spin_for(0.3)

    def statuses():
        return [s for m in diag for s in m.status if s.name.endswith(": policy")]

    def sample(n_before: int):
        back.publish(named_array(INPUTS, [0.1, 360.0]))
        probe.spin_for(0.1)
        meas.publish(named_array(OUTPUTS, [6.0, 360.0]))
        assert probe.spin_until(lambda: len(statuses()) > n_before, 15.0), node.output()

    for k in range(4):
        sample(k)
    held = statuses()
    assert [diag_values(s)["status"] for s in held] == ["not_solved"] * 4
    assert [s.level[0] if isinstance(s.level, bytes) else s.level for s in held] == [
        1,
        2,
        2,
        2,
    ]
    assert all("trained on [4.5, 6.5]" in s.message for s in held)
    assert [diag_values(s)["consecutive_failures"] for s in held] == ["1", "2", "3", "4"]
    assert all(np.allclose(json.loads(f"[{diag_values(s)['u']}]"), [0.1, 360.0]) for s in held)
    assert _set_setpoints(probe, [6.5]).successful
    sample(4)
    ok = statuses()[-1]
    assert diag_values(ok)["status"] == "optimal" and diag_values(ok)["consecutive_failures"] == "0"
    assert node.signal(signal.SIGINT) == 0
    assert "[ERROR]" in node.output() and "trained setpoints C in [4.5, 6.5]" in node.output()


def test_a_fallback_nmpc_takes_over_outside_the_range_and_hands_back(tmp_path):
    """config/cstr_rl_fallback.yaml: 5.0 (policy), 7.2 at 10 min (outside: the NMPC),
    6.0 at 20 min (the policy again), plant and node in lockstep through the runner."""
    proc = run_scenario(CONFIG / "cstr_rl_fallback.yaml", tmp_path, "--no-report", timeout=300)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    data = read_bag(tmp_path / "bag")
    policy = [s for s in data.diagnostics if s.name.endswith(": policy")]
    t_min = np.array([s.t_s for s in policy]) / 60.0
    charge = np.array([s.values["in_charge"] for s in policy])
    assert set(charge[t_min < 10.0]) == {"policy"}
    assert set(charge[(t_min >= 10.0) & (t_min < 20.0)]) == {"nonlinear"}
    assert set(charge[t_min >= 20.0]) == {"policy"}
    fallback = [s for s, c in zip(policy, charge) if c == "nonlinear"]
    assert all(s.level == 1 and "trained on [4.5, 6.5]" in s.message for s in fallback)
    assert {s.values["status"] for s in policy} == {"optimal"}
    meas, mv = data["/cstr/measurements"], data["/cstr/mv"]
    C, t = meas.column("C"), meas.t_s / 60.0
    assert np.mean(C[(t > 18.0) & (t <= 20.0)]) > 6.85  # beyond what the policy was trained on
    assert abs(np.mean(C[t > 25.0]) - 6.0) < 0.15
    assert np.all(np.abs(np.diff(mv.column("T"))) <= 5.0 + 1e-9)  # bumpless: rate limit held
    assert np.all(mv.column("T") <= 375.0 + 1e-9)


def _nan_clip(stem):
    path = stem.with_suffix(".json")
    config = json.loads(path.read_text())
    config["observation_scaling"]["clip"] = math.nan
    path.write_text(json.dumps(config))


def _truncated(stem):
    pt = stem.with_suffix(".pt")
    pt.write_bytes(pt.read_bytes()[:1000])


CASES = {
    "nan_clip": (_nan_clip, ".json", "'observation_scaling.clip' is not a finite number"),
    "truncated_pt": (_truncated, ".pt", "not a readable torch state dict"),
}


def test_unusable_policy_files_stop_the_node_with_one_line_naming_the_file(tmp_path, launch):
    """The two cases of the issue, started together (each its own process); the unit
    tests (test_learning_artifact.py) cover the 29 others through the same path."""
    nodes = {}
    for case, (corrupt, ext, needle) in CASES.items():
        stem = tmp_path / case / "policy"
        stem.parent.mkdir()
        for suffix in (".json", ".pt"):
            shutil.copy(shipped_path("cstr_ppo").with_suffix(suffix), stem.with_suffix(suffix))
        corrupt(stem)
        params = write_yaml(tmp_path / f"{case}.yaml", NODE.format(policy=stem))
        nodes[case] = (launch("rl_policy_node", params), stem.with_suffix(ext), needle)
    params = write_yaml(tmp_path / "empty.yaml", NODE.format(policy="''"))
    nodes["empty"] = (launch("rl_policy_node", params), "'policy' ''", "shipped name")
    for case, (node, where, needle) in nodes.items():
        code, out = node.wait(90.0), node.output()
        assert code == 2, (case, out)
        fatal = [line for line in out.splitlines() if line.startswith("[FATAL]")]
        assert len(fatal) == 1 and "Traceback" not in out, (case, out)
        assert str(where) in fatal[0] and needle in fatal[0], (case, fatal[0])
        assert "'policy'" in fatal[0], (case, fatal[0])
