"""setpoint_node: latched targets, a schedule on sim time, run-time changes."""

from __future__ import annotations

import signal

import pytest
from builtin_interfaces.msg import Time
from rcl_interfaces.srv import GetParameters
from rosgraph_msgs.msg import Clock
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
    schedule:
      variables: [T]
      times: [10.0]
      values: [355.0]
"""


def test_schedule_latching_and_parameter(tmp_path, launch, probe):
    node = launch(
        "setpoint_node",
        write_yaml(tmp_path / "sp.yaml", YAML),
        namespace="/unit",
        extra=["-p", "use_sim_time:=true"],
    )
    clock = probe.node.create_publisher(Clock, "/clock", qos.CLOCK)
    early = probe.subscribe(Float64MultiArray, "/unit/setpoints", qos.SETPOINTS)
    assert probe.spin_until(lambda: len(early) >= 1, 30.0), node.output()
    assert names_of(early[0]) == ("C", "T") and list(early[0].data) == [5.0, 360.0]
    for minute in (5, 9):  # before the scheduled time nothing changes
        clock.publish(Clock(clock=Time(sec=60 * minute)))
        probe.spin_for(0.3)
    assert len(early) == 1
    clock.publish(Clock(clock=Time(sec=600)))
    assert probe.spin_until(lambda: len(early) >= 2, 10.0)
    assert list(early[-1].data) == [5.0, 355.0]
    # a late subscriber (a restarted controller) gets the current targets at once
    late = []
    probe.node.create_subscription(Float64MultiArray, "/unit/setpoints", late.append, qos.SETPOINTS)
    assert probe.spin_until(lambda: len(late) >= 1, 10.0)
    assert list(late[0].data) == [5.0, 355.0]
    client = probe.node.create_client(GetParameters, "/unit/setpoint_node/get_parameters")
    assert client.wait_for_service(timeout_sec=10.0)
    reply = probe.call(client.call_async(GetParameters.Request(names=["setpoints"])))
    assert list(reply.values[0].double_array_value) == [5.0, 355.0]
    assert node.signal(signal.SIGINT) == 0
