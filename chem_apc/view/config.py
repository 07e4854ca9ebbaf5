"""The schema of apc_view_node (the operator's live view), in the core like every node's."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from chem_apc.config.schema import ParamSpec, Schema


def _ports_differ(values: Mapping[str, Any]) -> str | None:
    if values["foxglove_port"] and values["foxglove_port"] == values["port"]:
        return "'foxglove_port' must differ from 'port' (or be 0: no Foxglove server)"
    return None


VIEW_SPECS = (
    ParamSpec(
        "units",
        "string_array",
        ("/cstr",),
        "the plant units shown, by namespace (each with its controller, plant and RTO)",
        read_only=True,
        unique=True,
    ),
    ParamSpec(
        "host",
        "string",
        "127.0.0.1",
        "address the page is served on; anything but the loopback exposes the process "
        "values to the network (read without a token)",
        read_only=True,
    ),
    ParamSpec(
        "port",
        "integer",
        8770,
        "TCP port of the page; 0: any free port",
        lower=0,
        upper=65535,
        read_only=True,
    ),
    ParamSpec(
        "history_s",
        "double",
        7200.0,
        "trend length (sim time) kept and drawn",
        "s",
        lower=1.0,
        upper=7.0 * 86400.0,
        read_only=True,
    ),
    ParamSpec(
        "token_file",
        "string",
        "",
        "file whose first line is the token a change needs; empty: a new token, printed "
        "at start with the page's address",
        read_only=True,
    ),
    ParamSpec(
        "parameter_period_s",
        "double",
        2.0,
        "wall-clock period of reading each controller's parameters (limits, modes, source)",
        "s",
        lower=0.1,
        upper=3600.0,
        read_only=True,
    ),
    ParamSpec(
        "service_timeout_s",
        "double",
        5.0,
        "wall-clock time a parameter service may take to answer before the page says so",
        "s",
        lower=0.1,
        upper=60.0,
    ),
    ParamSpec(
        "foxglove_port",
        "integer",
        0,
        "0: off; else the port of a Foxglove WebSocket server (foxglove-sdk) on 'host' "
        "relaying the units' topics (raw CDR, ROS 2 schemas)",
        lower=0,
        upper=65535,
        read_only=True,
    ),
)

VIEW_SCHEMA = Schema("apc_view_node", VIEW_SPECS, (_ports_differ,))
