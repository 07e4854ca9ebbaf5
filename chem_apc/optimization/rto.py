"""The RTO layer's cycle, without ROS: detect steady state, adapt, optimise, limit, hold.

:class:`RealTimeOptimizer` is what rto_node runs on each measurement:

1. :meth:`observe` feeds the steady-state detector and says whether an execution is due
   (every ``period_steps`` measurements, or on steady state at most once every
   ``min_steps_between`` measurements).
2. :meth:`execute` adapts the model (two-step: parameter estimation from the mean of the
   measurements over the steady window, if configured and the plant is at steady
   state), optimises, and turns the
   optimum into targets, each moved at most ``max_move`` from the previous target.
   An infeasible or failed optimisation keeps the previous targets and says why. Targets
   that moved reset the steady-state detector: the plant is about to move, and a
   detector that was steady before a step calls its first samples steady (one to a few,
   more under noise) until the step shows.
3. :meth:`reoptimize` (a price or limit change) optimises at once on the model as last
   adapted, without waiting for the next scheduled execution.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.optimization.adaptation import EstimationResult, ParameterEstimator
from chem_apc.optimization.economic import EconomicOptimizer, EconomicResult
from chem_apc.optimization.ss_detection import SteadyStateDetector, SteadyStateSettings

TRIGGERS = ("period", "steady_state")
MOVE_TOL = 1e-9
"""A target change smaller than this (relative, at least absolute 1e-9) is no move: a
re-solve to the same optimum does not reset the steady-state detector."""


@dataclass
class RTOSettings:
    """How the RTO layer runs (see the module docstring).

    Attributes:
        target_names: what is published as targets: model inputs and/or outputs.
        max_move: largest change per execution, per target name [its unit] (missing: none).
        trigger: ``"period"`` or ``"steady_state"``.
        period_steps: measurements between executions (``"period"``).
        min_steps_between: least measurements between executions (``"steady_state"``).
        estimated, measured, sigma: two-step adaptation (empty ``estimated``: none).
        ss_variables, ss_noise_floor, ss_max_drift, ss: steady-state detection on these
            outputs (default: the measured outputs, else every output).
    """

    target_names: tuple[str, ...]
    max_move: dict[str, float] = field(default_factory=dict)
    trigger: str = "period"
    period_steps: int = 30
    min_steps_between: int = 30
    estimated: tuple[str, ...] = ()
    measured: tuple[str, ...] = ()
    sigma: tuple[float, ...] = ()
    ss_variables: tuple[str, ...] = ()
    ss_noise_floor: tuple[float, ...] = ()
    ss_max_drift: tuple[float, ...] = ()
    ss: SteadyStateSettings = field(default_factory=SteadyStateSettings)


@dataclass
class RTOExecution:
    """One execution of the RTO layer.

    Attributes:
        result: the economic optimisation (``None`` if none was run).
        targets: the targets now in force {name: value} [model units] (rate-limited).
        optimum_targets: the optimum's values of the targets, before rate limiting.
        held: the previous targets were kept (optimisation not optimal).
        limited: names whose move was cut by ``max_move``.
        estimation: the adaptation step (``None`` if none ran).
        parameters: the adapted parameters in force {name: value}.
        reason: one line for humans.
    """

    result: EconomicResult | None
    targets: dict[str, float]
    optimum_targets: dict[str, float]
    held: bool
    limited: tuple[str, ...]
    estimation: EstimationResult | None
    parameters: dict[str, float]
    reason: str


class RealTimeOptimizer:
    """Steady-state detection, adaptation and economic optimisation of one unit."""

    def __init__(
        self,
        model: ProcessModel,
        settings: RTOSettings,
        extra_limits: Mapping[str, tuple[float, float]] | None = None,
        multistart: int = 0,
        executor=None,
    ) -> None:
        self.model = model
        self.settings = settings
        self._check(settings)
        self.optimizer = EconomicOptimizer(model, extra_limits, multistart, executor)
        self.estimator = (
            ParameterEstimator(model, settings.estimated, settings.measured, settings.sigma or None)
            if settings.estimated
            else None
        )
        self.detector = self._detector(settings)
        self._recent: deque[np.ndarray] = deque(maxlen=settings.ss.window)
        self.base_parameters: dict[str, float] = {}
        self.adapted: dict[str, float] = {}
        self.targets: dict[str, float] = {}
        self.steps = 0
        self.last_execution_step: int | None = None
        self.steady = False
        self.executions = 0

    def _check(self, s: RTOSettings) -> None:
        m = self.model
        allowed = m.input_names + m.output_names
        bad = [n for n in s.target_names if n not in allowed]
        if bad or not s.target_names:
            raise ConfigError(
                f"target_names {list(s.target_names)}: each must be an input or an output of "
                f"model '{m.name}' ({list(allowed)}); unknown {bad}"
            )
        unknown = [n for n in s.max_move if n not in s.target_names]
        if unknown:
            raise ConfigError(f"max_move names {unknown} are not targets {list(s.target_names)}")
        if s.trigger not in TRIGGERS:
            raise ConfigError(f"trigger must be one of {TRIGGERS}, got '{s.trigger}'")
        if s.period_steps < 1 or s.min_steps_between < 1:
            raise ConfigError("period_steps and min_steps_between must be >= 1")

    def _detector(self, s: RTOSettings) -> SteadyStateDetector:
        m = self.model
        names = s.ss_variables or s.measured or m.output_names
        self.ss_index = [m.index("outputs", n) for n in names]
        scales = np.array([m.outputs[i].scale for i in self.ss_index])
        floor = np.asarray(s.ss_noise_floor, float) if s.ss_noise_floor else (1e-3 * scales) ** 2
        drift = np.asarray(s.ss_max_drift, float) if s.ss_max_drift else 1e-3 * scales
        if floor.size != len(names) or drift.size != len(names):
            raise ConfigError(
                f"ss_noise_floor and ss_max_drift need one value per ss variable {list(names)}"
            )
        return SteadyStateDetector(floor, drift, s.ss)

    def ss_diagnostics(self) -> dict[str, str]:
        """The detector's power per variable, for /diagnostics: the minimum detectable
        drift over ``window`` samples beside ``max_drift``, the noise sigma, the window in
        use and the variables undetermined (noise too large to resolve ``max_drift``)."""
        status = getattr(self, "ss_status", None)
        if status is None or status.min_detectable_drift is None:
            return {}
        names = [self.model.output_names[i] for i in self.ss_index]

        def join(values) -> str:
            return ",".join(f"{n}={float(v):.6g}" for n, v in zip(names, values))

        return {
            "ss_min_detectable_drift": join(status.min_detectable_drift),
            "ss_max_drift": join(self.detector.max_drift),
            "ss_noise_sigma": join(status.noise_sigma),
            "ss_window": join(status.windows),
            "ss_undetermined": ",".join(n for n, u in zip(names, status.undetermined) if u),
        }

    # ------------------------------------------------------------------ parameters
    def set_parameters(self, values: Mapping[str, float]) -> None:
        """Prices, costs or constants set by the operator (on top of the model's values)."""
        self.model.parameter_vector(values)  # validates names and values
        self.base_parameters.update({k: float(v) for k, v in values.items()})

    @property
    def parameters(self) -> dict[str, float]:
        """The parameter values the next optimisation uses: operator's, then adapted."""
        return {**self.base_parameters, **self.adapted}

    # ------------------------------------------------------------------ cycle
    def observe(self, y) -> bool:
        """Feed one measurement (every model output); True when an execution is due."""
        y = np.asarray(y, float).ravel()
        self._recent.append(y.copy())
        status = self.detector.update(y[self.ss_index])
        self.ss_status = status
        self.steady = status.steady  # False while undetermined
        self.ss_reason = status.reason
        step = self.steps
        self.steps += 1
        s = self.settings
        if s.trigger == "period":
            return step % s.period_steps == 0
        since = None if self.last_execution_step is None else step - self.last_execution_step
        return self.steady and (since is None or since >= s.min_steps_between)

    def execute(self, y, u_applied, d=None) -> RTOExecution:
        """Adapt (at steady state), optimise and update the targets."""
        y = np.asarray(y, float).ravel()
        u_applied = np.asarray(u_applied, float).ravel()
        self.last_execution_step = self.steps - 1
        if not self.targets:
            self.targets = self._current_values(y, u_applied)
        estimation = None
        if self.estimator is not None and self.steady:
            estimation = self._adapt(y, u_applied, d)
        return self._optimise(d, estimation)

    def reoptimize(self, d=None) -> RTOExecution:
        """Optimise now, on the model as last adapted (a price or limit change)."""
        return self._optimise(d, None)

    def _adapt(self, y, u_applied, d) -> EstimationResult:
        """Estimate from the mean of the steady window's measurements (noise / sqrt(n))."""
        m = self.model
        idx = [m.index("outputs", n) for n in self.settings.measured]
        mean = np.mean(np.array(self._recent), axis=0) if self._recent else y
        est = self.estimator.estimate(u_applied, mean[idx], d)
        if est.success:
            self.adapted = dict(est.parameters)
        return est

    def _optimise(self, d, estimation) -> RTOExecution:
        res = self.optimizer.optimize(d=d, parameters=self.parameters)
        self.executions += 1
        if not res.ok:
            return RTOExecution(
                res, dict(self.targets), {}, True, (), estimation, self.parameters, res.message
            )
        raw = self._values_of(res)
        new, limited = self._rate_limit(raw)
        moved = any(
            n not in self.targets or abs(v - self.targets[n]) > MOVE_TOL * max(1.0, abs(v))
            for n, v in new.items()
        )
        self.targets = new
        reason = res.message + (f"; moves limited: {list(limited)}" if limited else "")
        if moved:  # the plant is about to move: its steady history no longer holds
            self.detector.reset()  # (``steady`` keeps the state this execution ran at)
            self._recent.clear()
        return RTOExecution(
            res, dict(new), raw, False, limited, estimation, self.parameters, reason
        )

    def _values_of(self, res: EconomicResult) -> dict[str, float]:
        m = self.model
        out = {}
        for n in self.settings.target_names:
            if n in m.input_names:
                out[n] = float(res.u[m.input_names.index(n)])
            else:
                out[n] = float(res.y[m.output_names.index(n)])
        return out

    def _current_values(self, y, u) -> dict[str, float]:
        m = self.model
        out = {}
        for n in self.settings.target_names:
            out[n] = float(
                u[m.input_names.index(n)] if n in m.input_names else y[m.index("outputs", n)]
            )
        return out

    def _rate_limit(self, raw: dict[str, float]) -> tuple[dict[str, float], tuple[str, ...]]:
        new, limited = {}, []
        for n, v in raw.items():
            prev = self.targets.get(n, v)
            step = self.settings.max_move.get(n, np.inf)
            moved = prev + float(np.clip(v - prev, -step, step))
            if moved != v:
                limited.append(n)
            new[n] = moved
        return new, tuple(limited)

    def target_vector(self, names: Sequence[str] | None = None) -> np.ndarray:
        """The current targets in the order of ``names`` (default: ``target_names``)."""
        names = self.settings.target_names if names is None else names
        return np.array([self.targets[n] for n in names], float)
