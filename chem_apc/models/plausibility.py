"""Physical plausibility of received values: the model's limits, widened by a margin.

A finite value can still be absurd (a sensor fault reading 1e300 passes a finiteness
check and would wreck an estimator). Every value a node receives is therefore checked
against a range derived from the model's declared variables:

* measurements (noisy, may briefly leave the operating limits): the variable's physical
  limits widened on each side by ``MEASUREMENT_MARGIN`` x its scale (the span between
  finite limits, else max(|nominal|, 1));
* readbacks of manipulated variables (a valve position cannot leave its travel): the
  limits widened by ``READBACK_MARGIN`` x scale, a rounding allowance;
* a side with no finite limit: nominal +- ``UNBOUNDED_SPAN`` x scale.

A value outside its range is refused like a NaN: held, with a diagnostic naming the
variable, its value and the range, and never passed on to an estimator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from chem_apc.models.base import Variable

MEASUREMENT_MARGIN = 0.5
"""Measurements: plausible within the physical limits +- 50 % of the variable's scale."""
READBACK_MARGIN = 1e-6
"""MV readbacks: plausible within the MV's limits +- 1e-6 of its scale (rounding only)."""
UNBOUNDED_SPAN = 1e6
"""A side without a finite limit: plausible within nominal +- 1e6 x scale."""


def plausible_range(variable: Variable, margin: float) -> tuple[float, float]:
    """The (lower, upper) plausible values of ``variable`` with ``margin`` x its scale."""
    scale = variable.scale
    widen = margin * scale
    lower = (
        variable.lower - widen
        if math.isfinite(variable.lower)
        else variable.nominal - UNBOUNDED_SPAN * scale
    )
    upper = (
        variable.upper + widen
        if math.isfinite(variable.upper)
        else variable.nominal + UNBOUNDED_SPAN * scale
    )
    return lower, upper


def plausible_bounds(variables: Sequence[Variable], margin: float) -> tuple[np.ndarray, np.ndarray]:
    """Element-wise plausible lower and upper values of ``variables``."""
    pairs = [plausible_range(v, margin) for v in variables]
    return np.array([p[0] for p in pairs], float), np.array([p[1] for p in pairs], float)


def implausible(values: Sequence[float], variables: Sequence[Variable], margin: float) -> list[str]:
    """One line per value that is not finite or lies outside its plausible range."""
    problems = []
    for value, variable in zip(values, variables, strict=True):
        lower, upper = plausible_range(variable, margin)
        if not math.isfinite(value):
            problems.append(f"{variable.name} = {value!r} is not finite")
        elif not lower <= value <= upper:
            problems.append(
                f"{variable.name} = {value:.6g} {variable.unit} is outside its plausible "
                f"range [{lower:.6g}, {upper:.6g}]"
            )
    return problems
