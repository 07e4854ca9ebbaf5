"""PID: zero offset, anti-windup, bumpless transfer, no derivative kick; checked against a
first-order plant with its exact discretisation."""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from chem_apc.control.pid import PID, PIDTuning
from chem_apc.errors import ConfigError

TAU, GAIN, DT = 10.0, 2.0, 0.5  # plant: tau dy/dt = -y + GAIN u (exact ZOH step below)
A = math.exp(-DT / TAU)


def _run(pid, setpoints, y0=0.0, load=0.0):
    y, ys, us = y0, [], []
    for sp in setpoints:
        u = pid.step(sp, y).u
        y = A * y + (1 - A) * GAIN * (u + load)
        ys.append(y)
        us.append(u)
    return np.array(ys), np.array(us)


def test_pi_removes_offset_under_a_load():
    pid = PID(PIDTuning(kp=1.0, ti=8.0), DT)
    ys, us = _run(pid, [1.0] * 400, load=0.3)
    assert ys[-1] == pytest.approx(1.0, abs=1e-6)
    assert us[-1] == pytest.approx(1.0 / GAIN - 0.3, abs=1e-6)  # steady state: y = K (u + load)


def test_anti_windup_recovers_faster_than_a_winding_integrator():
    """A setpoint that needs u = 1.5 against an output limit of 1: with back-calculation
    the loop leaves saturation as soon as the setpoint comes back in reach."""
    steps = [3.0] * 200 + [1.0] * 200
    fast = PID(PIDTuning(kp=1.0, ti=5.0, u_min=0.0, u_max=1.0), DT)
    slow = PID(PIDTuning(kp=1.0, ti=5.0, u_min=0.0, u_max=1.0, tt=1e9), DT)  # no anti-windup
    y_fast, _ = _run(fast, steps)
    y_slow, _ = _run(slow, steps)

    def settle(y):
        inside = np.convolve(np.abs(y[200:] - 1.0) < 0.02, np.ones(20), "valid") == 20
        return int(np.argmax(inside)) if inside.any() else len(y) - 200

    assert settle(y_fast) < 60
    assert settle(y_slow) == 200  # the wound-up integrator holds u at its limit throughout
    assert y_fast[200:].min() > 0.85  # a small undershoot only
    assert fast.integral == pytest.approx(1.0 / GAIN, abs=1e-3)  # what y = 1 needs


def test_manual_to_auto_is_bumpless_and_retuning_does_not_jump():
    pid = PID(PIDTuning(kp=2.0, ti=4.0, td=1.0), DT, u0=0.2)
    pid.set_manual()
    y = 0.0
    for _ in range(50):
        u = pid.step(1.0, y, u_manual=0.4).u
        y = A * y + (1 - A) * GAIN * u
    assert u == 0.4
    pid.set_auto()
    first = pid.step(1.0, y).u
    assert first == pytest.approx(0.4, abs=0.05)  # only one sample of integral action
    same = copy.deepcopy(pid)
    pid.retune(PIDTuning(kp=4.0, ti=4.0, td=1.0))
    assert pid.step(1.0, y).u == pytest.approx(same.step(1.0, y).u, abs=1e-12)


def test_derivative_on_measurement_has_no_setpoint_kick():
    pid = PID(PIDTuning(kp=1.0, ti=math.inf, td=5.0), DT)
    pid.step(0.0, 0.0)
    kick = pid.step(1.0, 0.0)
    assert kick.d == 0.0 and kick.u == pytest.approx(1.0)


def test_rate_limit_and_hold_on_bad_measurement_and_bad_tuning():
    pid = PID(PIDTuning(kp=10.0, rate_limit=0.2), DT)
    assert pid.step(1.0, 0.0).u == pytest.approx(0.1)  # 0.2 per time unit x 0.5
    held = pid.step(1.0, math.nan)
    assert held.mode == "hold" and held.u == pytest.approx(0.1)
    with pytest.raises(ConfigError):
        PIDTuning(kp=1.0, ti=-1.0)
    with pytest.raises(ConfigError):
        PIDTuning(kp=1.0, u_min=1.0, u_max=0.0)
    with pytest.raises(ConfigError):
        PID(PIDTuning(kp=1.0), 0.0)


