"""The virtual DCS's configuration (``config/virtual_dcs_cstr.yaml``), validated.

::

    model: nonlinear_cstr
    endpoint: opc.tcp://127.0.0.1:4840/chem_apc/dcs
    real_time_factor: 1.0       # simulated seconds per wall-clock second
    scan_s: 1.0                 # DCS scan period [simulated s]
    watchdog_scans: 10          # scans without a heartbeat change that shed the APC
    initial_state: [5.0, 360.0]
    initial_input: [0.131, 105.0]
    measurement_noise_std: [0.0, 0.0]
    seed: 0
    loops:                      # one per model input: its tag and actuator dynamics
      - {name: F, tag: FIC101, tau_s: 4.0, lambda_s: 3.0}
    cvs:                        # one per model output
      - {name: C, tag: AI101}
    disturbances:
      - {name: C_in, tag: AI100}
    security:
      certificate: ""           # the DCS's certificate (DER) and key (PEM)
      private_key: ""
      trusted_dir: ""           # folder of trusted client certificates
      users: {}                 # user name -> password; empty: no user tokens
      allow_insecure_connection: false   # true: also serve None security and anonymous

Every tag is a string node id in namespace 2 (``ns=2;s=<tag>.PV``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

NAMESPACE_URI = "urn:chem_apc:virtual_dcs:tags"
APPLICATION_URI = "urn:chem_apc:virtual_dcs"


@dataclass(frozen=True)
class LoopSpec:
    name: str
    tag: str
    tau_s: float = 4.0
    lambda_s: float = 3.0


@dataclass(frozen=True)
class TagSpec:
    name: str
    tag: str


@dataclass(frozen=True)
class DcsSecurity:
    certificate: str = ""
    private_key: str = ""
    trusted_dir: str = ""
    users: dict[str, str] = field(default_factory=dict)
    allow_insecure_connection: bool = False

    def check(self) -> None:
        if not self.allow_insecure_connection and not (self.certificate and self.private_key):
            raise ConfigError(
                "virtual DCS: security needs 'certificate' and 'private_key' (make them with "
                "chem_apc_certs --server), or 'allow_insecure_connection: true' for a "
                "demo without encryption"
            )
        if self.certificate and not self.trusted_dir:
            raise ConfigError(
                "virtual DCS: 'trusted_dir' (the folder of trusted client certificates) is "
                "needed with a certificate"
            )


@dataclass(frozen=True)
class DcsConfig:
    model: str
    endpoint: str
    real_time_factor: float
    scan_s: float
    watchdog_scans: int
    loops: tuple[LoopSpec, ...]
    cvs: tuple[TagSpec, ...]
    disturbances: tuple[TagSpec, ...]
    security: DcsSecurity
    initial_state: tuple[float, ...] = ()
    initial_input: tuple[float, ...] = ()
    measurement_noise_std: tuple[float, ...] = ()
    seed: int = 0
    model_parameters: dict[str, float] = field(default_factory=dict)

    def check_against(self, model: ProcessModel) -> None:
        for what, given, names in (
            ("loops", [s.name for s in self.loops], model.input_names),
            ("cvs", [s.name for s in self.cvs], model.output_names),
        ):
            if sorted(given) != sorted(names):
                raise ConfigError(f"virtual DCS '{what}' names {given}; the model needs {names}")
        unknown = [s.name for s in self.disturbances if s.name not in model.disturbance_names]
        if unknown:
            raise ConfigError(f"virtual DCS 'disturbances' {unknown} are not in the model")


KNOWN = {
    "model",
    "endpoint",
    "real_time_factor",
    "scan_s",
    "watchdog_scans",
    "loops",
    "cvs",
    "disturbances",
    "security",
    "initial_state",
    "initial_input",
    "measurement_noise_std",
    "seed",
    "model_parameters",
}


def _tags(entries: Any, key: str) -> tuple[TagSpec, ...]:
    try:
        return tuple(TagSpec(str(e["name"]), str(e["tag"])) for e in entries or [])
    except (KeyError, TypeError) as exc:
        raise ConfigError(f"virtual DCS '{key}': each entry needs 'name' and 'tag'") from exc


def _loops(entries: Any) -> tuple[LoopSpec, ...]:
    out = []
    for e in entries or []:
        if not isinstance(e, dict) or "name" not in e or "tag" not in e:
            raise ConfigError("virtual DCS 'loops': each entry needs 'name' and 'tag'")
        spec = LoopSpec(
            str(e["name"]), str(e["tag"]), float(e.get("tau_s", 4.0)), float(e.get("lambda_s", 3.0))
        )
        if spec.tau_s <= 0 or spec.lambda_s <= 0:
            raise ConfigError(f"virtual DCS loop '{spec.name}': tau_s and lambda_s must be > 0")
        out.append(spec)
    return tuple(out)


def _parameters(entries: Any) -> dict[str, float]:
    """``model_parameters``: the plant's constants where they differ from the model's (the
    plant-model mismatch an RTO adapts to); names are checked when the model is built."""
    if entries is None:
        return {}
    if not isinstance(entries, dict):
        raise ConfigError("virtual DCS 'model_parameters': expected a mapping of name: value")
    try:
        return {str(k): float(v) for k, v in entries.items()}
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"virtual DCS 'model_parameters': {exc}; give numbers") from exc


def dcs_config_from_dict(data: dict[str, Any]) -> DcsConfig:
    """Validate the YAML's contents; :class:`ConfigError` names the bad key."""
    if not isinstance(data, dict):
        raise ConfigError("virtual DCS config: expected a mapping")
    unknown = sorted(set(data) - KNOWN)
    if unknown:
        raise ConfigError(f"virtual DCS config: unknown keys {unknown}; known {sorted(KNOWN)}")
    sec = dict(data.get("security") or {})
    bad = sorted(set(sec) - set(DcsSecurity.__dataclass_fields__))
    if bad:
        raise ConfigError(f"virtual DCS 'security': unknown keys {bad}")
    security = DcsSecurity(
        str(sec.get("certificate", "")),
        str(sec.get("private_key", "")),
        str(sec.get("trusted_dir", "")),
        {str(k): str(v) for k, v in (sec.get("users") or {}).items()},
        bool(sec.get("allow_insecure_connection", False)),
    )
    cfg = DcsConfig(
        model=str(data.get("model", "")),
        endpoint=str(data.get("endpoint", "opc.tcp://127.0.0.1:4840/chem_apc/dcs")),
        real_time_factor=float(data.get("real_time_factor", 1.0)),
        scan_s=float(data.get("scan_s", 1.0)),
        watchdog_scans=int(data.get("watchdog_scans", 10)),
        loops=_loops(data.get("loops")),
        cvs=_tags(data.get("cvs"), "cvs"),
        disturbances=_tags(data.get("disturbances"), "disturbances"),
        security=security,
        initial_state=tuple(float(v) for v in data.get("initial_state") or ()),
        initial_input=tuple(float(v) for v in data.get("initial_input") or ()),
        measurement_noise_std=tuple(float(v) for v in data.get("measurement_noise_std") or ()),
        seed=int(data.get("seed", 0)),
        model_parameters=_parameters(data.get("model_parameters")),
    )
    if not cfg.model:
        raise ConfigError("virtual DCS config: 'model' is required")
    if cfg.real_time_factor <= 0 or cfg.scan_s <= 0 or cfg.watchdog_scans < 1:
        raise ConfigError(
            "virtual DCS config: real_time_factor and scan_s must be > 0, watchdog_scans >= 1"
        )
    return cfg


def load_dcs_config(path: str | Path) -> DcsConfig:
    path = Path(path)
    if not path.is_file():
        raise ConfigError(f"virtual DCS config '{path}' not found")
    with path.open() as fh:
        return dcs_config_from_dict(yaml.safe_load(fh))
