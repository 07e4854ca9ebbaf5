"""The public safety filter: no out-of-bounds or over-rate move ever gets through.

Property tests over random limits, random controllers (any proposal, NaN and infinities
included, fed back in closed loop) and random out-of-service sets, checked against the
limits directly (not against the filter's own arithmetic).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from chem_apc.control.safety import SafetyFilter
from chem_apc.errors import ConfigError

TOL = 1e-9  # rounding of u_prev + rate


@st.composite
def limits(draw):
    nu = draw(st.integers(1, 4))
    centre = draw(st.lists(st.floats(-1e3, 1e3), min_size=nu, max_size=nu))
    span = draw(st.lists(st.floats(0.0, 1e3), min_size=nu, max_size=nu))
    rate = draw(st.lists(st.floats(1e-3, 1e3), min_size=nu, max_size=nu))
    lo = np.array(centre) - np.array(span) / 2
    hi = np.array(centre) + np.array(span) / 2
    return lo, hi, np.array(rate)


proposals = st.floats(allow_nan=True, allow_infinity=True, width=64)


@st.composite
def episodes(draw):
    """Limits, a start inside them, a random controller's proposals, out-of-service MVs."""
    lo, hi, rate = draw(limits())
    nu = lo.size
    frac = draw(st.lists(st.floats(0.0, 1.0), min_size=nu, max_size=nu))
    u0 = lo + np.array(frac) * (hi - lo)
    steps = draw(st.lists(st.lists(proposals, min_size=nu, max_size=nu), min_size=1, max_size=8))
    out = draw(st.sets(st.integers(0, nu - 1), max_size=nu - 1))
    return lo, hi, rate, u0, steps, out


def _scale(lo, hi):
    return np.maximum(1.0, np.maximum(np.abs(lo), np.abs(hi)))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(episodes())
def test_no_move_outside_the_limits_or_over_the_rate(episode):
    lo, hi, rate, u, steps, out = episode
    f = SafetyFilter(lo, hi, rate)
    held = {i: float(u[i]) for i in out}
    tol = TOL * _scale(lo, hi)
    for proposal in steps:
        safe, report = f.apply(proposal, u, held)
        assert safe.shape == u.shape and np.all(np.isfinite(safe))
        assert np.all(safe >= lo - tol) and np.all(safe <= hi + tol)
        assert np.all(np.abs(safe - u) <= rate + tol)
        for i, value in held.items():
            assert safe[i] == value  # out of service: does not move at all
        if not np.all(np.isfinite(proposal)):
            assert report.bad_input
        u = safe
    assert sum(f.totals.values()) >= 0


@settings(max_examples=200, deadline=None, derandomize=True)
@given(limits(), st.data())
def test_an_mv_outside_tightened_limits_returns_at_its_rate(lim, data):
    """The limits were tightened around the MV: it moves back at the rate limit, never away,
    and never leaves the physical range."""
    lo, hi, rate = lim
    nu = lo.size
    phys_lo, phys_hi = lo - 2e3, hi + 2e3
    side = data.draw(st.lists(st.sampled_from([-1.0, 1.0]), min_size=nu, max_size=nu))
    gap = data.draw(st.lists(st.floats(0.0, 1e3), min_size=nu, max_size=nu))
    u = np.where(np.array(side) > 0, hi + np.array(gap), lo - np.array(gap))
    f = SafetyFilter(lo, hi, rate, physical_lower=phys_lo, physical_upper=phys_hi)
    proposal = data.draw(st.lists(proposals, min_size=nu, max_size=nu))
    safe, _ = f.apply(proposal, u)
    tol = TOL * _scale(phys_lo, phys_hi)
    assert np.all(safe >= phys_lo - tol) and np.all(safe <= phys_hi + tol)
    assert np.all(np.abs(safe - u) <= rate + tol)
    distance = lambda v: np.maximum(lo - v, 0) + np.maximum(v - hi, 0)  # noqa: E731
    assert np.all(distance(safe) <= distance(u) + tol)


def test_interventions_are_counted_and_named():
    f = SafetyFilter([0.0, -1.0], [1.0, 1.0], [0.1, 0.5], names=("F", "Q"))
    safe, report = f.apply([5.0, 0.2], [0.95, 0.0])
    np.testing.assert_allclose(safe, [1.0, 0.2])
    # F was rate-limited and then clipped: two interventions on one MV, counted once
    assert (report.rate, report.bounds, report.interventions, report.changed) == (1, 1, 1, (0,))
    assert any(m.startswith("F:") for m in report.messages)
    safe, report = f.apply([np.nan, 0.0], [0.5, 0.0])
    assert report.bad_input and np.allclose(safe, [0.5, 0.0])
    assert report.interventions == 2  # the whole move refused: both MVs
    safe, report = f.apply([0.6, 0.3], [0.5, 0.0], held={1: 0.0})
    assert report.held == 1 and safe[1] == 0.0 and report.interventions == 1
    assert f.totals["rate"] == 1 and f.totals["bad_input"] == 1 and f.totals["held"] == 1


def test_limits_are_checked():
    with pytest.raises(ConfigError, match="lower <= upper"):
        SafetyFilter([1.0], [0.0], [1.0])
    with pytest.raises(ConfigError, match="rate limits must be > 0"):
        SafetyFilter([0.0], [1.0], [0.0])
    with pytest.raises(ConfigError, match="physical range"):
        SafetyFilter([0.0], [2.0], [1.0], physical_lower=[0.0], physical_upper=[1.0])
