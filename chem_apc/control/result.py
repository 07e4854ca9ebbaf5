"""What every controller step returns, and the fallback policy shared by all MPCs."""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from chem_apc.control.safety import SafetyReport


class SolveStatus(enum.StrEnum):
    """Outcome of one controller step."""

    OPTIMAL = "optimal"
    """The solver converged; ``u`` is the first move of the new plan."""
    FALLBACK_SHIFTED = "fallback_shifted"
    """The solve failed; ``u`` is the next move of the previous plan (clipped to bounds)."""
    FALLBACK_HOLD = "fallback_hold"
    """Too many failures in a row, or no plan left: the safe move is held."""
    NOT_SOLVED = "not_solved"
    """The input was refused (NaN, stale, wrong names): the last move is held."""


class DiagnosticLevel(enum.IntEnum):
    """Severity, numerically equal to diagnostic_msgs/DiagnosticStatus levels."""

    OK = 0
    WARN = 1
    ERROR = 2
    STALE = 3


@dataclass
class StepTiming:
    """Wall time of each part of one controller step [s] (``time.perf_counter``).

    Attributes:
        estimator: state/disturbance estimation.
        target: steady-state target calculation (all targets of the step).
        optimisation: the dynamic optimisation (every QP/NLP solve of the step).
        step: the whole ``step()`` call, the three parts and the bookkeeping.
    """

    estimator: float = 0.0
    target: float = 0.0
    optimisation: float = 0.0
    step: float = 0.0

    def as_dict(self) -> dict[str, float]:
        """The four figures in milliseconds, keyed ``<part>_ms`` (for diagnostics)."""
        return {
            "estimator_ms": self.estimator * 1e3,
            "target_ms": self.target * 1e3,
            "optimisation_ms": self.optimisation * 1e3,
            "step_ms": self.step * 1e3,
        }


@dataclass
class MPCResult:
    """One controller step (the result type of every :class:`~chem_apc.control.interface.
    Controller`, model-based or not).

    Arrays use the model's units; ``u_plan`` has one row per control move, ``y_pred``
    one row per prediction step (row 0 is the current estimate). ``solve_time_s`` is the
    dynamic optimisation only (``timing.optimisation``); ``timing`` has every part.
    ``diagnostics`` holds controller-specific figures (name -> number or text) that a
    node publishes in ``/diagnostics``; ``safety`` what the safety filter changed.
    """

    status: SolveStatus
    u: np.ndarray
    level: DiagnosticLevel = DiagnosticLevel.OK
    message: str = ""
    solver_status: str = ""
    u_plan: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    y_pred: np.ndarray = field(default_factory=lambda: np.zeros((0, 0)))
    objective: float = float("nan")
    iterations: int = 0
    solve_time_s: float = 0.0
    x_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    d_hat: np.ndarray = field(default_factory=lambda: np.zeros(0))
    y_target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    u_target: np.ndarray = field(default_factory=lambda: np.zeros(0))
    target_reachable: bool = True
    active_constraints: list[str] = field(default_factory=list)
    soft_violation: float = 0.0
    consecutive_failures: int = 0
    timing: StepTiming = field(default_factory=StepTiming)
    diagnostics: dict[str, object] = field(default_factory=dict)
    safety: SafetyReport | None = None

    @property
    def success(self) -> bool:
        return self.status is SolveStatus.OPTIMAL


ControllerResult = MPCResult
"""The name the controller interface uses for :class:`MPCResult`."""


class FallbackPolicy:
    """What to apply when a solve fails.

    On a failure the next move of the last good plan is applied (the plan is shifted
    one step); once ``max_consecutive_failures`` is reached, or the plan is used up,
    the safe move (the last applied move unless configured) is held with ERROR level.
    """

    def __init__(
        self,
        u_lower: np.ndarray,
        u_upper: np.ndarray,
        max_consecutive_failures: int = 3,
        safe_move: np.ndarray | None = None,
    ):
        self.u_lower = np.asarray(u_lower, float)
        self.u_upper = np.asarray(u_upper, float)
        self.max_consecutive_failures = int(max_consecutive_failures)
        self.safe_move = None if safe_move is None else np.asarray(safe_move, float)
        self._plan = np.zeros((0, len(self.u_lower)))
        self.failures = 0

    def accept(self, u_plan: np.ndarray) -> None:
        """Store the plan of a successful solve (row 0 is applied now)."""
        self._plan = np.array(u_plan, float)
        self.failures = 0

    def fallback(
        self, u_last: np.ndarray, reason: str
    ) -> tuple[np.ndarray, SolveStatus, DiagnosticLevel, str]:
        """The move to apply after a failed solve, with status, level and message."""
        self.failures += 1
        self._plan = self._plan[1:]
        if self.failures < self.max_consecutive_failures and len(self._plan):
            u = np.clip(self._plan[0], self.u_lower, self.u_upper)
            return (
                u,
                SolveStatus.FALLBACK_SHIFTED,
                DiagnosticLevel.WARN,
                f"solve failed ({reason}); applying the shifted previous plan "
                f"(failure {self.failures} of {self.max_consecutive_failures})",
            )
        safe = self.safe_move if self.safe_move is not None else np.asarray(u_last, float)
        u = np.clip(safe, self.u_lower, self.u_upper)
        return (
            u,
            SolveStatus.FALLBACK_HOLD,
            DiagnosticLevel.ERROR,
            f"solve failed ({reason}) {self.failures} time(s) in a row; holding the safe move",
        )
