"""What a learned policy sees and does: observation features and action maps.

One module for training and deployment, so the environment and the deployed controller
(``rl_policy_node``) build the observation and turn an action into MVs the same way. Both
are described by plain dicts, which the exported artifact stores next to the network.

Observation: raw features in engineering units (named, see ``FEATURES``) are scaled as
``(raw - center) / scale`` and clipped to ``[-clip, clip]``. The *training range* of a
feature is the raw interval that maps inside the clip; a deployed policy holds its move
when an observation leaves it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.models.base import ProcessModel

FEATURES = ("batch", "tracking")
"""Feature builders: 'batch' (concentrations, temperature, time left) and 'tracking'
(error, setpoint, integrated error, previous MVs)."""


@dataclass(frozen=True)
class ObservationScaling:
    """Affine scaling of raw features [feature units] to the network's input."""

    names: tuple[str, ...]
    center: tuple[float, ...]
    scale: tuple[float, ...]
    clip: float = 1.5

    def __post_init__(self) -> None:
        if not len(self.names) == len(self.center) == len(self.scale):
            raise ConfigError("observation scaling: names, center, scale need equal lengths")
        numbers = (*self.center, *self.scale, self.clip)
        if not all(np.isfinite(numbers)):
            raise ConfigError("observation scaling: center, scale and clip must be finite")
        if not (all(s > 0 for s in self.scale) and self.clip > 0):
            raise ConfigError("observation scaling: every scale and the clip must be > 0")

    @classmethod
    def from_ranges(cls, names, lower, upper, clip: float = 1.5) -> ObservationScaling:
        """The scaling whose training range is [lower, upper] [feature units]."""
        lo, hi = np.asarray(lower, float), np.asarray(upper, float)
        center, half = (lo + hi) / 2.0, (hi - lo) / 2.0
        return cls(tuple(names), tuple(center.tolist()), tuple((half / clip).tolist()), clip)

    def apply(self, raw: np.ndarray) -> np.ndarray:
        """Scaled, clipped observation (float32)."""
        z = (np.asarray(raw, float) - np.array(self.center)) / np.array(self.scale)
        return np.clip(z, -self.clip, self.clip).astype(np.float32)

    def training_range(self) -> tuple[np.ndarray, np.ndarray]:
        """Raw (lower, upper) that map inside the clip [feature units]."""
        c, s = np.array(self.center), np.array(self.scale)
        return c - self.clip * s, c + self.clip * s

    def out_of_range(self, raw: np.ndarray) -> list[str]:
        """Names of the features that are non-finite or outside the training range."""
        lo, hi = self.training_range()
        raw = np.asarray(raw, float)
        return [n for n, v, a, b in zip(self.names, raw, lo, hi) if not a <= v <= b]

    def to_dict(self) -> dict:
        return {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self).items()}

    @classmethod
    def from_dict(cls, d: Mapping) -> ObservationScaling:
        return cls(tuple(d["names"]), tuple(d["center"]), tuple(d["scale"]), float(d["clip"]))


class FeatureBuilder:
    """Raw features from measurements, the previous move and the setpoint.

    ``kind`` 'batch': ``(C_A, C_B, T, time_left)`` with T the previous temperature move
    [K] and time_left = batch end time - t [min]. ``kind`` 'tracking': ``(error, setpoint,
    integral, *previous MVs)`` with error = y[cv] - setpoint and integral the clipped
    running integral of the error [cv unit x time unit].
    """

    def __init__(self, kind: str, model: ProcessModel, options: Mapping) -> None:
        if kind not in FEATURES:
            raise ConfigError(f"feature kind must be one of {FEATURES}, got '{kind}'")
        self.kind, self.model, self.options = kind, model, dict(options)
        self.dt = float(model.sample_time)
        self.integral = 0.0
        if kind == "batch":
            self.iy = [model.index("outputs", n) for n in ("C_A", "C_B")]
            self.end_time = float(self.options["batch_end_time"])
        else:
            self.icv = model.index("outputs", str(self.options["cv"]))
            self.integral_limit = float(self.options["integral_limit"])

    @property
    def names(self) -> tuple[str, ...]:
        if self.kind == "batch":
            return ("C_A", "C_B", "T", "time_left")
        cv = self.options["cv"]
        return (f"{cv}_error", f"{cv}_setpoint", f"{cv}_integral", *self.model.input_names)

    def reset(self) -> None:
        """Forget the integrated error (a new episode or a controller restart)."""
        self.integral = 0.0

    def peek(self, y: Sequence[float], u_prev: Sequence[float], setpoint: float, t: float):
        """The raw features after a :meth:`reset` (integral 0), changing nothing."""
        saved, self.integral = self.integral, 0.0
        try:
            return self.build(y, u_prev, setpoint, t)
        finally:
            self.integral = saved

    def build(self, y: Sequence[float], u_prev: Sequence[float], setpoint: float, t: float):
        """Raw features at time ``t`` [model time unit] (and, for 'tracking', integrate)."""
        y, u_prev = np.asarray(y, float), np.asarray(u_prev, float)
        if self.kind == "batch":
            return np.array([y[self.iy[0]], y[self.iy[1]], u_prev[0], self.end_time - t])
        error = float(y[self.icv] - setpoint)
        raw = np.array([error, setpoint, self.integral, *u_prev])
        if np.isfinite(error):
            lim = self.integral_limit
            self.integral = float(np.clip(self.integral + error * self.dt, -lim, lim))
        return raw


class ActionMap:
    """Turns a policy action into the next MVs [input units].

    ``kind`` 'moves' (discrete): action i adds ``moves[i]`` to MV ``mv``.
    ``kind`` 'box' (continuous, actions in [-1, 1]): per MV either an absolute value
    ``center + half * a`` or an increment ``u_prev + half * a`` (``increment`` flags).
    Every result is clipped to the MV bounds; the rate limits hold by the action's size.
    """

    def __init__(self, spec: Mapping, model: ProcessModel) -> None:
        self.spec = dict(spec)
        self.kind = self.spec["kind"]
        self.lower, self.upper = model.bounds("inputs")
        if self.kind == "moves":
            self.mv = model.index("inputs", self.spec["mv"])
            self.moves = np.array(self.spec["moves"], float)
        elif self.kind == "box":
            self.center = np.array(self.spec["center"], float)
            self.half = np.array(self.spec["half"], float)
            self.increment = np.array(self.spec["increment"], bool)
        else:
            raise ConfigError(f"action kind must be 'moves' or 'box', got '{self.kind}'")

    @property
    def n(self) -> int:
        """Number of discrete actions, or the continuous action's dimension."""
        return len(self.moves) if self.kind == "moves" else len(self.center)

    def apply(self, action, u_prev: Sequence[float]) -> np.ndarray:
        """Next MVs after ``action`` from ``u_prev`` (clipped to the MV bounds)."""
        u = np.array(u_prev, float)
        if self.kind == "moves":
            u[self.mv] += self.moves[int(action)]
        else:
            a = np.clip(np.asarray(action, float).ravel(), -1.0, 1.0)
            u = np.where(self.increment, u + self.half * a, self.center + self.half * a)
        return np.clip(u, self.lower, self.upper)
