"""The RTO's disturbance vector with the plant's measured disturbances on top.

rto_node optimises for a disturbance vector: its ``disturbances`` parameter (else the
model's nominal values), with each of its ``measured_disturbances`` replaced by the last
plausible value the plant published on ``disturbances``. A value that is not finite or
lies outside the disturbance's limits widened by ``MEASUREMENT_MARGIN`` x its scale
(:mod:`chem_apc.models.plausibility`) is refused: the last good value stays, with a
reason. A measured value that has moved by more than its tolerance since the last
optimisation makes a re-optimisation due (as a price change does). No rclpy here: the
logic is tested without a ROS graph.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models import ProcessModel
from chem_apc.models.plausibility import MEASUREMENT_MARGIN, implausible

DEFAULT_TOLERANCE = 0.01
"""Without ``disturbance_tolerance``: a re-optimisation when a measured disturbance moves
by more than 1 % of its scale (span of its limits, else max(|nominal|, 1))."""


class MeasuredDisturbances:
    """Configured disturbances, overridden by the plausible measured ones.

    Args:
        model: the RTO's model (its disturbance Variables give limits and scales).
        names: the disturbances taken from the plant's ``disturbances`` topic.
        tolerance: per name, the change [disturbance unit] that triggers a
            re-optimisation; empty: ``DEFAULT_TOLERANCE`` x scale.
        base: the full disturbance vector used for what is not measured.

    Raises:
        ConfigError: a name that is not a disturbance of the model, or a tolerance list of
            the wrong length.
    """

    def __init__(
        self,
        model: ProcessModel,
        names: Sequence[str],
        tolerance: Sequence[float],
        base: np.ndarray,
    ) -> None:
        unknown = [n for n in names if n not in model.disturbance_names]
        if unknown:
            raise ConfigError(
                f"rto_node: 'measured_disturbances' {unknown} are not disturbances of the "
                f"model '{model.name}'; it has {list(model.disturbance_names)}"
            )
        if tolerance and len(tolerance) != len(names):
            raise ConfigError(
                f"rto_node: 'disturbance_tolerance' needs one value per measured disturbance "
                f"{list(names)} (or none), got {len(tolerance)}"
            )
        self.names = tuple(names)
        self.index = [model.index("disturbances", n) for n in self.names]
        self.variables = [model.disturbances[i] for i in self.index]
        self.tolerance = (
            np.asarray(tolerance, float)
            if tolerance
            else np.array([DEFAULT_TOLERANCE * v.scale for v in self.variables])
        )
        self.base = np.asarray(base, float).copy()
        self.measured: dict[str, float] = {}
        self.used: np.ndarray | None = None
        self.received = 0
        self.refused = 0

    def set_base(self, base: np.ndarray) -> None:
        """A new ``disturbances`` parameter (the measured values stay on top)."""
        self.base = np.asarray(base, float).copy()

    def take(self, values: Mapping[str, float]) -> list[str]:
        """Accept the plausible measured values among ``values`` (other names are the
        plant's business and ignored); return one reason per refused or missing value."""
        self.received += 1
        problems = []
        for name, variable in zip(self.names, self.variables):
            if name not in values:
                problems.append(f"disturbances: '{name}' not in the message; last value kept")
                continue
            bad = implausible([values[name]], [variable], MEASUREMENT_MARGIN)
            if bad:
                self.refused += 1
                problems.append(f"measured disturbance refused: {bad[0]}; last value kept")
            else:
                self.measured[name] = float(values[name])
        return problems

    def vector(self) -> np.ndarray:
        """The disturbance vector to optimise for."""
        d = self.base.copy()
        for name, i in zip(self.names, self.index):
            if name in self.measured:
                d[i] = self.measured[name]
        return d

    def mark_used(self, d: np.ndarray) -> None:
        """Remember the vector an optimisation used (the reference for ``moved``)."""
        self.used = np.asarray(d, float).copy()

    def moved(self) -> list[str]:
        """'name old -> new' for each measured disturbance that moved beyond its tolerance
        since the last optimisation (empty before the first one)."""
        if self.used is None:
            return []
        d = self.vector()
        return [
            f"{name} {self.used[i]:.6g} -> {d[i]:.6g}"
            for name, i, tol in zip(self.names, self.index, self.tolerance)
            if abs(d[i] - self.used[i]) > tol
        ]

    def describe(self) -> str:
        """The measured values in force, for /diagnostics."""
        return ",".join(f"{n}={v:.6g}" for n, v in self.measured.items())
