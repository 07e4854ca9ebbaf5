"""A user's controller module with three broken controllers (issue 18), loaded by
mpc_node through ``controller_module``: one that raises, one that holds, one that
drives the plant out of its bounds while reporting every step solved."""

from __future__ import annotations

import numpy as np

from chem_apc.control import MPCResult, SolveStatus, StepTiming, register_controller
from chem_apc.control.interface import VariableModes
from chem_apc.control.result import DiagnosticLevel


class _Base:
    def __init__(self, model, settings) -> None:
        self.model, self.settings = model, settings
        self.modes = VariableModes()
        self.steps = 0

    @property
    def cv_names(self) -> tuple[str, ...]:
        return tuple(self.settings.cv_names)

    def initialize(self, y, u) -> None:
        self.u_last = np.asarray(u, float).copy()

    def update_settings(self, settings) -> None:
        self.settings = settings

    def set_modes(self, modes, u_current) -> None:
        self.modes = modes


class Raising(_Base):
    """Solves its first two steps, then raises at every step (a bug in the user's code)."""

    def step(self, y, setpoints, u_prev, setpoint_trajectory=None, *, mv_targets=None):
        self.steps += 1
        if self.steps > 2:
            raise ValueError(f"shape mismatch in step {self.steps}")
        return MPCResult(SolveStatus.OPTIMAL, np.asarray(u_prev, float), timing=StepTiming())


class Holding(_Base):
    """Never finds a move: holds the current one at every step."""

    def step(self, y, setpoints, u_prev, setpoint_trajectory=None, *, mv_targets=None):
        return MPCResult(
            SolveStatus.FALLBACK_HOLD,
            np.asarray(u_prev, float),
            level=DiagnosticLevel.WARN,
            message="no feasible move found; holding",
            timing=StepTiming(),
        )


class Diverging(_Base):
    """Reports every step solved while it opens every MV to its upper limit."""

    def step(self, y, setpoints, u_prev, setpoint_trajectory=None, *, mv_targets=None):
        upper = np.array([v.upper for v in self.model.inputs], float)
        return MPCResult(SolveStatus.OPTIMAL, upper, timing=StepTiming())


register_controller("raising", Raising)
register_controller("holding", Holding)
register_controller("diverging", Diverging)
