"""pid_node is as safe as the controller nodes (issue 22, point 3), against real processes:
plant_sim_node (cstr_rto_jacket, lockstep) and pid_node, with the probe as the upper
controller (it answers every relayed measurement with its current move).

An implausible setpoint or pass-through value is refused whole and never reaches the
plant; every bad tuning is refused with a reason and changes nothing; a gain that made the
loop bang between its limits, once restored, restores control within a few steps. The
node is configured for the RTO handshake but no rto_node runs: no upper step waits for it.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from rosharness import NodeProc, Probe, get_parameter, write_yaml
from std_msgs.msg import Float64MultiArray
from test_mpc_node import set_param

from chem_apc.models import create_model
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array, parse_named_array

pytestmark = pytest.mark.ros

WARN = bytes([1])
PID_NODE = "/cstr/pid_node"

PLANT = """
/cstr/plant/plant_sim_node:
  ros__parameters:
    model: cstr_rto_jacket
    mode: lockstep
    lockstep_timeout_s: 20.0
    duration: 1.0e5
    measurement_noise_std: [0.0005, 0.0005, 0.5, 0.5, 0.5, 0.05, 0.0]
    seed: 3
"""

PID = """
/cstr/pid_node:
  ros__parameters:
    model: cstr_rto_jacket
    plant_prefix: plant/
    loop_setpoints: [T]
    loop_measurements: [T]
    loop_outputs: [Q]
    pass_through: [F]
    upper_outputs: [conversion, selectivity, product_rate, byproduct_rate, heating_power]
    upper_every: 1
    rto_measurement_topic: rto/measurements  # no rto_node runs: pid_node must not wait
    rto_ack_topic: rto/ack
    kp: [230.0]
    ti: [2.6]
    u_min: [0.0]
    u_max: [1000.0]
