"""A policy outside its range: holds escalated to ERROR, or handed to a fallback NMPC on the
same model and back; the one-CV NMPC the fallback uses equals the two-CV oracle."""

from __future__ import annotations

import numpy as np
import pytest

from chem_apc.control import controller_from_config, create_controller
from chem_apc.control.result import DiagnosticLevel, SolveStatus
from chem_apc.errors import ConfigError
from chem_apc.learning.controller import PolicySettings, rl_policy_schema
from chem_apc.learning.envs import CSTREnvConfig, CSTRTrackingEnv
from chem_apc.learning.evaluate import CSTR_EVALUATION_SCENARIO, CSTR_MPC_CONFIG
from chem_apc.learning.fallback import PolicyWithFallback, build_fallback
from chem_apc.models import create_model

Y0, U0 = np.array([5.0, 360.0]), np.array([0.1, 360.0])
FALLBACK = {
    "fallback.controller": "nonlinear",
    "fallback.nlp_solver": "ipopt",
    "fallback.prediction_horizon": 20,
    "fallback.control_horizon": 10,
    "fallback.cv_names": ("C",),
    "fallback.estimated_disturbances": ("C_in",),
    "fallback.measurement_noise": (0.05, 0.5),
    "fallback.move_weights": (0.1, 0.1),
    "fallback.mv_upper": (0.15, 375.0),
}
"""The oracle's NMPC (evaluate.CSTR_MPC_CONFIG) with C as its only CV."""


@pytest.fixture(scope="module")
def cstr():
    return create_model("rl_cstr")


def _policy(cstr, holds: int = 3):
    return create_controller("learned_policy", cstr, PolicySettings("cstr_ppo", 0.0, holds))


def test_holds_outside_the_range_escalate_to_error_after_the_limit(cstr):
    ctrl = _policy(cstr, holds=4)
    ctrl.initialize(Y0, U0)
    results = [ctrl.step(Y0, [7.2], U0) for _ in range(6)]
    assert [r.status for r in results] == [SolveStatus.NOT_SOLVED] * 6
    assert [r.level for r in results] == [DiagnosticLevel.WARN] * 3 + [DiagnosticLevel.ERROR] * 3
    assert [r.consecutive_failures for r in results] == [1, 2, 3, 4, 5, 6]
    assert "4 holds in a row" in results[3].message and "[4.5, 6.5]" in results[3].message
    ok = ctrl.step(Y0, [5.0], U0)
    assert ok.status is SolveStatus.OPTIMAL and ok.consecutive_failures == 0
    assert ctrl.step(Y0, [7.2], U0).level is DiagnosticLevel.WARN  # counted afresh


def test_the_hold_limit_is_tunable_and_the_artifact_is_not(cstr):
    ctrl = _policy(cstr, holds=5)
    ctrl.initialize(Y0, U0)
    ctrl.update_settings(PolicySettings("cstr_ppo", 0.0, 1))
    assert ctrl.step(Y0, [4.3], U0).level is DiagnosticLevel.ERROR  # the first hold now
    with pytest.raises(ConfigError, match="structural"):
        ctrl.update_settings(PolicySettings("batch_dqn", 0.0, 1))


def test_a_one_cv_nmpc_builds_and_moves_as_the_two_cv_oracle(cstr):
    two = controller_from_config(cstr, CSTR_MPC_CONFIG)
    one = controller_from_config(
        cstr, {**CSTR_MPC_CONFIG, "cv_names": ["C"], "setpoints": [5.0], "cv_weights": [1.0]}
    )
    env = CSTRTrackingEnv(CSTREnvConfig(fixed_scenario=dict(CSTR_EVALUATION_SCENARIO)))
    _, info = env.reset(seed=1000)
    for c in (one, two):
        c.initialize(info["y"], env.sim.u.copy())
    span = np.array([0.1, 60.0])  # MV ranges: F 0.05-0.15 m3/min, T 320-380 K
    for _ in range(70):  # through the setpoint step at 30 min
        sp = env.setpoint(env.sim.t)
        a = two.step(info["y"], [sp, 368.0], env.sim.u.copy()).u
        b = one.step(info["y"], [sp], env.sim.u.copy()).u
        assert np.all(np.abs(a - b) <= 1e-4 * span), (a, b)  # IPOPT's tolerance, not a model
        _, _, _, _, info = env.step_mv(a)


def _supervised(cstr):
    values = rl_policy_schema(True).validate({"model": "rl_cstr", "policy": "cstr_ppo", **FALLBACK})
    policy = _policy(cstr)
    return PolicyWithFallback(policy, build_fallback(cstr, values, policy), "nonlinear")


def test_outside_the_range_the_fallback_takes_over_bumplessly_and_hands_back(cstr):
    ctrl = _supervised(cstr)
    plain = _policy(cstr)
    env = CSTRTrackingEnv(CSTREnvConfig(fixed_scenario={**CSTR_EVALUATION_SCENARIO}))
    _, info = env.reset(seed=1001)
    ctrl.initialize(info["y"], env.sim.u)
    plain.initialize(info["y"], env.sim.u)
    lo, hi = cstr.bounds("inputs")
    schedule = [5.0] * 10 + [7.2] * 50 + [6.0] * 30
    charge, C = [], []
    for k, sp in enumerate(schedule):
        u_prev = env.sim.u.copy()
        r = ctrl.step(info["y"], [sp], u_prev)
        charge.append(r.diagnostics["in_charge"])
        if k < 10:  # in range: exactly the plain policy's moves
            np.testing.assert_array_equal(r.u, plain.step(info["y"], [sp], u_prev).u)
            assert r.level is DiagnosticLevel.OK
        elif k == 10:  # the take-over: from the move in force, within its rate limit
            assert r.diagnostics["handover"] == "fallback 'nonlinear' takes over"
            assert abs(r.u[1] - u_prev[1]) <= 5.0 + 1e-9
            assert "trained on [4.5, 6.5]" in r.message and r.level is DiagnosticLevel.WARN
        assert np.all(r.u >= lo - 1e-9) and np.all(r.u <= hi + 1e-9)
        _, _, _, _, info = env.step_mv(r.u)
        C.append(info["C"])
    assert charge == ["policy"] * 10 + ["nonlinear"] * 50 + ["policy"] * 30
    assert abs(np.mean(C[50:60]) - 7.2) < 0.1  # the fallback tracks what the policy cannot
    assert abs(np.mean(C[80:90]) - 6.0) < 0.15  # and the policy, back in charge, tracks 6.0


def test_fallback_settings_are_checked_with_their_prefixed_names(cstr):
    schema = rl_policy_schema(True)
    with pytest.raises(ConfigError, match="'fallback.prediction_horizon'"):
        schema.validate({"model": "rl_cstr", "policy": "cstr_ppo", **FALLBACK,
                         "fallback.prediction_horizon": 0})  # fmt: skip
    policy = _policy(cstr)
    bad = schema.validate({"model": "rl_cstr", "policy": "cstr_ppo", **FALLBACK,
                           "fallback.cv_names": ("T_measured",)})  # fmt: skip
    with pytest.raises(ConfigError, match="must include the policy's CVs"):
        build_fallback(cstr, bad, policy)
    unknown = {**FALLBACK, "fallback.controller": "no_such"}
    with pytest.raises(ConfigError, match="fallback.*no_such"):
        build_fallback(cstr, schema.validate({"model": "rl_cstr", "policy": "cstr_ppo",
                                              **unknown}), policy)  # fmt: skip
    assert "fallback.measured_disturbances" not in schema.specs  # no feedforward here
    assert "fallback.prediction_horizon" not in rl_policy_schema().specs
