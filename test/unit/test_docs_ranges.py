"""The ranges the tables of docs/nodes.md state are the ones the schemas enforce (issue 22: the
tables said "0 .. inf" for `duration` and `mv_rate_limits`, which refuse inf)."""

from __future__ import annotations

import math

import pytest

from chem_apc.config.docs import NODE_SCHEMAS, _range, node_schema


def _value(spec, x):
    return (x,) if spec.kind.endswith("_array") else x


def _numeric_specs():
    for node in sorted(NODE_SCHEMAS):
        for spec in node_schema(node):
            if spec.kind in ("double", "double_array"):
                yield pytest.param(spec, id=f"{node}.{spec.name}")


@pytest.mark.parametrize("spec", list(_numeric_specs()))
def test_a_stated_range_is_the_enforced_range(spec):
    stated = _range(spec)
    accepts = lambda x: spec.check(_value(spec, x))[1] is None  # noqa: E731
    assert accepts(math.inf) == ("inf" in stated.replace("-inf", "")), stated
    assert accepts(-math.inf) == ("-inf" in stated), stated
    if spec.lower is not None:
        assert accepts(spec.lower) == (not stated.startswith("> ")), stated
        assert not accepts(spec.lower - max(1.0, abs(spec.lower)))
    if spec.upper is not None:
        assert accepts(spec.upper)
        assert not accepts(spec.upper + max(1.0, abs(spec.upper)))
