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
2. **Windowed slope with stated power** (for slow drift, which the ratio test cannot see
   under noise). ``max_drift`` [unit] is the largest change over ``window`` samples still
   called steady, a rate ``r = max_drift / (window - 1)`` per sample. With noise sigma
   (estimated from the second differences, robustly, never below the floor's), the
   least-squares slope over ``n`` samples has the standard error
   ``se(n) = sigma sqrt(12 / (n (n^2 - 1)))``; a drift is detected with probability
   ``power`` when its rate is at least ``(t_critical + z_power) se(n)``. Expressed over
   ``window`` samples that is the **minimum detectable drift**
   ``MDD(n) = (t_critical + z_power) se(n) (window - 1)``. The test uses the shortest
   window ``n >= window`` with ``MDD(n) <= max_drift``, so ``max_drift`` means what it says
   whatever the noise; where that needs more than ``max_window`` samples the variable is
   **undetermined** (never steady) and the reason says by how much the noise is too
   large. A variable fails when its slope is significant (``|t| > t_critical``) and its
   rate exceeds ``r``, over its window or over any shorter one of ``window * 2^j``
   samples (a long window reacts late to a recent change; the short ones do not).

The plant is at steady state when every variable passes for ``hold_samples`` samples in a
row, after at least its window of samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from statistics import NormalDist

import numpy as np

from chem_apc.errors import ConfigError


class _History:
    """The last ``capacity`` samples, each row stored twice in a buffer of twice that
    length, so the most recent ``k`` are always one contiguous slice (no copy per sample)."""

    def __init__(self, capacity: int, width: int) -> None:
        self.capacity = capacity
        self._data = np.zeros((2 * capacity, width))
        self._next = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def append(self, row: np.ndarray) -> None:
        self._data[self._next] = row
        self._data[self._next + self.capacity] = row
        self._next = (self._next + 1) % self.capacity
        self._size = min(self._size + 1, self.capacity)

    def last(self, k: int) -> np.ndarray:
        """The most recent ``min(k, len)`` samples, oldest first (a view)."""
        k = min(int(k), self._size)
        end = self._next + self.capacity
        return self._data[end - k : end]


@dataclass(frozen=True)
class SteadyStateSettings:
    """Thresholds of :class:`SteadyStateDetector` (see the module docstring)."""

    lambda1: float = 0.2
    lambda2: float = 0.2
    lambda3: float = 0.2
    r_steady: float = 2.0
    r_transient: float = 2.5
    window: int = 30
    t_critical: float = 4.0
    use_ratio: bool = True
    use_slope: bool = True
    hold_samples: int = 5
    power: float = 0.9
    max_window: int = 2000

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
        if not 0.5 <= self.power < 1.0 or self.max_window < self.window:
            raise ConfigError(
                "steady-state detection: need 0.5 <= power < 1 and max_window >= window, got "
                f"{self.power}, {self.max_window}"
            )
        if not (self.use_ratio or self.use_slope):
            raise ConfigError("steady-state detection: enable use_ratio, use_slope or both")

    @property
    def z_power(self) -> float:
        """The normal quantile of ``power`` (1.28 for 0.9)."""
        return float(NormalDist().inv_cdf(self.power))


@dataclass
class SteadyStateStatus:
    """Result of one sample: overall verdict and the per-variable statistics.

    Attributes:
        steady: every variable passed ``hold_samples`` times in a row, none undetermined.
        ratio, slope_t: the two tests' statistics per variable.
        drift: change over ``window`` samples implied by the slope [unit].
        samples: samples seen.
        reason: one line for humans.
        undetermined: per variable, the noise hides a drift of ``max_drift`` even over
            ``max_window`` samples (never steady).
        min_detectable_drift: per variable, the drift over ``window`` samples detected
            with probability ``power`` over the window in use [unit].
        noise_sigma: per variable, the noise standard deviation used [unit].
        windows: per variable, the slope test's window [samples].
        variable_steady: per variable, passing ``hold_samples`` times in a row.
    """

    steady: bool
    ratio: np.ndarray
    slope_t: np.ndarray
    drift: np.ndarray
    samples: int
    reason: str
    undetermined: np.ndarray | None = None
    min_detectable_drift: np.ndarray | None = None
    noise_sigma: np.ndarray | None = None
    windows: np.ndarray | None = None
    variable_steady: np.ndarray | None = None


class SteadyStateDetector:
    """Per-variable ratio-of-variances and slope tests over a stream of samples.

    Args:
        noise_floor: per variable, the sensor noise variance [unit^2] (``floor``).
        max_drift: per variable, the largest change over ``window`` samples still called
            steady [unit]; the detector lengthens its window until it resolves that drift
            under the noise, or says undetermined.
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
        self._buffer = _History(self.settings.max_window, self.n)
        self._run = 0
        self._runs = np.zeros(self.n, int)
        self.samples = 0
        self.sigma = np.sqrt(self.floor)
        self.windows = np.full(self.n, self.settings.window)
        self.undetermined = np.zeros(self.n, bool)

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
        self._choose_windows()
        ratio_ok = self._ratio_ok()
        slope_ok = self._slope_ok()
        enough = self.samples >= self.windows
        passing = ratio_ok & slope_ok & enough & ~self.undetermined
        self._runs = np.where(passing, self._runs + 1, 0)
        self._run = self._run + 1 if np.all(passing) else 0
        steady = bool(self._run >= self.settings.hold_samples)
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

    # ------------------------------------------------------------------ power
    def _estimate_sigma(self) -> np.ndarray:
        """Noise sigma per variable from the second differences of the last
        ``max_window`` samples (variance 6 sigma^2 for white noise; a drift cancels and
        the median absolute deviation ignores a step), never below the floor's."""
        if len(self._buffer) < 4:
            return np.sqrt(self.floor)
        diff = np.diff(self._buffer.last(len(self._buffer)), n=2, axis=0)
        mad = np.median(np.abs(diff - np.median(diff, axis=0)), axis=0)
        return np.maximum(1.4826 * mad / math.sqrt(6.0), np.sqrt(self.floor))

    def min_detectable_drift(self, sigma, n) -> np.ndarray:
        """Drift over ``window`` samples [unit] detected with probability ``power`` by the
        slope over ``n`` samples under noise ``sigma`` [unit]."""
        s = self.settings
        n = np.asarray(n, float)
        se = np.asarray(sigma, float) * np.sqrt(12.0 / (n * (n**2 - 1.0)))
        return (s.t_critical + s.z_power) * se * (s.window - 1)

    def _choose_windows(self) -> None:
        """The shortest window per variable whose MDD is within ``max_drift``."""
        s = self.settings
        self.sigma = self._estimate_sigma()
        k = (s.t_critical + s.z_power) * self.sigma * (s.window - 1) / self.max_drift
        n = np.maximum(np.ceil(np.cbrt(12.0 * k**2 + 1.0)), s.window)  # n^3 - n >= 12 k^2
        n = np.where(self.min_detectable_drift(self.sigma, n) > self.max_drift, n + 1, n)
        self.undetermined = n > s.max_window if s.use_slope else np.zeros(self.n, bool)
        self.windows = np.minimum(n, s.max_window).astype(int) if s.use_slope else self.windows

    # ------------------------------------------------------------------ slope
    def _fit(self, y_all: np.ndarray, n: int, cols: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(t statistic, change over ``window`` samples) of the least-squares slope of the
        last ``n`` samples of columns ``cols``."""
        y = y_all[-int(n) :, cols]
        t = np.arange(len(y), dtype=float)
        t -= t.mean()
        sxx = float(t @ t)
        slope = t @ (y - y.mean(axis=0)) / sxx
        resid = y - y.mean(axis=0) - np.outer(t, slope)
        dof = max(len(y) - 2, 1)
        sigma2 = np.maximum((resid**2).sum(axis=0) / dof, self.sigma[cols] ** 2)
        return slope / np.sqrt(sigma2 / sxx), slope * (self.settings.window - 1)

    def slope_statistics(self) -> tuple[np.ndarray, np.ndarray]:
        """(t statistic of the slope, change over ``window`` samples [unit]) per variable,
        each over its own window (:attr:`windows`)."""
        t_stat, drift = np.zeros(self.n), np.zeros(self.n)
        if len(self._buffer) < 3:
            return t_stat, drift
        y_all = self._buffer.last(int(np.max(self.windows)))
        for n in np.unique(self.windows):
            cols = np.flatnonzero(self.windows == n)
            t_stat[cols], drift[cols] = self._fit(y_all, int(n), cols)
        return t_stat, drift

    def _drifting(self, t_stat: np.ndarray, drift: np.ndarray, cols=slice(None)) -> np.ndarray:
        big = np.abs(drift) > self.max_drift[cols]
        return (np.abs(t_stat) > self.settings.t_critical) & big

    def _slope_ok(self) -> np.ndarray:
        """Fails a variable whose slope is significant and above the rate over its own
        window, or over any shorter one of ``window * 2^j`` samples: a long window that
        resolves a small drift reacts late to a recent change, the short ones do not."""
        if not self.settings.use_slope:
            return np.ones(self.n, bool)
        t_stat, drift = self.slope_statistics()
        self._slope_cache = (t_stat, drift)
        failing = self._drifting(t_stat, drift)
        y_all = self._buffer.last(int(np.max(self.windows))) if len(self._buffer) >= 3 else None
        length = self.settings.window
        while y_all is not None and length < min(int(np.max(self.windows)), len(y_all)):
            cols = np.flatnonzero(self.windows > length)
            failing[cols] |= self._drifting(*self._fit(y_all, length, cols), cols)
            length *= 2
        return ~failing

    def _reason(self, enough: np.ndarray, ratio_ok: np.ndarray, slope_ok: np.ndarray) -> str:
        parts = []
        if np.any(self.undetermined):
            i = np.flatnonzero(self.undetermined)
            mdd = self.min_detectable_drift(self.sigma[i], self.settings.max_window)
            parts.append(
                f"undetermined for variables {i.tolist()}: under noise sigma "
                f"{np.round(self.sigma[i], 6).tolist()} a drift of max_drift "
                f"{self.max_drift[i].tolist()} is not resolvable even over max_window "
                f"{self.settings.max_window} samples (detectable: {np.round(mdd, 6).tolist()}); "
                "raise max_drift or max_window, or reduce the noise"
            )
        if not np.all(enough):
            i = np.flatnonzero(~enough)
            parts.append(
                f"collecting samples ({self.samples}/{int(np.max(self.windows[i]))}) for "
                f"variables {i.tolist()}"
            )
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
        t_stat, drift = getattr(self, "_slope_cache", None) or self.slope_statistics()
        ratio = self.ratio if self._xf is not None else np.full(self.n, math.nan)
        return SteadyStateStatus(
            steady,
            ratio,
            t_stat,
            drift,
            self.samples,
            reason,
            self.undetermined.copy(),
            self.min_detectable_drift(self.sigma, self.windows),
            self.sigma.copy(),
            self.windows.copy(),
            self._runs >= self.settings.hold_samples,
        )
