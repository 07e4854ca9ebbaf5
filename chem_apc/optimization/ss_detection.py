"""Steady-state detection on a plant's measurements, sample by sample.

Two tests, both must pass for a variable to count as steady (each can be switched off):

1. **Ratio of variances** (Cao and Rhinehart, 1995). With exponential filters

       xf_k   = l1 x_k + (1 - l1) xf_{k-1}
       v2_k   = l2 (x_k - xf_{k-1})^2 + (1 - l2) v2_{k-1}
       d2_k   = l3 (x_k - x_{k-1})^2  + (1 - l3) d2_{k-1}
       R_k    = (2 - l1) (v2_k + floor) / (d2_k + floor)

   ``R`` is about 1 when the signal is noise around a constant and grows in a transient
   (a ramp or a step inflates the filtered deviation ``v2`` much more than the
   successive-difference variance ``d2``). A variable turns steady when ``R < r_steady``
   and transient again when ``R > r_transient`` (hysteresis). ``floor`` [unit^2] stands
   for the sensor's noise variance, so a noise-free constant signal is steady.
2. **Windowed slope** (for slow drift, which the ratio test cannot see under noise): the
   least-squares slope over the last ``window`` samples; a variable fails when the slope
   is statistically significant (``|t| > t_critical``) *and* the change it implies over
   the window exceeds ``max_drift`` [unit], so a negligible but significant drift does
   not block the RTO.

The plant is at steady state when every variable passes for ``hold_samples`` samples in a
row, after at least ``window`` samples.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from chem_apc.errors import ConfigError


@dataclass(frozen=True)
class SteadyStateSettings:
    """Thresholds of :class:`SteadyStateDetector` (see the module docstring)."""

    lambda1: float = 0.2
    lambda2: float = 0.1
    lambda3: float = 0.1
    r_steady: float = 2.0
    r_transient: float = 2.5
    window: int = 30
    t_critical: float = 4.0
    use_ratio: bool = True
    use_slope: bool = True
    hold_samples: int = 5

    def __post_init__(self) -> None:
        for name in ("lambda1", "lambda2", "lambda3"):
            value = getattr(self, name)
            if not 0.0 < value <= 1.0:
                raise ConfigError(f"steady-state detection: {name} must be in (0, 1], got {value}")
        if not 1.0 < self.r_steady <= self.r_transient:
            raise ConfigError(
                "steady-state detection: need 1 < r_steady <= r_transient, got "
                f"{self.r_steady}, {self.r_transient}"
            )
        if self.window < 3 or self.hold_samples < 1 or self.t_critical <= 0:
            raise ConfigError(
                "steady-state detection: need window >= 3, hold_samples >= 1, t_critical > 0"
            )
        if not (self.use_ratio or self.use_slope):
            raise ConfigError("steady-state detection: enable use_ratio, use_slope or both")


@dataclass
class SteadyStateStatus:
    """Result of one sample: overall verdict and the per-variable statistics."""

    steady: bool
    ratio: np.ndarray
    slope_t: np.ndarray
    drift: np.ndarray
    samples: int
    reason: str


class SteadyStateDetector:
    """Per-variable ratio-of-variances and slope tests over a stream of samples.

    Args:
        noise_floor: per variable, the sensor noise variance [unit^2] (``floor``).
        max_drift: per variable, the largest change over the window still called steady
            [unit].
        settings: thresholds.
    """

    def __init__(self, noise_floor, max_drift, settings: SteadyStateSettings | None = None):
        self.floor = np.asarray(noise_floor, float).ravel()
        self.max_drift = np.asarray(max_drift, float).ravel()
        if self.floor.size != self.max_drift.size or self.floor.size == 0:
            raise ConfigError("noise_floor and max_drift need one value per variable")
        if np.any(self.floor <= 0) or np.any(self.max_drift <= 0):
            raise ConfigError("noise_floor and max_drift must be > 0 for every variable")
        self.settings = settings or SteadyStateSettings()
        self.reset()

    @property
    def n(self) -> int:
        return int(self.floor.size)

    def reset(self) -> None:
        """Forget the history (after a setpoint change, for example)."""
        self._xf: np.ndarray | None = None
        self._last: np.ndarray | None = None
        self._v2 = np.zeros(self.n)
        self._d2 = np.zeros(self.n)
        self._steady_var = np.zeros(self.n, bool)
        self._buffer: deque[np.ndarray] = deque(maxlen=self.settings.window)
        self._run = 0
        self.samples = 0

    def update(self, sample) -> SteadyStateStatus:
        """Add one sample (one value per variable); return the verdict after it.

        A non-finite sample is refused (``steady`` False, history kept).
        """
        x = np.asarray(sample, float).ravel()
        if x.size != self.n:
            raise ConfigError(f"steady-state detection: expected {self.n} values, got {x.size}")
        if not np.all(np.isfinite(x)):
            self._run = 0
            return self._status(False, "non-finite sample ignored")
        self._filter(x)
        self._buffer.append(x)
        self.samples += 1
        ratio_ok = self._ratio_ok()
        slope_ok = self._slope_ok()
        passing = ratio_ok & slope_ok
        self._run = self._run + 1 if np.all(passing) else 0
        enough = self.samples >= self.settings.window
        steady = bool(enough and self._run >= self.settings.hold_samples)
        return self._status(steady, self._reason(enough, ratio_ok, slope_ok))

    # ------------------------------------------------------------------ tests
    def _filter(self, x: np.ndarray) -> None:
        s = self.settings
        if self._xf is None:
            self._xf, self._last = x.copy(), x.copy()
            return
        self._v2 = s.lambda2 * (x - self._xf) ** 2 + (1 - s.lambda2) * self._v2
        self._d2 = s.lambda3 * (x - self._last) ** 2 + (1 - s.lambda3) * self._d2
        self._xf = s.lambda1 * x + (1 - s.lambda1) * self._xf
        self._last = x.copy()

    @property
    def ratio(self) -> np.ndarray:
        """The Cao-Rhinehart R statistic per variable (about 1 at steady state)."""
        return (2 - self.settings.lambda1) * (self._v2 + self.floor) / (self._d2 + self.floor)

    def _ratio_ok(self) -> np.ndarray:
        if not self.settings.use_ratio:
            return np.ones(self.n, bool)
        r = self.ratio
        self._steady_var = np.where(
            self._steady_var, r <= self.settings.r_transient, r < self.settings.r_steady
        )
        return self._steady_var.copy()

    def slope_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """(t statistic of the window's slope, change over the window [unit]) per variable."""
        if len(self._buffer) < 3:
            return np.zeros(self.n), np.zeros(self.n)
        y = np.array(self._buffer)
        t = np.arange(len(y), dtype=float)
        t -= t.mean()
        sxx = float(t @ t)
        slope = t @ (y - y.mean(axis=0)) / sxx
        resid = y - y.mean(axis=0) - np.outer(t, slope)
        dof = max(len(y) - 2, 1)
        sigma2 = np.maximum((resid**2).sum(axis=0) / dof, self.floor)
        t_stat = slope / np.sqrt(sigma2 / sxx)
        return t_stat, slope * (len(y) - 1)

    def _slope_ok(self) -> np.ndarray:
        if not self.settings.use_slope:
            return np.ones(self.n, bool)
        t_stat, drift = self.slope_statistics()
        return ~((np.abs(t_stat) > self.settings.t_critical) & (np.abs(drift) > self.max_drift))

    def _reason(self, enough: bool, ratio_ok: np.ndarray, slope_ok: np.ndarray) -> str:
        if not enough:
            return f"collecting samples ({self.samples}/{self.settings.window})"
        parts = []
        if not np.all(ratio_ok):
            parts.append(f"ratio test fails for variables {np.flatnonzero(~ratio_ok).tolist()}")
        if not np.all(slope_ok):
            parts.append(f"drift in variables {np.flatnonzero(~slope_ok).tolist()}")
        if parts:
            return "; ".join(parts)
        if self._run < self.settings.hold_samples:
            return f"passing for {self._run}/{self.settings.hold_samples} samples"
        return "steady"

    def _status(self, steady: bool, reason: str) -> SteadyStateStatus:
        t_stat, drift = self.slope_statistics()
        ratio = self.ratio if self._xf is not None else np.full(self.n, math.nan)
        return SteadyStateStatus(steady, ratio, t_stat, drift, self.samples, reason)
