"""Models by name, and loading of a user's own model module.

A user's plant is one Python module that defines a :class:`ProcessModel` subclass
decorated with :func:`register_model`; the scenario YAML names the module (a file path or
a dotted import path) in ``model_module`` and the model in ``model``.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Mapping

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel
from chem_apc.user_modules import import_user_module

_REGISTRY: dict[str, type[ProcessModel]] = {}


def register_model(cls: type[ProcessModel]) -> type[ProcessModel]:
    """Class decorator: make ``cls`` available as ``create_model(cls.name)``."""
    if not cls.name:
        raise ConfigError(f"{cls.__qualname__} needs a non-empty class attribute 'name'")
    existing = _REGISTRY.get(cls.name)
    if existing is not None and existing.__qualname__ != cls.__qualname__:
        raise ConfigError(
            f"model name '{cls.name}' is taken by {existing.__module__}.{existing.__qualname__}; "
            "choose another name"
        )
    _REGISTRY[cls.name] = cls
    return cls


def load_model_module(module: str) -> None:
    """Import a user's model module from a ``.py`` path or a dotted module name."""
    import_user_module(module, "model_module", "model")


def _load_builtin_models() -> None:
    importlib.import_module("chem_apc.models.catalog")


def available_models() -> list[str]:
    """Names of every registered model."""
    _load_builtin_models()
    return sorted(_REGISTRY)


def model_class(name: str, module: str = "") -> type[ProcessModel]:
    """The class registered as ``name`` (importing ``module`` first, if given)."""
    _load_builtin_models()
    if module:
        load_model_module(module)
    if name not in _REGISTRY:
        raise ConfigError(
            f"unknown model '{name}'; available: {sorted(_REGISTRY)}. "
            "For your own plant set 'model_module' to its .py file."
        )
    return _REGISTRY[name]


def create_model(
    name: str,
    parameters: Mapping[str, float] | None = None,
    module: str = "",
    model_file: str = "",
) -> ProcessModel:
    """Instantiate model ``name`` with parameter overrides.

    With ``model_file`` (a JSON file of :mod:`chem_apc.models.model_file`, for example an
    identified model) the model comes from the file and its name from the file; ``name``
    may then be empty or must equal the file's.
    """
    if model_file:
        if module:
            raise ConfigError("give either 'model_file' or 'model_module', not both")
        from chem_apc.models.model_file import load_model_file

        cls = load_model_file(model_file)
        if name and name != cls.name:
            raise ConfigError(
                f"model '{name}' differs from the name '{cls.name}' in model_file "
                f"'{model_file}'; leave 'model' empty to take the file's"
            )
        return cls(**dict(parameters or {}))
    if not name:
        raise ConfigError(
            "missing required parameter 'model' (a registered model name), or give "
            "'model_file' (a model JSON file)"
        )
    return model_class(name, module)(**dict(parameters or {}))
