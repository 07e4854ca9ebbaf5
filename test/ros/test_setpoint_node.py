"""setpoint_node: latched targets and run-time changes."""

from __future__ import annotations

import signal

import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosharness import write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import names_of

pytestmark = pytest.mark.ros

YAML = """
/unit/setpoint_node:
  ros__parameters:
    names: [C, T]
    setpoints: [5.0, 360.0]
"""


def test_latched_targets_and_run_time_change(tmp_path, launch, probe):
    node = launch("setpoint_node", write_yaml(tmp_path / "sp.yaml", YAML), namespace="/unit")
    early = probe.subscribe(Float64MultiArray, "/unit/setpoints", qos.SETPOINTS)
    assert probe.spin_until(lambda: len(early) >= 1, 30.0), node.output()
    assert names_of(early[0]) == ("C", "T") and list(early[0].data) == [5.0, 360.0]
    client = probe.node.create_client(SetParameters, "/unit/setpoint_node/set_parameters")
    assert client.wait_for_service(timeout_sec=10.0)
    value = ParameterValue(
        type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[5.0, 355.0]
    )
    bad = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=[5.0])
    for pv, ok in ((bad, False), (value, True)):
        req = SetParameters.Request(parameters=[ParameterMsg(name="setpoints", value=pv)])
        result = probe.call(client.call_async(req)).results[0]
        assert result.successful is ok, result.reason
    assert (
        "one value per name"
        in probe.call(
            client.call_async(
                SetParameters.Request(parameters=[ParameterMsg(name="setpoints", value=bad)])
            )
        )
        .results[0]
        .reason
    )
    assert probe.spin_until(lambda: len(early) >= 2, 10.0)
    assert list(early[-1].data) == [5.0, 355.0]
    # a late subscriber (a restarted controller) gets the current targets at once
    late = []
    probe.node.create_subscription(Float64MultiArray, "/unit/setpoints", late.append, qos.SETPOINTS)
    assert probe.spin_until(lambda: len(late) >= 1, 10.0)
    assert len(late) == 1 and list(late[0].data) == [5.0, 355.0]
    assert node.signal(signal.SIGINT) == 0
