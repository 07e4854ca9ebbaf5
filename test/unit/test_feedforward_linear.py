"""Measured disturbances as feedforward in the linear MPC (``measured_disturbances``).

A closed loop on the plant simulator: a measured disturbance steps; the controller that
takes it as a known input (estimator, prediction and steady-state target) is compared
with the same controller left to feedback alone (the disturbance estimated, or seen
through the output bias). Independent checks: the steady-state target right after the
step against the model's steady state solved with numpy (linear column), and the final
input against the nonlinear model's own steady state solved by SciPy (CSTR).
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.optimize import fsolve

from chem_apc.control.config import resolve_settings
from chem_apc.control.linear_mpc import LinearMPC
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.models.registry import create_model
from chem_apc.sim import PlantSimulator

COLUMN = create_model("distillation_column")
CSTR = create_model("nonlinear_cstr")
STEP_AT = 5


def run_loop(model, values, setpoint, n, step, x0=None, u0=None, feedforward=True):
    """``n`` steps under a LinearMPC from the plant at ``x0``, ``u0`` (default nominal);
    at ``STEP_AT`` the disturbances ``step`` (name -> new value) change. With
    ``feedforward`` the measured ones are passed to ``step()`` as the plant node publishes
    them: the values in force over the coming interval."""
    mpc = LinearMPC(model, resolve_settings(model, {"model": model.name, **values}))
    sim = PlantSimulator(model, x0=x0)
    names = mpc.settings.measured_disturbances
    idx = [model.index("disturbances", n) for n in names]
    u = model.nominal_input() if u0 is None else np.array(u0, float)
    y = sim.measure()
    mpc.initialize(y, u, disturbances=sim.disturbances()[idx] if feedforward else None)
    ys, results = [], []
    for k in range(n):
        if k == STEP_AT:
            for name, value in step.items():
                sim.set_disturbance(name, value)
        d = sim.disturbances()[idx] if feedforward else None
        res = mpc.step(y, setpoint, u, disturbances=d)
        assert res.status is SolveStatus.OPTIMAL, res.message
        u = res.u
        y = sim.step(u).y
        ys.append(y)
        results.append(res)
    return mpc, np.array(ys), results


def iae_and_peak(ys, setpoint, cv, dt):
    """IAE (integral of |error| over the samples after the step, output unit x time unit,
    sample period ``dt``) and the peak |error| after the step."""
    err = np.abs(ys[STEP_AT:, cv] - setpoint[cv])
    return float(err.sum() * dt), float(err.max())


# ---------------------------------------------------------------------- the linear column
COLUMN_SP = np.array([-1.0, 0.5])
COLUMN_LOAD = {"load_top": 0.15}
A_COL, B_COL, BD_COL = (np.array(getattr(COLUMN, k)) for k in ("A", "B", "Bd"))
COLUMN_TUNING = {  # the chapter's weights (test_linear_mpc.CHAPTER_WEIGHTS), a Kalman filter
    "estimator": "kalman",
    "cv_weights": [16000.0, 12800.0],
    "move_weights": [16.0, 100.0],
}


def column_steady_input(d: np.ndarray) -> np.ndarray:
    """The column's input that holds its states (= CVs) at the setpoints at loads ``d``,
    from the model's own A, B, Bd: ``x = A x + B u + Bd d`` with ``x = setpoints``."""
    return np.linalg.solve(B_COL, (np.eye(2) - A_COL) @ COLUMN_SP - BD_COL @ d)


def column_loop(values, n, loads, feedforward=True):
    """The column at rest at the setpoints, then ``loads`` step at ``STEP_AT``."""
    u0 = column_steady_input(np.zeros(2))
    return run_loop(
        COLUMN, values, COLUMN_SP, n, loads, x0=COLUMN_SP, u0=u0, feedforward=feedforward
    )


@pytest.fixture(scope="module")
def column_loops():
    """Feedforward (load_top measured, load_bottom estimated) against feedback alone
    (both loads estimated: the input disturbance model that fits this load)."""
    ff = column_loop(
        {
            **COLUMN_TUNING,
            "measured_disturbances": ["load_top"],
            "estimated_disturbances": ["load_bottom"],
        },
        60,
        COLUMN_LOAD,
    )
    fb = column_loop(
        {**COLUMN_TUNING, "estimated_disturbances": ["load_top", "load_bottom"]},
        60,
        COLUMN_LOAD,
        feedforward=False,
    )
    return ff, fb


