"""rto_node in its own process, on a real plant_sim_node (the chapter's CSTR, section 3.2).

The published targets are checked against the optimum found independently (closed-form
steady state, SciPy's bounded scalar search on the flow at the temperature bound, which a
dense grid in test_economic.py shows is where the optimum is).
"""

from __future__ import annotations

import copy
import math
import signal

import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.msg import ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters, SetParametersAtomically
from rosharness import diag_values, write_yaml
from scipy.optimize import brentq, minimize_scalar
from std_msgs.msg import Float64MultiArray

from chem_apc.models import create_model
from chem_apc.ros import qos
from chem_apc.ros.messages import named_array, names_of

pytestmark = pytest.mark.ros

EVERY_TARGET = copy.copy(qos.SETPOINTS)
EVERY_TARGET.depth = 100
"""Latched like the targets, but a deep reader history: the probe, busy with a flood of
measurements, must not lose a target to its own depth-1 queue (the test counts them)."""

PLANT = """
/cstr/plant_sim_node:
  ros__parameters:
    model: cstr_rto
    mode: free_running
    real_time_factor: 18000.0     # 0.25 h per 0.05 s
    startup_timeout_s: 20.0
    min_subscribers: 1
    duration: 10.0                # h (40 steps)
"""

RTO = """
/cstr/rto_node:
  ros__parameters:
    model: cstr_rto
    target_names: [T, F]
    trigger: period
    period_steps: 5
"""

V, X_MIN = 10.0, 0.85


def _k(T):
    return 1.2e10 * math.exp(-75000.0 / (8.314 * T)) + 3.5e9 * math.exp(-68000.0 / (8.314 * T))


def _profit(T, F, feed_price=50.0):
    """Closed-form CSTR profit [$/h] (the chapter's prices)."""
    k1 = 1.2e10 * math.exp(-75000.0 / (8.314 * T))
    k2 = 3.5e9 * math.exp(-68000.0 / (8.314 * T))
    tau = V / F
    c_a = 1000.0 / (1 + (k1 + k2) * tau)
    heat = F * 1000.0 * 4.18 * (T - 298.0) / 3600.0
    return 150 * F * k1 * tau * c_a + 40 * F * k2 * tau * c_a - feed_price * F * 1000 - 0.08 * heat


def _conversion(T, F):
    kt = _k(T) * V / F
    return kt / (1 + kt)


def _independent_optimum(feed_price=50.0):
    """F* at T = 380 K: the best flow with conversion >= 0.85 (bounded scalar search)."""
    f_max = min(5.0, brentq(lambda F: _conversion(380.0, F) - X_MIN, 0.5, 50.0))
    res = minimize_scalar(
        lambda F: -_profit(380.0, F, feed_price),
        bounds=(0.5, f_max),
        method="bounded",
        options={"xatol": 1e-9},
    )
    return res.x, -res.fun


def _set(probe, params: list[tuple[str, object, int]], atomic: bool = False):
    """SetParameters (what ``ros2 param set`` calls), or SetParametersAtomically for a
    change of several parameters that are only consistent together."""
    srv, name = (
        (SetParametersAtomically, "set_parameters_atomically")
        if atomic
        else (SetParameters, "set_parameters")
    )
    client = probe.node.create_client(srv, f"/cstr/rto_node/{name}")
    assert client.wait_for_service(timeout_sec=20.0)
    msgs = []
    for name, value, kind in params:
        pv = ParameterValue(type=kind)
        if kind == ParameterType.PARAMETER_DOUBLE:
            pv.double_value = value
        elif kind == ParameterType.PARAMETER_DOUBLE_ARRAY:
            pv.double_array_value = value
        elif kind == ParameterType.PARAMETER_STRING_ARRAY:
            pv.string_array_value = value
        msgs.append(ParameterMsg(name=name, value=pv))
    answer = probe.call(client.call_async(srv.Request(parameters=msgs)))
    return [answer.result] if atomic else answer.results


def _targets(msg) -> dict[str, float]:
    return dict(zip(names_of(msg), msg.data))


