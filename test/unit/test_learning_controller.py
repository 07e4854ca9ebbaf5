"""The learned policy under the controller contract (registry, holds, timing), and the
deployed path (controller + safety filter) equal to the evaluated one (environment)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from chem_apc.control import Controller, available_controllers, create_controller
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import ConfigError
from chem_apc.learning.controller import PolicySettings, safety_limits_of
from chem_apc.learning.envs import CSTREnvConfig, CSTRTrackingEnv
from chem_apc.learning.evaluate import CSTR_EVALUATION_SCENARIO
from chem_apc.models import create_model

Y0, U0 = np.array([5.2, 360.0]), np.array([0.1, 360.0])


@pytest.fixture(scope="module")
def cstr():
    return create_model("rl_cstr")


@pytest.fixture
def ctrl(cstr):
    c = create_controller("learned_policy", cstr, PolicySettings("cstr_ppo"))
    c.initialize(Y0, U0)
    return c


def test_registered_and_implements_the_interface(ctrl):
    assert "learned_policy" in available_controllers()
    assert isinstance(ctrl, Controller)
    assert ctrl.cv_names == ("C",)


def test_wrong_lengths_are_wiring_errors(ctrl):
    with pytest.raises(ConfigError):
        ctrl.step([5.0], [5.0], U0)
    with pytest.raises(ConfigError):
        ctrl.step(Y0, [5.0, 1.0], U0)
    with pytest.raises(ConfigError):
        ctrl.step(Y0, [5.0], [0.1])


def test_non_finite_inputs_hold(ctrl):
    r = ctrl.step([math.nan, 360.0], [5.0], U0)
    assert r.status is SolveStatus.NOT_SOLVED and r.level is DiagnosticLevel.WARN
    np.testing.assert_array_equal(r.u, U0)
    good = ctrl.step(Y0, [5.0], U0)
    assert good.status is SolveStatus.OPTIMAL
    r = ctrl.step(Y0, [5.0], [math.nan, 360.0])
    assert r.status is SolveStatus.NOT_SOLVED
    np.testing.assert_array_equal(r.u, good.u)


def test_outside_the_training_range_holds_and_names_the_feature(ctrl):
    r = ctrl.step([15.0, 360.0], [5.0], U0)
    assert r.status is SolveStatus.NOT_SOLVED and "C_error" in r.message
    np.testing.assert_array_equal(r.u, U0)


def test_inference_is_timed(ctrl):
    r = ctrl.step(Y0, [5.0], U0)
    assert r.timing.step >= r.timing.optimisation > 0
    assert r.diagnostics["inference_ms"] > 0


def test_batch_policy_counts_time_from_initialize():
    model = create_model("batch_reactor")
    c = create_controller("learned_policy", model, PolicySettings("batch_dqn"))
    y, u = np.array([10.0, 0.0, 0.0, 340.0]), np.array([340.0])
    c.initialize(y, u)
    times = [c.step(y, [], u).diagnostics["policy_time"] for _ in range(3)]
    assert times == [0.0, 1.0, 2.0]
    c.initialize(y, u)
    assert c.step(y, [], u).diagnostics["policy_time"] == 0.0
    assert c.cv_names == ()


def test_configuration_errors_say_what_to_fix(cstr, tmp_path):
    with pytest.raises(ConfigError, match="trained on model 'rl_cstr'"):
        create_controller(
            "learned_policy", create_model("batch_reactor"), PolicySettings("cstr_ppo")
        )
    with pytest.raises(ConfigError, match="acts every 0.5"):
        create_controller("learned_policy", cstr, PolicySettings("cstr_ppo", 1.0))
    with pytest.raises(ConfigError, match="not found"):
        create_controller("learned_policy", cstr, PolicySettings(str(tmp_path / "none")))
    with pytest.raises(ConfigError, match="rl_policy_node"):
        create_controller("learned_policy", cstr, object())  # e.g. mpc_node's MPCSettings


def test_deployed_path_equals_the_evaluated_environment(cstr):
    """Controller + safety filter on the env's plant give the env's own moves."""
    config = CSTREnvConfig(fixed_scenario=dict(CSTR_EVALUATION_SCENARIO))
    env_a, env_b = CSTRTrackingEnv(config), CSTRTrackingEnv(config)
    env_a.reset(seed=1000)
    env_b.reset(seed=1000)
    ctrl = create_controller("learned_policy", cstr, PolicySettings("cstr_ppo"))
    ctrl.initialize(env_b._y, env_b.sim.u)
    lo, hi, rate = safety_limits_of(cstr, {}, 0.5)
    safety = SafetyFilter(lo, hi, rate, cstr.input_names, *cstr.bounds("inputs"))
    from chem_apc.learning.policy import LearnedPolicy

    policy = LearnedPolicy.load("cstr_ppo")
    for _ in range(60):
        action = policy.act(env_a._y, env_a.sim.u, env_a.setpoint(env_a.sim.t)).action
        env_a.step(action)
        result = ctrl.step(env_b._y, [env_b.setpoint(env_b.sim.t)], env_b.sim.u)
        u, report = safety.apply(result.u, env_b.sim.u)
        env_b.step_mv(u)
        np.testing.assert_allclose(env_b.sim.u, env_a.sim.u, rtol=0, atol=1e-9)
        assert report.interventions == 0  # the action map already keeps every limit
