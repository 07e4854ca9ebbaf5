"""Distillation-column temperature model of the chapter's linear MPC example (section 3.4).

A 2x2 discrete-time model with a 1-minute sample: top and bottom temperature deviations
(K) driven by reflux-ratio and reflux-flow changes. The chapter's A and B are kept as
they are; two unmeasured load disturbances (additive on the states, in K per sample) are
added so that offset-free control can be exercised.
"""

from __future__ import annotations

from chem_apc.models.base import LinearStateSpaceModel, Variable
from chem_apc.models.registry import register_model


@register_model
class DistillationColumn(LinearStateSpaceModel):
    name = "distillation_column"
    description = "2x2 linear column model: top/bottom temperatures by reflux ratio and flow"
    states = (
        Variable("T_top", "K", -20.0, 20.0, 0.0, "top temperature deviation", deviation=True),
        Variable("T_bottom", "K", -20.0, 20.0, 0.0, "bottom temperature deviation", deviation=True),
    )
    inputs = (
        Variable(
            "reflux_ratio",
            "-",
            -2.0,
            2.0,
            0.0,
            "reflux-ratio change",
            rate_limit=0.5,
            deviation=True,
        ),
        Variable(
            "reflux_flow",
            "kg/min",
            -5.0,
            5.0,
            0.0,
            "reflux-flow change",
            rate_limit=1.0,
            deviation=True,
        ),
    )
    disturbances = (
        Variable("load_top", "K", -5.0, 5.0, 0.0, "unmeasured load on the top section"),
        Variable("load_bottom", "K", -5.0, 5.0, 0.0, "unmeasured load on the bottom section"),
    )
    outputs = states
    time_unit = "min"
    seconds_per_time_unit = 60.0
    sample_time = 1.0
    A = [[0.85, 0.10], [0.05, 0.90]]
    B = [[0.5, 0.1], [0.1, 0.4]]
    C = [[1.0, 0.0], [0.0, 1.0]]
    Bd = [[1.0, 0.0], [0.0, 1.0]]
