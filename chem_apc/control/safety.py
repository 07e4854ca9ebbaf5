"""The safety filter every controller's move passes before it is published.

One filter, public, for every controller (linear MPC, nonlinear MPC, a learned policy, a
user's own): a controller proposes a move, the filter makes it safe to apply::

    1. bad input: a move that is not ``nu`` finite values is replaced by the last move
       (the whole move is held);
    2. MVs out of service: held at the value they were taken out of service with;
    3. rate limits: ``|u - u_prev| <= rate`` per MV;
    4. MV limits: ``lower <= u <= upper`` per MV (the operating limits, ``mv_lower`` /
       ``mv_upper``);
    5. physical limits: the MV's physical range (the model's bounds), always.

So **a move outside the physical range is never returned, and neither is a move outside
the MV limits when the last move was inside them**; the rate limit always holds for a
last move inside the physical range. The one case where a returned move lies outside
the MV limits is an MV that already is (the limits were just tightened around it, or an
operator moved it by hand): it then returns towards the limits at its rate limit, never
away from them, as the MPCs plan it (a limit change never slams a valve); the report
counts it as ``returning``.

Every change is counted per step (:class:`SafetyReport`) and in total
(:attr:`SafetyFilter.totals`), so a node can put both into ``/diagnostics``.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np

from chem_apc.errors import ConfigError

CHANGE_TOL = 1e-9
"""A change smaller than this fraction of an MV's range (or of 1 for an infinite range)
is not counted as an intervention (rounding)."""


@dataclass
class SafetyReport:
    """What the filter changed in one move.

    Attributes:
        bounds: MVs moved onto a bound.
        rate: MVs moved onto their rate limit.
        held: MVs held because they are out of service.
        bad_input: the whole move was refused (not finite or wrong size) and held.
        returning: MVs outside the MV limits, moving back towards them at the rate limit.
        changed: positions of the MVs whose published value differs from the proposal
            (every MV when ``bad_input``); an MV both rate-limited and clipped is one.
        messages: one line per intervention, naming the MV.
    """

    bounds: int = 0
    rate: int = 0
    held: int = 0
    bad_input: bool = False
    returning: int = 0
    changed: tuple[int, ...] = ()
    messages: list[str] = field(default_factory=list)

    @property
    def interventions(self) -> int:
        """MVs changed by the filter this step, each counted once (an MV held, rate-limited
        and clipped is one; every MV when the whole move was refused as ``bad_input``)."""
        return len(self.changed)


class SafetyFilter:
    """MV bounds, rate limits, out-of-service holds and a hold on bad input.

    Args:
        lower, upper: MV limits [input units]; ``lower <= upper``.
        rate: largest move per control interval [input units per interval], > 0
            (``inf`` for none).
        names: the MV names, for the messages.
        physical_lower, physical_upper: the MVs' physical range (default: unbounded); the
            MV limits must lie inside it.

    Raises:
        ConfigError: for limits of the wrong size, crossed, or a rate that is not > 0.
    """

    def __init__(
        self,
        lower: Sequence[float],
        upper: Sequence[float],
        rate: Sequence[float],
        names: Sequence[str] = (),
        physical_lower: Sequence[float] | None = None,
        physical_upper: Sequence[float] | None = None,
    ) -> None:
        self.names = tuple(names)
        n = np.asarray(lower, float).size
        self.physical_lower = (
            np.full(n, -np.inf)
            if physical_lower is None
            else np.asarray(physical_lower, float).ravel()
        )
        self.physical_upper = (
            np.full(n, np.inf)
            if physical_upper is None
            else np.asarray(physical_upper, float).ravel()
        )
        self.update_limits(lower, upper, rate)
        self.totals = {"bounds": 0, "rate": 0, "held": 0, "bad_input": 0, "returning": 0}

    @property
    def nu(self) -> int:
        return self.lower.size

    def update_limits(
        self, lower: Sequence[float], upper: Sequence[float], rate: Sequence[float]
    ) -> None:
        """New limits (for example after ``ros2 param set mv_upper``), checked."""
        lo, hi, r = (np.asarray(v, float).ravel() for v in (lower, upper, rate))
        if not (lo.size == hi.size == r.size) or (self.names and lo.size != len(self.names)):
            raise ConfigError(
                f"safety filter: lower, upper and rate need one value per MV "
                f"{list(self.names)}; got {lo.size}, {hi.size}, {r.size}"
            )
        if np.any(np.isnan(lo)) or np.any(np.isnan(hi)) or np.any(lo > hi):
            raise ConfigError(f"safety filter: MV limits must be lower <= upper; got {lo}, {hi}")
        if (
            lo.size != self.physical_lower.size
            or np.any(lo < self.physical_lower)
            or np.any(hi > self.physical_upper)
        ):
            raise ConfigError(
                f"safety filter: MV limits [{lo}, {hi}] must lie within the physical range "
                f"[{self.physical_lower}, {self.physical_upper}]"
            )
        if not np.all(r > 0):
            raise ConfigError(f"safety filter: rate limits must be > 0; got {r}")
        self.lower, self.upper, self.rate = lo, hi, r
        span = np.where(np.isfinite(hi - lo), hi - lo, 1.0)
        self._tol = CHANGE_TOL * np.maximum(span, 1.0)

    def safe_hold(self, u_prev: Sequence[float]) -> np.ndarray:
        """``u_prev`` inside the physical range; non-finite entries at the middle of the MV
        limits (or the finite limit, or 0)."""
        u = np.asarray(u_prev, float).ravel()
        if u.size != self.nu:
            u = np.full(self.nu, np.nan)
        lo, hi = self.lower, self.upper
        one_sided = np.where(np.isfinite(lo), lo, np.where(np.isfinite(hi), hi, 0.0))
        mid = np.where(np.isfinite(lo) & np.isfinite(hi), 0.5 * (lo + hi), one_sided)
        return np.clip(np.where(np.isfinite(u), u, mid), self.physical_lower, self.physical_upper)

    def _name(self, i: int) -> str:
        return self.names[i] if self.names else f"MV {i}"

    def apply(
        self,
        u: Sequence[float],
        u_prev: Sequence[float],
        held: Mapping[int, float] | None = None,
    ) -> tuple[np.ndarray, SafetyReport]:
        """The safe move for proposal ``u`` after the applied move ``u_prev``.

        Args:
            u: the controller's proposed move [input units].
            u_prev: the move in force over the last interval (the MV readback).
            held: position -> value of the MVs out of service.

        Returns:
            the move to publish (always finite and inside the physical range; inside the
            MV limits unless returning to them at the rate limit) and the report.
        """
        report = SafetyReport()
        last = self.safe_hold(u_prev)
        proposed = np.asarray(u, float).ravel()
        changed: set[int] = set()
        if proposed.size != self.nu or not np.all(np.isfinite(proposed)):
            changed.update(range(self.nu))
            report.bad_input = True
            report.messages.append(
                f"move {proposed.tolist()} is not {self.nu} finite values; holding the last move"
            )
            out = last.copy()
        else:
            out = proposed.copy()
        for i, value in (held or {}).items():
            if abs(out[i] - value) > self._tol[i]:
                report.held += 1
                changed.add(int(i))
                report.messages.append(f"{self._name(i)} is out of service: held at {value:g}")
            out[i] = value
        limited = np.clip(out, last - self.rate, last + self.rate)
        for i in np.flatnonzero(np.abs(limited - out) > self._tol):
            report.rate += 1
            changed.add(int(i))
            report.messages.append(
                f"{self._name(i)}: move {out[i] - last[i]:+.6g} limited to rate {self.rate[i]:g}"
            )
        # outside the limits already: the limit nearest is widened to what the rate allows
        lo = np.minimum(self.lower, last + self.rate)
        hi = np.maximum(self.upper, last - self.rate)
        bounded = np.clip(np.clip(limited, lo, hi), self.physical_lower, self.physical_upper)
        for i in np.flatnonzero(np.abs(bounded - limited) > self._tol):
            report.bounds += 1
            changed.add(int(i))
            report.messages.append(
                f"{self._name(i)}: {limited[i]:.6g} clipped to [{lo[i]:.6g}, {hi[i]:.6g}]"
            )
        outside = (bounded < self.lower - self._tol) | (bounded > self.upper + self._tol)
        report.returning = int(np.count_nonzero(outside))
        report.changed = tuple(sorted(changed))
        for i in np.flatnonzero(outside):
            report.messages.append(
                f"{self._name(i)} at {bounded[i]:.6g} is outside its limits "
                f"[{self.lower[i]:g}, {self.upper[i]:g}]: returning at its rate limit"
            )
        self._count(report)
        return bounded, report

    def _count(self, report: SafetyReport) -> None:
        for key in ("bounds", "rate", "held", "returning"):
            self.totals[key] += getattr(report, key)
        self.totals["bad_input"] += int(report.bad_input)
