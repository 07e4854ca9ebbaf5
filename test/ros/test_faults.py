"""Faults and bad input against real node processes (issue 7, points 2 and 3).

Absurd measurements, readbacks and parameters are refused with a reason and change
nothing; restoring a value restores the behaviour; a flood of bad messages gives bounded
diagnostics; a dead plant (both trigger modes) and a quiet controller are reported on the
wall clock. The node processes are shared by the module's tests.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from builtin_interfaces.msg import Time
from rcl_interfaces.msg import ParameterType
from rosgraph_msgs.msg import Clock
from rosharness import NodeProc, Probe, diag_values, get_parameter, write_yaml
from std_msgs.msg import Float64MultiArray
from test_mpc_node import INPUTS, OUTPUTS, FakePlant, set_param

from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

WARN, ERROR = bytes([1]), bytes([2])
MV_LOWER, MV_UPPER = np.array([-2.0, -5.0]), np.array([2.0, 5.0])  # distillation_column
MV_RATE = np.array([0.5, 1.0])  # per interval

MPC = """
/{ns}/mpc_node:
  ros__parameters:
    model: distillation_column
    prediction_horizon: 10
    control_horizon: 5
    setpoints: [0.0, 0.0]
    cv_weights: [10.0, 8.0]
    move_weights: [1.0, 1.0]
    trigger: {trigger}
    measurement_timeout_s: {timeout}
"""

PLANT = """
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: free_running
    real_time_factor: 60.0
    duration: 1.0e6
    controller_timeout_s: 1.0
    initial_state: [2.0, 350.0]
    initial_input: [0.1, 0.0]
