"""plant_sim_node in its own process, observed and driven by a probe node."""

from __future__ import annotations

import math
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rosgraph_msgs.msg import Clock
from rosharness import diag_values, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import named_array, names_of

pytestmark = pytest.mark.ros

PLANT = """
/cstr/plant_sim_node:
  ros__parameters:
    model: nonlinear_cstr
    mode: {mode}
    real_time_factor: {rtf}
    lockstep_timeout_s: 0.5
    startup_timeout_s: 20.0
    duration: {duration}
    initial_state: [2.0, 350.0]
    initial_input: [0.1, 0.0]
    measurement_noise_std: [0.05, 0.5]
    seed: 3
"""


def plant_yaml(tmp_path, mode="free_running", rtf=60.0, duration=1000.0, extra=""):
    return write_yaml(
        tmp_path / "plant.yaml", PLANT.format(mode=mode, rtf=rtf, duration=duration) + extra
    )


def _set(probe, name: str, value, kind: int):
    client = probe.node.create_client(SetParameters, "/cstr/plant_sim_node/set_parameters")
    assert client.wait_for_service(timeout_sec=20.0)
    pv = ParameterValue(type=kind)
    if kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
        pv.double_array_value = value
    elif kind == ParameterType.PARAMETER_DOUBLE:
        pv.double_value = value
    req = SetParameters.Request(parameters=[ParameterMsg(name=name, value=pv)])
    return probe.call(client.call_async(req)).results[0]


