"""gymnasium environments over the package's plant simulator and models.

Two plants of the chapter (sections 3.6 and 3.7), each a thin layer over one
:class:`~chem_apc.sim.PlantSimulator` built once (its CVODES integrator is reused: a reset
rewinds the simulator, it never rebuilds it) and one registered model:

* :class:`BatchReactorEnv` (``batch_reactor``): discrete cool / hold / heat moves of the
  reactor temperature (-2, 0, +2 K per 1-min step), a fixed batch end time; the return is
  the product concentration C_B at the end of the batch.
* :class:`CSTRTrackingEnv` (``rl_cstr``): continuous flow and temperature moves tracking a
  concentration setpoint that can be reached inside the MV and CV limits (4.5-6.5 mol/L,
  see ``rl_cstr``'s docstring: the chapter's C = 3 needs T >= 373 K).

Both put the raw measurement (every model output, ``model.output_names`` order, with its
noise, as a controller would read it) in ``info['y']`` at reset and at every step, so a
model-based controller can run on the same environment (see ``CSTRTrackingEnv.step_mv``).

Constraint handling (both): the action map clips MVs to their bounds and its step size is
the rate limit, so MV limits hold by construction. The CV limit (reactor temperature at or
below ``model.cv_limits``, 375 K) is learned: crossing it ends the episode (``terminated``)
with ``violation_penalty``, and ``info['violation']`` says so.

Disturbances are a fresh :class:`~chem_apc.sim.DisturbanceSchedule` per episode built from
the configured base events plus that episode's random ones, so nothing accumulates.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gymnasium as gym
import numpy as np

from chem_apc.learning.features import ActionMap, FeatureBuilder, ObservationScaling
from chem_apc.models import create_model
from chem_apc.sim import PlantSimulator
from chem_apc.sim.schedule import DisturbanceEvent, DisturbanceSchedule


def rewind(
    sim: PlantSimulator,
    x0: np.ndarray,
    u0: np.ndarray,
    d0: np.ndarray,
    schedule: DisturbanceSchedule,
    seed: int,
) -> None:
    """Put ``sim`` back to t = 0 with a new state, input, schedule and noise seed.

    The integrator is kept; ``schedule`` replaces the previous one (never appended to).
    """
    sim.reset(x0, u0, d0, schedule, seed)


def _cv_limit(model, name: str) -> tuple[int, float, float]:
    lo, hi = model.cv_limits[name]
    return model.index("outputs", name), lo, hi


@dataclass
class BatchEnvConfig:
    """Batch reactor episode settings.

    Attributes:
        batch_end_time: fixed batch length [min] (the model's ``batch_time``, 120).
        initial_temperatures: start temperatures drawn at reset [K], on the 2-K lattice.
        initial_charge: (low, high) of the initial C_A drawn at reset [mol/L].
        measurement_noise_std: per output (C_A, C_B, C_C, T) [output units].
        violation_penalty: return when the CV limit is crossed [mol/L of C_B].
        discount: the learner's gamma, for which the shaping below is exact: the
            return discounted by it is ``discount**(N-1)`` x the final C_B (N steps);
            with the default 1 (the shipped DQN's gamma, a finite batch) the return is
            exactly the final C_B.
        reward_scale: rewards are multiplied by it (1/reward_scale mol/L per unit).
        terminate_on_violation: end the episode at a CV violation (training); False
            (evaluation) counts it in ``info`` and carries on.
    """

    batch_end_time: float = 120.0
    initial_temperatures: tuple[float, ...] = (336.0, 338.0, 340.0, 342.0, 344.0)
    initial_charge: tuple[float, float] = (9.5, 10.5)
    measurement_noise_std: tuple[float, ...] = (0.02, 0.02, 0.02, 0.1)
    violation_penalty: float = 2.0
    discount: float = 1.0
    reward_scale: float = 1.0
    terminate_on_violation: bool = True


class BatchReactorEnv(gym.Env):
    """Batch A -> B -> C; maximise C_B at the batch end with cool / hold / heat moves.

    Observation (scaled, see :data:`BATCH_SCALING`): measured C_A, C_B [mol/L], the
    temperature set by the last move [K], time left [min]. Reward: the potential-based
    shaping ``gamma C_B[k+1] - C_B[k]`` (true C_B) with the terminal value C_B at the end,
    so the return discounted by gamma is ``gamma**(N-1)`` x C_B at the batch end and ranks
    policies exactly as it does (Ng, Harada, Russell 1999); a CV violation ends the batch
    with ``-violation_penalty``. ``info['y']``: the measured outputs.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: BatchEnvConfig | None = None) -> None:
        self.config = config or BatchEnvConfig()
        self.model = create_model("batch_reactor")
        self.sim = PlantSimulator(
            self.model, measurement_noise_std=list(self.config.measurement_noise_std)
        )
        self.n_steps = int(round(self.config.batch_end_time / self.model.sample_time))
        self.features = FeatureBuilder(
            "batch", self.model, {"batch_end_time": self.config.batch_end_time}
        )
        self.scaling = batch_scaling(self.config.batch_end_time)
        self.actions = ActionMap(batch_action_spec(), self.model)
        self.icv, self.cv_lo, self.cv_hi = _cv_limit(self.model, "T_measured")
        self.observation_space = gym.spaces.Box(
            -self.scaling.clip, self.scaling.clip, (len(self.scaling.names),), np.float32
        )
        self.action_space = gym.spaces.Discrete(self.actions.n)
        self._y = np.zeros(self.model.ny)

    def _obs(self) -> np.ndarray:
        raw = self.features.build(self._y, self.sim.u, 0.0, self.sim.t)
        return self.scaling.apply(raw)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        rng = self.np_random
        T0 = float(rng.choice(self.config.initial_temperatures))
        ca0 = float(rng.uniform(*self.config.initial_charge))
        rewind(
            self.sim,
            [ca0, 0.0, 0.0],
            [T0],
            np.zeros(0),
            DisturbanceSchedule(),
            int(rng.integers(2**31)),
        )
        self.features.reset()
        self._y = self.sim.measure()
        return self._obs(), {"C_B": 0.0, "T": T0, "C_A0": ca0, "y": self._y.copy()}

    def setpoint_ranges(self) -> dict[str, tuple[float, float]]:
        """No setpoints: the batch maximises C_B at its end."""
        return {}

    def step(self, action):
        u = self.actions.apply(action, self.sim.u)
        cb_before = float(self.sim.x[1])
        result = self.sim.step(u)
        self._y = result.y
        cb = float(result.x[1])
        true_cv = float(self.model.evaluate_outputs(result.x, result.u_applied, [])[self.icv])
        violation = not self.cv_lo <= true_cv <= self.cv_hi
        done = result.k >= self.n_steps
        if violation and self.config.terminate_on_violation:
            reward = -self.config.violation_penalty - cb_before
        elif done:
            reward = cb - cb_before
        else:
            reward = self.config.discount * cb - cb_before
        reward *= self.config.reward_scale
        info = {"C_B": cb, "T": float(u[0]), "violation": violation, "y": self._y.copy()}
        stop = violation and self.config.terminate_on_violation
        return self._obs(), float(reward), bool(done or stop), False, info


def batch_scaling(batch_end_time: float) -> ObservationScaling:
    """Training range of (C_A, C_B [mol/L], T [K], time_left [min])."""
    return ObservationScaling.from_ranges(
        ("C_A", "C_B", "T", "time_left"),
        (-0.5, -0.5, 318.0, -1.0),
        (11.0, 5.0, 382.0, batch_end_time + 1.0),
    )


def batch_action_spec() -> dict:
    """The chapter's moves: cool / hold / heat by 2 K a step."""
    from chem_apc.models.batch_reactor import BatchReactor

    return {"kind": "moves", "mv": "T", "moves": list(BatchReactor.temperature_moves)}


@dataclass
class CSTREnvConfig:
    """CSTR tracking episode settings (times in min).

    Attributes:
        episode_steps: steps of 0.5 min per episode.
        setpoint_range: setpoints drawn at reset and at one random step [mol/L].
        setpoint_step_window: when the setpoint step happens [min].
        inlet_range: C_in after one random step [mol/L] (base 8.0).
        inlet_step_window: when the C_in step happens [min].
        initial_concentration: (low, high) of C at reset [mol/L].
        initial_temperature: (low, high) of T at reset [K].
        measurement_noise_std: per output (C, T) [mol/L, K]: the chapter's 0.05 on C.
        move_penalty: reward weight of |a| (both MVs) per step.
        violation_penalty: reward when the CV limit is crossed (the episode ends).
        integral_limit: clip of the integrated error [mol/L min].
        terminate_on_violation: end the episode at a CV violation (training); False
            (evaluation) penalises it and carries on.
        fixed_scenario: when set, every reset uses this scenario (evaluation):
            keys setpoint, setpoint_step_time, setpoint_after, inlet_step_time,
            inlet_after, C0, T0, F0.
    """

    episode_steps: int = 120
    setpoint_range: tuple[float, float] = (4.5, 6.5)
    setpoint_step_window: tuple[float, float] = (10.0, 50.0)
    inlet_range: tuple[float, float] = (7.5, 8.5)
    inlet_step_window: tuple[float, float] = (5.0, 55.0)
    initial_concentration: tuple[float, float] = (4.0, 7.5)
    initial_temperature: tuple[float, float] = (340.0, 370.0)
    measurement_noise_std: tuple[float, ...] = (0.05, 0.5)
    move_penalty: float = 0.02
    violation_penalty: float = 20.0
    integral_limit: float = 5.0
    terminate_on_violation: bool = True
    fixed_scenario: dict | None = field(default=None)


class CSTRTrackingEnv(gym.Env):
    """CSTR concentration tracking with feed flow (absolute) and temperature (increment).

    Observation (scaled, see :func:`cstr_scaling`): C error and setpoint [mol/L], the
    integrated error [mol/L min], the previous F [m3/min] and T [K]; ``info['y']``: the
    measured C [mol/L] and T_measured [K]. Action in [-1, 1]^2:
    F = 0.1 + 0.05 a0 (the chapter's map), T += 5 a1 K (the 10 K/min rate limit). Reward:
    ``-|C - C_sp| - move_penalty |a|_1`` on the true C; a CV violation ends the episode with
    ``-violation_penalty``; the time limit truncates.
    """

    metadata = {"render_modes": []}

    def __init__(self, config: CSTREnvConfig | None = None) -> None:
        self.config = config or CSTREnvConfig()
        self.model = create_model("rl_cstr")
        self.sim = PlantSimulator(
            self.model, measurement_noise_std=list(self.config.measurement_noise_std)
        )
        self.features = FeatureBuilder(
            "tracking", self.model, {"cv": "C", "integral_limit": self.config.integral_limit}
        )
        self.scaling = cstr_scaling(self.config.integral_limit)
        self.actions = ActionMap(cstr_action_spec(), self.model)
        self.icv, self.cv_lo, self.cv_hi = _cv_limit(self.model, "T_measured")
        self.observation_space = gym.spaces.Box(
            -self.scaling.clip, self.scaling.clip, (len(self.scaling.names),), np.float32
        )
        self.action_space = gym.spaces.Box(-1.0, 1.0, (2,), np.float32)
        self.scenario: dict = {}
        self._y = np.zeros(self.model.ny)

    def _draw_scenario(self) -> dict:
        if self.config.fixed_scenario is not None:
            return dict(self.config.fixed_scenario)
        c, rng = self.config, self.np_random
        return {
            "setpoint": float(rng.uniform(*c.setpoint_range)),
            "setpoint_step_time": float(rng.uniform(*c.setpoint_step_window)),
            "setpoint_after": float(rng.uniform(*c.setpoint_range)),
            "inlet_step_time": float(rng.uniform(*c.inlet_step_window)),
            "inlet_after": float(rng.uniform(*c.inlet_range)),
            "C0": float(rng.uniform(*c.initial_concentration)),
            "T0": float(rng.uniform(*c.initial_temperature)),
            "F0": 0.1,
        }

    def setpoint(self, t: float) -> float:
        """The scenario's setpoint at time ``t`` [mol/L]."""
        s = self.scenario
        return s["setpoint_after"] if t >= s["setpoint_step_time"] - 1e-9 else s["setpoint"]

    def _obs(self) -> np.ndarray:
        raw = self.features.build(self._y, self.sim.u, self.setpoint(self.sim.t), self.sim.t)
        return self.scaling.apply(raw)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        self.scenario = s = self._draw_scenario()
        schedule = DisturbanceSchedule(
            [DisturbanceEvent("C_in", s["inlet_step_time"], "step", s["inlet_after"])]
        )
        rewind(
            self.sim,
            [s["C0"]],
            [s["F0"], s["T0"]],
            self.model.nominal_disturbance(),
            schedule,
            int(self.np_random.integers(2**31)),
        )
        self.features.reset()
        self._y = self.sim.measure()
        return self._obs(), {"setpoint": self.setpoint(0.0), "y": self._y.copy()}

    def setpoint_ranges(self) -> dict[str, tuple[float, float]]:
        """The setpoints this environment draws: ``setpoint_range`` for C [mol/L]
        (the fixed scenario's two setpoints when one is set)."""
        if self.config.fixed_scenario is not None:
            s = self.config.fixed_scenario
            pair = (s["setpoint"], s["setpoint_after"])
            return {"C": (float(min(pair)), float(max(pair)))}
        return {"C": tuple(float(v) for v in self.config.setpoint_range)}

    def step(self, action):
        u = self.actions.apply(action, self.sim.u)
        a = np.clip(np.asarray(action, float).ravel(), -1.0, 1.0)
        return self._advance(u, self.config.move_penalty * float(np.abs(a).sum()))

    def step_mv(self, u):
        """Step with MVs [F m3/min, T K] from another controller (an MPC): clipped to the
        bounds and to the temperature rate limit, as the safety filter does; no move cost."""
        lo, hi = self.model.bounds("inputs")
        rate = np.array([np.inf, self.model.inputs[1].rate_limit * self.sim.dt])
        u = np.clip(np.asarray(u, float), self.sim.u - rate, self.sim.u + rate)
        return self._advance(np.clip(u, lo, hi), 0.0)

    def _advance(self, u: np.ndarray, move_cost: float):
        result = self.sim.step(u)
        self._y = result.y
        setpoint_used = self.setpoint(result.t - self.sim.dt)
        error = abs(float(result.x[0]) - setpoint_used)
        true_cv = float(self.model.evaluate_outputs(result.x, result.u_applied, result.d)[self.icv])
        violation = not self.cv_lo <= true_cv <= self.cv_hi
        reward = -self.config.violation_penalty if violation else -error - move_cost
        stop = violation and self.config.terminate_on_violation
        truncated = result.k >= self.config.episode_steps and not stop
        info = {
            "abs_error": error,
            "C": float(result.x[0]),
            "setpoint": setpoint_used,
            "u": u.copy(),
            "violation": violation,
            "cv": true_cv,
            "y": self._y.copy(),
        }
        return self._obs(), float(reward), bool(stop), bool(truncated), info


def cstr_scaling(integral_limit: float) -> ObservationScaling:
    """Training range of (C error, C setpoint [mol/L], integral [mol/L min], F, T)."""
    lim = integral_limit * 1.01
    return ObservationScaling.from_ranges(
        ("C_error", "C_setpoint", "C_integral", "F", "T"),
        (-4.0, 4.0, -lim, 0.0495, 319.5),
        (4.0, 7.0, lim, 0.1505, 380.5),
    )


def cstr_action_spec() -> dict:
    """F = 0.1 + 0.05 a0 [m3/min]; T += 5 a1 [K] (10 K/min x 0.5 min)."""
    return {"kind": "box", "center": [0.1, 0.0], "half": [0.05, 5.0], "increment": [False, True]}


gym.register("chem_apc/BatchReactor-v0", entry_point=BatchReactorEnv)
gym.register("chem_apc/CSTRTracking-v0", entry_point=CSTRTrackingEnv)
