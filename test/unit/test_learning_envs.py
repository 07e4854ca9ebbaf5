"""Learning environments and the batch oracle: checker, seeding, resets, rewards, bounds."""

from __future__ import annotations

import math

import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

from chem_apc.learning.envs import (
    BatchEnvConfig,
    BatchReactorEnv,
    CSTREnvConfig,
    CSTRTrackingEnv,
)
from chem_apc.learning.features import ObservationScaling
from chem_apc.learning.oracles import BatchTransitions, batch_oracle
from chem_apc.models import create_model
from chem_apc.sim import PlantSimulator

ENVS = (BatchReactorEnv, CSTRTrackingEnv)


@pytest.mark.parametrize("make", ENVS)
def test_gymnasium_env_checker(make):
    check_env(make(), skip_render_check=True)


def _rollout(env, seed: int, steps: int = 30):
    obs, _ = env.reset(seed=seed)
    env.action_space.seed(seed)
    trace = [obs]
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        trace.append(np.append(obs, reward))
        if terminated or truncated:
            break
    return np.concatenate(trace)


@pytest.mark.parametrize("make", ENVS)
def test_reset_with_a_seed_is_deterministic(make):
    env = make()
    a, b = _rollout(env, 7), _rollout(make(), 7)
    np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(_rollout(env, 7), a)  # same env, after other episodes
    assert not np.array_equal(_rollout(env, 8), a)


def test_reset_keeps_the_integrator_and_does_not_accumulate_disturbances():
    env = CSTRTrackingEnv()
    advance = env.sim._advance
    for seed in range(5):
        env.reset(seed=seed)
        for _ in range(3):
            env.step(env.action_space.sample())
    assert env.sim._advance is advance
    assert len(env.sim.schedule.events) == 1
    assert env.sim.k == 3


def test_observations_are_scaled_and_clipped_and_actions_clipped_to_mv_bounds():
    env = CSTRTrackingEnv()
    env.reset(seed=0)
    for _ in range(40):  # push T and F to their limits
        obs, *_ = env.step(np.array([5.0, 5.0], np.float32))
        assert env.observation_space.contains(obs)
    lo, hi = env.model.bounds("inputs")
    assert np.all(env.sim.u >= lo) and np.all(env.sim.u <= hi)
    assert env.sim.u[0] == pytest.approx(0.15)
    scaling = ObservationScaling.from_ranges(("a",), (0.0,), (10.0,))
    assert scaling.apply([20.0])[0] == pytest.approx(scaling.clip)
    assert scaling.out_of_range([10.5]) == ["a"] and scaling.out_of_range([5.0]) == []
    assert scaling.out_of_range([math.nan]) == ["a"]


def test_batch_cv_violation_terminates_with_the_penalty():
    env = BatchReactorEnv(BatchEnvConfig(initial_temperatures=(344.0,)))
    env.reset(seed=0)
    for _ in range(40):
        _, reward, terminated, _, info = env.step(2)  # heat
        if terminated:
            break
    assert info["violation"] and info["T"] == 376.0 and env.sim.k == 16
    assert reward == pytest.approx(-env.config.violation_penalty - info["C_B"], abs=0.2)


def test_cstr_cv_violation_terminates_in_training_not_in_evaluation():
    for terminate in (True, False):
        env = CSTRTrackingEnv(CSTREnvConfig(terminate_on_violation=terminate))
        env.reset(seed=0)
        flags = [env.step(np.array([0.0, 1.0], np.float32))[2] for _ in range(8)]
        assert any(flags) is terminate


def test_batch_shaped_return_equals_final_product_when_undiscounted():
    env = BatchReactorEnv(BatchEnvConfig(discount=1.0))
    env.reset(seed=3)
    total, done = 0.0, False
    moves = iter([0] * 10 + [1] * 60 + [2] * 17 + [1] * 40)
    while not done:
        _, reward, done, _, info = env.step(next(moves))
        total += reward
    assert total == pytest.approx(info["C_B"], abs=1e-12)


@pytest.fixture(scope="module")
def oracle_340():
    return batch_oracle(340.0, 10.0)


def test_batch_oracle_is_bracketed_and_below_the_constant_temperature_bound(oracle_340):
    """Independent bound: with T <= 375 K no path beats C_B's peak at constant 375 K
    (the comparison argument of batch_reactor's docstring, closed form)."""
    model = create_model("batch_reactor")
    oracle = oracle_340
    peak, _ = model.peak_product(375.0)
    assert oracle.discrete_value <= oracle.relaxed_bound + 1e-9 <= peak + 1e-9
    assert oracle.relaxed_bound > 0.995 * peak  # the fixed end time costs little
    assert 0.0 <= oracle.rounding_gap < 0.005
    temps = 340.0 + np.cumsum(np.array(model.temperature_moves)[oracle.discrete_moves])
    assert temps.max() <= 375.0 and temps.min() >= 320.0
    # cools first, then heats late, so that C_B peaks at the batch end
    assert oracle.discrete_moves[0] == 0 and oracle.discrete_moves[-1] == 1


def test_exact_transitions_agree_with_the_simulator(oracle_340):
    model = create_model("batch_reactor")
    oracle = oracle_340
    temps = 340.0 + np.cumsum(np.array(model.temperature_moves)[oracle.discrete_moves])
    sim = PlantSimulator(model, x0=[10.0, 0.0, 0.0], u0=[340.0])
    for T in temps:
        sim.step([T])
    exact = BatchTransitions(model, 1.0).final_state([10.0, 0.0, 0.0], temps)
    np.testing.assert_allclose(sim.x, exact, atol=1e-8)
    assert exact[1] == pytest.approx(oracle.discrete_value, abs=1e-12)


def test_batch_default_discount_is_the_shipped_gamma_and_the_shaping_exact_for_any():
    """The default return is exactly the final C_B (the shipped DQN's gamma is 1); with
    another discount the discounted return is discount**(N-1) x the final C_B."""
    from chem_apc.learning.train import RECIPES

    assert BatchEnvConfig().discount == RECIPES["batch_dqn"].hyperparameters["gamma"] == 1.0
    for gamma in (1.0, 0.99):
        env = BatchReactorEnv(BatchEnvConfig(discount=gamma))
        env.reset(seed=5)
        moves = iter([0] * 20 + [1] * 40 + [2] * 15 + [1] * 45)
        total, k, done = 0.0, 0, False
        while not done:
            _, reward, done, _, info = env.step(next(moves))
            total += gamma**k * reward
            k += 1
        assert total == pytest.approx(gamma ** (k - 1) * info["C_B"], abs=1e-12)
        assert k == env.n_steps


@pytest.mark.parametrize("make", ENVS)
def test_the_raw_measurement_is_in_info(make):
    env = make()
    _, info = env.reset(seed=2)
    assert info["y"].shape == (env.model.ny,)
    np.testing.assert_array_equal(info["y"], env._y)
    true_y = env.model.evaluate_outputs(env.sim.x, env.sim.u, env.sim.disturbances())
    assert not np.array_equal(info["y"], true_y)  # measured, with its noise
    for _ in range(3):
        _, _, _, _, info = env.step(env.action_space.sample())
        np.testing.assert_array_equal(info["y"], env._y)
    info["y"][0] = -1.0  # a copy: the caller cannot change the environment
    assert env._y[0] != -1.0
