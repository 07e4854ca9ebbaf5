"""What the model-predictive controllers share: the step contract, timing and modes.

:class:`PredictiveController` implements the orchestration of
:class:`~chem_apc.control.interface.Controller` once -- input checks, the
initialise-then-step rule, the timing of each part, per-variable modes, the structural
check of a settings change -- and leaves three things to a subclass:

* ``_apply_settings(effective)``: take tunable settings (modes already folded in);
* ``_initialize(y, u)`` and ``_estimate(y, u_prev, fresh)``: the estimator;
* ``_solve_step(setpoints, u_prev, trajectory, mv_targets)``: target + optimisation;
* ``_not_solved(u, message)``: the NOT_SOLVED result holding ``u``.

Measured disturbances (``settings.measured_disturbances``) arrive with each ``step`` (and
``initialize``) as ``disturbances``; the base keeps their latest finite values in
:attr:`measured_disturbances` (the model's nominal values until the first arrives) and
:meth:`disturbance_vector` gives the whole model disturbance vector with them in place,
for a subclass's estimator (feed them as known inputs) and prediction (feedforward). A
non-finite value, or one outside the disturbance's limits widened by
``MEASUREMENT_MARGIN`` x its scale (a sensor fault), keeps the last good one, with a WARN
on the step's result.

Modes are folded into the settings the problem sees (:meth:`effective_settings`): a CV out
of the objective gets weight 0 and no soft limits; an MV out of service gets
``mv_lower = mv_upper =`` its held value. The settings the caller gave are kept in
``given_settings``; ``settings`` is what is in force.
"""

from __future__ import annotations

import dataclasses
import time
from contextlib import contextmanager

import numpy as np

from chem_apc.control.config import STRUCTURAL_SETTINGS, MPCSettings
from chem_apc.control.interface import VariableModes, held_values, vector
from chem_apc.control.result import DiagnosticLevel, MPCResult, StepTiming
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, implausible, plausible_bounds


