"""rto_node and pid_node refuse physically implausible values with a diagnostic, as the
controller nodes do: a finite but absurd measurement never reaches the RTO's detector and
estimator, nor a PID loop."""

from __future__ import annotations

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rosharness import diagnostics_text, write_yaml
from std_msgs.msg import Float64MultiArray

from chem_apc.models import create_model
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array

pytestmark = pytest.mark.ros

RTO = """
/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [T, F]
    trigger: period
    period_steps: 1000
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
    upper_every: 10
    kp: [230.0]
    ti: [2.6]
    u_min: [0.0]
    u_max: [1000.0]
"""


def _nominal_outputs(name):
    model = create_model(name)
    x = model.nominal_state()
    return model, model.evaluate_outputs(x, model.nominal_input(), model.nominal_disturbance())


def _feed_until(probe, pub, msg, diags, name_part, needle, timeout=30.0):
    def seen():
        pub.publish(msg)
        return any(needle in text for text in diagnostics_text(diags, name_part))

    return probe.spin_until(seen, timeout)


@pytest.mark.parametrize(
    "node, text, model_name, topic, name_part",
    [
        ("rto_node", RTO, "cstr_rto", "/cstr/measurements", ": rto"),
        ("pid_node", PID, "cstr_rto_jacket", "/cstr/plant/measurements", ": pid"),
    ],
)
def test_absurd_measurement_is_refused_with_a_diagnostic(
    tmp_path, launch, probe, node, text, model_name, topic, name_part
):
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    pub = probe.node.create_publisher(Float64MultiArray, topic, qos.MEASUREMENTS)
    proc = launch(node, write_yaml(tmp_path / "node.yaml", text))
    model, y = _nominal_outputs(model_name)
    absurd = y.copy()
    absurd[0] = 1e300
    msg = named_array(model.output_names, absurd)
    assert _feed_until(probe, pub, msg, diags, name_part, "outside its plausible range"), (
        proc.output()
    )
    refusal = next(
        t for t in diagnostics_text(diags, name_part) if "outside its plausible range" in t
    )
    assert f"{model.output_names[0]} = 1e+300" in refusal
    assert proc.proc.poll() is None, proc.output()  # the node is still up
