"""End to end over ROS: step test, identification, and MPC on the identified model.

For one shipped plant (a :class:`Plant` below): the scenario runner runs plant_sim_node
with step_test_node (the bag), :func:`chem_apc.identification.identify` builds the model,
then the runner runs plant_sim_node with mpc_node twice on the same setpoint steps (10 % of
each CV's range) and disturbance step (10 % of its range): once on the identified model
(``model_file:``), once on the plant's own model (the exact linearisation at the operating
point). Used by test/ros/test_ident_e2e.py (short) and benchmarks/bench_ident.py (full).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml

from chem_apc.bags.reader import read_bag
from chem_apc.identification import IdentificationSettings, from_bag, identify
from chem_apc.models import create_model
from chem_apc.models.discretize import discrete_linearization
from chem_apc.models.model_file import write_model_file

REPO = Path(__file__).resolve().parents[1]


class _NoAliases(yaml.SafeDumper):
    """rcl's YAML parser refuses aliases: write repeated lists out."""

    def ignore_aliases(self, data) -> bool:
        return True


@dataclass
class Plant:
    """One plant's end-to-end case; times in the model's time unit.

    Attributes:
        model: shipped model name; cvs, mvs: the controlled and tested variables.
        amplitudes: test amplitude per MV; settling_time: expected, of the slowest pair.
        test_duration: length of the step test; sample_time: the controller interval.
        noise: measurement noise std per model output (the plant's).
        disturbance: (name, step) of the disturbance step; loop_duration: each closed loop.
        mpc: extra mpc_node parameters (horizons, weights).
    """

    model: str
    cvs: list[str]
    mvs: list[str]
    amplitudes: list[float]
    settling_time: float
    test_duration: float
    sample_time: float
    noise: list[float]
    disturbance: tuple[str, float]
    loop_duration: float
    mpc: dict = field(default_factory=dict)
    fir_length: int = 0


def run_scenario(doc: dict, path: Path, out: Path, domain: str | None) -> float:
    """Write ``doc`` to ``path``, run it with the scenario runner; wall time [s]."""
    path.write_text(yaml.dump(doc, Dumper=_NoAliases, sort_keys=False))
    cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(path), "--out", str(out)]
    cmd += ["--no-report"] + (["--domain", domain] if domain else [])
    start = time.perf_counter()
    proc = subprocess.run(
        cmd, cwd=REPO, env=dict(os.environ), capture_output=True, text=True, timeout=1800
    )
    if proc.returncode != 0:
        raise RuntimeError(
            f"{path.name}: runner exit {proc.returncode}\n{proc.stdout}\n{proc.stderr}"
        )
    return time.perf_counter() - start


def step_test_doc(p: Plant, seed: int = 1) -> dict:
    plant = {
        "model": p.model,
        "mode": "lockstep",
        "lockstep_timeout_s": 20.0,
        "duration": p.test_duration,
        "sample_time": p.sample_time,
        "measurement_noise_std": p.noise,
        "seed": seed,
    }
    test = {
        "model": p.model,
        "test_mvs": p.mvs,
        "watch_cvs": p.cvs,
        "amplitudes": p.amplitudes,
        "settling_time": p.settling_time,
        "duration": p.test_duration,
        "sample_time": p.sample_time,
        "seed": seed + 10,
    }
    return {
        "/unit/plant_sim_node": {"ros__parameters": plant},
        "/unit/step_test_node": {"ros__parameters": test},
        "scenario_runner": {"ros__parameters": {"timeout_s": 1500.0}},
    }


def targets(p: Plant) -> tuple[list[float], list[float], list[float], float]:
    """(nominal CVs, stepped CVs, step times, disturbance time): each CV's setpoint steps
    by +10 % of its range in turn, then the disturbance steps."""
    model = create_model(p.model)
    nominal, stepped, times = [], [], []
    gap = p.loop_duration / (len(p.cvs) + 2)
    for i, name in enumerate(p.cvs):
        v = model.outputs[model.index("outputs", name)]
        nominal.append(v.nominal)
        stepped.append(v.nominal + 0.1 * (v.upper - v.lower))
        times.append(gap * (i + 0.5))
    return nominal, stepped, times, gap * (len(p.cvs) + 0.5)


def loop_doc(p: Plant, model_keys: dict, seed: int = 2) -> dict:
    model = create_model(p.model)
    nominal, stepped, times, t_dist = targets(p)
    name, step = p.disturbance
    d = model.disturbances[model.index("disturbances", name)]
    plant = {
        "model": p.model,
        "mode": "lockstep",
        "lockstep_timeout_s": 20.0,
        "duration": p.loop_duration,
        "sample_time": p.sample_time,
        "measurement_noise_std": p.noise,
        "seed": seed,
        "setpoint_schedule": {
            "topic": "targets/schedule",
            "names": p.cvs,
            "initial": nominal,
            "variables": p.cvs,
            "times": times,
            "values": stepped,
        },
        "disturbance_schedule": {
            "variables": [name],
            "times": [t_dist],
            "values": [d.nominal + step],
        },
    }
    mpc = {
        **model_keys,
        "controller": "linear",
        "sample_time": p.sample_time,
        "cv_names": p.cvs,
        "setpoints": nominal,
        "target_source": "schedule",
        "wait_for_setpoints": True,
        "measurement_noise": [max(n, 1e-6) for n in p.noise],
        **p.mpc,
    }
    return {
        "/unit/plant_sim_node": {"ros__parameters": plant},
        "/unit/mpc_node": {"ros__parameters": mpc},
        "scenario_runner": {"ros__parameters": {"timeout_s": 1500.0}},
    }