def test_column_feedforward_rejects_the_measured_step_faster(column_loops):
    (_, ys_ff, _), (_, ys_fb, _) = column_loops
    iae_ff, peak_ff = iae_and_peak(ys_ff, COLUMN_SP, 0, COLUMN.sample_time)
    iae_fb, peak_fb = iae_and_peak(ys_fb, COLUMN_SP, 0, COLUMN.sample_time)
    print(
        f"column, T_top after load_top +0.15 K/min: IAE {iae_ff:.4f} K min (feedforward) "
        f"against {iae_fb:.4f} (feedback); peak {peak_ff:.4f} K against {peak_fb:.4f}"
    )
    assert iae_ff < 0.2 * iae_fb and peak_ff < 0.5 * peak_fb
    assert np.abs(ys_ff[STEP_AT - 1] - COLUMN_SP).max() < 1e-9  # at rest before the step
    for ys in (ys_ff, ys_fb):  # both offset-free
        assert np.abs(ys[-1] - COLUMN_SP).max() < 1e-5


def test_column_target_is_the_models_steady_state_at_the_new_disturbance(column_loops):
    """From the first step that sees the new load, the target is the steady state of the
    model's own A, B, Bd at that load (numpy), before any feedback correction."""
    (mpc, _, results), _ = column_loops
    u_s = column_steady_input(np.array([COLUMN_LOAD["load_top"], 0.0]))
    first = results[STEP_AT]
    assert np.allclose(first.u_target, u_s, atol=1e-9), (first.u_target, u_s)
    assert np.allclose(first.y_target, COLUMN_SP, atol=1e-9)
    assert np.allclose(results[-1].u_target, u_s, atol=1e-9)
    assert np.allclose(results[-1].u, u_s, atol=1e-6)
    assert mpc.measured_disturbances.tolist() == [COLUMN_LOAD["load_top"]]


def test_only_the_unmeasured_disturbance_is_estimated():
    """load_top measured, load_bottom estimated: both step; the estimate converges to
    the true load_bottom and the target to numpy's steady state at both loads."""
    values = {
        **COLUMN_TUNING,
        "measured_disturbances": ["load_top"],
        "estimated_disturbances": ["load_bottom"],
    }
    mpc, ys, results = column_loop(values, 80, {"load_top": 0.15, "load_bottom": -0.1})
    assert mpc.aug.nd == 1 and mpc.aug.disturbance_names == ("load_bottom",)
    assert results[-1].d_hat == pytest.approx([-0.1], abs=1e-6)
    u_s = column_steady_input(np.array([0.15, -0.1]))
    assert np.allclose(results[-1].u_target, u_s, atol=1e-6)
    assert np.abs(ys[-1] - COLUMN_SP).max() < 1e-5


@pytest.mark.parametrize("estimator", ["bias", "none"])
def test_bias_and_none_estimators_take_the_known_input(estimator):
    """The open-loop ('bias') and measured-state ('none') estimators: with the load fed
    forward the model predicts it, the output bias stays at zero (no mismatch) and the
    target is numpy's steady state from the first step that sees the load."""
    values = {**COLUMN_TUNING, "estimator": estimator, "measured_disturbances": ["load_top"]}
    _, ys, results = column_loop(values, 40, COLUMN_LOAD)
    u_s = column_steady_input(np.array([COLUMN_LOAD["load_top"], 0.0]))
    for res in results[STEP_AT:]:
        assert np.allclose(res.u_target, u_s, atol=1e-9)
        assert np.abs(res.d_hat).max(initial=0.0) < 1e-9  # no bias: the load is known
    assert np.abs(ys[-1] - COLUMN_SP).max() < 1e-6


def test_non_finite_disturbance_keeps_the_last_good_value_with_warn():
    values = {"estimator": "kalman", "measured_disturbances": ["load_top"]}
    settings = resolve_settings(COLUMN, {"model": COLUMN.name, **values})
    mpc, twin = LinearMPC(COLUMN, settings), LinearMPC(COLUMN, settings)
    for m in (mpc, twin):
        m.initialize(np.zeros(2), np.zeros(2), disturbances=[0.1])
    y, u = np.array([0.02, -0.01]), np.zeros(2)
    for bad in (np.nan, 1e6):  # non-finite; far outside the disturbance's range
        res = mpc.step(y, COLUMN_SP, u, disturbances=[bad])
        good = twin.step(y, COLUMN_SP, u, disturbances=[0.1])
        assert res.status is SolveStatus.OPTIMAL and res.level is DiagnosticLevel.WARN
        assert "measured disturbance ['load_top']" in res.message, res.message
        assert "last good value" in res.message
        assert good.level is DiagnosticLevel.OK
        np.testing.assert_array_equal(res.u, good.u)  # the last good value was used
        np.testing.assert_array_equal(res.u_target, good.u_target)
        assert mpc.measured_disturbances.tolist() == [0.1]
        u = good.u