def test_targets_price_change_infeasible_hold_and_late_joiner(tmp_path, launch, probe):
    rto = launch("rto_node", write_yaml(tmp_path / "rto.yaml", RTO))
    targets = probe.subscribe(Float64MultiArray, "/cstr/targets/rto", EVERY_TARGET)
    econ = probe.subscribe(Float64MultiArray, "/cstr/rto/economics", EVERY_TARGET)
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    plant = launch("plant_sim_node", write_yaml(tmp_path / "plant.yaml", PLANT))
    assert probe.spin_until(lambda: len(targets) >= 1, 40.0), rto.output() + plant.output()

    # 1. the published optimum is the independent one: T on its bound, F where X = 0.85
    f_star, p_star = _independent_optimum()
    first = _targets(targets[-1])
    assert set(first) == {"T", "F"}
    assert first["T"] == pytest.approx(380.0, abs=1e-4)
    assert first["F"] == pytest.approx(f_star, rel=1e-5)
    assert f_star == pytest.approx(3.81, abs=0.01)  # SEED_NOTES: about 36.0 k$/h at 3.81
    assert probe.spin_until(lambda: len(econ) >= 1, 10.0)
    e = _targets(econ[-1])
    assert e["status"] == 0.0 and e["held"] == 0.0
    assert e["profit"] == pytest.approx(p_star, rel=1e-6)
    assert e["margin.conversion"] == pytest.approx(0.0, abs=1e-6)  # active constraint

    # 2. a price change by parameter re-optimises at once (feed 50 -> 60 $/kg)
    n = len(targets)
    bad = _set(probe, [("model_parameters.feed_price", math.nan, ParameterType.PARAMETER_DOUBLE)])
    assert not bad[0].successful and "NaN" in bad[0].reason
    ok = _set(probe, [("model_parameters.feed_price", 60.0, ParameterType.PARAMETER_DOUBLE)])
    assert ok[0].successful, ok[0].reason
    assert probe.spin_until(lambda: len(targets) > n, 10.0), rto.output()
    f_new, p_new = _independent_optimum(feed_price=60.0)
    changed = _targets(targets[-1])
    assert changed["F"] == pytest.approx(f_new, rel=1e-4)
    assert abs(changed["F"] - first["F"]) > 1.0
    assert probe.spin_until(
        lambda: _targets(econ[-1])["profit"] == pytest.approx(p_new, rel=1e-6), 10.0
    )

    # 3. limits that leave no feasible steady state: the targets are kept, with a diagnostic
    held_before = _targets(targets[-1])
    res = _set(
        probe,
        [
            ("limit_names", ["F"], ParameterType.PARAMETER_STRING_ARRAY),
            ("limit_lower", [4.9], ParameterType.PARAMETER_DOUBLE_ARRAY),
            ("limit_upper", [5.0], ParameterType.PARAMETER_DOUBLE_ARRAY),
        ],
        atomic=True,
    )
    assert all(r.successful for r in res), [r.reason for r in res]
    assert probe.spin_until(lambda: _targets(econ[-1])["held"] == 1.0, 10.0)
    assert _targets(econ[-1])["status"] == 1.0  # infeasible
    assert _targets(targets[-1]) == pytest.approx(held_before, rel=1e-9)
    assert probe.spin_until(
        lambda: any(
            "keep the previous targets" in s.message and diag_values(s).get("held") == "True"
            for m in diags
            for s in m.status
            if "rto" in s.name
        ),
        10.0,
    )
    # the detector's power is in the diagnostics, per variable, beside max_drift
    values = diag_values([s for m in diags for s in m.status if "rto" in s.name][-1])
    assert (
        "conversion=" in values["ss_min_detectable_drift"] and "conversion=" in values["ss_window"]
    )
    assert "ss_undetermined" in values and "ss_max_drift" in values
    refused = _set(probe, [("limit_lower", [6.0], ParameterType.PARAMETER_DOUBLE_ARRAY)])
    assert not refused[0].successful and "lower" in refused[0].reason

    # 4. a controller that starts late gets the current targets at once (latched)
    late: list = []
    probe.node.create_subscription(
        Float64MultiArray, "/cstr/targets/rto", late.append, qos.SETPOINTS
    )
    assert probe.spin_until(lambda: len(late) >= 1, 10.0)
    assert _targets(late[0]) == pytest.approx(held_before, rel=1e-9)
    assert rto.signal(signal.SIGINT) == 0


MEASURED_RTO = """
/unit/rto_node:
  ros__parameters:
    model: reactor_column
    target_names: [T_reactor, reflux_ratio]
    trigger: period
    period_steps: 1000            # the first measurement only; the rest by the feed
    ack_topic: rto/ack
    measured_disturbances: [feed_rate]
    disturbance_tolerance: [0.1]
"""


def test_measured_disturbances_refused_or_reoptimised(tmp_path, launch, probe):
    """rto_node takes the plant's measured feed: an implausible value is refused with a
    diagnostic (no new targets), a plausible change beyond the tolerance re-optimises on
    that measurement, before the acknowledgement."""
    model = create_model("reactor_column")
    y = [v.nominal for v in model.outputs]
    targets = probe.subscribe(Float64MultiArray, "/unit/targets/rto", EVERY_TARGET)
    acks = probe.subscribe(Float64MultiArray, "/unit/rto/ack", qos.MOVES)
    diags = probe.subscribe(DiagnosticArray, "/diagnostics", qos.DIAGNOSTICS)
    pubs = {
        name: probe.node.create_publisher(Float64MultiArray, f"/unit/{name}", profile)
        for name, profile in (
            ("mv_applied", qos.MOVES),
            ("disturbances", qos.MEASUREMENTS),
            ("measurements", qos.MEASUREMENTS),
        )
    }
    rto = launch("rto_node", write_yaml(tmp_path / "rto.yaml", MEASURED_RTO), namespace="/unit")
    assert probe.spin_until(
        lambda: (
            all(p.get_subscription_count() >= 1 for p in pubs.values())
            and probe.node.count_publishers("/unit/targets/rto") >= 1
        ),
        60.0,
    ), rto.output()
    probe.spin_for(0.5)

    def step(feed: float) -> None:
        n = len(acks)
        pubs["mv_applied"].publish(named_array(model.input_names, [0.0, 0.0]))
        pubs["disturbances"].publish(named_array(["feed_rate"], [feed]))
        probe.spin_for(0.05)  # the plant's order: disturbances before the measurement
        pubs["measurements"].publish(named_array(model.output_names, y))
        assert probe.spin_until(lambda: len(acks) > n, 20.0), rto.output()

    def rto_messages() -> list[str]:
        return [s.message for m in diags for s in m.status if "rto_node" in s.name]

    step(10.0)
    assert probe.spin_until(lambda: len(targets) >= 1, 10.0)
    step(math.nan)
    assert probe.spin_until(
        lambda: any("measured disturbance refused" in t for t in rto_messages()), 10.0
    ), rto_messages()
    step(10.05)  # within the tolerance: no re-optimisation
    step(13.0)
    assert probe.spin_until(lambda: len(targets) >= 2, 10.0), rto_messages()
    probe.spin_for(0.3)
    assert len(targets) == 2
    assert any("measured disturbance change ['feed_rate 10 -> 13']" in t for t in rto_messages())
    assert rto.signal(signal.SIGINT) == 0
