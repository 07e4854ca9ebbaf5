"""Step-test data: read from a bag, resampled to the controller interval, checked.

A step test's bag (plant_sim_node or the plant gateway, with any controller) holds the
unit's ``measurements`` (the CVs) and ``mv_applied`` (the MVs in force, the valves'
readback). On the sample grid ``t_k = t_0 + k dt`` of the controller interval ``dt``:

* ``y[k]`` is the last measurement at or before ``t_k``;
* ``u[k]`` is the input in force during ``[t_k, t_k + dt)``: the mean of the readbacks
  stamped in ``(t_k, t_k + dt]`` (a readback reports the input of the interval that just
  ended, as plant_sim_node publishes it).

Data that cannot identify a model is refused with :class:`IdentificationRefused`, whose
message names the variable and how to fix the test: an MV that never moved, a CV that sat
at a limit (saturated), or too few samples.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from chem_apc.bags.kpis import context_for, topic_in
from chem_apc.bags.reader import BagData, read_bag
from chem_apc.errors import ChemApcError
from chem_apc.models.base import Variable

SATURATION_FRACTION = 0.05
"""A CV is saturated when more than 5 % of its samples lie at one limit (within
``SATURATION_BAND`` of its range) or at its observed extreme (a clipped sensor)."""
SATURATION_BAND = 1e-3
"""Distance to a limit that counts as 'at the limit': 0.1 % of the CV's range."""
MIN_MOVES = 4
"""An MV must change at least this many times (by more than 1e-6 of its scale)."""


class IdentificationRefused(ChemApcError, ValueError):
    """The data cannot identify the model; the message says why and what to change."""


@dataclass(frozen=True)
class StepTestData:
    """Samples of one unit on the controller's grid.

    Attributes:
        t: sample times [time_unit], shape (N,).
        u: MVs in force during each interval [input units], shape (N, nu).
        y: CVs at each sample [output units], shape (N, ny).
        inputs, outputs: the unit's variables (names, units, limits).
        sample_time: the grid's interval [time_unit].
        time_unit, seconds_per_time_unit: the unit's time axis.
        source: where the data came from (for reports).
    """

    t: np.ndarray
    u: np.ndarray
    y: np.ndarray
    inputs: tuple[Variable, ...]
    outputs: tuple[Variable, ...]
    sample_time: float
    time_unit: str = "min"
    seconds_per_time_unit: float = 60.0
    source: str = ""

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.inputs)

    @property
    def output_names(self) -> tuple[str, ...]:
        return tuple(v.name for v in self.outputs)

    def __len__(self) -> int:
        return len(self.t)

    def segment(self, start: int, stop: int) -> StepTestData:
        """Samples ``start:stop`` as data of their own."""
        return replace(self, t=self.t[start:stop], u=self.u[start:stop], y=self.y[start:stop])


def _grid(t_first: float, t_last: float, dt_s: float) -> np.ndarray:
    count = int(math.floor((t_last - t_first) / dt_s + 1e-9))
    return t_first + dt_s * np.arange(count)


def _interval_means(series, grid_s: np.ndarray, dt_s: float) -> np.ndarray:
    """Mean of the samples stamped in ``(t_k, t_k + dt]``; NaN where there is none."""
    t = series.t_s
    lo = np.searchsorted(t, grid_s + 1e-9 * dt_s, side="left")
    hi = np.searchsorted(t, grid_s + dt_s * (1 + 1e-9), side="right")
    out = np.full((len(grid_s), series.values.shape[1]), np.nan)
    sums = np.vstack([np.zeros(series.values.shape[1]), np.cumsum(series.values, axis=0)])
    ok = hi > lo
    out[ok] = (sums[hi[ok]] - sums[lo[ok]]) / (hi[ok] - lo[ok])[:, None]
    return out


def _variables(names, known: dict[str, Variable]) -> tuple[Variable, ...]:
    return tuple(known.get(n, Variable(n, "")) for n in names)


