"""A user's own controller, written as a user would: registered by name at import.

Proportional feedback on the CVs through a fixed gain matrix, with a deliberately
configurable ``overshoot`` factor that makes it propose moves far beyond the MV limits
(so a test can check that the safety filter, not the controller, keeps them).
"""

from __future__ import annotations

import numpy as np

from chem_apc.control import MPCResult, SolveStatus, StepTiming, register_controller
from chem_apc.control.interface import VariableModes


class ToyProportional:
    """``u = u_prev + overshoot * K (setpoint - y)``, every MV; implements Controller."""

    overshoot = 1.0e3

    def __init__(self, model, settings) -> None:
        self.model, self.settings = model, settings
        self.modes = VariableModes()
        self.gain = np.ones((model.nu, len(settings.cv_index)))

    @property
    def cv_names(self) -> tuple[str, ...]:
        return tuple(self.settings.cv_names)

    def initialize(self, y, u) -> None:
        self.u_last = np.asarray(u, float).copy()

    def step(self, y, setpoints, u_prev, setpoint_trajectory=None, *, mv_targets=None):
        y_cv = np.asarray(y, float)[self.settings.cv_index]
        error = np.asarray(setpoints, float) - y_cv
        u = np.asarray(u_prev, float) + self.overshoot * self.gain @ error
        return MPCResult(SolveStatus.OPTIMAL, u, timing=StepTiming(step=1e-6))

    def update_settings(self, settings) -> None:
        self.settings = settings

    def set_modes(self, modes, u_current) -> None:
        self.modes = modes


register_controller("toy_proportional", ToyProportional)
