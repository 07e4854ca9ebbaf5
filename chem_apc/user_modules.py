"""Importing a user's own module (a plant model, a controller) named by a YAML key."""

from __future__ import annotations

import importlib
import importlib.util
import sys
from pathlib import Path

from chem_apc.errors import ConfigError


def import_user_module(module: str, key: str, kind: str) -> None:
    """Import ``module``: a ``.py`` path (run as ``chem_apc_user_<kind>_<stem>``) or a dotted
    module name. Every failure, a user's module that raises or exits on import included, is
    a ConfigError naming ``key`` (the YAML key, e.g. ``model_module``) and the module."""
    if not module.endswith(".py"):
        try:
            importlib.import_module(module)
        except ImportError as exc:
            raise ConfigError(f"{key} '{module}' cannot be imported: {exc}") from exc
        return
    path = Path(module).expanduser()
    if not path.is_file():
        raise ConfigError(f"{key} '{module}' does not exist; give a path to a .py file")
    name = f"chem_apc_user_{kind}_{path.stem}"
    spec = importlib.util.spec_from_file_location(name, path)
    if spec is None or spec.loader is None:
        raise ConfigError(f"{key} '{module}' cannot be imported")
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    try:
        spec.loader.exec_module(mod)
    except (Exception, SystemExit) as exc:  # a user's module may raise, or exit
        raise ConfigError(f"{key} '{module}' failed to import: {exc!r}") from exc
