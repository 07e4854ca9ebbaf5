"""Controllers: linear MPC (OSQP), nonlinear MPC (CasADi/IPOPT).

Every controller has the same step API (``initialize``, ``step``, ``update_settings``)
and returns an :class:`~chem_apc.control.result.MPCResult`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from chem_apc.control.config import MPC_SCHEMA, MPCSettings, resolve_settings, update_settings
from chem_apc.control.result import DiagnosticLevel, FallbackPolicy, MPCResult, SolveStatus
from chem_apc.models.base import ProcessModel


def build_controller(model: ProcessModel, settings: MPCSettings):
    """The controller that ``settings.controller`` names, built once for ``model``."""
    if settings.controller == "nonlinear":
        from chem_apc.control.nmpc import NonlinearMPC

        return NonlinearMPC(model, settings)
    from chem_apc.control.linear_mpc import LinearMPC

    return LinearMPC(model, settings)


def controller_from_config(model: ProcessModel, values: Mapping[str, Any]):
    """Validate ``values`` (mpc_node parameters) and build the controller."""
    return build_controller(model, resolve_settings(model, values))


__all__ = [
    "MPC_SCHEMA",
    "DiagnosticLevel",
    "FallbackPolicy",
    "MPCResult",
    "MPCSettings",
    "SolveStatus",
    "build_controller",
    "controller_from_config",
    "resolve_settings",
    "update_settings",
]
