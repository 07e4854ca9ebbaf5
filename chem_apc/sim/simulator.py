"""The plant simulator: integrates a model over one sample with its inputs held.

Continuous models are integrated by CVODES (variable-order BDF, suited to stiff,
exothermic reactors) at tight tolerances; discrete models are stepped exactly.
Measurement and process noise are seeded; MVs are clamped to their physical limits and
non-finite MVs are refused (the last valid input is kept), each reported in the step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

from chem_apc.errors import ConfigError, SolverError
from chem_apc.models.base import ProcessModel
from chem_apc.sim.schedule import DisturbanceEvent, DisturbanceSchedule


@dataclass
class SimStep:
    """One simulated interval, ending at time ``t`` [model time unit]."""

    k: int
    t: float
    x: np.ndarray
    y: np.ndarray
    u_applied: np.ndarray
    d: np.ndarray
    clamped: list[str] = field(default_factory=list)
    input_rejected: bool = False
    messages: list[str] = field(default_factory=list)


def _vector(value, n: int, default: np.ndarray, what: str) -> np.ndarray:
    if value is None:
        return np.array(default, float)
    arr = np.asarray(value, float).ravel()
    if arr.size == 1 and n > 1:
        arr = np.full(n, float(arr[0]))
    if arr.size != n:
        raise ConfigError(f"{what} needs {n} values, got {arr.size}")
    return arr


class PlantSimulator:
    """Simulates ``model`` with a zero-order hold on its inputs.

    Args:
        model: the plant.
        x0, u0, d0: initial state, input and disturbance values (default: nominal).
        measurement_noise_std: std of additive output noise, per output (or one scalar).
        process_noise_std: std of additive state noise at the end of each interval.
        schedule: disturbance steps and ramps.
        seed: seed of the noise generator.
        dt: sample time [model time unit] (default: ``model.sample_time``).
        rtol, atol: CVODES tolerances.
    """

    def __init__(
        self,
        model: ProcessModel,
        x0=None,
        u0=None,
        d0=None,
        measurement_noise_std=None,
        process_noise_std=None,
        schedule: DisturbanceSchedule | None = None,
        seed: int = 0,
        dt: float | None = None,
        rtol: float = 1e-10,
        atol: float = 1e-10,
    ) -> None:
        self.model = model
        self.dt = float(dt if dt else model.sample_time)
        if not model.continuous and not np.isclose(self.dt, model.sample_time):
            raise ConfigError(
                f"model '{model.name}' is discrete with period "
                f"{model.sample_time}; the simulator cannot use dt={self.dt}"
            )
        self.x = _vector(x0, model.nx, model.nominal_state(), "initial_state (x0)")
        self.u = _vector(u0, model.nu, model.nominal_input(), "initial_input (u0)")
        self.d_base = _vector(
            d0, model.nd, model.nominal_disturbance(), "initial disturbances (d0)"
        )
        self.measurement_noise_std = _vector(
            measurement_noise_std, model.ny, np.zeros(model.ny), "measurement_noise_std"
        )
        self.process_noise_std = _vector(
            process_noise_std, model.nx, np.zeros(model.nx), "process_noise_std"
        )
        self.schedule = schedule or DisturbanceSchedule()
        self.schedule.check_names(model.disturbance_names)
        self.rng = np.random.default_rng(seed)
        self.k = 0
        self.u_lower, self.u_upper = model.bounds("inputs")
        self._advance = self._build_integrator(rtol, atol)

    def reset(
        self,
        x0=None,
        u0=None,
        d0=None,
        schedule: DisturbanceSchedule | None = None,
        seed: int = 0,
    ) -> None:
        """Back to t = 0 with a new state, input, disturbances, schedule and noise seed.

        The integrator is kept (no rebuild); ``schedule`` replaces the previous one, so
        nothing accumulates across episodes. ``None`` takes the model's nominal values
        (an empty schedule).
        """
        model = self.model
        self.x = _vector(x0, model.nx, model.nominal_state(), "initial_state (x0)")
        self.u = _vector(u0, model.nu, model.nominal_input(), "initial_input (u0)")
        self.d_base = _vector(
            d0, model.nd, model.nominal_disturbance(), "initial disturbances (d0)"
        )
        self.schedule = schedule or DisturbanceSchedule()
        self.schedule.check_names(model.disturbance_names)
        self.rng = np.random.default_rng(seed)
        self.k = 0

    @property
    def t(self) -> float:
        """Current time [model time unit]."""
        return self.k * self.dt

    def _build_integrator(self, rtol: float, atol: float):
        model = self.model
        if model.nx == 0:
            return lambda x, u, d: x
        if not model.continuous:
            return lambda x, u, d: np.asarray(model.f(x, u, d), float).ravel()
        x, u, d = model.symbols
        dae = {"x": x, "p": ca.vertcat(u, d), "ode": model.f(x, u, d)}
        opts = {"abstol": atol, "reltol": rtol, "max_num_steps": 100000}
        integ = ca.integrator("plant", "cvodes", dae, 0.0, self.dt, opts)

        def advance(xk, uk, dk):
            return np.asarray(integ(x0=xk, p=np.concatenate([uk, dk]))["xf"], float).ravel()

        return advance

    def disturbances(self, t: float | None = None) -> np.ndarray:
        """Disturbance values at time ``t`` (default: now)."""
        t = self.t if t is None else t
        return np.array(
            [
                self.schedule.value(n, t, b)
                for n, b in zip(self.model.disturbance_names, self.d_base)
            ]
        )

    def set_disturbance(self, name: str, value: float) -> None:
        """Override disturbance ``name`` from now on (later scheduled events still apply)."""
        self.model.index("disturbances", name)
        self.schedule.add(DisturbanceEvent(name, self.t, "step", float(value)))

    def measure(self) -> np.ndarray:
        """Noisy outputs at the current time."""
        y = self.model.evaluate_outputs(self.x, self.u, self.disturbances())
        return y + self.rng.normal(0.0, 1.0, self.model.ny) * self.measurement_noise_std

    def _accept_input(self, u: Sequence[float]) -> tuple[np.ndarray, list[str], bool, list[str]]:
        arr = np.asarray(u, float).ravel()
        if arr.size != self.model.nu:
            return (
                self.u,
                [],
                True,
                [f"input has {arr.size} values, expected {self.model.nu}; last valid input kept"],
            )
        if not np.all(np.isfinite(arr)):
            bad = [n for n, v in zip(self.model.input_names, arr) if not np.isfinite(v)]
            return self.u, [], True, [f"non-finite input for {bad}; last valid input kept"]
        clipped = np.clip(arr, self.u_lower, self.u_upper)
        clamped = [n for n, a, c in zip(self.model.input_names, arr, clipped) if a != c]
        msgs = [f"'{n}' clamped to its physical limit" for n in clamped]
        return clipped, clamped, False, msgs

    def step(self, u: Sequence[float]) -> SimStep:
        """Apply ``u`` over one interval and return the state and noisy measurement after it.

        Raises:
            SolverError: if the integrator fails (the state is left unchanged).
        """
        self.u, clamped, rejected, messages = self._accept_input(u)
        d = self.disturbances()
        try:
            x_next = self._advance(self.x, self.u, d)
        except RuntimeError as exc:
            raise SolverError(
                f"integration failed at t={self.t:g} {self.model.time_unit}: "
                f"{exc}. Check the inputs and the model's stiffness."
            ) from exc
        if not np.all(np.isfinite(x_next)):
            raise SolverError(f"integration gave a non-finite state at t={self.t:g}")
        x_next = x_next + self.rng.normal(0.0, 1.0, self.model.nx) * self.process_noise_std
        self.x = x_next
        self.k += 1
        lo, hi = self.model.bounds("states")
        out = [n for n, v, a, b in zip(self.model.state_names, self.x, lo, hi) if not a <= v <= b]
        if out:
            messages.append(f"states {out} outside their physical range")
        return SimStep(
            self.k,
            self.t,
            self.x.copy(),
            self.measure(),
            self.u.copy(),
            d,
            clamped,
            rejected,
            messages,
        )
