"""Disturbance schedules: steps and ramps of disturbance variables at given times."""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from chem_apc.errors import ConfigError

KINDS = ("step", "ramp")


@dataclass(frozen=True)
class DisturbanceEvent:
    """A change of one disturbance.

    Attributes:
        variable: disturbance name in the model.
        time: when the change starts [model time unit].
        kind: 'step' (jump to ``value``) or 'ramp' (linear to ``value`` over ``duration``).
        value: the new value [variable unit].
        duration: ramp length [model time unit]; ignored for steps.
    """

    variable: str
    time: float
    kind: str
    value: float
    duration: float = 0.0

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise ConfigError(f"disturbance event kind must be one of {KINDS}, got '{self.kind}'")
        for key in ("time", "value", "duration"):
            if not math.isfinite(getattr(self, key)):
                raise ConfigError(f"disturbance event '{key}' must be finite")
        if self.time < 0 or self.duration < 0:
            raise ConfigError("disturbance event 'time' and 'duration' must be >= 0")
        if self.kind == "ramp" and self.duration <= 0:
            raise ConfigError(f"ramp of '{self.variable}' at t={self.time} needs 'duration' > 0")


class DisturbanceSchedule:
    """Disturbance values over time, from base values and a list of events."""

    def __init__(self, events: Iterable[DisturbanceEvent] = ()) -> None:
        self.events: list[DisturbanceEvent] = sorted(events, key=lambda e: e.time)

    @classmethod
    def from_events(cls, events: Sequence[Mapping[str, Any]]) -> DisturbanceSchedule:
        """From dicts with keys variable, time, kind (default 'step'), value, duration."""
        parsed = []
        for i, e in enumerate(events):
            unknown = set(e) - {"variable", "time", "kind", "value", "duration"}
            missing = {"variable", "time", "value"} - set(e)
            if unknown or missing:
                raise ConfigError(
                    f"disturbance event {i}: unknown keys {sorted(unknown)}, "
                    f"missing keys {sorted(missing)}"
                )
            try:
                parsed.append(
                    DisturbanceEvent(
                        str(e["variable"]),
                        float(e["time"]),
                        str(e.get("kind", "step")),
                        float(e["value"]),
                        float(e.get("duration", 0.0)),
                    )
                )
            except (TypeError, ValueError) as exc:
                if isinstance(exc, ConfigError):
                    raise
                raise ConfigError(f"disturbance event {i}: {exc}") from exc
        return cls(parsed)

    @classmethod
    def from_arrays(
        cls,
        variables: Sequence[str],
        times: Sequence[float],
        kinds: Sequence[str],
        values: Sequence[float],
        durations: Sequence[float],
    ) -> DisturbanceSchedule:
        """From parallel arrays (the ROS parameter form); ``kinds``/``durations`` may be empty."""
        n = len(variables)
        kinds = list(kinds) or ["step"] * n
        durations = list(durations) or [0.0] * n
        if not (len(times) == len(values) == len(kinds) == len(durations) == n):
            raise ConfigError(
                "disturbance_schedule: 'variables', 'times', 'values' (and 'kinds', "
                f"'durations' if given) must have the same length; got {n}, {len(times)}, "
                f"{len(values)}, {len(kinds)}, {len(durations)}"
            )
        return cls(
            DisturbanceEvent(v, float(t), k, float(x), float(dur))
            for v, t, k, x, dur in zip(variables, times, kinds, values, durations)
        )

    def check_names(self, names: Sequence[str]) -> None:
        bad = sorted({e.variable for e in self.events} - set(names))
        if bad:
            raise ConfigError(
                f"disturbance schedule names {bad}, which the model does not "
                f"have; its disturbances are {list(names)}"
            )

    def add(self, event: DisturbanceEvent) -> None:
        self.events.append(event)
        self.events.sort(key=lambda e: e.time)

    def value(self, variable: str, t: float, base: float) -> float:
        """The value of ``variable`` at time ``t`` given its initial value ``base``."""
        value = base
        for e in self.events:
            if e.variable != variable or e.time > t + 1e-9:
                continue
            if e.kind == "step" or t >= e.time + e.duration:
                value = e.value
            else:
                value = value + (e.value - value) * (t - e.time) / e.duration
        return value
