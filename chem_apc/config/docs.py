"""The parameter tables of docs/nodes.md, generated from the nodes' schemas.

Each node's schema lives in the core; this module renders it as a markdown table and
rewrites the page's tables between markers, so the documentation cannot drift from
what the nodes declare::

    <!-- params:plant_sim_node -->
    | parameter | type | default | unit | range | run-time | meaning |
    ...
    <!-- /params -->

``python -m chem_apc.config.docs docs/nodes.md`` rewrites the tables in place;
``--check`` exits 1 (naming the node) when a table differs from its schema.
"""

from __future__ import annotations

import argparse
import importlib
import math
import re
import sys
from collections.abc import Callable
from pathlib import Path

from chem_apc.config.schema import ParamSpec, Schema

NODE_SCHEMAS: dict[str, str] = {
    "plant_sim_node": "chem_apc.sim.config:PLANT_SCHEMA",
    "mpc_node": "chem_apc.control.config:MPC_DOC_SCHEMA",
    "setpoint_node": "chem_apc.config.setpoint:SETPOINT_SCHEMA",
    "rto_node": "chem_apc.optimization.config:RTO_DOC_SCHEMA",
    "rl_policy_node": "chem_apc.learning.controller:rl_policy_schema",
    "pid_node": "chem_apc.control.pid_config:PID_NODE_SCHEMA",
    "step_test_node": "chem_apc.identification.step_test:step_test_schema",
    "opcua_gateway_node": "chem_apc.plant_io.gateway_config:GATEWAY_SCHEMA",
}
"""Node name -> ``module:attribute`` of its schema (a Schema, or a callable returning one)."""

MARKER = re.compile(r"<!-- params:(?P<node>[\w]+) -->\n(?P<body>.*?)<!-- /params -->", re.S)


def register_node_schema(node: str, target: str) -> None:
    """Document ``node`` from the schema at ``target`` (``"package.module:NAME"``)."""
    NODE_SCHEMAS[node] = target


def node_schema(node: str) -> Schema:
    """The schema documented for ``node``."""
    module, _, attribute = NODE_SCHEMAS[node].partition(":")
    found = getattr(importlib.import_module(module), attribute)
    return found() if isinstance(found, Callable) and not isinstance(found, Schema) else found


def _number(value: float) -> str:
    if isinstance(value, float) and math.isinf(value):
        return "inf" if value > 0 else "-inf"
    return f"{value:g}"


def _default(spec: ParamSpec) -> str:
    if spec.required:
        return "required"
    value = spec.default
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_number(v) if isinstance(v, float) else str(v) for v in value) + "]"
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float):
        return _number(value)
    return f"'{value}'" if isinstance(value, str) else str(value)


def _range(spec: ParamSpec) -> str:
    """The range that the schema enforces: ``L .. U`` with both ends, ``L .. inf`` only
    where ``inf`` is accepted, else ``>= L`` / ``<= U`` (finite); ``> L`` for an open end."""
    if spec.choices:
        return ", ".join(spec.choices)
    infinite = spec.allow_infinite and spec.kind.startswith("double")
    low = None if spec.lower is None else _number(spec.lower)
    high = None if spec.upper is None else _number(spec.upper)
    if low is None and high is None:
        return "-inf .. inf" if infinite else ""
    if low is not None and high is not None:
        return f"> {low}, <= {high}" if spec.lower_open else f"{low} .. {high}"
    if low is not None:
        if infinite:
            return f"> {low} .. inf" if spec.lower_open else f"{low} .. inf"
        return f"> {low}" if spec.lower_open else f">= {low}"
    return f"-inf .. {high}" if infinite else f"<= {high}"


def markdown_table(schema: Schema) -> str:
    """The schema as a markdown table, one row per parameter, in declaration order."""
    rows = [
        "| parameter | type | default | unit | range | run-time | meaning |",
        "|---|---|---|---|---|---|---|",
    ]
    for spec in schema:
        meaning = spec.description.replace("|", "\\|")
        rows.append(
            f"| `{spec.name}` | {spec.kind} | {_default(spec)} | {spec.unit} | "
            f"{_range(spec)} | {'read-only' if spec.read_only else 'tunable'} | {meaning} |"
        )
    return "\n".join(rows) + "\n"


def render(text: str) -> str:
    """``text`` with every marked table regenerated from its node's schema."""

    def _table(match: re.Match) -> str:
        node = match.group("node")
        return f"<!-- params:{node} -->\n{markdown_table(node_schema(node))}<!-- /params -->"

    return MARKER.sub(_table, text)


def stale_tables(text: str) -> list[str]:
    """Nodes whose marked table differs from their schema."""
    return [
        m.group("node")
        for m in MARKER.finditer(text)
        if m.group("body") != markdown_table(node_schema(m.group("node")))
    ]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("files", nargs="+", type=Path, help="markdown files with markers")
    parser.add_argument("--check", action="store_true", help="exit 1 if a table is stale")
    args = parser.parse_args(argv)
    status = 0
    for path in args.files:
        text = path.read_text()
        if args.check:
            for node in stale_tables(text):
                print(
                    f"{path}: the '{node}' parameter table differs from its schema; run "
                    f"python -m chem_apc.config.docs {path}",
                    file=sys.stderr,
                )
                status = 1
        else:
            path.write_text(render(text))
    return status


if __name__ == "__main__":
    raise SystemExit(main())