def test_pid_node_schema_checks_loops_against_the_plant_model():
    from chem_apc.control.pid_config import PID_NODE_SCHEMA, check_against_model, tunings
    from chem_apc.models import create_model

    model = create_model("cstr_rto_jacket")
    given = {
        "model": "cstr_rto_jacket",
        "loop_setpoints": ["T"],
        "loop_measurements": ["T"],
        "loop_outputs": ["Q"],
        "pass_through": ["F"],
        "upper_outputs": ["conversion", "selectivity"],
        "kp": [230.0],
        "ti": [2.6],
    }
    values = PID_NODE_SCHEMA.validate(given)
    check_against_model(model, values)
    (tuning,) = tunings(model, values)
    assert (tuning.kp, tuning.ti, tuning.u_min, tuning.u_max) == (230.0, 2.6, 0.0, 1000.0)
    with pytest.raises(ConfigError, match="one value per loop"):
        PID_NODE_SCHEMA.validate({**given, "kp": [1.0, 2.0]})
    with pytest.raises(ConfigError, match="exactly once"):
        check_against_model(model, PID_NODE_SCHEMA.validate({**given, "pass_through": []}))
    with pytest.raises(ConfigError, match="no output 'flow'"):
        check_against_model(model, PID_NODE_SCHEMA.validate({**given, "upper_outputs": ["flow"]}))


def test_a_retune_resets_a_wound_up_integrator_to_the_output_in_force():
    """A huge gain holds the output at its lower limit (the measurement 0.01 above the
    setpoint); once the gain is restored, the loop acts on the next error at once. An
    integral that only absorbed the change of P (the old retune) would carry
    -1e6 x 0.01 into it and hold the output at 0 for hundreds of steps."""
    pid = PID(PIDTuning(kp=1.0, ti=5.0, u_min=0.0, u_max=1.0), DT, u0=0.5)
    pid.retune(PIDTuning(kp=1.0e6, ti=5.0, u_min=0.0, u_max=1.0))
    for _ in range(20):
        assert pid.step(1.0, 1.01).u == 0.0
    pid.retune(PIDTuning(kp=1.0, ti=5.0, u_min=0.0, u_max=1.0))
    assert pid.integral == pytest.approx(0.01, abs=1e-6)  # reproduces u = 0 at e = -0.01
    assert 0.0 < pid.step(1.0, 0.95).u < 1.0  # below the setpoint: heating at once


@pytest.mark.parametrize(
    "change, needle",
    [
        ({"kp": [1e300]}, "kp of loop 'T' = 1e+300 kW/K is outside its range"),
        ({"kp": [0.0]}, "not 0"),
        ({"ti": [0.0]}, "ti of loop 'T' = 0: no integral action is written .inf"),
        ({"ti": [1e-4]}, "outside [0.025, 25000] h"),
        ({"td": [1e9]}, "td of loop 'T'"),
        ({"u_min": [-1e9]}, "physical range of plant input Q [0, 1000] kW"),
        ({"u_max": [1e4]}, "physical range of plant input Q [0, 1000] kW"),
        ({"rate_limit": [0.0]}, "would freeze the output"),
    ],
)
def test_pid_tunings_are_ranged_against_the_plant(change, needle):
    from chem_apc.control.pid_config import loop_reason, tunings
    from chem_apc.models import create_model

    model = create_model("cstr_rto_jacket")
    values = {
        "loop_setpoints": ("T",),
        "loop_measurements": ("T",),
        "loop_outputs": ("Q",),
        "kp": (230.0,),
        "ti": (2.6,),
        "td": (),
        "u_min": (),
        "u_max": (),
        "rate_limit": (),
    }
    assert loop_reason(model, values) is None
    assert loop_reason(model, {**values, "ti": (math.inf,), "rate_limit": (math.inf,)}) is None
    bad = {**values, **{k: tuple(v) for k, v in change.items()}}
    assert needle in loop_reason(model, bad)
    with pytest.raises(ConfigError, match="pid_node"):
        tunings(model, bad)
