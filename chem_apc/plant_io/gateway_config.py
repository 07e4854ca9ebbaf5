"""Parameters of ``opcua_gateway_node`` (the schema lives in the core, as for every node)."""

from __future__ import annotations

from pathlib import Path

from chem_apc.config.schema import MODEL_SELECTION_SPECS, REQUIRED, ParamSpec, Schema
from chem_apc.errors import ConfigError

REENGAGE_CHOICES = ("operator", "auto")

GATEWAY_SPECS = MODEL_SELECTION_SPECS + (
    ParamSpec(
        "tag_map",
        "string",
        REQUIRED,
        "tag map YAML (chem_apc.plant_io.tagmap): a path, or a file name in the package's config/",
        read_only=True,
    ),
    ParamSpec(
        "endpoint",
        "string",
        "opc.tcp://127.0.0.1:4840/chem_apc/dcs",
        "the DCS's OPC UA endpoint",
        read_only=True,
    ),
    ParamSpec(
        "security.certificate",
        "string",
        "",
        "client certificate (DER or PEM) for Basic256Sha256 Sign&Encrypt",
        read_only=True,
    ),
    ParamSpec("security.private_key", "string", "", "client private key (PEM)", read_only=True),
    ParamSpec(
        "security.server_certificate",
        "string",
        "",
        "the DCS's certificate, pinned; empty: taken from the endpoint (trust on first use)",
        read_only=True,
    ),
    ParamSpec("security.username", "string", "", "OPC UA user name; empty: none", read_only=True),
    ParamSpec(
        "security.password_file",
        "string",
        "",
        "file holding the OPC UA password (first line); never the password in the YAML",
        read_only=True,
    ),
    ParamSpec(
        "allow_insecure_connection",
        "bool",
        False,
        "true: connect without encryption and anonymously when no certificate is given "
        "(demos only; a plant's DCS should refuse it)",
        read_only=True,
    ),
    ParamSpec(
        "duration",
        "double",
        0.0,
        "the gateway exits (code 0) when its clock (the DCS's, else the wall clock since it "
        "started) reaches this time: the end of a scenario run; 0: runs until stopped",
        "s",
        lower=0.0,
        upper=1.0e9,
        read_only=True,
    ),
    ParamSpec(
        "controller_node",
        "string",
        "mpc_node",
        "the controller (same namespace) whose 'enabled', 'cv_out_of_objective' and "
        "'mv_out_of_service' the gateway sets from the DCS's state; empty: none",
        read_only=True,
    ),
    ParamSpec(
        "controller_timeout_cycles",
        "integer",
        2,
        "the heartbeat is written only while the controller is alive: a status on the "
        "status topic of 'controller_node' (<node>/status) within this many control cycles "
        "(so a dead controller or a cut link to its host sheds the APC on the DCS's watchdog)",
        "cycles",
        lower=1,
        upper=1000,
    ),
    ParamSpec(
        "stale_after_cycles",
        "integer",
        3,
        "a tag whose source timestamp has not advanced for this many control cycles is stale",
        "cycles",
        lower=1,
        upper=1000,
    ),
    ParamSpec(
        "confirm_timeout_s",
        "double",
        2.0,
        "wall-clock time within which a written setpoint must come back on its readback tag",
        "s",
        lower=0.01,
        upper=600.0,
    ),
    ParamSpec(
        "failed_writes_to_shed",
        "integer",
        3,
        "consecutive refused or unconfirmed writes of one MV after which the gateway stops "
        "its heartbeat so that the DCS sheds the APC",
        "writes",
        lower=1,
        upper=1000,
    ),
    ParamSpec(
        "reengage",
        "string",
        "operator",
        "after APC off or shed: 'operator' (only the operator's APC-on request on the DCS "
        "brings it back) or 'auto' (the gateway requests APC on after "
        "'reengage_after_good_cycles' good cycles)",
        choices=REENGAGE_CHOICES,
    ),
    ParamSpec(
        "reengage_after_good_cycles",
        "integer",
        5,
        "reengage 'auto': consecutive cycles with a live connection and every CV and MV "
        "readback valid before the APC-on request",
        "cycles",
        lower=1,
        upper=100000,
    ),
    ParamSpec(
        "mv_lower",
        "double_array",
        (),
        "operating lower limits of the MVs written [input units]; empty: the model's",
        read_only=True,
        allow_infinite=True,
    ),
    ParamSpec(
        "mv_upper",
        "double_array",
        (),
        "operating upper limits of the MVs written [input units]; empty: the model's",
        read_only=True,
        allow_infinite=True,
    ),
    ParamSpec(
        "mv_rate",
        "double_array",
        (),
        "largest change of a written setpoint per control interval [input units]; empty: "
        "the model's rate limits x sample time",
        read_only=True,
        allow_infinite=True,
    ),
)

GATEWAY_SCHEMA = Schema("opcua_gateway_node", GATEWAY_SPECS)


def resolve_config_path(given: str, share_config: Path | None) -> Path:
    """``given`` as a path, else as a file in the package's installed ``config/``."""
    path = Path(given).expanduser()
    if path.is_file():
        return path
    if share_config is not None and (share_config / given).is_file():
        return share_config / given
    raise ConfigError(
        f"'{given}' not found (looked at the path and in {share_config}); give an absolute path"
    )


def read_password(path: str) -> str:
    """The first line of the password file; '' when no file is named."""
    if not path:
        return ""
    try:
        return Path(path).read_text().splitlines()[0].strip()
    except (OSError, IndexError) as exc:
        raise ConfigError(
            f"'security.password_file' {path}: cannot read a password ({exc})"
        ) from exc
