"""rto_node's configuration in the core: validated key by key, refused with reasons."""

from __future__ import annotations

import pytest

from chem_apc.errors import ConfigError
from chem_apc.optimization.config import rto_from_config, rto_schema_for


def test_defaults_and_model_parameters_are_declared():
    schema, values, model = rto_schema_for({"model": "cstr_rto"})
    assert values["model_parameters.feed_price"] == 50.0
    assert schema.specs["model_parameters.feed_price"].unit == "$/kg"
    assert not schema.specs["model_parameters.feed_price"].read_only
    rto = rto_from_config(model, values)
    assert rto.settings.target_names == ("T", "F")  # empty: every input
    assert rto.settings.trigger == "period" and rto.settings.period_steps == 30


def test_overrides_become_the_model_and_the_defaults():
    _, values, model = rto_schema_for({"model": "cstr_rto", "model_parameters.V": 12.0})
    assert model.p["V"] == 12.0 and values["model_parameters.V"] == 12.0


@pytest.mark.parametrize(
    ("given", "reason"),
    [
        ({"target_names": ["flow"]}, "each must be an input or an output"),
        ({"target_names": ["T", "F"], "max_target_move": [1.0]}, "one value per target"),
        ({"limit_names": ["F"], "limit_lower": [1.0]}, "same length"),
        ({"limit_names": ["F"], "limit_lower": [2.0], "limit_upper": [1.0]}, "lower 2.0 > upper"),
        ({"trigger": "hourly"}, "must be one of"),
        ({"period_steps": 0}, ">= 1"),
        ({"model_parameters.feed_price": float("nan")}, "finite|NaN"),
        ({"feed_price": 60.0}, "unknown parameter"),
        (
            {"estimated_parameters": ["A9"], "estimation_outputs": ["conversion"]},
            "no such parameter",
        ),
        ({"ss_noise_floor": [1e-6]}, "one value per ss variable"),
    ],
)
def test_bad_configurations_are_refused_with_a_reason(given, reason):
    with pytest.raises(ConfigError, match=reason):
        _, values, model = rto_schema_for({"model": "cstr_rto", **given})
        rto_from_config(model, values)


def test_a_run_time_change_is_checked_by_the_schema():
    schema, values, _ = rto_schema_for({"model": "cstr_rto"})
    assert schema.change_reason(values, {"model_parameters.feed_price": 60.0}) is None
    assert "read-only" in schema.change_reason(values, {"target_names": ("T",)})
    assert "same length" in schema.change_reason(values, {"limit_names": ("F",)})
