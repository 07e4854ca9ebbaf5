"""Closed-loop scenarios on the user plants of this folder, shared by
test/unit/test_nmpc_globalised.py and benchmarks/bench_nmpc.py.

Each plant is loaded the way a user's plant is, through ``model_module`` (a ``.py`` path)
and the controller built by ``controller_from_config`` from a plain settings mapping.
A scenario starts away from its first setpoint (a cold start far from the optimum), and
jumps its setpoints at ``jump``. Its closed-loop cost is computed from the true plant
(the outputs of the true state, without noise), against the setpoints:

    sum_k  sum_cv w_cv ((y_k - sp_k) / scale_cv)^2  +  sum_mv w_du (du_k / scale_mv)^2
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from chem_apc.control import controller_from_config
from chem_apc.control.nlp_backends import NLPBackendSettings, build_nlp_backend
from chem_apc.models import create_model
from chem_apc.sim import PlantSimulator

HERE = Path(__file__).resolve().parent


@dataclass(frozen=True)
class Scenario:
    """One plant, its controller settings and its run.

    Attributes:
        module: the model module's file name in this folder; model: its registered name.
        settings: the controller's settings (as a YAML would give them).
        x0, u0: the plant's initial state and input.
        setpoints: before and after the jump [output units]; jump: the step it happens.
        steps: control steps; noise: measurement noise std as a fraction of each output's
            scale (the same fraction as process noise of the states' scales).
    """

    name: str
    module: str
    model: str
    settings: dict
    x0: tuple
    u0: tuple
    setpoints: tuple
    jump: int
    steps: int
    noise: float = 0.002
    notes: str = ""
    extra: dict = field(default_factory=dict)


def _mpc(model: str, module: str, **values) -> dict:
    return {
        "model": model,
        "model_module": str(HERE / module),
        "controller": "nonlinear",
        **values,
    }


SCENARIOS = {
    s.name: s
    for s in (
        Scenario(
            "level_tank",
            "level_tank.py",
            "user_level_tank",
            _mpc(
                "user_level_tank",
                "level_tank.py",
                prediction_horizon=15,
                control_horizon=5,
                cv_weights=[10.0],
                move_weights=[0.1],
            ),
            x0=(1.0,),
            u0=(0.3,),
            setpoints=((3.5,), (1.5,)),
            jump=25,
            steps=50,
            notes="one state, one rate-limited MV, a large setpoint step",
        ),
        Scenario(
            "squared_input",
            "squared_input.py",
            "user_squared_input",
            _mpc(
                "user_squared_input",
                "squared_input.py",
                prediction_horizon=15,
                control_horizon=5,
                cv_weights=[10.0],
                move_weights=[0.1],
            ),
            x0=(0.0,),
            u0=(0.0,),
            setpoints=((20.0,), (5.0,)),
            jump=20,
            steps=35,
            notes="zero gain at the initial input (u = 0)",
        ),
        Scenario(
            "haldane_chemostat",
            "haldane_chemostat.py",
            "user_haldane_chemostat",
            _mpc(
                "user_haldane_chemostat",
                "haldane_chemostat.py",
                cv_names=["P"],
                estimator="none",
                prediction_horizon=15,
                control_horizon=5,
                cv_weights=[10.0],
                move_weights=[1.0],
            ),
            x0=(2.47, 3.06),  # the unstable steady state of D = 0.35 (high substrate)
            u0=(0.35,),
            setpoints=((1.35,), (1.1,)),
            jump=25,
            steps=40,
            notes="started on the unstable branch; P has two D for one value",
        ),
        Scenario(
            "washout_chemostat",
            "washout_chemostat.py",
            "user_washout_chemostat",
            _mpc(
                "user_washout_chemostat",
                "washout_chemostat.py",
                prediction_horizon=15,
                control_horizon=5,
                cv_weights=[10.0],
                move_weights=[1.0],
            ),
            x0=(0.2, 9.5),  # D = 0.7 is near washout (0.727): little biomass left
            u0=(0.7,),
            setpoints=((4.5,), (3.0,)),
            jump=25,
            steps=40,
            notes="started near washout, the gains of D vanish with X",
        ),
        Scenario(
            "van_de_vusse",
            "van_de_vusse.py",
            "user_van_de_vusse",
            _mpc(
                "user_van_de_vusse",
                "van_de_vusse.py",
                prediction_horizon=15,
                control_horizon=5,
                cv_weights=[10.0, 1.0],
                move_weights=[0.1, 0.1],
            ),
            x0=(0.2, 0.05, 0.1, 0.02),  # start-up: nearly empty of product
            u0=(20.0, 5.1),
            setpoints=((0.7, 2.0), (0.6, 1.5)),
            jump=25,
            steps=40,
            notes="series-parallel kinetics, four states, two MVs",
        ),
    )
}


def build(scenario: Scenario, **overrides):
    """(model, controller) of ``scenario`` with settings ``overrides``."""
    model = create_model(scenario.model, module=str(HERE / scenario.module))
    values = {**scenario.settings, "setpoints": list(scenario.setpoints[0]), **overrides}
    return model, controller_from_config(model, values)


def setpoint_at(scenario: Scenario, k: int) -> np.ndarray:
    return np.asarray(scenario.setpoints[0 if k < scenario.jump else 1], float)


def run(scenario: Scenario, seed: int, steps: int | None = None, **overrides) -> dict:
    """The closed loop: results, true outputs, moves, and the problem solved at the jump."""
    model, mpc = build(scenario, **overrides)
    frac = scenario.noise
    sim = PlantSimulator(
        model,
        x0=scenario.x0,
        u0=scenario.u0,
        measurement_noise_std=[frac * v.scale for v in model.outputs],
        process_noise_std=[frac * v.scale for v in model.states],
        seed=seed,
    )
    y, u = sim.measure(), np.asarray(scenario.u0, float)
    mpc.initialize(y, u)
    out = {"results": [], "y_true": [], "u": [], "sp": [], "problems": {}}
    for k in range(scenario.steps if steps is None else steps):
        sp = setpoint_at(scenario, k)
        r = mpc.step(y, sp, u)
        if k in (0, scenario.jump):
            out["problems"][k] = tuple(np.copy(a) for a in mpc.last_problem)
        u = r.u
        st = sim.step(u)
        y = st.y
        out["results"].append(r)
        out["u"].append(np.copy(u))
        out["sp"].append(sp)
        out["y_true"].append(np.asarray(model.h(st.x, u, st.d), float).ravel())
    out.update(model=model, mpc=mpc)
    return out


def closed_loop_cost(run_: dict) -> float:
    """The true closed-loop cost of the module docstring."""
    mpc, model = run_["mpc"], run_["model"]
    s = mpc.settings
    sy = np.array([model.outputs[i].scale for i in s.cv_index])
    su = np.array([v.scale for v in model.inputs])
    y = np.array(run_["y_true"])[:, s.cv_index]
    u = np.array(run_["u"])
    du = np.diff(u, axis=0, prepend=u[:1])
    track = np.sum(s.cv_weights * ((y - np.array(run_["sp"])) / sy) ** 2)
    return float(track + np.sum(s.move_weights * (du / su) ** 2))


def failed_steps(run_: dict) -> int:
    return sum(not r.success for r in run_["results"])


def converged_first_move(mpc, problem) -> np.ndarray:
    """The first move of ``problem`` (``mpc.last_problem`` of a step) solved to
    convergence by IPOPT from a cold start (tolerance 1e-10), independently of the
    controller's own solver and warm start."""
    p, lbx, ubx, lbg, ubg = problem
    nlp = mpc.nlp
    ipopt = build_nlp_backend(
        "reference",
        dict(nlp.nlp),
        NLPBackendSettings("ipopt", max_iterations=3000, options={"tol": 1e-10}),
    )
    w0 = np.clip(_stage_guess(mpc, lbx, ubx), lbx, ubx)
    sol = ipopt.solve(w0, np.zeros_like(w0), np.zeros(lbg.size), p, lbx, ubx, lbg, ubg)
    if not sol.success:
        raise AssertionError(f"the reference IPOPT solve failed: {sol.status}")
    return mpc._plan(sol.x)[0]


def _stage_guess(mpc, lbx, ubx) -> np.ndarray:
    """Every stage at the fixed initial stage (a cold guess)."""
    w = mpc.problem.w
    z0 = lbx[mpc._stage0_rows]
    w0 = np.zeros(w.size)
    for k in range(mpc.np_ + 1):
        w0[np.concatenate([w.index[n][:, k] for n in ("x", "u", "s")])] = z0
    return w0
