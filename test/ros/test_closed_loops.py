"""The chapter's closed loops over ROS, run by the scenario runner with the scenario YAMLs
users run, checked on the recorded bag against independently computed targets."""

from __future__ import annotations

import numpy as np
import pytest
import yaml
from rosharness import CONFIG, run_scenario
from scipy.optimize import brentq, minimize_scalar

from chem_apc.bags.reader import read_bag

pytestmark = pytest.mark.ros


def run(scenario: str, out) -> None:
    """The shipped scenario through the scenario runner; it must succeed and leave a bag."""
    proc = run_scenario(CONFIG / f"{scenario}.yaml", out, timeout=600)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    assert (out / "bag").is_dir()


def test_distillation_tracks_steps_without_preview_and_within_rate_limits(tmp_path):
    run("distillation_mpc", tmp_path)
    data = read_bag(tmp_path / "bag")
    meas, mv = data["/column/measurements"], data["/column/mv"]
    t_min = meas.t_s / 60.0
    top, bottom = meas.column("T_top"), meas.column("T_bottom")
    assert len(meas) == 51 and len(mv) == 51  # the answer to the last step is recorded too
    assert np.array_equal(mv.t_s, meas.t_s)  # each move stamped with its step
    # no preview: nothing moves ahead of the top step at 10 min beyond the noise, and the
    # controller acts at the step the setpoint changes (it is published with that step)
    before = (t_min >= 5) & (t_min < 10)
    assert np.max(np.abs(top[before])) < 0.25
    mv_min = mv.t_s / 60.0
    ratio = mv.column("reflux_ratio")
    assert np.max(np.abs(np.diff(ratio[(mv_min >= 5) & (mv_min < 10)]))) < 0.1
    jump = ratio[mv_min == 10.0][0] - ratio[mv_min == 9.0][0]
    assert jump < -0.2  # a large first move toward the new top setpoint, at 10 min
    sp = data["/column/targets/schedule"]
    assert sp.t_s.tolist() == [0.0, 600.0, 1800.0]
    moves = np.diff(np.vstack([np.zeros(2), mv.values]), axis=0)  # from the initial 0
    assert np.all(np.abs(moves) <= np.array([0.5, 1.0]) + 1e-6)  # hard rate limits
    assert np.all(np.abs(mv.values) <= np.array([2.0, 5.0]) + 1e-9)
    # steady-state error within the noise level (process noise 0.05 K per step)
    final = t_min >= 40
    assert abs(np.mean(top[final]) + 1.5) < 0.05
    assert abs(np.mean(bottom[final]) - 1.0) < 0.05
    settled_top = (t_min >= 20) & (t_min < 30)
    assert abs(np.mean(top[settled_top]) + 1.5) < 0.05


def cstr_steady_state(T: float, Q: float, C_in: float = 12.0) -> tuple[float, float]:
    """(C, F) of a steady state at temperature T and duty Q, from the balances in numpy."""
    k = 1.0e10 * np.exp(-75000.0 / (8.314 * T))

    def energy(F):
        C = F * C_in / (F + k)
        return F * (300.0 - T) + 50000.0 * k * C / 4180.0 + Q / 4180.0

    grid = np.linspace(0.02, 0.2, 2001)  # the flow's physical range, m3/min
    values = np.array([energy(F) for F in grid])
    i = int(np.flatnonzero(np.diff(np.sign(values)))[0])
    F = brentq(energy, grid[i], grid[i + 1])
    return F * C_in / (F + k), F


def test_cstr_reaches_unstable_setpoint_then_best_reachable_state(tmp_path):
    run("cstr_nmpc", tmp_path)
    data = read_bag(tmp_path / "bag")
    meas, mv = data["/cstr/measurements"], data["/cstr/mv"]
    t_min = meas.t_s / 60.0
    C, T = meas.column("C"), meas.column("T")
    assert np.max(T) < 380.0  # no runaway, ever
    # T is on its setpoint within 5 min; C follows more slowly, held back by the +5000 kJ/min
    # heating limit (raising F cools the tank) and the chapter's priority on T
    on_t = (t_min >= 10) & (t_min < 20)
    assert abs(np.mean(T[on_t]) - 360.0) < 0.5
    before = (t_min >= 17.5) & (t_min < 20)
    assert abs(np.mean(C[before]) - 5.0) < 0.3
    assert np.mean(C[before]) > np.mean(C[(t_min >= 5) & (t_min < 7.5)]) + 1.0
    # independent best reachable steady state at Q = -5000 for the scenario's CV weights,
    # which weigh C/20 and T/250 (the model's ranges): the chapter's raw-unit Q = diag(10, 5)
    w_c, w_t = yaml.safe_load((CONFIG / "cstr_nmpc.yaml").read_text())["/cstr/mpc_node"][
        "ros__parameters"
    ]["cv_weights"]

    def cost(T_ss):
        C_ss, _ = cstr_steady_state(T_ss, -5000.0)
        return w_c * ((C_ss - 5.0) / 20.0) ** 2 + w_t * ((T_ss - 360.0) / 250.0) ** 2

    best_T = minimize_scalar(cost, bounds=(356.0, 364.0), method="bounded").x
    best_C, best_F = cstr_steady_state(best_T, -5000.0)
    final_meas = t_min >= 40
    final_mv = mv.t_s / 60.0 >= 40
    assert abs(np.mean(C[final_meas]) - best_C) < 0.1
    assert abs(np.mean(T[final_meas]) - best_T) < 0.5
    # Q rides its -5000 kJ/min limit; with the chapter's noise the estimate of C_in wanders
    # by about 0.2 kmol/m3 and Q backs off the limit by a few percent at times
    q_final = mv.column("Q")[final_mv]
    assert np.mean(q_final) < -4750.0 and np.min(q_final) >= -5000.0 - 1e-6
    assert np.mean(mv.column("F")[final_mv]) == pytest.approx(best_F, rel=0.05)