"""


class Loop:
    """The shared processes and the probe acting as their plant and controller."""

    def __init__(self, tmp) -> None:
        self.tmp = tmp
        self.probe = Probe()
        self.procs = {
            "column": NodeProc(
                "mpc_node",
                write_yaml(
                    tmp / "column.yaml", MPC.format(ns="column", trigger="measurement", timeout=10)
                ),
                namespace="/column",
                log_dir=tmp,
            ),
            "timed": NodeProc(
                "mpc_node",
                write_yaml(tmp / "timed.yaml", MPC.format(ns="timed", trigger="timer", timeout=1)),
                namespace="/timed",
                extra=["-p", "use_sim_time:=true"],
                log_dir=tmp,
            ),
            "plant": NodeProc("plant_sim_node", write_yaml(tmp / "plant.yaml", PLANT), log_dir=tmp),
        }
        self.column = FakePlant(self.probe, "/column")
        # every status of the nodes, from their own status topics
        self.diag = self.probe.subscribe_status(
            "/column/mpc_node", "/timed/mpc_node", "/cstr/plant_sim_node"
        )
        self.column.connect()

    def output(self) -> str:
        return "\n".join(f"--- {k}\n{p.output()}" for k, p in self.procs.items())

    def statuses(self, node: str, text: str = "", start: int = 0):
        return [
            s
            for m in self.diag[start:]
            for s in m.status
            if s.name.startswith(node) and text in s.message
        ]

    def wait_status(self, node: str, text: str, start: int = 0, timeout: float = 20.0):
        found = self.probe.spin_until(lambda: self.statuses(node, text, start), timeout)
        assert found, f"no '{text}' from {node}:\n{self.output()}"
        return self.statuses(node, text, start)[0]

    def step(self, y, u=None):
        """One measurement to /column/mpc_node; (move, its diagnostics status)."""
        start = len(self.diag)
        move = self.column.send(y, u)
        assert self.probe.spin_until(lambda: self.statuses("/column/mpc_node", "", start), 10.0), (
            self.output()
        )
        return move, self.statuses("/column/mpc_node", "", start)[-1]

    def get(self, node: str, name: str):
        return get_parameter(self.probe, node, name)


@pytest.fixture(scope="module")
def loop(tmp_path_factory):
    rclpy.init(args=[])
    shared = Loop(tmp_path_factory.mktemp("faults"))
    yield shared
    for proc in shared.procs.values():
        proc.close()
    shared.probe.node.destroy_node()
    rclpy.try_shutdown()


def _solved(status) -> None:
    values = diag_values(status)
    assert values["status"] == "optimal", (status.message, values)
    assert values["consecutive_failures"] == "0"


def _d_hat(status) -> np.ndarray:
    return np.array([float(v) for v in diag_values(status)["d_hat"].split(",")])


# ---------------------------------------------------------------- measurements, readbacks
def test_absurd_measurement_is_held_and_never_reaches_the_estimator(loop):
    for _ in range(3):
        move, status = loop.step([0.5, 0.5], [0.0, 0.0])
    _solved(status)
    d_before = _d_hat(status)
    held, status = loop.step([1e300, 0.5])
    assert "measurement refused" in status.message and "T_top = 1e+300" in status.message
    assert status.level == WARN and diag_values(status)["status"] == "not_solved"
    assert np.allclose(held, move)  # the move in force, held
    move, status = loop.step([0.5, 0.5], held)
    _solved(status)
    # the estimate moved by one ordinary step, not by 1e298
    assert np.all(np.abs(_d_hat(status) - d_before) < 1.0), (_d_hat(status), d_before)


@pytest.mark.parametrize("bad", [1e300, math.nan, math.inf])
def test_absurd_readback_is_refused_with_a_diagnostic_and_never_published(loop, bad):
    move, status = loop.step([0.5, 0.5], [0.0, 0.0])
    loop.column.readback.publish(named_array(INPUTS, [bad, 0.0]))
    loop.probe.spin_for(0.1)
    nxt, status = loop.step([0.5, 0.5])
    assert "mv_applied refused" in status.message and "reflux_ratio" in status.message
    assert status.level >= WARN
    assert np.all(nxt >= MV_LOWER) and np.all(nxt <= MV_UPPER)
    # rate-limited from the move kept in force, not from the refused readback
    assert np.all(np.abs(nxt - move) <= MV_RATE + 1e-9)


def test_flood_of_bad_readbacks_gives_one_bounded_diagnostics_message(loop):
    loop.step([0.5, 0.5], [0.0, 0.0])
    for i in range(2000):
        loop.column.readback.publish(named_array(("x", "y"), (float(i), 0.0)))  # misnamed
        loop.column.readback.publish(named_array(INPUTS, (1e300 * (1.0 + i * 1e-3), 0.0)))
    loop.probe.spin_for(0.5)
    _, status = loop.step([0.5, 0.5])
    size = len(status.message)
    assert size < 5000, size
    assert "(x" in status.message and "more notes" in status.message, status.message


# ---------------------------------------------------------------- parameters
@pytest.mark.parametrize(
    "name, bad, reason",
    [
        ("cv_weights", [1e300, 8.0], "<= 1e+06"),
        ("mv_weights", [math.inf, 0.0], "finite"),
        ("move_weights", [1.0, 1e300], "<= 1e+06"),
        ("soft_limit_weight", 1e300, "out of range"),
        ("setpoints", [1e300, 0.0], "plausible range"),
        ("initial_move", [0.0, 0.0], "read-only"),
        ("measurement_timeout_s", math.inf, "out of range"),
    ],
)
def test_absurd_parameter_is_refused_and_changes_nothing(loop, name, bad, reason):
    before = loop.get("/column/mpc_node", name)
    result = set_param(loop.probe, "/column/mpc_node", name, bad)
    assert not result.successful and reason in result.reason, result.reason
    assert loop.get("/column/mpc_node", name) == before
    _, status = loop.step([0.5, 0.5], [0.0, 0.0])
    _solved(status)


def test_restoring_a_weight_restores_the_behaviour(loop):
    assert set_param(loop.probe, "/column/mpc_node", "cv_weights", [1e6, 8.0]).successful
    _, status = loop.step([0.5, 0.5], [0.0, 0.0])
    _solved(status)
    assert set_param(loop.probe, "/column/mpc_node", "cv_weights", [10.0, 8.0]).successful
    assert loop.get("/column/mpc_node", "cv_weights") == [10.0, 8.0]
    for _ in range(3):
        _, status = loop.step([0.5, 0.5], [0.0, 0.0])
        _solved(status)


# ---------------------------------------------------------------- a dead plant
def test_dead_plant_is_reported_on_the_wall_clock_with_measurement_trigger(loop):
    assert set_param(loop.probe, "/column/mpc_node", "measurement_timeout_s", 1.0).successful
    loop.step([0.5, 0.5], [0.0, 0.0])
    start = len(loop.diag)
    silent = loop.wait_status("/column/mpc_node", "plant silent", start)
    assert silent.level == ERROR and float(diag_values(silent)["plant_silent_s"]) > 1.0
    assert set_param(loop.probe, "/column/mpc_node", "measurement_timeout_s", 10.0).successful
    _, status = loop.step([0.5, 0.5], [0.0, 0.0])
    assert "measurements resumed" in status.message


def test_dead_plant_is_reported_on_the_wall_clock_with_timer_trigger(loop):
    timed = FakePlant(loop.probe, "/timed")
    clock = loop.probe.node.create_publisher(Clock, "/clock", qos.CLOCK)
    timed.connect()
    for k in range(4):  # the plant runs: sim time and measurements
        clock.publish(Clock(clock=Time(sec=60 * k)))
        loop.probe.spin_for(0.1)
        timed.meas.publish(named_array(OUTPUTS, [0.2, 0.1]))
        loop.probe.spin_for(0.2)
    assert len(timed.mv) >= 1, loop.output()
    start = len(loop.diag)  # the plant dies: /clock stops with it, sim-time timers stop
    silent = loop.wait_status("/timed/mpc_node", "plant silent", start)
    assert silent.level == ERROR


# ---------------------------------------------------------------- the plant's side
def test_plant_refuses_an_absurd_move_and_holds_the_last(loop):
    pub = loop.probe.node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)
    start = len(loop.diag)
    assert loop.probe.spin_until(lambda: pub.get_subscription_count() > 0, 20.0)
    loop.probe.spin_for(0.3)
    pub.publish(named_array(("F", "Q"), (0.12, 50.0)))
    assert loop.probe.spin_until(
        lambda: any(
            diag_values(s)["u_applied"] == "0.12,50"
            for s in loop.statuses("/cstr/plant_sim_node", "", start)
        ),
        20.0,
    ), loop.output()
    start = len(loop.diag)
    pub.publish(named_array(("F", "Q"), (1e300, 50.0)))
    refused = loop.wait_status("/cstr/plant_sim_node", "implausible input refused", start)
    assert refused.level == WARN and "F = 1e+300" in refused.message
    assert diag_values(refused)["u_applied"] == "0.12,50"
    start = len(loop.diag)
    for i in range(2000):  # a flood: one bounded message per step
        pub.publish(named_array(("F", "Q"), (1e300 * (1.0 + i * 1e-3), 50.0)))
    loop.probe.spin_for(1.0)
    flooded = loop.statuses("/cstr/plant_sim_node", "implausible", start)
    assert flooded and max(len(s.message) for s in flooded) < 5000
    assert any("more notes" in s.message for s in flooded)


def test_plant_reports_a_quiet_controller(loop):
    pub = loop.probe.node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)
    assert loop.probe.spin_until(lambda: pub.get_subscription_count() > 0, 20.0)
    pub.publish(named_array(("F", "Q"), (0.12, 50.0)))
    start = len(loop.diag)
    quiet = loop.wait_status("/cstr/plant_sim_node", "controller quiet", start)
    assert quiet.level == WARN and "last input held" in quiet.message


@pytest.mark.parametrize(
    "bad, reason",
    [([math.inf, 0.0], "finite"), ([1e300, 0.0], "<= 1e+06"), ([100.0, 0.0], "scale")],
)
def test_plant_refuses_absurd_noise_and_changes_nothing(loop, bad, reason):
    from rcl_interfaces.msg import Parameter as ParameterMsg
    from rcl_interfaces.msg import ParameterValue
    from rcl_interfaces.srv import SetParameters

    def set_noise(value):
        client = loop.probe.node.create_client(SetParameters, "/cstr/plant_sim_node/set_parameters")
        assert client.wait_for_service(timeout_sec=20.0)
        pv = ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
        req = SetParameters.Request(parameters=[ParameterMsg(name="process_noise_std", value=pv)])
        return loop.probe.call(client.call_async(req)).results[0]

    before = loop.get("/cstr/plant_sim_node", "process_noise_std")
    result = set_noise(bad)
    assert not result.successful and reason in result.reason, result.reason
    assert loop.get("/cstr/plant_sim_node", "process_noise_std") == before
    assert set_noise([0.01, 0.1]).successful  # a sane value is taken ...
    assert set_noise([0.0, 0.0]).successful  # ... and the original restored
    start = len(loop.diag)
    loop.wait_status("/cstr/plant_sim_node", "", start)  # still stepping
    assert loop.procs["plant"].proc.poll() is None, loop.output()