def test_measurements_and_clock_are_named_and_advance(tmp_path, launch, probe):
    plant = launch("plant_sim_node", plant_yaml(tmp_path))
    meas = probe.subscribe(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    clock = probe.subscribe(Clock, "/clock", qos.CLOCK)
    assert probe.spin_until(lambda: len(meas) >= 5 and len(clock) >= 5), plant.output()
    assert names_of(meas[-1]) == ("C", "T")
    assert meas[-1].layout.dim[0].size == 2
    c, t = meas[-1].data
    assert 0.0 < c < 20.0 and 250.0 < t < 500.0
    stamps = [m.clock.sec + m.clock.nanosec * 1e-9 for m in clock]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert stamps[1] - stamps[0] == pytest.approx(30.0)  # 0.5 min per step in seconds
    assert plant.signal(signal.SIGINT) == 0


def test_parameters_accepted_and_refused_with_reason(tmp_path, launch, probe):
    plant = launch("plant_sim_node", plant_yaml(tmp_path))
    ok = _set(probe, "measurement_noise_std", [0.1, 1.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert ok.successful, ok.reason
    neg = _set(probe, "measurement_noise_std", [-0.1, 1.0], ParameterType.PARAMETER_DOUBLE_ARRAY)
    assert not neg.successful and ">= 0" in neg.reason
    ro = _set(probe, "duration", 5.0, ParameterType.PARAMETER_DOUBLE)
    assert not ro.successful and "read-only" in ro.reason.lower()
    high = _set(probe, "disturbances.C_in", 99.0, ParameterType.PARAMETER_DOUBLE)
    assert not high.successful and "30" in high.reason  # the range, as rclpy states it
    dist = _set(probe, "disturbances.C_in", 12.0, ParameterType.PARAMETER_DOUBLE)
    assert dist.successful, dist.reason
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    assert probe.spin_until(
        lambda: any(
            diag_values(s).get("disturbances", "").startswith("12") for m in diags for s in m.status
        )
    ), plant.output()
    assert plant.signal(signal.SIGTERM) == 0


def test_nan_input_is_refused_and_reported(tmp_path, launch, probe):
    plant = launch("plant_sim_node", plant_yaml(tmp_path, mode="lockstep"))
    meas = probe.subscribe(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    pub = probe.node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)
    assert probe.spin_until(lambda: len(meas) >= 1, 30.0), plant.output()
    pub.publish(named_array(("F", "Q"), (math.nan, 0.0)))
    assert probe.spin_until(
        lambda: any("implausible input refused" in s.message for m in diags for s in m.status)
    ), plant.output()
    bad = [s for m in diags for s in m.status if "implausible input refused" in s.message][0]
    assert bad.level == bytes([1])
    assert diag_values(bad)["u_applied"] == "0.1,0"  # the last valid input was kept
    pub.publish(named_array(("Q", "X"), (0.0, 1.0)))
    assert probe.spin_until(
        lambda: any("configured for" in s.message for m in diags for s in m.status)
    ), plant.output()
    assert plant.proc.poll() is None  # still alive
    assert plant.signal(signal.SIGINT) == 0


def test_lockstep_waits_then_holds_on_timeout(tmp_path, launch, probe):
    plant = launch("plant_sim_node", plant_yaml(tmp_path, mode="lockstep"))
    meas = probe.subscribe(Float64MultiArray, "/cstr/measurements", qos.MEASUREMENTS)
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    pub = probe.node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)
    assert probe.spin_until(lambda: len(meas) >= 1, 30.0), plant.output()
    for k in range(5):  # answer five steps as a controller would
        n = len(meas)
        pub.publish(named_array(("F", "Q"), (0.12, 100.0 * k)))
        assert probe.spin_until(lambda n=n: len(meas) > n, 10.0)
    assert len(meas) == 6
    assert probe.spin_until(
        lambda: any("no answer within" in s.message for m in diags for s in m.status), 10.0
    )
    assert plant.signal(signal.SIGINT) == 0


def test_stops_at_duration_with_exit_code_zero(tmp_path, launch, probe):
    plant = launch("plant_sim_node", plant_yaml(tmp_path, rtf=6000.0, duration=5.0))
    assert plant.wait(60.0) == 0, plant.output()
    assert "duration reached after 10 steps" in plant.output()


@pytest.mark.parametrize(
    "line, key",
    [
        ("    bogus_key: 1.0\n", "bogus_key"),
        ("    seed: fast\n", "seed"),
        (
            "    disturbance_schedule.variables: [C_out]\n    disturbance_schedule.times: [1.0]\n"
            "    disturbance_schedule.values: [1.0]\n",
            "C_out",
        ),
    ],
)
def test_bad_yaml_names_the_key_and_exits_non_zero(tmp_path, launch, line, key):
    text = PLANT.format(mode="free_running", rtf=1.0, duration=1.0).replace("    seed: 3\n", "")
    plant = launch("plant_sim_node", write_yaml(tmp_path / "bad.yaml", text + line))
    assert plant.wait(60.0) == 2
    assert key in plant.output() and "configuration error" in plant.output()


def test_missing_model_is_named(tmp_path, launch):
    text = PLANT.format(mode="free_running", rtf=1.0, duration=1.0)
    text = text.replace("    model: nonlinear_cstr\n", "")
    plant = launch("plant_sim_node", write_yaml(tmp_path / "bad.yaml", text))
    assert plant.wait(60.0) == 2
    assert "missing required parameter 'model'" in plant.output()


RTO_HANDSHAKE = (
    "    rto_measurement_topic: rto/measurements\n"
    "    rto_ack_topic: rto/ack\n"
    "    rto_ack_timeout_s: 0.5\n"
)


def test_the_rto_answers_each_step_first_and_a_silent_rto_never_blocks(tmp_path, launch, probe):
    """With the RTO handshake the plant gives the RTO step k first and publishes the
    controller's measurement only after the RTO's ack; once the RTO stops answering, each
    step goes on after rto_ack_timeout_s with a WARN, counted in /diagnostics."""
    yaml_path = plant_yaml(tmp_path, mode="lockstep", duration=4.0, extra=RTO_HANDSHAKE)
    events: list[str] = []
    ack = probe.node.create_publisher(Float64MultiArray, "/cstr/rto/ack", qos.MOVES)
    mv = probe.node.create_publisher(Float64MultiArray, "/cstr/mv", qos.MOVES)

    def on_rto(_msg) -> None:
        events.append("rto")
        if events.count("rto") <= 3:  # the RTO answers the first three steps only
            ack.publish(named_array(("step", "executed"), (0.0, 0.0)))
            events.append("ack")

    def on_measurement(_msg) -> None:
        events.append("meas")
        mv.publish(named_array(("F", "Q"), (0.1, 0.0)))

    probe.node.create_subscription(
        Float64MultiArray, "/cstr/rto/measurements", on_rto, qos.MEASUREMENTS
    )
    probe.node.create_subscription(
        Float64MultiArray, "/cstr/measurements", on_measurement, qos.MEASUREMENTS
    )
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    plant = launch("plant_sim_node", yaml_path)
    assert probe.spin_until(lambda: plant.proc.poll() is not None, 60.0), plant.output()
    assert plant.wait() == 0, plant.output()
    probe.spin_for(0.5)
    # 8 steps of 0.5 min: 9 measurements, each to the RTO first
    assert events == ["rto", "ack", "meas"] * 3 + ["rto", "meas"] * 6, events
    plant_status = [s for m in diags for s in m.status if s.name.endswith(": plant")]
    last = diag_values(plant_status[-1])
    assert (last["rto_sent"], last["rto_acknowledged"], last["rto_ack_timeouts"]) == (
        "9",
        "3",
        "6",
    )
    warned = [s for s in plant_status if "no RTO acknowledgement within 0.5 s" in s.message]
    assert len(warned) == 6 and all(s.level == bytes([1]) for s in warned)


def test_rto_handshake_topics_go_together(tmp_path, launch):
    text = PLANT.format(mode="lockstep", rtf=1.0, duration=1.0)
    plant = launch(
        "plant_sim_node",
        write_yaml(tmp_path / "bad.yaml", text + "    rto_measurement_topic: rto/measurements\n"),
    )
    assert plant.wait(60.0) == 2
    assert "'rto_measurement_topic' and 'rto_ack_topic' go together" in plant.output()
