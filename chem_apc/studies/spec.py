"""Study files: one YAML file describes a sweep or a Pareto study, checked before any work.

A sweep::

    study: sweep
    title: "CSTR: optimum against the feed price"
    model: cstr_rto                # a built-in model, or your own with model_module
    model_module: ""               # path to your model's .py file (optional)
    parameters: {}                 # overrides of model parameters
    executor: inprocess            # inprocess | pool | ray | ray:<cluster address>
    workers: 2                     # pool / local Ray size (default: all cores)
    sweep:
      parameter: feed_price        # a model parameter (prices are) or a disturbance
      values: [40, 50, 60, 70]     # or start, stop, points
      limits: {}                   # extra limits {name: [lower, upper]}
      multistart: 0

A Pareto study::

    study: pareto
    model: yield_energy
    pareto:
      objectives: [productivity, operating_cost]   # two declared objectives
      exact_points: 201
      nsga2: {population: 200, generations: 200, seed: 1}
      refine: true
      reference_margin: 0.1
      choose: knee                 # or {weights: {productivity: 1, operating_cost: 1}}

Every problem (unknown key, model, parameter or objective; empty range; wrong type: a
string, a null or a quoted boolean where a number or true/false belongs; a swept
disturbance outside its declared range; an unquoted ``y``/``on``/... as a name) is a
:class:`~chem_apc.errors.ConfigError` whose message starts with the key.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from chem_apc.config.yaml_names import check_yaml_names
from chem_apc.errors import ConfigError
from chem_apc.studies.choose import parse_rule
from chem_apc.studies.nsga import NSGA2Settings
from chem_apc.studies.pareto import ParetoSettings
from chem_apc.studies.problem import ModelSpec, ProblemSpec
from chem_apc.studies.sweep import SweepSpec

TOP_KEYS = (
    "study",
    "name",
    "title",
    "model",
    "model_module",
    "parameters",
    "executor",
    "workers",
    "sweep",
    "pareto",
)
SWEEP_KEYS = ("parameter", "values", "start", "stop", "points", "limits", "multistart")
PARETO_KEYS = ("objectives", "exact_points", "nsga2", "refine", "reference_margin", "choose")
NSGA2_KEYS = ("population", "generations", "seed")


@dataclass
class StudyConfig:
    """A checked study: what to run and how."""

    kind: str
    name: str
    title: str
    executor: str
    workers: int | None
    sweep: SweepSpec | None = None
    problem: ProblemSpec | None = None
    pareto: ParetoSettings | None = None


def _unknown(section: str, doc: Mapping, known: tuple[str, ...]) -> None:
    extra = [k for k in doc if k not in known]
    if extra:
        where = f"{section}." if section else ""
        raise ConfigError(f"{where}{extra[0]}: unknown key; known keys: {list(known)}")


def _mapping(key: str, value) -> dict:
    if value is None:
        return {}
    if not isinstance(value, Mapping):
        raise ConfigError(f"{key}: must be a mapping, got {value!r}")
    return dict(value)


def _number(
    key: str,
    value,
    integer: bool = False,
    minimum: float | None = None,
    infinite_ok: bool = False,
) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        hint = " (write .inf or -.inf for no limit)" if infinite_ok and value is None else ""
        raise ConfigError(f"{key}: must be a number, got {value!r}{hint}")
    if integer and int(value) != value:
        raise ConfigError(f"{key}: must be a whole number, got {value!r}")
    if math.isnan(float(value)) or not (infinite_ok or math.isfinite(float(value))):
        raise ConfigError(f"{key}: must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{key}: must be at least {minimum:g}, got {value!r}")
    return int(value) if integer else float(value)


def _flag(key: str, value) -> bool:
    """A YAML boolean (true/false), never a string such as ``"false"``."""
    if not isinstance(value, bool):
        raise ConfigError(f"{key}: must be true or false (unquoted), got {value!r}")
    return value


def _text(key: str, value, default: str = "") -> str:
    """An optional string value (``None``: the default)."""
    if value is None:
        return default
    if not isinstance(value, str):
        raise ConfigError(f"{key}: must be a string, got {value!r}")
    return value


def _limits(raw) -> tuple[tuple[str, tuple[float, float]], ...]:
    """``sweep.limits``: ``{name: [lower, upper]}`` of numbers (``.inf``: no limit)."""
    pairs = []
    for k, v in _mapping("sweep.limits", raw).items():
        if not isinstance(k, str):
            raise ConfigError(f"sweep.limits: a name must be a string, got {k!r} (quote it)")
        if not isinstance(v, (list, tuple)) or len(v) != 2:
            raise ConfigError(f"sweep.limits.{k}: must be [lower, upper], got {v!r}")
        lo = _number(f"sweep.limits.{k}[0]", v[0], infinite_ok=True)
        hi = _number(f"sweep.limits.{k}[1]", v[1], infinite_ok=True)
        if lo > hi:
            raise ConfigError(f"sweep.limits.{k}: need lower <= upper, got {list(v)}")
        pairs.append((k, (lo, hi)))
    return tuple(pairs)


def _model(doc: Mapping) -> ModelSpec:
    name = doc.get("model")
    if not isinstance(name, str) or not name:
        raise ConfigError(f"model: give the model's registry name (e.g. cstr_rto), got {name!r}")
    module = doc.get("model_module") or ""
    if not isinstance(module, str):
        raise ConfigError(f"model_module: must be a path or module name, got {module!r}")
    params = _mapping("parameters", doc.get("parameters"))
    for k, v in params.items():
        _number(f"parameters.{k}", v)
    spec = ModelSpec.of(name, module, {k: float(v) for k, v in params.items()})
    try:
        spec.create()
    except ConfigError as exc:
        text = str(exc)
        key = "model_module" if text.startswith("model_module") else "model"
        if params and "has no parameter" in text:
            key = "parameters"
        raise ConfigError(f"{key}: {exc}") from exc
    return spec


def _sweep_values(doc: Mapping) -> tuple[float, ...]:
    if "values" in doc:
        if any(k in doc for k in ("start", "stop", "points")):
            raise ConfigError("sweep.values: give either values or start/stop/points, not both")
        values = doc["values"]
        if not isinstance(values, (list, tuple)):
            raise ConfigError(f"sweep.values: must be a list of numbers, got {values!r}")
        return tuple(_number(f"sweep.values[{i}]", v) for i, v in enumerate(values))
    missing = [k for k in ("start", "stop", "points") if k not in doc]
    if missing:
        raise ConfigError(f"sweep.{missing[0]}: missing; give values, or start, stop and points")
    start, stop = _number("sweep.start", doc["start"]), _number("sweep.stop", doc["stop"])
    points = _number("sweep.points", doc["points"], integer=True, minimum=0)
    if points == 0 or (points > 1 and start == stop):
        raise ConfigError(
            f"sweep: the range is empty (start {start:g}, stop {stop:g}, points {points}); "
            "give points >= 1 and start != stop"
        )
    return tuple(float(v) for v in np.linspace(start, stop, int(points)))


def _sweep(doc: Mapping, model: ModelSpec) -> SweepSpec:
    sw = _mapping("sweep", doc.get("sweep"))
    if not sw:
        raise ConfigError("sweep: missing; a sweep study needs a 'sweep' section")
    _unknown("sweep", sw, SWEEP_KEYS)
    parameter = sw.get("parameter")
    if not isinstance(parameter, str) or not parameter:
        raise ConfigError("sweep.parameter: give the name of a model parameter or disturbance")
    spec = SweepSpec(
        model,
        parameter,
        _sweep_values(sw),
        _limits(sw.get("limits")),
        _number("sweep.multistart", sw.get("multistart", 0), True, 0),
    )
    spec.validate()
    return spec


def _pareto(doc: Mapping, model: ModelSpec) -> tuple[ProblemSpec, ParetoSettings]:
    pa = _mapping("pareto", doc.get("pareto"))
    if not pa:
        raise ConfigError("pareto: missing; a Pareto study needs a 'pareto' section")
    _unknown("pareto", pa, PARETO_KEYS)
    objectives = pa.get("objectives")
    if (
        not isinstance(objectives, (list, tuple))
        or len(objectives) != 2
        or not all(isinstance(o, str) for o in objectives)
    ):
        raise ConfigError(f"pareto.objectives: give two objective names, got {objectives!r}")
    m = model.create()
    declared = [o.name for o in m.objectives]
    for name in objectives:
        if name not in declared:
            raise ConfigError(
                f"pareto.objectives: model '{m.name}' declares no objective '{name}'; "
                f"it declares {declared}"
            )
    if objectives[0] == objectives[1]:
        raise ConfigError(f"pareto.objectives: two different objectives, got {objectives}")
    nsga = _mapping("pareto.nsga2", pa.get("nsga2"))
    _unknown("pareto.nsga2", nsga, NSGA2_KEYS)
    defaults = NSGA2Settings()
    settings = ParetoSettings(
        exact_points=_number("pareto.exact_points", pa.get("exact_points", 201), True, 2),
        nsga2=NSGA2Settings(
            _number(
                "pareto.nsga2.population", nsga.get("population", defaults.population), True, 4
            ),
            _number(
                "pareto.nsga2.generations", nsga.get("generations", defaults.generations), True, 1
            ),
            _number("pareto.nsga2.seed", nsga.get("seed", defaults.seed), True, 0),
        ),
        refine=_flag("pareto.refine", pa.get("refine", True)),
        reference_margin=_number(
            "pareto.reference_margin", pa.get("reference_margin", 0.1), minimum=0.0
        ),
        choose=pa.get("choose", "knee"),
    )
    parse_rule(settings.choose, tuple(objectives))
    return ProblemSpec(model, (objectives[0], objectives[1])), settings


def study_from_dict(doc: Mapping, name: str = "study") -> StudyConfig:
    """Check a study document and return what to run; ConfigError names the bad key."""
    if not isinstance(doc, Mapping):
        raise ConfigError(f"study file: must be a mapping of keys, got {type(doc).__name__}")
    _unknown("", doc, TOP_KEYS)
    kind = doc.get("study")
    if not isinstance(kind, str) or kind not in ("sweep", "pareto"):
        raise ConfigError(f"study: must be 'sweep' or 'pareto', got {kind!r}")
    executor = doc.get("executor", "inprocess") or "inprocess"
    if not isinstance(executor, str) or not (
        executor in ("inprocess", "pool", "ray") or executor.startswith("ray:")
    ):
        raise ConfigError(
            f"executor: '{executor}' is not known; use inprocess, pool, ray or ray:<address>"
        )
    workers = doc.get("workers")
    workers = None if workers is None else _number("workers", workers, True, 1)
    model = _model(doc)
    config = StudyConfig(
        kind,
        _text("name", doc.get("name"), name) or name,
        _text("title", doc.get("title")),
        executor,
        workers,
    )
    if kind == "sweep":
        config.sweep = _sweep(doc, model)
    else:
        config.problem, config.pareto = _pareto(doc, model)
    return config


def load_study(path: str | Path) -> StudyConfig:
    """Read and check a study YAML file (its stem names the outputs)."""
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"study file '{path}' does not exist")
    try:
        doc = yaml.safe_load(check_yaml_names(path.read_text(), str(path)))
    except yaml.YAMLError as exc:
        raise ConfigError(f"study file '{path}' is not valid YAML: {exc}") from exc
    return study_from_dict(doc or {}, path.stem)