def from_bag(
    bag: str | Path | BagData,
    namespace: str,
    sample_time: float | None = None,
    mvs: tuple[str, ...] = (),
    cvs: tuple[str, ...] = (),
    scenario: str | Path | None = None,
) -> StepTestData:
    """The unit's step-test data from a bag (see the module docstring).

    Args:
        bag: the bag folder (or an already read bag).
        namespace: the unit's namespace, e.g. ``"/cstr"``.
        sample_time: the controller interval [model time unit]; default the plant's
            measurement interval.
        mvs, cvs: the variables to identify; default every MV and every measurement.
        scenario: the scenario YAML naming the plant model (units, limits); default the
            copy the runner stored in the bag.
    """
    data = bag if isinstance(bag, BagData) else read_bag(bag)
    ctx = context_for(data, namespace, scenario)
    meas = data.get(topic_in(namespace, "measurements"))
    readback = data.get(topic_in(namespace, "mv_applied"))
    if meas is None or readback is None or len(meas) < 3 or len(readback) < 3:
        raise IdentificationRefused(
            f"{data.path}: the bag needs the unit's 'measurements' and 'mv_applied' topics "
            f"under {namespace!r} with samples; it has {sorted(data.series)}"
        )
    seconds = ctx.seconds_per_unit
    dt_plant_s = float(np.median(np.diff(meas.t_s)))
    dt_s = dt_plant_s if not sample_time else float(sample_time) * seconds
    if dt_s < dt_plant_s * (1 - 1e-6):
        raise IdentificationRefused(
            f"sample_time {dt_s / seconds:g} {ctx.time_unit} is shorter than the plant's "
            f"measurement interval {dt_plant_s / seconds:g} {ctx.time_unit}"
        )
    grid = _grid(meas.t_s[0], min(meas.t_s[-1], readback.t_s[-1]), dt_s)
    known = {}
    model = ctx.process_model
    if model is not None:
        known = {v.name: v for v in (*model.inputs, *model.outputs)}
    mvs = tuple(mvs) or readback.names
    cvs = tuple(cvs) or meas.names
    for name, have, what in [(n, readback.names, "MV") for n in mvs] + [
        (n, meas.names, "CV") for n in cvs
    ]:
        if name not in have:
            raise IdentificationRefused(f"{what} {name!r} is not in the bag; it has {list(have)}")
    u = _interval_means(readback, grid, dt_s)[:, [readback.names.index(n) for n in mvs]]
    y = meas.hold_at(grid + 1e-6 * dt_s)[:, [meas.names.index(n) for n in cvs]]  # stamp rounding
    ok = np.all(np.isfinite(u), axis=1) & np.all(np.isfinite(y), axis=1)
    last = int(np.flatnonzero(ok)[-1]) + 1 if ok.any() else 0
    first = int(np.argmax(ok)) if ok.any() else 0
    return StepTestData(
        t=grid[first:last] / seconds,
        u=u[first:last],
        y=y[first:last],
        inputs=_variables(mvs, known),
        outputs=_variables(cvs, known),
        sample_time=dt_s / seconds,
        time_unit=ctx.time_unit,
        seconds_per_time_unit=seconds,
        source=str(data.path),
    )


def check_identifiable(data: StepTestData, min_samples: int) -> None:
    """Raise :class:`IdentificationRefused` when ``data`` cannot identify a model."""
    if (
        len(data) < min_samples
        or not np.all(np.isfinite(data.u))
        or not np.all(np.isfinite(data.y))
    ):
        raise IdentificationRefused(
            f"too few samples: {len(data)} finite samples of {data.sample_time:g} "
            f"{data.time_unit}, at least {min_samples} are needed for this model size; run the "
            "step test longer or shorten the model (a smaller 'fir_length')"
        )
    for j, v in enumerate(data.inputs):
        moves = int(np.sum(np.abs(np.diff(data.u[:, j])) > 1e-6 * v.scale))
        if moves < MIN_MOVES:
            raise IdentificationRefused(
                f"MV {v.name!r} never moved enough to identify its effect ({moves} changes in "
                f"{len(data)} samples, at least {MIN_MOVES} needed); give it a test signal "
                "(step_test_node) or leave it out (--mvs)"
            )
    for i, v in enumerate(data.outputs):
        problem = _saturation(data.y[:, i], v)
        if problem:
            raise IdentificationRefused(
                f"CV {v.name!r} is saturated: {problem}; the test drove it into a limit, so "
                "its response is clipped. Repeat the test with smaller MV amplitudes or "
                "leave the saturated part out"
            )


def _saturation(y: np.ndarray, v: Variable) -> str:
    n = len(y)
    span = float(np.ptp(y))
    band = SATURATION_BAND * (v.scale if math.isfinite(v.scale) else 1.0)
    for side, limit in (("lower", v.lower), ("upper", v.upper)):
        if math.isfinite(limit):
            share = float(np.mean(np.abs(y - limit) <= band))
            if share > SATURATION_FRACTION:
                return f"{100 * share:.0f} % of the samples at its {side} limit {limit:g}"
    if span > 0:
        for side, extreme in (("lowest", y.min()), ("highest", y.max())):
            share = float(np.mean(np.abs(y - extreme) <= 1e-9 * max(span, abs(extreme))))
            if share > SATURATION_FRACTION and share * n > 5:
                return f"{100 * share:.0f} % of the samples stuck at its {side} value {extreme:g}"
    return ""
