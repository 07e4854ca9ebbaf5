"""Choosing one operating point of a Pareto front, and the targets it gives the RTO.

Both rules work on the objectives normalised by the front's ideal and nadir points, so
the units of the two objectives do not decide the choice:

- ``knee``: the point farthest from the straight line joining the front's two ends, where
  a little more of one objective starts costing much more of the other;
- ``weights``: the point minimising ``sum_i w_i * Fn_i`` (``Fn`` the normalised objective in
  minimisation form; weights by objective name, non-negative, not all zero).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from chem_apc.errors import ConfigError
from chem_apc.studies.exact_front import Front
from chem_apc.studies.problem import ObjectiveProblem


@dataclass
class FrontPoint:
    """A chosen point of a front, in model units.

    Attributes:
        rule: how it was chosen (``"knee"`` or ``"weights"``).
        index: its row in the front.
        objectives, inputs, states, outputs: ``{name: value}``.
    """

    rule: str
    index: int
    objectives: dict[str, float]
    inputs: dict[str, float]
    states: dict[str, float]
    outputs: dict[str, float]

    def rto_targets(self) -> dict[str, dict[str, float]]:
        """Targets for the RTO / MPC layer: MV values and the CV values they give."""
        return {"inputs": dict(self.inputs), "outputs": dict(self.outputs)}


def _normalised(F: np.ndarray) -> np.ndarray:
    ideal, nadir = F.min(axis=0), F.max(axis=0)
    span = np.where(nadir > ideal, nadir - ideal, 1.0)
    return (F - ideal) / span


def knee_index(F: np.ndarray) -> int:
    """Row of ``F`` (N, 2, minimisation form, sorted by F1) farthest from the ends' chord."""
    Fn = _normalised(np.asarray(F, float))
    a, b = Fn[np.argmin(Fn[:, 0])], Fn[np.argmin(Fn[:, 1])]
    chord = b - a
    length = float(np.hypot(*chord))
    if length == 0.0:
        return 0
    distance = np.abs(chord[0] * (Fn[:, 1] - a[1]) - chord[1] * (Fn[:, 0] - a[0])) / length
    return int(np.argmax(distance))


def weighted_index(F: np.ndarray, weights: np.ndarray) -> int:
    """Row of ``F`` minimising ``weights . Fn`` (normalised, minimisation form)."""
    return int(np.argmin(_normalised(np.asarray(F, float)) @ np.asarray(weights, float)))


def parse_rule(rule: str | Mapping, names: tuple[str, str]) -> tuple[str, np.ndarray | None]:
    """``"knee"`` or ``{"weights": {name: w}}`` -> (rule, weights); ConfigError if bad."""
    if rule == "knee":
        return "knee", None
    if isinstance(rule, Mapping) and set(rule) == {"weights"}:
        weights = rule["weights"]
        if not isinstance(weights, Mapping) or set(weights) != set(names):
            raise ConfigError(
                f"pareto.choose.weights: give one weight for each objective {list(names)}, "
                f"got {weights!r}"
            )
        if not all(
            isinstance(weights[n], (int, float)) and not isinstance(weights[n], bool) for n in names
        ):
            raise ConfigError(f"pareto.choose.weights: weights must be numbers, got {weights!r}")
        w = np.array([weights[n] for n in names], dtype=float)
        if np.any(~np.isfinite(w)) or np.any(w < 0) or not np.any(w > 0):
            raise ConfigError(
                f"pareto.choose.weights: weights must be finite, >= 0, not all 0; got {weights!r}"
            )
        return "weights", w
    raise ConfigError(
        f"pareto.choose: use 'knee' or {{weights: {{{names[0]}: w1, {names[1]}: w2}}}}, "
        f"got {rule!r}"
    )


def choose_point(problem: ObjectiveProblem, front: Front, rule: str | Mapping) -> FrontPoint:
    """The point of ``front`` that ``rule`` picks, with its inputs, states and outputs."""
    kind, weights = parse_rule(rule, problem.names)
    i = knee_index(front.F) if kind == "knee" else weighted_index(front.F, weights)
    m = problem.model
    u, x = front.U[i], front.X[i]
    values = problem.evaluate(u[:, None], x[:, None] if m.nx else None)
    f = problem.natural(front.F[i][:, None]).ravel()
    return FrontPoint(
        rule=kind,
        index=i,
        objectives={n: float(v) for n, v in zip(problem.names, f)},
        inputs={n: float(v) for n, v in zip(m.input_names, u)},
        states={n: float(v) for n, v in zip(m.state_names, x)},
        outputs={n: float(v) for n, v in zip(m.output_names, values["y"].ravel())},
    )
