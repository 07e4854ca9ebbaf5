"""The verdict of a scenario run: its exit codes and why the run ended (no rclpy here)."""

from __future__ import annotations

import signal
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from chem_apc.ros.runner_processes import StopRequest

EXIT_OK = 0
EXIT_NODE_FAILED = 1
EXIT_CONFIG_ERROR = 2
EXIT_RECORDING_INCOMPLETE = 3
EXIT_TIMEOUT = 4
EXIT_SIGNAL_BASE = 128
EXIT_CODES = {
    EXIT_OK: "the plant finished, every node ended cleanly, the bag holds every message",
    EXIT_NODE_FAILED: "a node failed or exited early (its log in <out>/logs says why)",
    EXIT_CONFIG_ERROR: "the scenario or a command-line option is invalid",
    EXIT_RECORDING_INCOMPLETE: "the recording lost or missed messages (the message says which)",
    EXIT_TIMEOUT: "cut short: the plant did not finish within the wall-clock timeout",
    EXIT_SIGNAL_BASE + signal.SIGINT: "cut short by SIGINT (Ctrl-C)",
    EXIT_SIGNAL_BASE + signal.SIGTERM: "cut short by SIGTERM",
}


@dataclass
class Outcome:
    """Why a run ended, and its exit code."""

    failures: list[str] = field(default_factory=list)
    recording: list[str] = field(default_factory=list)
    cut_short: str | None = None
    code: int = EXIT_OK

    def decide(self, stop: StopRequest, timed_out: bool) -> None:
        if stop.signum is not None:
            self.code = EXIT_SIGNAL_BASE + stop.signum
        elif timed_out:
            self.code = EXIT_TIMEOUT
        elif self.failures:
            self.code = EXIT_NODE_FAILED
        elif self.recording:
            self.code = EXIT_RECORDING_INCOMPLETE

    @property
    def run_status(self) -> str:
        return self.cut_short or ("complete" if not self.failures else "failed")