def iae(bag: Path, p: Plant) -> dict[str, float]:
    """Per CV the integral of |CV - setpoint| over the loop [CV unit x time unit], the
    setpoints of the schedule (known here), the measurements of the bag."""
    data = read_bag(bag)
    meas = data["/unit/measurements"]
    model = create_model(p.model)
    t = meas.t_s / model.seconds_per_time_unit
    nominal, stepped, times, _ = targets(p)
    out = {}
    for i, name in enumerate(p.cvs):
        sp = np.where(t >= times[i], stepped[i], nominal[i])
        out[name] = float(np.sum(np.abs(meas.column(name) - sp)) * p.sample_time)
    return out


def violations(bag: Path, p: Plant) -> list[str]:
    """MVs outside their limits and CVs outside the model's bounds in the bag."""
    data = read_bag(bag)
    model = create_model(p.model)
    found = []
    for topic, variables in (("mv_applied", model.inputs), ("measurements", model.outputs)):
        series = data[f"/unit/{topic}"]
        for v in variables:
            col = series.column(v.name)
            if np.any(col < v.lower - 1e-9) or np.any(col > v.upper + 1e-9):
                found.append(
                    f"{v.name} in [{col.min():.4g}, {col.max():.4g}] outside "
                    f"[{v.lower:g}, {v.upper:g}]"
                )
    return found


def true_gains(p: Plant) -> np.ndarray:
    """CV x MV gains of the plant's exact linearisation at its nominal steady state."""
    model = create_model(p.model)
    u0, d0 = model.nominal_input(), model.nominal_disturbance()
    x0 = model.solve_steady_state(u0, d0)
    lin = discrete_linearization(model, x0, u0, d0, p.sample_time)
    g = lin["C"] @ np.linalg.solve(np.eye(model.nx) - lin["A"], lin["B"]) + lin["D"]
    rows = [model.index("outputs", n) for n in p.cvs]
    cols = [model.index("inputs", n) for n in p.mvs]
    return g[np.ix_(rows, cols)]


def gain_check(identified: np.ndarray, truth: np.ndarray) -> np.ndarray:
    """True where a gain is within 10 % of the truth, or within 5 % of the largest gain of
    its CV's row where the true gain is small (the acceptance rule of the issue)."""
    row = np.abs(truth).max(axis=1, keepdims=True)
    err = np.abs(identified - truth)
    return (err <= 0.10 * np.abs(truth)) | (err <= 0.05 * row)


def end_to_end(p: Plant, work: Path, domain: str | None = None, method: str = "fir") -> dict:
    """The whole case; returns the figures (gains, IAE, times, fits, violations)."""
    work.mkdir(parents=True, exist_ok=True)
    t_test = run_scenario(step_test_doc(p), work / "step_test.yaml", work / "step_test", domain)
    bag = work / "step_test" / "bag"
    data = from_bag(bag, "/unit", sample_time=p.sample_time)
    start = time.perf_counter()
    result = identify(
        data,
        IdentificationSettings(
            method=method,
            name=f"{p.model}_identified",
            settling_time=p.settling_time,
            fir_length=p.fir_length,
        ),
    )
    t_ident = time.perf_counter() - start
    model_path = write_model_file(
        result.model, work / f"{p.model}_identified.json", result.summary()
    )
    g = result.model.steady_state_gain()
    rows = [result.model.index("outputs", n) for n in p.cvs]
    cols = [result.model.index("inputs", n) for n in p.mvs]
    ident_gains = g[np.ix_(rows, cols)]
    truth = true_gains(p)
    ident_loop = work / "loop_identified"
    exact_loop = work / "loop_exact"
    run_scenario(
        loop_doc(p, {"model_file": str(model_path)}), work / "loop_id.yaml", ident_loop, domain
    )
    run_scenario(loop_doc(p, {"model": p.model}), work / "loop_exact.yaml", exact_loop, domain)
    return {
        "plant": p.model,
        "method": method,
        "order": result.order,
        "samples": len(data),
        "test_wall_s": t_test,
        "identification_s": t_ident,
        "identified_gains": ident_gains,
        "true_gains": truth,
        "gains_ok": gain_check(ident_gains, truth),
        "fit": result.fit_identification,
        "iae_identified": iae(ident_loop / "bag", p),
        "iae_exact": iae(exact_loop / "bag", p),
        "violations": violations(ident_loop / "bag", p) + violations(exact_loop / "bag", p),
        "step_test_violations": violations(bag, p),
        "result": result,
    }


REACTOR_COLUMN = Plant(
    model="reactor_column",
    cvs=["T_reactor", "reflux_ratio"],
    mvs=["jacket_offset", "reflux_offset"],
    amplitudes=[2.0, 0.3],
    settling_time=100.0,
    test_duration=1200.0,
    sample_time=1.0,
    noise=[0.05, 0.005, 0.0005, 0.0005, 0.005, 0.5, 0.01, 0.05],
    disturbance=("reactor_load", 1.0),
    loop_duration=160.0,
    mpc={
        "prediction_horizon": 30,
        "control_horizon": 5,
        "cv_weights": [1.0, 1.0],
        "move_weights": [0.1, 0.1],
        "estimator": "bias",
    },
)

CSTR_RTO_JACKET = Plant(
    model="cstr_rto_jacket",
    cvs=["T", "conversion"],
    mvs=["Q", "F"],
    amplitudes=[40.0, 0.3],
    settling_time=10.0,
    test_duration=100.0,
    sample_time=0.1,
    noise=[0.002, 0.002, 2.0, 5.0, 1.0, 0.1, 1.0],
    disturbance=("T_feed", 6.7),
    loop_duration=40.0,
    mpc={
        "prediction_horizon": 60,
        "control_horizon": 8,
        "cv_weights": [1.0, 1.0],
        "move_weights": [0.1, 0.1],
        "estimator": "bias",
    },
)
