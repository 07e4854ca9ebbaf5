"""Controllers by name, as models are by name: the built-in MPCs and a user's own.

A factory takes the model and the resolved settings and returns a
:class:`~chem_apc.control.interface.Controller`; it builds whatever the controller needs
(estimator, steady-state target) and injects it. A user's controller lives in a module of
their own (a ``.py`` path or a dotted name) that calls :func:`register_controller` at
import; mpc_node loads it from its ``controller_module`` parameter::

    # my_controller.py
    from chem_apc.control import register_controller

    @register_controller("my_pi")
    def build(model, settings):
        return MyPI(model, settings)

then ``controller: my_pi`` and ``controller_module: /path/to/my_controller.py``.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable
from typing import Any

from chem_apc.control.interface import Controller
from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.user_modules import import_user_module

ControllerFactory = Callable[[ProcessModel, Any], Controller]

_REGISTRY: dict[str, ControllerFactory] = {}
_LOADED: set[str] = set()


def register_controller(name: str, factory: ControllerFactory | None = None):
    """Register ``factory(model, settings) -> Controller`` under ``name``.

    Usable as a call or as a decorator. Registering a name again replaces the factory
    (a module reloaded in the same process).
    """
    if not name or not isinstance(name, str):
        raise ConfigError("a controller needs a non-empty name")

    def add(f: ControllerFactory) -> ControllerFactory:
        _REGISTRY[name] = f
        return f

    return add(factory) if factory is not None else add


def load_controller_module(module: str) -> None:
    """Import a user's controller module (a ``.py`` path or a dotted module name), once
    per process: settings resolved again later do not re-run it."""
    if module in _LOADED:
        return
    import_user_module(module, "controller_module", "controller")
    _LOADED.add(module)


def _load_builtin() -> None:
    importlib.import_module("chem_apc.control.builtin")


def available_controllers(module: str = "") -> list[str]:
    """Names of every registered controller (after importing ``module``, if given)."""
    _load_builtin()
    if module:
        load_controller_module(module)
    return sorted(_REGISTRY)


def controller_factory(name: str, module: str = "") -> ControllerFactory:
    """The factory registered as ``name`` (importing ``module`` first, if given)."""
    known = available_controllers(module)
    if name not in _REGISTRY:
        raise ConfigError(
            f"unknown controller '{name}'; available: {known}. For your own controller set "
            "'controller_module' to the .py file that registers it"
        )
    return _REGISTRY[name]


CONTROLLER_MEMBERS = (
    "model",
    "settings",
    "cv_names",
    "initialize",
    "step",
    "update_settings",
    "set_modes",
)
"""What :class:`Controller` requires, attributes first (named in the refusal)."""


def create_controller(
    name: str, model: ProcessModel, settings: Any, module: str = ""
) -> Controller:
    """Build the controller registered as ``name`` for ``model`` and ``settings``.

    Raises:
        ConfigError: for an unknown name, or a factory that returns something that is not
            a :class:`Controller`.
    """
    controller = controller_factory(name, module)(model, settings)
    if not isinstance(controller, Controller):
        missing = [m for m in CONTROLLER_MEMBERS if not hasattr(controller, m)]
        raise ConfigError(
            f"controller '{name}' ({type(controller).__name__}) does not implement the "
            f"Controller interface: missing {', '.join(missing) or '(none by name)'}; "
            "set them on the object the factory returns (attributes model, settings; "
            "cv_names; methods initialize, step, update_settings, set_modes), see "
            "chem_apc.control.interface"
        )
    return controller
