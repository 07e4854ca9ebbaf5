"""Per-variable validity from OPC UA quality: status code and source timestamp.

A sample is valid for control when its status code is Good and its source timestamp has
advanced within the last ``stale_after_cycles`` control cycles. Uncertain counts as not
valid (commercial APC drops an Uncertain CV from the objective rather than trust a
last-usable value); Bad always does. A variable that never received a sample is not valid.
No asyncua here: status codes are plain 32-bit integers (OPC UA Part 4, 7.34: the top two
bits are the severity, 00 Good, 01 Uncertain, 10 Bad), so the logic is tested without a
server.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

STATUS_GOOD = 0x00000000
STATUS_UNCERTAIN = 0x40000000
STATUS_BAD = 0x80000000
STATUS_BAD_NO_SAMPLE = 0x80320000
"""BadNoData [OPC UA]: nothing received yet (or the connection is down)."""


def severity(status: int) -> str:
    """``good``, ``uncertain`` or ``bad`` of a 32-bit OPC UA status code."""
    top = (int(status) >> 30) & 0b11
    return {0: "good", 1: "uncertain"}.get(top, "bad")


@dataclass
class Sample:
    """The latest value of one tag.

    Attributes:
        value: in the model's unit (scaled), NaN if the tag carried none.
        status: OPC UA status code (32-bit).
        source_time: source timestamp [s since the UNIX epoch], 0 if none.
        received: when the client received it [s, ``time.monotonic``].
    """

    value: float
    status: int = STATUS_GOOD
    source_time: float = 0.0
    received: float = 0.0


@dataclass
class Validity:
    """Whether one variable may be used, and why not."""

    valid: bool
    reason: str = ""


@dataclass
class QualityTracker:
    """Judges each variable once per control cycle (:meth:`judge`).

    Args:
        stale_after_cycles: a source timestamp that has not advanced for this many
            consecutive cycles makes the variable stale (not valid).
    """

    stale_after_cycles: int = 3
    _last_time: dict[str, float] = field(default_factory=dict)
    _still: dict[str, int] = field(default_factory=dict)

    def judge(self, name: str, sample: Sample | None) -> Validity:
        """This cycle's verdict on ``name``; call exactly once per cycle per variable."""
        if sample is None:
            self._still.pop(name, None)
            return Validity(False, "no sample received")
        previous = self._last_time.get(name)
        if previous is not None and sample.source_time <= previous:
            self._still[name] = self._still.get(name, 0) + 1
        else:
            self._still[name] = 0
        self._last_time[name] = sample.source_time
        grade = severity(sample.status)
        if grade != "good":
            return Validity(False, f"{grade} quality (status 0x{int(sample.status):08X})")
        still = self._still[name]
        if still >= self.stale_after_cycles:
            return Validity(
                False,
                f"stale: source timestamp unchanged for {still} cycles "
                f"(limit {self.stale_after_cycles}, 'stale_after_cycles')",
            )
        return Validity(True)

    def forget(self) -> None:
        """After a reconnect: judge every variable afresh."""
        self._last_time.clear()
        self._still.clear()


@dataclass
class WriteOutcome:
    """One MV write's fate: ``confirmed``, ``refused`` or ``unconfirmed``."""

    name: str
    value: float
    result: str
    detail: str = ""
    latency_s: float = math.nan
