"""The operator's services of a controller node (std_srvs/SetBool), accepted and refused
with the same reasons as the parameters they set, and the setpoint owner's refusal."""

from __future__ import annotations

import pytest
from rcl_interfaces.srv import GetParameters
from rosharness import COLUMN_MPC_YAML, write_yaml
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import SetBool

from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

NODE = "/column/mpc_node"
MPC = COLUMN_MPC_YAML


@pytest.fixture
def mpc(launch, probe, tmp_path):
    proc = launch("mpc_node", write_yaml(tmp_path / "mpc.yaml", MPC), namespace="/column")
    yield proc
    assert proc.signal() == 0, proc.output()


def call(probe, service: str, value: bool) -> SetBool.Response:
    client = probe.node.create_client(SetBool, service)
    assert probe.spin_until(client.service_is_ready, 30.0), service
    return probe.call(client.call_async(SetBool.Request(data=value)))


def parameters(probe, *names: str) -> list:
    client = probe.node.create_client(GetParameters, f"{NODE}/get_parameters")
    assert probe.spin_until(client.service_is_ready, 20.0)
    values = probe.call(client.call_async(GetParameters.Request(names=list(names)))).values
    return [v.bool_value if v.type == 1 else list(v.string_array_value) for v in values]


def test_each_service_sets_its_parameter_and_refuses_like_it(mpc, probe):
    off = call(probe, f"{NODE}/enable", False)
    assert off.success and "off" in off.message
    assert parameters(probe, "enabled") == [False]
    assert call(probe, f"{NODE}/enable", True).success
    assert parameters(probe, "enabled") == [True]

    out = call(probe, f"{NODE}/cv/T_bottom/in_objective", False)
    assert out.success, out.message
    assert parameters(probe, "cv_out_of_objective") == [["T_bottom"]]
    assert call(probe, f"{NODE}/cv/T_bottom/in_objective", True).success
    assert parameters(probe, "cv_out_of_objective") == [[]]

    assert call(probe, f"{NODE}/mv/reflux_flow/in_service", False).success
    assert parameters(probe, "mv_out_of_service") == [["reflux_flow"]]
    # the last MV in service: refused with the parameter's own reason, nothing changed
    refused = call(probe, f"{NODE}/mv/reflux_ratio/in_service", False)
    assert not refused.success
    assert "every MV would be out of service" in refused.message, refused.message
    assert parameters(probe, "mv_out_of_service") == [["reflux_flow"]]
    assert call(probe, f"{NODE}/mv/reflux_flow/in_service", True).success
    assert parameters(probe, "mv_out_of_service") == [[]]


def test_a_setpoint_is_refused_while_another_node_owns_the_targets(mpc, probe):
    from test_mpc_node import set_param

    assert set_param(probe, NODE, "setpoints", [0.5, -0.5]).successful  # nobody owns them
    owner = probe.node.create_publisher(Float64MultiArray, "/column/setpoints", qos.SETPOINTS)
    owner.publish(named_array(("T_top", "T_bottom"), [0.1, 0.2]))
    assert probe.spin_until(lambda: owner.get_subscription_count() >= 1, 20.0)
    refused = set_param(probe, NODE, "setpoints", [0.3, 0.3])
    assert not refused.successful
    assert probe.node.get_name() in refused.reason and "target_source" in refused.reason
    assert set_param(probe, NODE, "target_source", "operator").successful
    assert set_param(probe, NODE, "setpoints", [0.3, 0.3]).successful  # the operator's now