def test_injected_estimator_must_know_the_measured_disturbances():
    from chem_apc.control.linear_mpc import linear_parts

    plain = resolve_settings(COLUMN, {"model": COLUMN.name})
    measured = resolve_settings(
        COLUMN, {"model": COLUMN.name, "measured_disturbances": ["load_top"]}
    )
    estimator, target = linear_parts(COLUMN, plain)
    with pytest.raises(ConfigError, match="measured disturbances"):
        LinearMPC(COLUMN, measured, estimator=estimator, target=target)


# ---------------------------------------------------------------------- the nonlinear CSTR
CSTR_SP = np.array([5.0, 360.0])
CSTR_STEP = {"T_in": 303.0}
CSTR_COMMON = {  # test_linear_mpc's tuning of this plant
    "cv_weights": [10.0, 100.0],
    "process_noise": [0.01, 0.1],
    "measurement_noise": [0.01, 0.1],
}


@pytest.fixture(scope="module")
def cstr_loops():
    ff = run_loop(
        CSTR,
        {
            **CSTR_COMMON,
            "measured_disturbances": ["T_in"],
            "estimated_disturbances": ["C_in"],
            "disturbance_noise": [0.05],
        },
        CSTR_SP,
        80,
        CSTR_STEP,
    )
    fb = run_loop(
        CSTR,
        {
            **CSTR_COMMON,
            "estimated_disturbances": ["C_in", "T_in"],
            "disturbance_noise": [0.05, 0.5],
        },
        CSTR_SP,
        80,
        CSTR_STEP,
        feedforward=False,
    )
    return ff, fb


def nonlinear_steady_input(d: np.ndarray) -> np.ndarray:
    """The input that holds the CSTR's states at the setpoints at disturbances ``d``:
    ``f(x = setpoints, u, d) = 0`` solved by SciPy's fsolve on the model's own rhs."""
    u0 = CSTR.nominal_input()
    scale = np.array([v.scale for v in CSTR.inputs])
    sol, info, flag, msg = fsolve(
        lambda s: CSTR.evaluate_rhs(CSTR_SP, u0 + s * scale, d),
        np.zeros(2),
        full_output=True,
        xtol=1e-13,
    )
    assert flag == 1, msg
    return u0 + sol * scale


def test_cstr_feedforward_rejects_the_measured_step_faster(cstr_loops):
    (_, ys_ff, _), (_, ys_fb, _) = cstr_loops
    iae_ff, peak_ff = iae_and_peak(ys_ff, CSTR_SP, 1, CSTR.sample_time)
    iae_fb, peak_fb = iae_and_peak(ys_fb, CSTR_SP, 1, CSTR.sample_time)
    print(
        f"CSTR, T after T_in 300 -> 303 K: IAE {iae_ff:.3f} K min (feedforward) "
        f"against {iae_fb:.3f} (feedback); peak {peak_ff:.3f} K against {peak_fb:.3f}"
    )
    assert iae_ff < 0.5 * iae_fb and peak_ff < 0.5 * peak_fb
    for ys in (ys_ff, ys_fb):  # both offset-free on the nonlinear plant
        assert abs(ys[-1, 0] - CSTR_SP[0]) < 1e-4 and abs(ys[-1, 1] - CSTR_SP[1]) < 1e-3


def test_cstr_target_and_final_input_against_the_nonlinear_steady_state(cstr_loops):
    (_, _, results), _ = cstr_loops
    d_new = CSTR.nominal_disturbance()
    d_new[CSTR.index("disturbances", "T_in")] = CSTR_STEP["T_in"]
    u_nl = nonlinear_steady_input(d_new)
    u_nom = nonlinear_steady_input(CSTR.nominal_disturbance())
    change = np.abs(u_nl - u_nom)
    scale = np.array([v.scale for v in CSTR.inputs])
    # right after the step (feedback has not acted yet): the linear model's target, within
    # linearisation error: under 1 % of each input's scale, and 2 % of the duty change
    # the step calls for (about 1640 kJ/min)
    first = results[STEP_AT].u_target
    q = CSTR.index("inputs", "Q")
    assert np.all(np.abs(first - u_nl) <= 0.01 * scale), (first, u_nl, u_nom)
    assert abs(first[q] - u_nl[q]) <= 0.02 * change[q], (first, u_nl, u_nom)
    assert abs(first[q] - u_nom[q]) >= 0.9 * change[q]  # the step itself is in the target
    # at the end, offset-free on the plant: the nonlinear model's steady input itself
    assert np.all(np.abs(results[-1].u - u_nl) <= 1e-4 * scale), (results[-1].u, u_nl)
