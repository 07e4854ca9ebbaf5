"""PID loops of the regulatory layer: anti-windup and bumpless transfer.

Discrete PID in velocity-free positional form, sample time ``dt`` [s or the loop's time
unit], derivative on the measurement (no kick on a setpoint step), filtered with time
constant ``derivative_filter`` [same time unit], and setpoint weight ``b`` on the
proportional term::

    e     = sp - y
    P     = Kp (b sp - y)
    I    += Kp dt / Ti e + dt / Tt (u - v)           (back-calculation anti-windup)
    D     = filtered - Kp Td dy/dt
    v     = P + I + D + bias,  u = clip(v, u_min, u_max), rate-limited

* **Anti-windup** by back-calculation (Astrom and Hagglund): while the output saturates
  the integral is pulled back at rate ``1/Tt`` towards the value that makes ``v = u``, so
  the loop leaves saturation as soon as the error changes sign. ``Tt`` defaults to
  ``sqrt(Ti Td)`` (``Ti`` without derivative action), and is never taken below ``dt``.
* **Bumpless transfer**: in ``manual`` the loop follows the operator's (or the upper
  layer's) output and keeps its integral at the value that reproduces that output, so
  switching to ``auto`` starts from the current output without a jump; a tuning change
  resets the integral to the value that reproduces the current output with the new gains
  (no jump, and no wound-up integrator carried over from the old gains).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

from chem_apc.errors import ConfigError


@dataclass(frozen=True)
class PIDTuning:
    """Gains and limits of one loop.

    Attributes:
        kp: proportional gain [output unit / measurement unit] (sign: reverse acting < 0).
        ti: integral time [time unit] (``inf``: no integral action).
        td: derivative time [time unit].
        b: setpoint weight of the proportional term [-].
        derivative_filter: time constant of the derivative filter [time unit]
            (default ``td / 10``).
        tt: anti-windup tracking time [time unit] (default ``sqrt(ti td)``, or ``ti``).
        u_min, u_max: output limits [output unit].
        rate_limit: largest output change per time unit (``inf``: none).
        bias: output at zero error with no integral [output unit].
    """

    kp: float
    ti: float = math.inf
    td: float = 0.0
    b: float = 1.0
    derivative_filter: float | None = None
    tt: float | None = None
    u_min: float = -math.inf
    u_max: float = math.inf
    rate_limit: float = math.inf
    bias: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "b", "bias"):
            if not math.isfinite(getattr(self, name)):
                raise ConfigError(f"PID {name} must be finite")
        if not self.ti > 0 or self.td < 0 or not self.rate_limit > 0:
            raise ConfigError("PID needs ti > 0 (inf: no integral), td >= 0, rate_limit > 0")
        if not self.u_min < self.u_max:
            raise ConfigError(f"PID needs u_min < u_max, got {self.u_min}, {self.u_max}")
        for name in ("derivative_filter", "tt"):
            value = getattr(self, name)
            if value is not None and not value > 0:
                raise ConfigError(f"PID {name} must be > 0 when given")

    @property
    def tracking_time(self) -> float:
        if self.tt is not None:
            return self.tt
        if math.isfinite(self.ti) and self.td > 0:
            return math.sqrt(self.ti * self.td)
        return self.ti if math.isfinite(self.ti) else 1.0

    @property
    def filter_time(self) -> float:
        return self.derivative_filter if self.derivative_filter is not None else self.td / 10.0


@dataclass
class PIDOutput:
    """One step of a loop: output, its parts, and whether a limit held it."""

    u: float
    p: float
    i: float
    d: float
    saturated: bool
    mode: str


class PID:
    """One PID loop with sample time ``dt`` (same time unit as the tuning)."""

    def __init__(self, tuning: PIDTuning, dt: float, u0: float | None = None) -> None:
        if not dt > 0:
            raise ConfigError(f"PID sample time must be > 0, got {dt}")
        self.tuning = tuning
        self.dt = float(dt)
        self.mode = "auto"
        self.u = float(tuning.bias if u0 is None else u0)
        self.integral = self.u - tuning.bias
        self._y_last: float | None = None
        self._d = 0.0
        self._sp_last = 0.0

    def set_manual(self, u: float | None = None) -> None:
        """Manual: the output is set from outside (``track``); no bump on return to auto."""
        self.mode = "manual"
        if u is not None:
            self.u = self._clip(float(u))

    def set_auto(self) -> None:
        """Automatic, continuing from the current output (bumpless)."""
        self.mode = "auto"

    def retune(self, tuning: PIDTuning) -> None:
        """New gains without an output jump, and with a clean integrator.

        The output the old gains would give now (``P + I + D + bias`` at the last
        setpoint and measurement), clipped to the new limits, is what the new gains give
        too: the integral is reset to that value. Whatever the old gains did to the
        integrator (a huge gain winding it far beyond the limits), a restored gain
        restores the loop at once.
        """
        old = self.tuning
        y_last = self._y_last or 0.0
        old_p = old.kp * (old.b * self._sp_last - y_last)
        old_d = self._d if old.td > 0.0 else 0.0
        v_old = old_p + self.integral + old_d + old.bias
        if tuning.td == 0.0 or not math.isfinite(self._d):
            self._d = 0.0  # the derivative filter decays within a few td / 10 otherwise
        self.tuning = tuning
        self.u = self._clip(self.u)
        new_p = tuning.kp * (tuning.b * self._sp_last - y_last)
        new_d = self._d if tuning.td > 0.0 else 0.0
        target = self._clip(v_old) if math.isfinite(v_old) else self.u
        self.integral = target - new_p - new_d - tuning.bias

    def with_limits(self, u_min: float, u_max: float) -> None:
        """Change the output limits (the integral keeps the current output within them)."""
        self.tuning = replace(self.tuning, u_min=u_min, u_max=u_max)
        self.u = self._clip(self.u)

    def _clip(self, v: float) -> float:
        return min(max(v, self.tuning.u_min), self.tuning.u_max)

    def step(self, setpoint: float, y: float, u_manual: float | None = None) -> PIDOutput:
        """One sample: the new output for measurement ``y`` and ``setpoint``.

        In manual mode ``u_manual`` (default: the last output) is passed through and the
        integral tracks it. A non-finite ``y`` or setpoint holds the output.
        """
        t = self.tuning
        if not (math.isfinite(y) and math.isfinite(setpoint)):
            return PIDOutput(self.u, 0.0, self.integral, self._d, False, "hold")
        d_part = self._derivative(y)
        p_part = t.kp * (t.b * setpoint - y)
        self._sp_last = setpoint
        if self.mode == "manual":
            self.u = self._clip(self.u if u_manual is None else float(u_manual))
            self.integral = self.u - p_part - d_part - t.bias
            return PIDOutput(self.u, p_part, self.integral, d_part, False, "manual")
        error = setpoint - y
        v = p_part + self.integral + d_part + t.bias
        u = self._limit(v)
        if math.isfinite(t.ti):
            self.integral += t.kp * self.dt / t.ti * error
        # back-calculation; a tracking time below dt would overshoot: at most dt
        self.integral += self.dt / max(t.tracking_time, self.dt) * (u - v)
        self.u = u
        return PIDOutput(u, p_part, self.integral, d_part, u != v, "auto")

    def _limit(self, v: float) -> float:
        t = self.tuning
        step = t.rate_limit * self.dt
        u = min(max(v, self.u - step), self.u + step)
        return self._clip(u)

    def _derivative(self, y: float) -> float:
        t = self.tuning
        if t.td == 0.0 or self._y_last is None:
            self._y_last = y
            return 0.0
        tf = t.filter_time
        alpha = tf / (tf + self.dt)
        raw = -t.kp * t.td * (y - self._y_last) / self.dt
        self._d = alpha * self._d + (1 - alpha) * raw
        self._y_last = y
        return self._d
