"""Plausible ranges of received values, against hand-computed limits."""

from __future__ import annotations

import math

import pytest

from chem_apc.models import Variable, create_model
from chem_apc.models.plausibility import (
    MEASUREMENT_MARGIN,
    READBACK_MARGIN,
    implausible,
    plausible_range,
)


def test_bounded_variable_is_widened_by_the_margin_of_its_span():
    t = Variable("T", "K", 300.0, 400.0, 350.0)
    assert plausible_range(t, 0.5) == pytest.approx((250.0, 450.0))


def test_unbounded_side_is_a_wide_span_around_the_nominal():
    f = Variable("F", "m3/h", 0.0, math.inf, 2.0)
    lower, upper = plausible_range(f, 0.5)
    assert lower == pytest.approx(-1.0)  # 0 - 0.5 x max(|2|, 1)
    assert upper == pytest.approx(2.0 + 1e6 * 2.0)


def test_absurd_finite_values_are_refused_and_named():
    model = create_model("nonlinear_cstr")
    y = model.nominal_state()
    assert implausible(y, model.outputs, MEASUREMENT_MARGIN) == []
    bad = y.copy()
    bad[1] = 1e300
    problems = implausible(bad, model.outputs, MEASUREMENT_MARGIN)
    assert len(problems) == 1 and problems[0].startswith(f"{model.output_names[1]} = 1e+300")
    nan = y.copy()
    nan[0] = math.nan
    assert "not finite" in implausible(nan, model.outputs, MEASUREMENT_MARGIN)[0]


def test_readback_outside_the_valve_travel_is_refused():
    model = create_model("nonlinear_cstr")
    lower, upper = model.bounds("inputs")
    assert implausible(upper, model.inputs, READBACK_MARGIN) == []
    over = upper + 1e-3 * (upper - lower)
    assert len(implausible(over, model.inputs, READBACK_MARGIN)) == model.nu


def test_notebook_counts_repeats_and_bounds_a_flood():
    from chem_apc.ros.messages import NoteBook

    notes = NoteBook(max_notes=3, max_chars=50)
    for i in range(1000):
        notes.add("mv refused: not finite")
        notes.add(f"value {i} outside its range")
    notes.add("x" * 500)
    lines = notes.lines()
    assert lines[0] == "mv refused: not finite (x1000)"
    assert lines[1:3] == ["value 0 outside its range", "value 1 outside its range"]
    assert lines[3] == "... and 999 more notes"
    assert len("; ".join(lines)) < 200
    notes.clear()
    assert not notes and notes.lines() == []
