"""mpc_node in its own process: parameters, operator switch, bad data, restart."""

from __future__ import annotations

import math
import signal

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosharness import diag_values, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import named_array, names_of

pytestmark = pytest.mark.ros

MPC = """
/column/mpc_node:
  ros__parameters:
    model: distillation_column
    controller: linear
    prediction_horizon: 10
    control_horizon: 5
    setpoints: [0.0, 0.0]
    cv_weights: [10.0, 8.0]
    move_weights: [1.0, 1.0]
    trigger: {trigger}
    enabled: {enabled}
"""
OUTPUTS = ("T_top", "T_bottom")
INPUTS = ("reflux_ratio", "reflux_flow")


def mpc_yaml(tmp_path, trigger="measurement", enabled="true", extra=""):
    return write_yaml(tmp_path / "mpc.yaml", MPC.format(trigger=trigger, enabled=enabled) + extra)


def set_param(probe, node: str, name: str, value):
    client = probe.node.create_client(SetParameters, f"{node}/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    pv = ParameterValue()
    if isinstance(value, bool):
        pv.type, pv.bool_value = ParameterType.PARAMETER_BOOL, value
    elif isinstance(value, str):
        pv.type, pv.string_value = ParameterType.PARAMETER_STRING, value
    elif isinstance(value, int):
        pv.type, pv.integer_value = ParameterType.PARAMETER_INTEGER, value
    elif isinstance(value, float):
        pv.type, pv.double_value = ParameterType.PARAMETER_DOUBLE, value
    else:
        pv.type, pv.double_array_value = ParameterType.PARAMETER_DOUBLE_ARRAY, list(value)
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
    return probe.call(client.call_async(req)).results[0]


class FakePlant:
    """The probe as the plant: publishes measurements and the MV readback."""

    def __init__(self, probe, ns="/column"):
        self.probe = probe
        self.meas = probe.node.create_publisher(
            Float64MultiArray, f"{ns}/measurements", qos.MEASUREMENTS
        )
        self.readback = probe.node.create_publisher(
            Float64MultiArray, f"{ns}/mv_applied", qos.MOVES
        )
        self.mv = probe.subscribe(Float64MultiArray, f"{ns}/mv", qos.MOVES)
        self.diag = probe.subscribe_status(f"{ns}/mpc_node")  # every step's status

    def connect(self):
        assert self.probe.spin_until(lambda: self.meas.get_subscription_count() > 0, 30.0)
        self.probe.spin_for(0.3)

    def send(self, y, u=None, wait_mv=True):
        if u is not None:
            self.readback.publish(named_array(INPUTS, u))
            self.probe.spin_for(0.05)
        n, nd = len(self.mv), len(self.diag)
        self.meas.publish(named_array(OUTPUTS, y))
        if wait_mv:
            assert self.probe.spin_until(lambda: len(self.mv) > n, 10.0), "no move"
            return np.array(self.mv[-1].data)
        assert self.probe.spin_until(lambda: len(self.diag) > nd, 10.0), "no diagnostics"
        return None

    def mpc_status(self):
        return [s for m in self.diag for s in m.status if s.name.endswith(": mpc")]


def test_parameters_accepted_and_refused(tmp_path, launch, probe):
    node = launch("mpc_node", mpc_yaml(tmp_path), namespace="/column")
    plant = FakePlant(probe)
    plant.connect()
    ok = set_param(probe, "/column/mpc_node", "cv_weights", [20.0, 8.0])
    assert ok.successful, ok.reason
    neg = set_param(probe, "/column/mpc_node", "cv_weights", [-1.0, 8.0])
    assert not neg.successful and ">= 0" in neg.reason
    crossed = set_param(probe, "/column/mpc_node", "mv_lower", [1.0, -5.0])
    crossed2 = set_param(probe, "/column/mpc_node", "mv_upper", [0.5, 5.0])
    assert crossed.successful, crossed.reason
    assert not crossed2.successful and "must not exceed" in crossed2.reason
    wide = set_param(probe, "/column/mpc_node", "mv_upper", [3.0, 5.0])
    assert not wide.successful and "physical range" in wide.reason
    horizon = set_param(probe, "/column/mpc_node", "prediction_horizon", 20)
    assert not horizon.successful and "read-only" in horizon.reason.lower()
    u = plant.send([0.0, 0.0], [0.0, 0.0])
    # the raised lower limit is in force at the next step: reflux_ratio climbs toward it at
    # its rate limit (0.5 per interval) from the current 0
    assert u[0] == pytest.approx(0.5, abs=1e-6)
    assert node.signal(signal.SIGINT) == 0


def test_off_publishes_nothing_and_switching_on_is_bumpless(tmp_path, launch, probe):
    node = launch("mpc_node", mpc_yaml(tmp_path, enabled="false"), namespace="/column")
    plant = FakePlant(probe)
    plant.connect()
    current = np.array([0.8, -2.0])  # the operator left the MVs here
    for _ in range(3):
        plant.send([0.3, -0.2], current, wait_mv=False)
    assert len(plant.mv) == 0
    assert set_param(probe, "/column/mpc_node", "setpoints", [-1.5, 1.0]).successful
    assert set_param(probe, "/column/mpc_node", "enabled", True).successful
    u = plant.send([0.3, -0.2], current)
    # bumpless: the first move starts from the current MVs, within the rate limits
    assert np.all(np.abs(u - current) <= np.array([0.5, 1.0]) + 1e-6)
    assert np.any(np.abs(u - current) > 1e-3)  # and the controller does act
    assert node.signal(signal.SIGINT) == 0


def test_nan_and_misnamed_measurements_hold_and_say_why(tmp_path, launch, probe):
    node = launch("mpc_node", mpc_yaml(tmp_path), namespace="/column")
    plant = FakePlant(probe)
    plant.connect()
    u0 = plant.send([0.5, 0.5], [0.0, 0.0])
    # the readback says u0 is in force (two topics are not ordered: give it time to land)
    plant.readback.publish(named_array(INPUTS, u0))
    plant.probe.spin_for(0.3)
    held = plant.send([math.nan, 0.5])
    assert np.allclose(held, u0)
    assert probe.spin_until(
        lambda: any("not finite" in s.message for s in plant.mpc_status()), 10.0
    )
    n = len(plant.mv)
    plant.meas.publish(named_array(("T_top", "pressure"), (0.1, 1.0)))
    assert probe.spin_until(
        lambda: any("configured for" in s.message for s in plant.mpc_status()), 10.0
    )
    assert probe.spin_until(lambda: len(plant.mv) > n, 5.0)
    assert np.allclose(plant.mv[-1].data, u0)
    assert node.proc.poll() is None
    assert node.signal(signal.SIGTERM) == 0


def test_stale_measurement_is_not_solved_on(tmp_path, launch, probe):
    node = launch(
        "mpc_node",
        mpc_yaml(tmp_path, trigger="timer"),
        namespace="/column",
        extra=["-p", "use_sim_time:=true"],
    )
    from builtin_interfaces.msg import Time
    from rosgraph_msgs.msg import Clock

    clock = probe.node.create_publisher(Clock, "/clock", qos.CLOCK)
    plant = FakePlant(probe)
    plant.connect()
    for k in range(3):  # fresh measurements each minute of sim time
        clock.publish(Clock(clock=Time(sec=60 * k)))
        probe.spin_for(0.1)
        plant.meas.publish(named_array(OUTPUTS, [0.2, 0.1]))
        probe.spin_for(0.2)
    assert len(plant.mv) >= 1  # the timer solved on the fresh measurements
    for k in range(3, 9):  # the clock runs on, the measurements stop
        clock.publish(Clock(clock=Time(sec=60 * k)))
        probe.spin_for(0.2)
    assert probe.spin_until(lambda: any("stale" in s.message for s in plant.mpc_status()), 10.0)
    stale = [s for s in plant.mpc_status() if "stale" in s.message][-1]
    assert diag_values(stale)["status"] == "not_solved"
    assert node.signal(signal.SIGINT) == 0


def test_restarted_controller_gets_current_setpoint_and_continues(tmp_path, launch, probe):
    scenario = write_yaml(
        tmp_path / "loop.yaml",
        """
/column/plant_sim_node:
  ros__parameters:
    model: distillation_column
    mode: lockstep
    lockstep_timeout_s: 0.3
    duration: 100000.0
/column/setpoint_node:
  ros__parameters:
    names: [T_top, T_bottom]
    setpoints: [0.0, 0.0]
"""
        + MPC.format(trigger="measurement", enabled="true")
        + "    wait_for_setpoints: true\n",
    )
    sp_node = launch(
        "setpoint_node", scenario, namespace="/column", extra=["-p", "use_sim_time:=true"]
    )
    mpc = launch("mpc_node", scenario, namespace="/column", extra=["-p", "use_sim_time:=true"])
    plant = launch("plant_sim_node", scenario, namespace="/column")
    mv = probe.subscribe(Float64MultiArray, "/column/mv", qos.MOVES)
    diag = probe.subscribe_status("/column/mpc_node", "/column/plant_sim_node")
    assert probe.spin_until(lambda: len(mv) >= 5, 30.0), mpc.output() + plant.output()
    assert set_param(probe, "/column/setpoint_node", "setpoints", [-1.5, 1.0]).successful
    probe.spin_for(1.0)
    mpc.proc.kill()  # killed mid-run
    mpc.wait(10.0)
    k = len(diag)
    assert probe.spin_until(  # the plant holds its last input meanwhile, and says so
        lambda: any(
            "no answer within" in s.message
            for m in diag[k:]
            for s in m.status
            if s.name.endswith(": plant")
        ),
        15.0,
    ), plant.output()
    restarted = launch(
        "mpc_node", scenario, namespace="/column", extra=["-p", "use_sim_time:=true"]
    )
    k = len(diag)

    def solved():
        return [
            diag_values(s)
            for m in diag[k:]
            for s in m.status
            if s.name.endswith(": mpc") and diag_values(s).get("status") == "optimal"
        ]

    assert probe.spin_until(lambda: len(solved()) >= 5, 30.0), restarted.output()
    # every solve of the restarted controller used the latched current setpoint, none the
    # YAML's [0, 0]: it held the move until the setpoint arrived
    assert all(v["setpoints"] == "-1.5,1" for v in solved())
    assert names_of(mv[-1]) == INPUTS
    for proc in (restarted, plant, sp_node):
        assert proc.signal(signal.SIGINT) == 0, proc.output()


def test_failed_solves_fall_back_then_hold_with_error(tmp_path, launch, probe):
    node = launch(
        "mpc_node", mpc_yaml(tmp_path, extra="    max_iterations: 1\n"), namespace="/column"
    )
    plant = FakePlant(probe)
    plant.connect()
    plant.send([0.0, 0.0], [0.0, 0.0])
    for _ in range(4):  # the setpoint step cannot be solved in one OSQP iteration
        plant.send([0.0, 0.0])
    assert set_param(probe, "/column/mpc_node", "setpoints", [-1.5, 1.0]).successful
    for _ in range(4):
        plant.send([0.0, 0.0])
    assert probe.spin_until(lambda: len(plant.mpc_status()) >= 9, 10.0)
    statuses = [(diag_values(s)["status"], s.level) for s in plant.mpc_status()]
    assert ("fallback_shifted", bytes([1])) in statuses
    assert ("fallback_hold", bytes([2])) in statuses
    assert node.proc.poll() is None  # never an exception out of the node
    assert node.signal(signal.SIGINT) == 0


def test_late_controller_takes_its_active_target_source_only(tmp_path, launch, probe):
    """Four latched writers (operator, schedule, RTO, the shared 'setpoints'); a controller
    started after all of them acts on the active source's current targets only, and a
    switch of source at run time takes the new source's latched targets (CVs and MVs)."""
    operator = write_yaml(
        tmp_path / "op.yaml",
        """
/column/setpoint_node:
  ros__parameters:
    names: [T_top, T_bottom]
    setpoints: [-1.0, 0.5]
    topic: targets/operator
""",
    )
    sp_node = launch("setpoint_node", operator, namespace="/column")
    others = {
        "/column/setpoints": ((OUTPUTS), (0.3, 0.3)),
        "/column/targets/schedule": (("T_bottom",), (-0.7,)),
        "/column/targets/rto": (("T_top", "reflux_flow"), (0.7, 1.2)),
    }
    pubs = {}
    for topic, (names, values) in others.items():
        pubs[topic] = probe.node.create_publisher(Float64MultiArray, topic, qos.SETPOINTS)
        pubs[topic].publish(named_array(names, values))
    extra = "    wait_for_setpoints: true\n    target_source: operator\n"
    node = launch("mpc_node", mpc_yaml(tmp_path, extra=extra), namespace="/column")
    plant = FakePlant(probe)
    plant.connect()

    def last():
        return diag_values(plant.mpc_status()[-1])

    plant.send([0.0, 0.0], [0.0, 0.0])
    for _ in range(50):  # it holds until the operator's latched targets have arrived
        assert probe.spin_until(lambda: len(plant.mpc_status()) >= 1, 10.0)
        if last()["status"] == "optimal":
            break
        assert "waiting for the first message on 'targets/operator'" in (
            plant.mpc_status()[-1].message
        )
        probe.spin_for(0.1)
        plant.send([0.0, 0.0])
    assert last()["status"] == "optimal", last()
    assert (last()["setpoints"], last()["mv_targets"]) == ("-1,0.5", "nan,nan")
    assert last()["target_source"] == "operator"
    ok = set_param(probe, "/column/mpc_node", "target_source", "rto")
    assert ok.successful, ok.reason
    probe.spin_for(0.5)  # the latched RTO targets arrive
    plant.send([0.0, 0.0])
    assert probe.spin_until(lambda: last()["target_source"] == "rto", 10.0)
    # the RTO names T_top and reflux_flow: T_bottom keeps the operator's setpoint
    assert (last()["setpoints"], last()["mv_targets"]) == ("0.7,0.5", "nan,1.2")
    pubs["/column/targets/rto"].publish(named_array(("T_top", "pressure"), (0.1, 1.0)))
    probe.spin_for(0.3)
    plant.send([0.0, 0.0])
    assert probe.spin_until(
        lambda: any("this node takes any of" in s.message for s in plant.mpc_status()), 10.0
    )
    assert last()["setpoints"] == "0.7,0.5"  # the bad message changed nothing
    second = probe.node.create_publisher(Float64MultiArray, "/column/targets/rto", qos.SETPOINTS)
    probe.spin_for(0.3)
    second.publish(named_array(("T_top",), (0.6,)))
    probe.spin_for(0.3)
    plant.send([0.0, 0.0])
    assert probe.spin_until(
        lambda: any("2 publishers write" in s.message for s in plant.mpc_status()), 10.0
    )
    bad = set_param(probe, "/column/mpc_node", "target_source", "radio")
    assert not bad.successful and "must be one of" in bad.reason
    for proc in (node, sp_node):
        assert proc.signal(signal.SIGINT) == 0, proc.output()
