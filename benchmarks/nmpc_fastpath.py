"""The fast path of the default nonlinear MPC, timed alone: the chapter CSTR scenario of
:mod:`benchmarks.bench_nmpc` (100 steps from C=2, T=350 K; C_in 10 -> 12 at 20 min) under
the default settings. Written against the API that ``e2c51b7`` already had, so that
``bench_nmpc --against REV`` runs it in a child process under that revision's tree, in
turn with the working tree's, and compares the median whole steps measured in the same
run. Prints one JSON line: the step times [s], the number of failed steps and, where the
tree has them, the globalised solves per reason.

Run:  python -m benchmarks.nmpc_fastpath   (from the tree to measure)
"""

from __future__ import annotations

import json

import numpy as np

from chem_apc.blas import limit_blas_threads
from chem_apc.control.config import resolve_settings
from chem_apc.control.nmpc import NonlinearMPC
from chem_apc.models import create_model
from chem_apc.sim import DisturbanceSchedule, PlantSimulator

NOISE = (0.05, 0.5)


def main() -> None:
    limit_blas_threads(1)
    model = create_model("nonlinear_cstr")
    s = resolve_settings(
        model,
        {
            "model": "nonlinear_cstr",
            "controller": "nonlinear",
            "prediction_horizon": 20,
            "control_horizon": 20,
            "estimated_disturbances": ["C_in"],
            "setpoints": [5.0, 360.0],
            "cv_weights": [1.0, 78.125],
            "move_weights": [0.01, 0.25],
            "process_noise": list(NOISE),
            "measurement_noise": list(NOISE),
            "disturbance_noise": [0.3],
        },
    )
    mpc = NonlinearMPC(model, s)
    schedule = DisturbanceSchedule.from_events(
        [{"variable": "C_in", "time": 20.0, "kind": "step", "value": 12.0}]
    )
    sim = PlantSimulator(
        model,
        x0=[2.0, 350.0],
        u0=[0.1, 0.0],
        measurement_noise_std=NOISE,
        process_noise_std=NOISE,
        schedule=schedule,
        seed=0,
    )
    y, u = sim.measure(), np.array([0.1, 0.0])
    mpc.initialize(y, u)
    steps, failed = [], 0
    for _ in range(100):
        r = mpc.step(y, s.setpoints, u)
        steps.append(r.timing.step)
        failed += not r.success
        u = r.u
        y = sim.step(u).y
    globaliser = getattr(mpc, "globaliser", None)  # (none before the globalisation)
    counts = dict(globaliser.counts) if globaliser is not None else {}
    print(json.dumps({"step_s": steps, "failed": failed, "counts": counts}))


if __name__ == "__main__":
    main()
