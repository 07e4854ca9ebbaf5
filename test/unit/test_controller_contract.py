"""One contract, every controller: the linear and the nonlinear MPC run the same checks.

Same statuses, levels, errors and fallbacks for the same situation; per-part timing;
initialise-then-step feeds the estimator one sample once; per-variable modes; the
registry and a user's own controller module.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from scipy.optimize import fsolve

from chem_apc.control import (
    Controller,
    VariableModes,
    available_controllers,
    controller_from_config,
    create_controller,
)
from chem_apc.control.config import resolve_settings
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.models import create_model
from chem_apc.sim import PlantSimulator

KINDS = ("linear", "nonlinear")
BASE = {
    "model": "nonlinear_cstr",
    "prediction_horizon": 10,
    "control_horizon": 5,
    "estimated_disturbances": ["C_in"],
    "setpoints": [5.0, 360.0],
    "cv_weights": [1.0, 78.125],
    "move_weights": [0.01, 0.25],
}
Y0, U0 = np.array([5.0, 360.0]), np.array([0.131, 105.0])
TOY = Path(__file__).with_name("toy_controller.py")


@pytest.fixture(scope="module")
def model():
    return create_model("nonlinear_cstr")


def config(kind: str, **extra) -> dict:
    return {**BASE, "controller": kind, **extra}


@pytest.fixture(scope="module", params=KINDS)
def built(request, model):
    """(controller, base settings), built once per kind; each test re-initialises."""
    values = config(request.param)
    return controller_from_config(model, values), resolve_settings(model, values)


@pytest.fixture
def ctrl(built):
    mpc, settings = built
    mpc.update_settings(settings)
    mpc.set_modes(VariableModes(), U0)
    mpc.initialize(Y0, U0)
    return mpc


@pytest.fixture(scope="module", params=KINDS)
def failing(request, model):
    """A controller whose solver gets one iteration: a setpoint step cannot be solved."""
    return controller_from_config(model, config(request.param, max_iterations=1))


def test_both_implement_the_interface_and_come_from_the_registry(model):
    assert {"linear", "nonlinear"} <= set(available_controllers())
    for kind in KINDS:
        settings = resolve_settings(model, config(kind))
        mpc = create_controller(kind, model, settings)
        assert isinstance(mpc, Controller)
        assert mpc.cv_names == ("C", "T")


def test_wrong_lengths_are_wiring_errors(ctrl):
    sp = np.array([5.0, 360.0])
    with pytest.raises(ConfigError, match="'y' needs 2"):
        ctrl.step(Y0[:1], sp, U0)
    with pytest.raises(ConfigError, match="'setpoints' needs 2"):
        ctrl.step(Y0, sp[:1], U0)
    with pytest.raises(ConfigError, match="'u_prev' needs 2"):
        ctrl.step(Y0, sp, np.ones(3))
    with pytest.raises(ConfigError, match="'mv_targets' needs 2"):
        ctrl.step(Y0, sp, U0, mv_targets=[1.0])


@pytest.mark.parametrize("bad", ["measurement", "setpoint", "absurd setpoint"])
def test_non_finite_input_holds_u_prev_with_warn(ctrl, bad):
    """A NaN measurement, an infinite setpoint and an absurd but finite one (1e300 K: the
    target and the QP would overflow) are held alike, with a message that names them."""
    y = np.array([np.nan, 360.0]) if bad == "measurement" else Y0
    sp = {"setpoint": [5.0, np.inf], "absurd setpoint": [5.0, 1e300]}.get(bad, [5.0, 360.0])
    u_prev = U0 + [0.001, 10.0]
    r = ctrl.step(y, np.array(sp), u_prev)
    assert (r.status, r.level) == (SolveStatus.NOT_SOLVED, DiagnosticLevel.WARN)
    np.testing.assert_array_equal(r.u, u_prev)
    assert bad.split()[-1] in r.message
    if bad == "absurd setpoint":
        assert "T = 1e+300 K is outside its plausible range" in r.message, r.message
    assert ctrl.step(Y0, [5.0, 360.0], u_prev).status is SolveStatus.OPTIMAL


def test_non_finite_u_prev_holds_the_last_move(ctrl):
    good = ctrl.step(Y0, [5.0, 361.0], U0)
    assert good.status is SolveStatus.OPTIMAL
    r = ctrl.step(Y0, [5.0, 361.0], [np.nan, 105.0])
    assert (r.status, r.level) == (SolveStatus.NOT_SOLVED, DiagnosticLevel.WARN)
    np.testing.assert_array_equal(r.u, good.u)


def test_initialize_then_step_feeds_the_sample_once(model, ctrl):
    """The README's loop on a plant away from its steady state: initialize(y, u) and
    step(y, ...) with the same y leave the estimate on the measurement (it was 1.4 K off
    when the sample was fed twice); a new sample does advance the estimate."""
    sim = PlantSimulator(model, x0=[2.0, 350.0], u0=[0.1, 0.0])
    y, u = sim.measure(), sim.u
    ctrl.initialize(y, u)
    r = ctrl.step(y, [5.0, 360.0], u)
    np.testing.assert_allclose(r.x_hat, y, atol=1e-6)  # C and T are both measured states
    y_next = sim.step(r.u).y
    r2 = ctrl.step(y_next, [5.0, 360.0], r.u)
    assert np.abs(r2.x_hat - r.x_hat).max() > 1e-3


def test_first_step_without_initialize_starts_from_its_measurement(built):
    mpc, settings = built
    fresh = type(mpc)(mpc.model, settings)
    y = np.array([4.0, 355.0])
    r = fresh.step(y, [5.0, 360.0], U0)
    assert r.status is SolveStatus.OPTIMAL
    np.testing.assert_allclose(r.x_hat, y, atol=1e-6)


def test_every_part_of_the_step_is_timed(ctrl):
    r = ctrl.step(Y0 + [0.1, 1.0], [5.0, 362.0], U0)
    t = r.timing
    assert min(t.estimator, t.target, t.optimisation) > 0.0
    assert t.step >= t.estimator + t.target + t.optimisation
    assert r.solve_time_s <= t.optimisation + 1e-9
    assert set(t.as_dict()) == {"estimator_ms", "target_ms", "optimisation_ms", "step_ms"}


def test_failed_solves_shift_the_plan_then_hold_the_same_way(failing):
    failing.initialize(Y0, U0)
    u, statuses = U0, []
    for _ in range(4):
        r = failing.step(Y0, [6.5, 370.0], u)
        statuses.append((r.status, r.level, r.consecutive_failures))
        np.testing.assert_allclose(r.u, U0)  # the plan of initialize() holds U0
        u = r.u
    assert statuses == [
        (SolveStatus.FALLBACK_SHIFTED, DiagnosticLevel.WARN, 1),
        (SolveStatus.FALLBACK_SHIFTED, DiagnosticLevel.WARN, 2),
        (SolveStatus.FALLBACK_HOLD, DiagnosticLevel.ERROR, 3),
        (SolveStatus.FALLBACK_HOLD, DiagnosticLevel.ERROR, 4),
    ]


def test_structural_change_is_refused(built, model):
    mpc, _ = built
    other = resolve_settings(model, config(mpc.settings.controller, prediction_horizon=12))
    with pytest.raises(ConfigError, match="structural"):
        mpc.update_settings(other)


def test_mv_out_of_service_is_held_while_the_other_moves(ctrl):
    held_at = U0 + [0.0, 40.0]
    ctrl.set_modes(VariableModes(mv_out=("Q",)), held_at)
    u = held_at
    for _ in range(5):
        r = ctrl.step(Y0, [5.0, 362.0], u)
        assert r.status is SolveStatus.OPTIMAL, r.message
        assert r.u[1] == held_at[1]  # exactly: its limits are pinched to the held value
        u = r.u
    assert abs(u[0] - U0[0]) > 1e-4  # F does the work alone
    ctrl.set_modes(VariableModes(), u)
    r = ctrl.step(Y0, [5.0, 362.0], u)
    assert r.u[1] != held_at[1]  # back in service: Q moves again


def test_cv_out_of_objective_ignores_its_setpoint_until_put_back(ctrl):
    ctrl.set_modes(VariableModes(cv_out=("C",)), U0)
    moves = []
    for c_sp in (4.0, 6.0):
        ctrl.initialize(Y0, U0)
        moves.append(ctrl.step(Y0, [c_sp, 362.0], U0).u)
    np.testing.assert_allclose(moves[0], moves[1], rtol=1e-6, atol=1e-9)
    ctrl.set_modes(VariableModes(), U0)
    back = []
    for c_sp in (4.0, 6.0):
        ctrl.initialize(Y0, U0)
        back.append(ctrl.step(Y0, [c_sp, 362.0], U0).u)
    assert np.abs(back[0] - back[1]).max() > 1e-4


def test_unknown_names_in_modes_are_refused(ctrl):
    with pytest.raises(ConfigError, match="unknown CV"):
        ctrl.set_modes(VariableModes(cv_out=("pressure",)), U0)
    with pytest.raises(ConfigError, match="switch the controller off"):
        ctrl.set_modes(VariableModes(mv_out=("F", "Q")), U0)


def test_unknown_controller_is_refused_with_the_list(model):
    with pytest.raises(ConfigError, match=r"unknown controller 'pid_x'.*linear.*nonlinear"):
        resolve_settings(model, config("pid_x"))


def test_users_controller_module_from_a_folder(model, tmp_path):
    module = shutil.copy(TOY, tmp_path / "my_controller.py")
    values = config("toy_proportional", controller_module=str(module))
    mpc = controller_from_config(model, values)
    assert isinstance(mpc, Controller) and type(mpc).__name__ == "ToyProportional"
    r = mpc.step(Y0, [5.0, 361.0], U0)
    assert r.status is SolveStatus.OPTIMAL and r.u[1] > U0[1] + 100.0


def test_a_factory_that_returns_no_controller_is_refused(model, tmp_path):
    bad = tmp_path / "bad_controller.py"
    bad.write_text(
        "from chem_apc.control import register_controller\n"
        "register_controller('not_a_controller', lambda model, settings: object())\n"
    )
    values = config("not_a_controller", controller_module=str(bad))
    with pytest.raises(ConfigError, match="does not implement the Controller interface"):
        controller_from_config(model, values)


def test_a_controller_without_model_is_told_what_is_missing(model, tmp_path):
    """Every method there, no ``model`` attribute: the refusal names ``model``."""
    bad = tmp_path / "no_model_controller.py"
    bad.write_text(
        "from chem_apc.control import register_controller\n"
        "class NoModel:\n"
        "    settings = None\n"
        "    cv_names = ('C',)\n"
        "    def initialize(self, y, u): pass\n"
        "    def step(self, *a, **k): pass\n"
        "    def update_settings(self, s): pass\n"
        "    def set_modes(self, m, u): pass\n"
        "register_controller('no_model', lambda model, settings: NoModel())\n"
    )
    values = config("no_model", controller_module=str(bad))
    with pytest.raises(ConfigError, match=r"\(NoModel\).*missing model;") as err:
        controller_from_config(model, values)
    assert "missing []" not in str(err.value)


@pytest.fixture(scope="module", params=KINDS)
def one_cv(request, model):
    """T is the only CV: one steady-state degree of freedom is left to the MVs."""
    return controller_from_config(
        model, config(request.param, cv_names=["T"], setpoints=[360.0], cv_weights=[78.125])
    )


def test_mv_targets_pick_the_steady_state_among_the_free_ones(model, one_cv):
    # the steady state at T = 360 K with F = 0.15 m3/min, from the balances (fsolve), not
    # from a controller: the duty Q it needs
    d = model.nominal_disturbance()
    c_ss, q_ss = fsolve(
        lambda z: np.asarray(model.f([z[0], 360.0], [0.15, z[1]], d), float).ravel(),
        [5.0, 105.0],
        xtol=1e-12,
    )
    assert 5.0 < c_ss < 6.0
    one_cv.initialize(Y0, U0)
    plain = one_cv.step(Y0, [360.0], U0)
    np.testing.assert_allclose(plain.u_target, U0, rtol=0.05)  # no targets: nominal input
    one_cv.initialize(Y0, U0)
    aimed = one_cv.step(Y0, [360.0], U0, mv_targets=[0.15, q_ss])
    assert aimed.status is SolveStatus.OPTIMAL
    assert abs(aimed.u_target[0] - 0.15) < 2e-3  # linear: within its linearisation error
    assert abs(aimed.u_target[1] - q_ss) < 0.005 * 1e4
    assert abs(aimed.y_target[0] - 360.0) < 1e-4  # the CV setpoint still comes first
    one_cv.initialize(Y0, U0)
    half = one_cv.step(Y0, [360.0], U0, mv_targets=[0.15, np.nan])  # Q: nominal reference
    assert plain.u_target[0] < half.u_target[0] < aimed.u_target[0]
