"""The parameter tables of docs/nodes.md are the nodes' schemas, and the schemas are what the
nodes declare (table, descriptor ranges): a changed spec fails here until the page is
regenerated with ``python -m chem_apc.config.docs docs/nodes.md``."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import pytest

from chem_apc.config.docs import (
    MARKER,
    NODE_SCHEMAS,
    markdown_table,
    node_schema,
    render,
    stale_tables,
)
from chem_apc.config.schema import Schema

README = Path(__file__).resolve().parents[2] / "docs" / "nodes.md"


def test_every_documented_node_has_its_generated_table_in_the_readme():
    text = README.read_text()
    marked = {m.group("node") for m in MARKER.finditer(text)}
    assert marked == set(NODE_SCHEMAS), (marked, set(NODE_SCHEMAS))
    assert stale_tables(text) == [], "run: python -m chem_apc.config.docs docs/nodes.md"


def test_a_changed_spec_makes_its_table_stale():
    text = README.read_text()
    schema = node_schema("mpc_node")
    changed = Schema(
        "mpc_node",
        [dataclasses.replace(s, upper=2.0e6) if s.name == "cv_weights" else s for s in schema],
    )
    assert markdown_table(changed) != markdown_table(schema)
    assert "| `cv_weights` | double_array | [] |  | 0 .. 1e+06 | tunable |" in text
    assert render(text) == text  # regenerating a fresh README changes nothing


@pytest.mark.parametrize("model", ["nonlinear_cstr", "distillation_column"])
def test_documented_schemas_are_the_ones_the_nodes_use(model):
    from chem_apc.control.config import mpc_node_schema
    from chem_apc.models import create_model
    from chem_apc.sim.config import plant_schema_for

    plant, _, _ = plant_schema_for({"model": model})
    mpc = mpc_node_schema(create_model(model))
    for node, used in (("plant_sim_node", plant), ("mpc_node", mpc)):
        documented = node_schema(node)
        for spec in documented:
            assert used.specs[spec.name] == spec, (node, spec.name)
        extra = [n for n in used.specs if n not in documented.specs]
        assert all(n.startswith(("model_parameters.", "disturbances.")) for n in extra), extra


def test_descriptor_ranges_come_from_the_schema():
    from chem_apc.ros.params import _descriptor

    for node in NODE_SCHEMAS:
        for spec in node_schema(node):
            d = _descriptor(spec)
            if spec.kind == "double" and d.floating_point_range:
                r = d.floating_point_range[0]
                assert (r.from_value, r.to_value) == (spec.lower, spec.upper), spec.name
            if spec.kind == "integer" and spec.lower is not None and spec.upper is not None:
                r = d.integer_range[0]
                assert (r.from_value, r.to_value) == (spec.lower, spec.upper), spec.name
            assert d.read_only == spec.read_only


def test_runner_settings_table_in_docs_is_current():
    """docs/runner.md shows chem_apc.ros.runner_scenario.settings_table() verbatim
    (regenerate: paste its output into the 'Settings' section)."""
    from chem_apc.ros.runner_scenario import settings_table

    assert settings_table() in (README.parent / "runner.md").read_text()