class PredictiveController:
    """Base of the MPCs; see the module docstring. Subclasses call ``super().__init__``
    first and ``_apply_settings`` is not called by it."""

    def __init__(self, model: ProcessModel, settings: MPCSettings) -> None:
        self.model = model
        self.given_settings = settings
        self.settings = settings
        self.modes = VariableModes()
        self._held: dict[str, float] = {}
        self._timing = StepTiming()
        self._init_sample: np.ndarray | None = None
        self._initialized = False
        self._no_mv_targets = np.full(model.nu, np.nan)
        self._no_mv_targets.flags.writeable = False
        """``mv_targets`` of a step that gave none (one read-only array: a subclass may
        test ``mv_targets is self._no_mv_targets`` to skip the work)."""
        self._dm_index = np.array(
            [model.index("disturbances", n) for n in settings.measured_disturbances], int
        )
        self._dm = model.nominal_disturbance()[self._dm_index]
        self._dm_range = plausible_bounds(
            [model.disturbances[i] for i in self._dm_index], MEASUREMENT_MARGIN
        )
        self._dm_bad: list[str] = []
        self._cv_variables = [model.outputs[i] for i in settings.cv_index]
        self._sp_range = plausible_bounds(self._cv_variables, MEASUREMENT_MARGIN)

    @property
    def cv_names(self) -> tuple[str, ...]:
        return tuple(self.settings.cv_names)

    # ------------------------------------------------------------------ measured disturbances
    @property
    def measured_disturbances(self) -> np.ndarray:
        """Latest values of ``settings.measured_disturbances``, in that order [model units]."""
        return self._dm.copy()

    @property
    def measured_disturbance_index(self) -> np.ndarray:
        """Positions of the measured disturbances in the model's disturbance vector."""
        return self._dm_index.copy()

    def disturbance_vector(self) -> np.ndarray:
        """The model's disturbance vector: nominal values, the measured ones in place."""
        d = self.model.nominal_disturbance()
        d[self._dm_index] = self._dm
        return d

    def _take_disturbances(self, disturbances) -> None:
        """Keep the finite entries of ``disturbances`` (None: no news); note the others."""
        self._dm_bad = []
        if disturbances is None or not self._dm_index.size:
            return
        dm = vector(disturbances, self._dm_index.size, "disturbances")
        lo, hi = self._dm_range
        ok = np.isfinite(dm) & (dm >= lo) & (dm <= hi)
        self._dm[ok] = dm[ok]
        self._dm_bad = [n for n, good in zip(self.settings.measured_disturbances, ok) if not good]

    # ------------------------------------------------------------------ settings, modes
    def update_settings(self, settings: MPCSettings) -> None:
        """Apply tunable changes in place (no rebuild); the current modes stay in force.

        Raises:
            ConfigError: if a structural setting differs; build a new controller for that.
        """
        changed = [
            k
            for k in (*STRUCTURAL_SETTINGS, "cv_index")
            if not np.array_equal(
                np.asarray(getattr(settings, k)), np.asarray(getattr(self.given_settings, k))
            )
        ]
        if changed:
            raise ConfigError(
                f"settings {changed} are structural; build a new {type(self).__name__} "
                "to change them"
            )
        self._check_sizes(settings)
        self.given_settings = settings
        self._apply_settings(self.effective_settings(settings))

    def set_modes(self, modes: VariableModes, u_current: np.ndarray) -> None:
        """CVs out of the objective, MVs out of service (held at their value in
        ``u_current`` when taken out); takes effect at the next step.

        Raises:
            ConfigError: for an unknown name, or every MV out of service.
        """
        names = self.model.input_names
        modes.check(self.given_settings.cv_names, names)
        u = vector(u_current, self.model.nu, "u_current")
        self._held = held_values(modes, list(names), u, self._held)
        self.modes = modes
        self._apply_settings(self.effective_settings(self.given_settings))

    @property
    def held(self) -> dict[str, float]:
        """Hold value of each MV out of service [input units]."""
        return dict(self._held)

    def effective_settings(self, s: MPCSettings) -> MPCSettings:
        """``s`` with the current modes folded in (see the module docstring)."""
        if not (self.modes.cv_out or self.modes.mv_out):
            return s
        cv_on = self.modes.cv_active(s.cv_names)
        lo, hi = np.array(s.mv_lower, float), np.array(s.mv_upper, float)
        for name, value in self._held.items():
            i = self.model.input_names.index(name)
            lo[i] = hi[i] = float(np.clip(value, s.mv_lower[i], s.mv_upper[i]))
        return dataclasses.replace(
            s,
            cv_weights=np.where(cv_on, s.cv_weights, 0.0),
            cv_lower=np.where(cv_on, s.cv_lower, -np.inf),
            cv_upper=np.where(cv_on, s.cv_upper, np.inf),
            mv_lower=lo,
            mv_upper=hi,
        )

    def _check_sizes(self, s: MPCSettings) -> None:
        nu, ncv = self.model.nu, len(s.cv_index)
        for key, n in {
            **{k: nu for k in ("mv_lower", "mv_upper", "mv_rate_limits", "move_weights")},
            "mv_weights": nu,
            **{k: ncv for k in ("cv_weights", "setpoints", "cv_lower", "cv_upper")},
        }.items():
            size = np.asarray(getattr(s, key)).size
            if size != n:
                raise ConfigError(
                    f"'{key}' has {size} values, the model needs {n}; resolve the settings "
                    f"against model '{self.model.name}'"
                )

    # ------------------------------------------------------------------ the contract
    def initialize(
        self, y: np.ndarray, u: np.ndarray, *, disturbances: np.ndarray | None = None
    ) -> None:
        """Bumpless start from measured outputs ``y`` (every model output) and MVs ``u``
        (and the measured disturbances, ``settings.measured_disturbances`` order).

        The estimate takes the sample ``y``; a following :meth:`step` with the same
        sample does not feed it again, one with a new sample advances one interval.

        Raises:
            ConfigError: for a wrong length or non-finite values.
        """
        y = vector(y, self.model.ny, "y")
        u = vector(u, self.model.nu, "u")
        if not (np.isfinite(y).all() and np.isfinite(u).all()):
            raise ConfigError("initialize() needs finite outputs and inputs")
        if disturbances is not None:
            self._take_disturbances(disturbances)
        self._initialize(y, u)
        self._init_sample = y.copy()
        self._initialized = True

    def step(
        self,
        y: np.ndarray,
        setpoints: np.ndarray,
        u_prev: np.ndarray,
        setpoint_trajectory: np.ndarray | None = None,
        *,
        mv_targets: np.ndarray | None = None,
        disturbances: np.ndarray | None = None,
    ) -> MPCResult:
        """One control step (the contract of :mod:`chem_apc.control.interface`).

        Args:
            y: measured outputs, every model output in ``model.outputs`` order.
            setpoints: one per CV (``settings.cv_names``) [output units].
            u_prev: the MVs applied over the last interval [input units].
            setpoint_trajectory: ``Np x ncv``; row ``k`` is the setpoint for prediction
                step ``k + 1``. Used only when ``settings.setpoint_preview`` is True.
            mv_targets: one per MV [input units], NaN where there is none: the
                steady-state target is, among equally good ones, the one closest to them
                (else to the nominal input), and the ``mv_weights`` pull towards it.
            disturbances: this sample's measured disturbances, one per
                ``settings.measured_disturbances`` [disturbance units]; None: no new
                values (the last ones are used), NaN: that one is stale (WARN).

        Raises:
            ConfigError: for arrays of the wrong length (a wiring error).
        """
        start = time.perf_counter()
        self._timing = StepTiming()
        m = self.model
        y = vector(y, m.ny, "y")
        sp = vector(setpoints, len(self.settings.cv_index), "setpoints")
        u_prev = vector(u_prev, m.nu, "u_prev")
        mvt = self._no_mv_targets if mv_targets is None else vector(mv_targets, m.nu, "mv_targets")
        self._take_disturbances(disturbances)
        result = self._checked_step(y, sp, u_prev, setpoint_trajectory, mvt)
        if self._dm_bad:
            result.level = max(result.level, DiagnosticLevel.WARN)
            note = (
                f"non-finite or implausible measured disturbance {self._dm_bad}; "
                "last good value used"
            )
            result.message = f"{result.message}; {note}" if result.message else note
        result.timing = self._timing
        result.timing.step = time.perf_counter() - start
        return result

    def _checked_step(self, y, sp, u_prev, trajectory, mvt) -> MPCResult:
        if not np.isfinite(u_prev).all():
            return self._not_solved(self._u_last, "non-finite u_prev; holding the last move")
        sample, self._init_sample = self._init_sample, None
        finite_y = bool(np.isfinite(y).all())
        if not self._initialized and finite_y:
            self.initialize(y, u_prev)
            sample, self._init_sample = y, None
        if self._initialized:
            fresh = sample is None or not np.array_equal(sample, y)
            t0 = time.perf_counter()  # (inline: a context manager costs microseconds)
            self._estimate(y, u_prev, fresh, finite_y)
            self._timing.estimator += time.perf_counter() - t0
        if not finite_y:
            bad = [n for n, v in zip(self.model.output_names, y) if not np.isfinite(v)]
            return self._not_solved(u_prev, f"non-finite measurement of {bad}; holding u_prev")
        lo, hi = self._sp_range  # (finite: NaN and inf fail these comparisons too)
        if not ((sp >= lo).all() and (sp <= hi).all()):
            problems = "; ".join(implausible(sp, self._cv_variables, MEASUREMENT_MARGIN))
            return self._not_solved(u_prev, f"setpoint refused: {problems}; holding u_prev")
        return self._solve_step(sp, u_prev, trajectory, mvt)

    @contextmanager
    def _timed(self, part: str):
        """Add the wall time of the ``with`` block to ``self._timing.<part>``."""
        t0 = time.perf_counter()
        try:
            yield
        finally:
            setattr(self._timing, part, getattr(self._timing, part) + time.perf_counter() - t0)

    # ------------------------------------------------------------------ for subclasses
    _u_last: np.ndarray

    def _apply_settings(self, settings: MPCSettings) -> None:
        raise NotImplementedError

    def _initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        raise NotImplementedError

    def _estimate(self, y: np.ndarray, u_prev: np.ndarray, fresh: bool, finite: bool) -> None:
        """Feed the estimator sample ``y`` (``fresh`` False: it already has it; ``finite``
        False: an entry of ``y`` is NaN or infinite)."""
        raise NotImplementedError

    def _solve_step(self, sp, u_prev, trajectory, mv_targets) -> MPCResult:
        raise NotImplementedError

    def _not_solved(self, u_hold: np.ndarray, message: str) -> MPCResult:
        raise NotImplementedError
