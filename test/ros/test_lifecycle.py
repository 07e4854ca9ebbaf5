"""Managed nodes driven over their lifecycle services, as ``ros2 lifecycle set`` does:
unconfigured -> configure -> inactive -> activate -> active -> deactivate -> cleanup ->
configure again -> shutdown; a refused configure; the transition events."""

from __future__ import annotations

import pytest
from lifecycle_msgs.msg import Transition, TransitionEvent
from lifecycle_msgs.srv import ChangeState, GetState
from rcl_interfaces.srv import ListParameters
from rclpy.qos import QoSProfile
from rosharness import COLUMN_MPC_YAML, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

NODE = "/column/mpc_node"
MPC = COLUMN_MPC_YAML
OUTPUTS = ("T_top", "T_bottom")
INPUTS = ("reflux_ratio", "reflux_flow")


class Lifecycle:
    """The lifecycle services of one node, called from the probe."""

    def __init__(self, probe, node: str) -> None:
        self.probe = probe
        self.change = probe.node.create_client(ChangeState, f"{node}/change_state")
        self.get = probe.node.create_client(GetState, f"{node}/get_state")
        self.params = probe.node.create_client(ListParameters, f"{node}/list_parameters")
        assert probe.spin_until(lambda: self.change.service_is_ready(), 30.0)

    def state(self) -> str:
        return self.probe.call(self.get.call_async(GetState.Request())).current_state.label

    def set(self, label: str) -> bool:
        request = ChangeState.Request(transition=Transition(label=label))
        return self.probe.call(self.change.call_async(request), timeout=60.0).success

    def parameters(self) -> list[str]:
        return list(self.probe.call(self.params.call_async(ListParameters.Request())).result.names)


def _moves_after_measurement(probe, pub, moves, n: int = 3) -> int:
    """Publish ``n`` measurements; how many moves came back."""
    before = len(moves)
    for _ in range(n):
        pub.publish(named_array(OUTPUTS, [0.0, 0.0]))
        probe.spin_for(0.3)
    return len(moves) - before


def test_a_node_goes_through_its_lifecycle_over_the_services(launch, probe, tmp_path):
    proc = launch(
        "mpc_node",
        write_yaml(tmp_path / "mpc.yaml", MPC),
        namespace="/column",
        extra=["-p", "autostart:=false"],
    )
    events = []
    probe.node.create_subscription(
        TransitionEvent, f"{NODE}/transition_event", events.append, QoSProfile(depth=20)
    )
    moves: list = []
    probe.node.create_subscription(Float64MultiArray, "/column/mv", moves.append, qos.MOVES)
    meas = probe.node.create_publisher(Float64MultiArray, "/column/measurements", qos.MEASUREMENTS)
    node = Lifecycle(probe, NODE)

    assert node.state() == "unconfigured"
    assert "prediction_horizon" not in node.parameters()  # nothing configured yet
    assert node.set("configure") and node.state() == "inactive"
    assert "prediction_horizon" in node.parameters()
    assert probe.spin_until(lambda: meas.get_subscription_count() >= 1, 20.0)
    assert _moves_after_measurement(probe, meas, moves) == 0  # inactive: no moves

    assert node.set("activate") and node.state() == "active"
    assert _moves_after_measurement(probe, meas, moves) == 3
    assert node.set("deactivate") and node.state() == "inactive"
    assert _moves_after_measurement(probe, meas, moves) == 0

    assert node.set("cleanup") and node.state() == "unconfigured"
    assert "prediction_horizon" not in node.parameters()  # released with the controller
    assert node.set("configure") and node.state() == "inactive"  # from the file again
    assert node.set("activate")
    assert _moves_after_measurement(probe, meas, moves) == 3

    assert node.set("shutdown")
    assert proc.wait(30.0) == 0  # finalized: the process ends cleanly
    probe.spin_for(0.3)
    goals = [e.goal_state.label for e in events]
    assert goals[:4] == ["configuring", "inactive", "activating", "active"], goals
    assert goals[-2:] == ["shuttingdown", "finalized"], goals


def test_a_refused_configure_leaves_the_node_unconfigured_with_the_reason(launch, probe, tmp_path):
    bad = MPC.replace("    controller: linear\n", "    controller: linear\n    bogus_key: 1.0\n")
    proc = launch(
        "mpc_node",
        write_yaml(tmp_path / "bad.yaml", bad),
        namespace="/column",
        extra=["-p", "autostart:=false"],
    )
    node = Lifecycle(probe, NODE)
    assert not node.set("configure")
    assert node.state() == "unconfigured"
    assert not node.set("configure")  # the same file: refused again, the same way
    out = proc.output()
    assert "configure failed, still unconfigured" in out
    assert "unknown parameter(s) ['bogus_key']" in out
    assert proc.proc.poll() is None  # still there for the orchestrator
    assert proc.signal() == 0


@pytest.mark.parametrize(
    ("executable", "params", "extra"),
    [
        ("plant_sim_node", "cstr_nmpc.yaml", []),
        ("rto_node", "cstr_rto_hierarchy.yaml", []),
        ("pid_node", "cstr_pid_hierarchy.yaml", []),
        ("setpoint_node", "cstr_nmpc.yaml", []),
        # no DCS behind it: configure starts the client, which keeps trying to connect
        ("opcua_gateway_node", "cstr_opcua.yaml", ["-p", "allow_insecure_connection:=true"]),
    ],
)
def test_every_node_kind_is_managed(launch, probe, executable, params, extra):
    from rosharness import CONFIG

    namespace = "/cstr"
    extra = ["-p", "autostart:=false", *extra]
    launch(executable, CONFIG / params, namespace=namespace, extra=extra)
    node = Lifecycle(probe, f"{namespace}/{executable}")
    assert node.state() == "unconfigured"
    assert node.set("configure") and node.state() == "inactive"
    assert node.set("activate") and node.state() == "active"
    assert node.set("deactivate") and node.set("cleanup")
    assert node.state() == "unconfigured"