"""

JACKET = create_model("cstr_rto_jacket")
T_SP, F_NOM = 380.0, 3.8


class Rig:
    """The two processes and the probe as their upper controller."""

    def __init__(self, tmp) -> None:
        self.probe = Probe()
        self.procs = [
            NodeProc(
                "plant_sim_node",
                write_yaml(tmp / "plant.yaml", PLANT),
                namespace="/cstr/plant",
                log_dir=tmp,
            ),
            NodeProc("pid_node", write_yaml(tmp / "pid.yaml", PID), log_dir=tmp),
        ]
        self.move = [T_SP, F_NOM]
        node = self.probe.node
        self.pub = node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)
        node.create_subscription(
            Float64MultiArray, "/cstr/measurements", self._answer, qos.MEASUREMENTS
        )
        self.plant_mv: list[np.ndarray] = []
        self.plant_y: list[np.ndarray] = []
        node.create_subscription(
            Float64MultiArray,
            "/cstr/plant/mv",
            lambda m: self.plant_mv.append(parse_named_array(m, JACKET.input_names, "mv")),
            qos.MOVES,
        )
        node.create_subscription(
            Float64MultiArray,
            "/cstr/plant/measurements",
            lambda m: self.plant_y.append(parse_named_array(m, JACKET.output_names, "y")),
            qos.MEASUREMENTS,
        )
        self.diag = self.probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)

    def _answer(self, _msg) -> None:
        self.pub.publish(named_array(("T", "F"), self.move))

    def output(self) -> str:
        return "\n".join(f"--- {p.log.name}\n{p.output()}" for p in self.procs)

    def run(self, steps: int) -> None:
        """Spin until the plant has received ``steps`` more moves."""
        goal = len(self.plant_mv) + steps
        assert self.probe.spin_until(lambda: len(self.plant_mv) >= goal, 60.0), self.output()

    def pid_statuses(self, start: int = 0, text: str = ""):
        return [
            s
            for m in self.diag[start:]
            for s in m.status
            if s.name.startswith(PID_NODE) and text in s.message
        ]

    def get(self, name: str):
        return get_parameter(self.probe, PID_NODE, name)


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    rclpy.init(args=[])
    shared = Rig(tmp_path_factory.mktemp("pid_safety"))
    shared.run(20)  # started, the loop holding T near its setpoint
    yield shared
    for proc in shared.procs:
        proc.close()
    shared.probe.node.destroy_node()
    rclpy.try_shutdown()


def _q_and_t(rig, last: int) -> tuple[np.ndarray, np.ndarray]:
    iq, it = JACKET.index("inputs", "Q"), JACKET.index("outputs", "T")
    q = np.array([u[iq] for u in rig.plant_mv[-last:]])
    t = np.array([y[it] for y in rig.plant_y[-last:]])
    return q, t


@pytest.mark.parametrize(
    "move, needle",
    [
        ((1.0e300, F_NOM), "T = 1e+300 K is outside its plausible range [280, 420]"),
        ((1000.0, F_NOM), "T = 1000 K is outside its plausible range [280, 420]"),
        ((T_SP, 1.0e300), "F = 1e+300 m3/h is outside its plausible range"),
        ((T_SP, -5.0), "F = -5 m3/h is outside its plausible range"),
        ((math.nan, F_NOM), "is not finite"),
    ],
)
def test_implausible_setpoint_and_pass_through_values_are_refused(rig, move, needle):
    start, first = len(rig.diag), len(rig.plant_mv)
    rig.move = list(move)
    try:
        rig.run(10)
    finally:
        rig.move = [T_SP, F_NOM]
    refused = rig.pid_statuses(start, "upper move refused")
    assert refused and all(s.level == WARN for s in refused), rig.output()
    assert needle in refused[0].message, refused[0].message
    lo, hi = JACKET.bounds("inputs")
    sent = np.array(rig.plant_mv[first:])
    assert np.all(sent >= lo) and np.all(sent <= hi), sent  # nothing absurd reached it
    ifl = JACKET.index("inputs", "F")
    assert np.allclose(sent[:, ifl], F_NOM)  # the last good pass-through value held
    _, t = _q_and_t(rig, 10)
    assert np.all(np.abs(t - T_SP) < 5.0), t  # the setpoint in force stayed 380 K
    rig.run(5)
    assert not rig.pid_statuses(len(rig.diag) - 2, "upper move refused")  # good again


@pytest.mark.parametrize(
    "name, bad, reason",
    [
        ("kp", [1.0e300], "kp of loop 'T' = 1e+300 kW/K is outside its range"),
        ("kp", [0.0], "not 0"),
        ("kp", [math.nan], "'kp' must not be NaN"),
        ("kp", [230.0, 1.0], "one value per loop"),
        ("ti", [0.0], "'ti' must be > 0"),
        ("ti", [-1.0], "'ti' must be > 0"),
        ("ti", [1.0e-4], "outside [0.025, 25000] h"),
        ("td", [-1.0], "'td' must be >= 0"),
        ("td", [1.0e300], "td of loop 'T' = 1e+300 h is outside [0, 25000] h"),
        ("u_min", [-1.0e9], "within the physical range of plant input Q [0, 1000] kW"),
        ("u_max", [2000.0], "within the physical range of plant input Q [0, 1000] kW"),
        ("u_min", [1000.0], "u_min < u_max"),
        ("rate_limit", [0.0], "'rate_limit' must be > 0"),
        ("rate_limit", [-5.0], "'rate_limit' must be > 0"),
        ("upper_timeout_s", -1.0, "out of range Min: 0.0, Max: 3600.0"),
        ("upper_timeout_s", 1.0e9, "out of range Min: 0.0, Max: 3600.0"),
    ],
)
def test_every_bad_parameter_is_refused_with_a_reason(rig, name, bad, reason):
    before = rig.get(name)
    result = set_param(rig.probe, PID_NODE, name, bad)
    assert not result.successful and reason in result.reason, result.reason
    assert rig.get(name) == before
    q, _ = _q_and_t(rig, 1)
    rig.run(3)
    q, _ = _q_and_t(rig, 3)
    assert np.all((q >= 0.0) & (q <= 1000.0))


def test_an_infinite_integral_time_and_rate_limit_are_accepted_by_name(rig):
    for name, value in (("ti", [math.inf]), ("rate_limit", [math.inf]), ("ti", [2.6])):
        result = set_param(rig.probe, PID_NODE, name, value)
        assert result.successful, result.reason
    rig.run(3)


def test_restoring_kp_restores_control_within_a_few_steps(rig):
    rig.run(20)
    q, t = _q_and_t(rig, 10)
    assert np.all(np.abs(t - T_SP) < 3.0) and np.all((q > 0.0) & (q < 1000.0)), (q, t)
    assert set_param(rig.probe, PID_NODE, "kp", [7000.0]).successful  # near its largest
    rig.run(40)
    q, _ = _q_and_t(rig, 40)
    banging = np.mean((q == 0.0) | (q == 1000.0))
    assert banging > 0.5, q  # the noise alone drives Q from limit to limit
    assert set_param(rig.probe, PID_NODE, "kp", [230.0]).successful
    rig.run(15)
    q, t = _q_and_t(rig, 10)  # 5 steps after the restore, then 10 more
    assert np.all((q > 0.0) & (q < 1000.0)), q  # off the limits: no wound-up integrator
    assert np.all(np.abs(t - T_SP) < 3.0), t


def test_an_absent_rto_is_warned_about_once_and_never_waited_for(rig):
    rig.run(5)
    warned = rig.pid_statuses(0, "no RTO (its reader or writer is gone)")
    assert len(warned) == 1 and warned[0].level == WARN, rig.output()
    last = {kv.key: kv.value for kv in rig.pid_statuses()[-1].values}
    assert last["rto_present"] == "0" and last["rto_ack_timeouts"] == "0", last
    assert int(last["rto_absent_steps"]) >= 5, last
