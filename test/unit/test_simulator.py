"""The simulator against an independent tight-tolerance reference, and its input checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.sim import DisturbanceSchedule, PlantSimulator


def cstr_rhs(t, s, F, Q, C_in):
    """The chapter's CSTR balances written again in numpy (independent of the model code)."""
    C, T = s
    k = 1.0e10 * math.exp(-75000.0 / (8.314 * T))
    dC = F / 1.0 * (C_in - C) - k * C
    dT = F / 1.0 * (300.0 - T) + 50000.0 * k * C / (1000.0 * 4.18) + Q / (1.0 * 1000.0 * 4.18)
    return [dC, dT]


def test_cstr_matches_solve_ivp_reference_through_a_disturbance_step():
    model = create_model("nonlinear_cstr")
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "C_in", "time": 20.0, "kind": "step", "value": 12.0}]
    )
    sim = PlantSimulator(model, x0=[2.0, 350.0], schedule=schedule)
    rng = np.random.default_rng(0)
    moves = np.column_stack([rng.uniform(0.05, 0.2, 100), rng.uniform(-3000, 3000, 100)])
    ref = np.array([2.0, 350.0])
    worst = 0.0
    for k, u in enumerate(moves):
        c_in = 12.0 if k * 0.5 >= 20.0 else 10.0
        sol = solve_ivp(
            cstr_rhs,
            (0.0, 0.5),
            ref,
            method="Radau",
            rtol=1e-10,
            atol=1e-10,
            args=(u[0], u[1], c_in),
        )
        ref = sol.y[:, -1]
        step = sim.step(u)
        worst = max(worst, float(np.max(np.abs(step.x - ref) / np.maximum(1.0, np.abs(ref)))))
        assert step.d[0] == c_in
    # stated accuracy: relative error below 1e-7 over the whole run
    assert worst < 1e-7


def test_discrete_model_steps_exactly():
    model = create_model("distillation_column")
    sim = PlantSimulator(model, x0=[1.0, -1.0], d0=[0.1, 0.0])
    a = np.array(model.A)
    b = np.array(model.B)
    x = np.array([1.0, -1.0])
    for u in ([0.5, 1.0], [0.2, -0.3]):
        x = a @ x + b @ np.array(u) + np.array([0.1, 0.0])
        assert np.allclose(sim.step(u).x, x, atol=1e-14)


def test_inputs_are_clamped_and_non_finite_inputs_refused():
    sim = PlantSimulator(create_model("nonlinear_cstr"), u0=[0.1, 0.0])
    step = sim.step([0.5, -9000.0])
    assert step.clamped == ["F", "Q"]
    assert np.allclose(step.u_applied, [0.2, -5000.0])
    step = sim.step([math.nan, 100.0])
    assert step.input_rejected and np.allclose(step.u_applied, [0.2, -5000.0])
    step = sim.step([0.1])
    assert step.input_rejected


def test_noise_is_seeded_and_has_the_configured_size():
    model = create_model("nonlinear_cstr")
    a = PlantSimulator(model, measurement_noise_std=[0.05, 0.5], seed=7)
    b = PlantSimulator(model, measurement_noise_std=[0.05, 0.5], seed=7)
    ya = np.array([a.measure() for _ in range(2000)])
    yb = np.array([b.measure() for _ in range(2000)])
    assert np.array_equal(ya, yb)
    assert np.allclose(ya.std(axis=0), [0.05, 0.5], rtol=0.1)


def test_ramp_and_override():
    model = create_model("nonlinear_cstr")
    sched = DisturbanceSchedule.from_arrays(["C_in"], [1.0], ["ramp"], [12.0], [2.0])
    sim = PlantSimulator(model, schedule=sched)
    assert sim.disturbances(0.5)[0] == 10.0
    assert sim.disturbances(2.0)[0] == pytest.approx(11.0)
    assert sim.disturbances(5.0)[0] == 12.0
    sim.k = 20
    sim.set_disturbance("C_in", 9.0)
    assert sim.disturbances()[0] == 9.0


def test_schedule_with_unknown_variable_is_refused():
    with pytest.raises(ConfigError, match="C_out"):
        PlantSimulator(
            create_model("nonlinear_cstr"),
            schedule=DisturbanceSchedule.from_events(
                [{"variable": "C_out", "time": 1.0, "value": 1.0}]
            ),
        )


def test_reset_rewinds_without_rebuilding_and_replaces_the_schedule():
    model = create_model("nonlinear_cstr")
    schedule = DisturbanceSchedule.from_events([{"variable": "C_in", "time": 1.0, "value": 12.0}])
    sim = PlantSimulator(model, x0=[2.0, 350.0], u0=[0.1, 0.0], schedule=schedule, seed=3)
    first = [sim.step([0.1, 0.0]).y.copy() for _ in range(4)]
    integrator = sim._advance
    sim.reset([2.0, 350.0], [0.1, 0.0], None, schedule, seed=3)
    again = [sim.step([0.1, 0.0]).y.copy() for _ in range(4)]
    assert sim._advance is integrator
    np.testing.assert_array_equal(np.array(first), np.array(again))
    sim.reset(seed=3)  # nominal point, empty schedule: C_in never steps
    for _ in range(4):
        sim.step(model.nominal_input())
    assert sim.disturbances()[0] == model.nominal_disturbance()[0]
