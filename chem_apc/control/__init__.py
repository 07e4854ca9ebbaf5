"""Controllers: linear MPC (OSQP), nonlinear MPC (CasADi/IPOPT), and any registered one.

Every controller implements :class:`~chem_apc.control.interface.Controller`
(``initialize``, ``step``, ``update_settings``, ``set_modes``) and returns an
:class:`~chem_apc.control.result.MPCResult`; controllers are built by name through
:mod:`chem_apc.control.registry`, and every move passes the public
:class:`~chem_apc.control.safety.SafetyFilter` before a node publishes it.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from chem_apc.control.config import MPC_SCHEMA, MPCSettings, resolve_settings, update_settings
from chem_apc.control.interface import Controller, VariableModes
from chem_apc.control.registry import (
    available_controllers,
    create_controller,
    load_controller_module,
    register_controller,
)
from chem_apc.control.result import (
    ControllerResult,
    DiagnosticLevel,
    FallbackPolicy,
    MPCResult,
    SolveStatus,
    StepTiming,
)
from chem_apc.control.safety import SafetyFilter, SafetyReport
from chem_apc.models.base import ProcessModel


def build_controller(model: ProcessModel, settings: MPCSettings) -> Controller:
    """The controller that ``settings.controller`` names (from the registry), built once."""
    return create_controller(settings.controller, model, settings, settings.controller_module)


def controller_from_config(model: ProcessModel, values: Mapping[str, Any]):
    """Validate ``values`` (mpc_node parameters) and build the controller."""
    return build_controller(model, resolve_settings(model, values))


__all__ = [
    "MPC_SCHEMA",
    "Controller",
    "ControllerResult",
    "SafetyFilter",
    "SafetyReport",
    "StepTiming",
    "VariableModes",
    "available_controllers",
    "create_controller",
    "load_controller_module",
    "register_controller",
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
