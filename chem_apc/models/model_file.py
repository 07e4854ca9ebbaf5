"""Model files: a :class:`DiscreteLinearModel` written to and read from JSON.

An identified model (``chem_apc_ident``) is saved as one JSON file and loaded with the
``model_file:`` key of a node's YAML; the model's name comes from the file. The file holds
the variables of the tested unit (names, units, limits, nominal values = the operating
point), the sample time, the matrices and, under ``"identification"``, what the
identification reported (kept, not interpreted here). Infinite limits are written as
``null``.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import Variable
from chem_apc.models.discrete_linear import DiscreteLinearModel
from chem_apc.models.registry import register_model

FORMAT = "chem_apc.discrete_linear_model"
VERSION = 1
_VARIABLE_KEYS = ("name", "unit", "lower", "upper", "nominal", "description", "rate_limit")


def _finite_or_none(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def variable_to_dict(v: Variable) -> dict[str, Any]:
    """A variable as JSON-ready values (infinite limits as ``None``)."""
    return {
        "name": v.name,
        "unit": v.unit,
        "lower": _finite_or_none(v.lower),
        "upper": _finite_or_none(v.upper),
        "nominal": float(v.nominal),
        "description": v.description,
        "rate_limit": _finite_or_none(v.rate_limit),
    }


def variable_from_dict(doc: dict[str, Any], where: str) -> Variable:
    """The inverse of :func:`variable_to_dict`; a ConfigError names ``where``."""
    if not isinstance(doc, dict) or not isinstance(doc.get("name"), str):
        raise ConfigError(f"{where}: each variable needs at least a 'name' string")
    unknown = sorted(set(doc) - set(_VARIABLE_KEYS))
    if unknown:
        raise ConfigError(f"{where}: unknown variable keys {unknown}")

    def num(key: str, missing: float) -> float:
        value = doc.get(key)
        return missing if value is None else float(value)

    return Variable(
        doc["name"],
        str(doc.get("unit", "")),
        num("lower", -math.inf),
        num("upper", math.inf),
        num("nominal", 0.0),
        str(doc.get("description", "")),
        num("rate_limit", math.inf),
    )


def model_to_dict(model: DiscreteLinearModel, extra: dict[str, Any] | None = None) -> dict:
    """Everything needed to rebuild ``model``, plus ``extra`` under ``identification``."""
    n = np.atleast_2d(np.asarray(model.A, float)).shape[0]
    return {
        "format": FORMAT,
        "version": VERSION,
        "name": model.name,
        "description": model.description,
        "time_unit": model.time_unit,
        "seconds_per_time_unit": model.seconds_per_time_unit,
        "sample_time": model.sample_time,
        "inputs": [variable_to_dict(v) for v in model.inputs],
        "outputs": [variable_to_dict(v) for v in model.outputs],
        "A": np.asarray(model.A, float).reshape(n, n).tolist(),
        "B_taps": [np.asarray(t).tolist() for t in model._taps()],
        "C": np.asarray(model.C, float).reshape(model.ny, n).tolist(),
        "identification": extra or {},
    }


def write_model_file(model: DiscreteLinearModel, path: str | Path, extra: dict | None = None):
    """Write ``model`` (and ``extra``) to ``path`` as JSON; returns the path."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(model_to_dict(model, extra), indent=1, allow_nan=False) + "\n")
    return path


def model_class_from_dict(doc: dict, where: str = "model file") -> type[DiscreteLinearModel]:
    """Build (and register under its name) the model class that ``doc`` describes."""
    if doc.get("format") != FORMAT or doc.get("version") != VERSION:
        raise ConfigError(
            f"{where}: not a chem_apc model file (expected format '{FORMAT}' version "
            f"{VERSION}, got {doc.get('format')!r} version {doc.get('version')!r})"
        )
    required = ("name", "sample_time", "inputs", "outputs", "A", "B_taps", "C")
    missing = [k for k in required if k not in doc]
    if missing:
        raise ConfigError(f"{where}: missing keys {missing}")
    name = str(doc["name"])
    attrs = {
        "name": name,
        "description": str(doc.get("description", "")),
        "time_unit": str(doc.get("time_unit", "min")),
        "seconds_per_time_unit": float(doc.get("seconds_per_time_unit", 60.0)),
        "sample_time": float(doc["sample_time"]),
        "inputs": tuple(variable_from_dict(v, f"{where} inputs") for v in doc["inputs"]),
        "outputs": tuple(variable_from_dict(v, f"{where} outputs") for v in doc["outputs"]),
        "A": np.asarray(doc["A"], float),
        "B_taps": [np.asarray(t, float) for t in doc["B_taps"]],
        "C": np.asarray(doc["C"], float),
        "identification": doc.get("identification", {}),
    }
    _check_shapes(attrs, where)
    cls = type(f"FileModel_{name}", (DiscreteLinearModel,), attrs)
    cls.__qualname__ = f"FileModel_{name}"
    return register_model(cls)


def _check_shapes(attrs: dict, where: str) -> None:
    a, c = np.atleast_2d(attrs["A"]), np.atleast_2d(attrs["C"])
    n, nu, ny = a.shape[0], len(attrs["inputs"]), len(attrs["outputs"])
    problems = []
    if a.shape != (n, n):
        problems.append(f"A is {a.shape}, not square")
    if c.shape != (ny, n):
        problems.append(f"C is {c.shape}, expected ({ny}, {n})")
    if not attrs["B_taps"] or any(t.shape != (n, nu) for t in attrs["B_taps"]):
        problems.append(f"every B_taps entry must be ({n}, {nu})")
    if attrs["sample_time"] <= 0 or not math.isfinite(attrs["sample_time"]):
        problems.append(f"sample_time must be positive, got {attrs['sample_time']}")
    if problems:
        raise ConfigError(f"{where}: " + "; ".join(problems))


def load_model_file(path: str | Path) -> type[DiscreteLinearModel]:
    """The model class in the JSON file ``path`` (registered under the file's name)."""
    path = Path(path).expanduser()
    if not path.is_file():
        raise ConfigError(f"model_file '{path}' does not exist; give the path to a model JSON")
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"model_file '{path}' is not readable JSON: {exc}") from exc
    return model_class_from_dict(doc, f"model_file '{path}'")
