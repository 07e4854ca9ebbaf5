"""The contract every controller implements, and per-variable operating modes.

A controller (linear MPC, nonlinear MPC, a learned policy, a user's own) is anything with
the :class:`Controller` methods. It is built once for a model by a factory registered
by name (:mod:`chem_apc.control.registry`), started bumplessly with :meth:`initialize`,
called once per control interval with :meth:`step`, and retuned with
:meth:`update_settings` and :meth:`set_modes` without a rebuild. Every step returns a
:class:`~chem_apc.control.result.MPCResult` (alias ``ControllerResult``) with a status,
the move, the time of each part (:class:`~chem_apc.control.result.StepTiming`) and
diagnostics. The move then goes through the public
:class:`~chem_apc.control.safety.SafetyFilter` before anything publishes it.

The input contract, the same for every controller (checked by
``test/unit/test_controller_contract.py``):

* arrays of the wrong length are a wiring error: :class:`~chem_apc.errors.ConfigError`;
* a non-finite measurement or setpoint: status ``NOT_SOLVED``, WARN, ``u = u_prev``;
* a non-finite ``u_prev``: ``NOT_SOLVED``, WARN, ``u`` = the move the controller last
  returned;
* a ``step`` without a prior ``initialize`` starts from its measurement; a ``step``
  whose measurement is the very sample ``initialize`` was given (the same values, first
  step after it) does not feed it to the estimator a second time;
* a failed solve: ``FALLBACK_SHIFTED`` (WARN) with the next move of the last good plan,
  then after ``max_consecutive_failures`` in a row ``FALLBACK_HOLD`` (ERROR);
* numerical trouble never raises out of ``step``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import numpy as np

from chem_apc.control.result import MPCResult
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel


@dataclass(frozen=True)
class VariableModes:
    """Operating modes per variable, as an operator sets them on a commercial APC.

    Attributes:
        cv_out: CVs taken out of the objective: their setpoint and soft limits are
            ignored (weight 0) until they are put back; they are still predicted.
        mv_out: MVs out of service: held at the value they had when taken out; the
            other MVs are still optimised.
    """

    cv_out: tuple[str, ...] = ()
    mv_out: tuple[str, ...] = ()

    def check(self, cv_names: Sequence[str], mv_names: Sequence[str]) -> None:
        """Raise :class:`ConfigError` for a name that is not a CV / MV of the controller."""
        for what, given, known in (("CV", self.cv_out, cv_names), ("MV", self.mv_out, mv_names)):
            unknown = [n for n in given if n not in known]
            if unknown:
                raise ConfigError(f"unknown {what}(s) {unknown}; the controller has {list(known)}")
        if mv_names and len(set(self.mv_out)) >= len(mv_names):
            raise ConfigError(
                "every MV would be out of service; switch the controller off ('enabled') instead"
            )

    def cv_active(self, cv_names: Sequence[str]) -> np.ndarray:
        """Boolean mask over ``cv_names``: True where the CV is in the objective."""
        return np.array([n not in self.cv_out for n in cv_names], bool)

    def mv_active(self, mv_names: Sequence[str]) -> np.ndarray:
        """Boolean mask over ``mv_names``: True where the MV is in service."""
        return np.array([n not in self.mv_out for n in mv_names], bool)


def held_values(
    modes: VariableModes,
    mv_names: Sequence[str],
    u_current: Sequence[float],
    previous: dict[str, float] | None = None,
) -> dict[str, float]:
    """Hold value of every out-of-service MV: kept from ``previous`` if it was already
    out, else its value in ``u_current`` (so taking an MV out never moves it)."""
    previous = previous or {}
    u = np.asarray(u_current, float).ravel()
    return {n: previous.get(n, float(u[mv_names.index(n)])) for n in modes.mv_out}


@runtime_checkable
class Controller(Protocol):
    """What every controller implements (see the module docstring for the contract).

    Attributes:
        model: the process model it controls (names, units, bounds).
        settings: its resolved settings (an :class:`~chem_apc.control.config.MPCSettings`
            for the controllers registered here; a user's controller may keep its own).
        cv_names: the CVs it tracks, in the order of ``setpoints``.
    """

    model: ProcessModel
    settings: Any

    @property
    def cv_names(self) -> tuple[str, ...]: ...

    def initialize(self, y: np.ndarray, u: np.ndarray) -> None:
        """Bumpless start from measured outputs ``y`` (every model output, model order)
        and the MVs ``u`` in force; the plan is to hold ``u``."""
        ...

    def step(
        self,
        y: np.ndarray,
        setpoints: np.ndarray,
        u_prev: np.ndarray,
        setpoint_trajectory: np.ndarray | None = None,
        *,
        mv_targets: np.ndarray | None = None,
        disturbances: np.ndarray | None = None,
    ) -> MPCResult:
        """One control step.

        Args:
            y: measurement of this sample, every model output [output units].
            setpoints: one per CV [output units].
            u_prev: the MVs applied over the last interval [input units].
            setpoint_trajectory: ``Np x ncv`` future setpoints (controllers with preview).
            mv_targets: one per MV, NaN where the MV has no target [input units].
            disturbances: the measured disturbances of this sample, one per name in
                ``settings.measured_disturbances`` [disturbance units]. A node passes it
                only to a controller whose settings name measured disturbances, so a
                controller without feedforward need not accept it.
        """
        ...

    def update_settings(self, settings: Any) -> None:
        """Take new tunable settings without a rebuild; ConfigError for structural ones."""
        ...

    def set_modes(self, modes: VariableModes, u_current: np.ndarray) -> None:
        """Take CVs out of / into the objective and MVs out of / into service, at once
        and bumplessly (an MV taken out is held at its value in ``u_current``)."""
        ...


def vector(value: Any, n: int, what: str) -> np.ndarray:
    """``value`` as a flat float array of ``n`` entries, or ConfigError (a wiring error)."""
    arr = np.asarray(value, float).ravel()
    if arr.size != n:
        raise ConfigError(f"'{what}' needs {n} values, got {arr.size}")
    return arr
