"""Wall-clock marks of each lockstep step, for ``benchmarks/bench_step_breakdown.py``.

With ``CHEM_APC_STEP_TRACE=<folder>`` in its environment a node keeps one
``(CLOCK_MONOTONIC ns, event)`` pair per mark and writes them, one ``"<ns> <event>"`` line
each, to ``<folder>/<role>.<pid>.trace`` when it ends. CLOCK_MONOTONIC is one clock for every
process of a host, so the plant's and the controller's marks compare. Without the variable
:meth:`StepTrace.mark` is a single attribute test: the nodes keep the calls in production.
"""

from __future__ import annotations

import atexit
import os
import time
from pathlib import Path

TRACE_VARIABLE = "CHEM_APC_STEP_TRACE"


class StepTrace:
    """The marks of one node (see the module docstring)."""

    def __init__(self, role: str, folder: str | None = None) -> None:
        folder = os.environ.get(TRACE_VARIABLE, "") if folder is None else folder
        self.enabled = bool(folder)
        self._marks: list[tuple[int, str]] = []
        if self.enabled:
            self._path = Path(folder) / f"{role}.{os.getpid()}.trace"
            atexit.register(self.write)

    def mark(self, event: str) -> None:
        """Note ``event`` now (no-op unless tracing)."""
        if self.enabled:
            self._marks.append((time.monotonic_ns(), event))

    def write(self) -> None:
        """Write the marks kept so far (at exit; again later with the ones added since)."""
        if self.enabled and self._marks:
            self._path.parent.mkdir(parents=True, exist_ok=True)
            self._path.write_text("".join(f"{ns} {event}\n" for ns, event in self._marks))


def read_trace(path: Path) -> list[tuple[int, str]]:
    """The ``(ns, event)`` marks of one trace file."""
    out = []
    for line in path.read_text().splitlines():
        ns, _, event = line.partition(" ")
        out.append((int(ns), event))
    return out
