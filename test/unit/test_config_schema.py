"""The generic parameter schema: finiteness, repeated names, explicit empty arrays."""

from __future__ import annotations

import math

import pytest

from chem_apc.config.schema import ParamSpec, Schema
from chem_apc.errors import ConfigError


def _schema(*specs):
    return Schema("node", specs)


def test_infinite_doubles_are_refused_unless_the_spec_allows_them():
    strict = _schema(ParamSpec("duration", "double", 1.0))
    with pytest.raises(ConfigError, match="'duration' must be finite"):
        strict.validate({"duration": math.inf})
    arrays = _schema(ParamSpec("noise", "double_array", ()))
    with pytest.raises(ConfigError, match="'noise' must be finite"):
        arrays.validate({"noise": [0.1, -math.inf]})
    limits = _schema(ParamSpec("cv_upper", "double_array", (), allow_infinite=True))
    assert limits.validate({"cv_upper": [math.inf, 3.0]})["cv_upper"] == (math.inf, 3.0)


def test_nan_is_refused_even_where_infinity_is_allowed():
    limits = _schema(ParamSpec("cv_upper", "double_array", (), allow_infinite=True))
    with pytest.raises(ConfigError, match="NaN"):
        limits.validate({"cv_upper": [math.nan]})


def test_repeated_names_are_refused_where_names_must_be_unique():
    names = _schema(ParamSpec("cv_names", "string_array", (), unique=True))
    with pytest.raises(ConfigError, match=r"must not repeat names, got \['T'\]"):
        names.validate({"cv_names": ["T", "C", "T"]})
    schedule = _schema(ParamSpec("variables", "string_array", ()))
    assert schedule.validate({"variables": ["C_in", "C_in"]})["variables"] == ("C_in", "C_in")


def test_explicit_empty_array_from_rcl_is_the_empty_default():
    # rcl hands an explicit `[]` of a params file over as a value that is not set (None).
    schema = _schema(ParamSpec("initial_state", "double_array", (1.0, 2.0)))
    assert schema.validate({"initial_state": None})["initial_state"] == ()
    assert schema.validate({"initial_state": []})["initial_state"] == ()


def test_runtime_change_to_infinity_is_refused_with_a_reason():
    schema = _schema(ParamSpec("rate", "double", 1.0))
    assert "finite" in schema.change_reason({"rate": 1.0}, {"rate": math.inf})
