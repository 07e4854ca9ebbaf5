"""Identification of a known linear MIMO system with dead times from noisy data.

The truth: two first-order CVs (time constants 4 and 8 min), gains [[1.5, -0.5],
[0.8, 2.0]] per unit of MV, dead times [[2, 4], [1, 3]] samples, output noise of 5 % of
each CV's standard deviation, two uncorrelated GBN MVs (1500 samples). Tolerances (stated
in docs/identification.md): each gain within 3 % of the largest gain of its CV's row,
dead times exact, time constants within 15 %, step responses within 3 % (RMS, of the
row's largest gain), simulation fit above 85 %; for every shipped method.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import yaml

from chem_apc.bags import BagWriter
from chem_apc.bags.kpis import SCENARIO_KEY
from chem_apc.bags.writer import named_array_msg
from chem_apc.identification import (
    IdentificationRefused,
    IdentificationSettings,
    StepTestData,
    from_bag,
    identify,
)
from chem_apc.identification.cli import main as ident_main
from chem_apc.identification.signals import gbn_design
from chem_apc.models import DiscreteLinearModel, Variable
from chem_apc.models.model_file import write_model_file

GAINS = np.array([[1.5, -0.5], [0.8, 2.0]])
DEAD = np.array([[2, 4], [1, 3]])
TAUS = (4.0, 8.0)
INPUTS = (
    Variable("F", "m3/h", 0.0, 10.0, 5.0, rate_limit=5.0),
    Variable("Q", "kW", 0.0, 100.0, 50.0, rate_limit=50.0),
)
OUTPUTS = (Variable("T", "K", 300.0, 400.0, 350.0), Variable("L", "m", -10.0, 14.0, 2.0))


def truth() -> DiscreteLinearModel:
    taps = [np.zeros((2, 2)) for _ in range(5)]
    for i, tau in enumerate(TAUS):
        for j in range(2):
            taps[DEAD[i, j]][i, j] = GAINS[i, j] * (1 - math.exp(-1 / tau))

    class Truth(DiscreteLinearModel):
        name = "test_ident_truth"
        inputs, outputs = INPUTS, OUTPUTS
        A = np.diag([math.exp(-1 / t) for t in TAUS])
        B_taps = taps
        C = np.eye(2)
        sample_time = 1.0

    return Truth()


def simulate_truth(u: np.ndarray, noise: float = 0.05, seed: int = 3) -> np.ndarray:
    model = truth()
    m = model.matrices()
    x = np.zeros(model.nx)
    y = np.zeros((len(u), 2))
    for k in range(len(u)):
        y[k] = model.evaluate_outputs(x, u[k], [])
        x = m["A"] @ x + m["B"] @ (u[k] - model.nominal_input())
    rng = np.random.default_rng(seed)
    return y + noise * y.std(axis=0) * rng.standard_normal(y.shape)


def make_data(samples: int = 1500) -> StepTestData:
    design = gbn_design(
        ["F", "Q"],
        [5.0, 50.0],
        [1.0, 1.0],
        switching_time=6.0,
        duration=samples,
        sample_time=1.0,
        seed=11,
    )
    u = design.values
    return StepTestData(np.arange(samples, dtype=float), u, simulate_truth(u), INPUTS, OUTPUTS, 1.0)


@pytest.fixture(scope="module")
def data() -> StepTestData:
    return make_data()


@pytest.mark.parametrize("method", ["fir", "n4sid"])
def test_identifies_gains_dead_times_and_step_responses(data, method):
    result = identify(data, IdentificationSettings(method=method, fir_length=40, max_order=6))
    truth_steps = truth().step_response(40)
    for i in range(2):
        row_max = np.max(np.abs(GAINS[i]))
        for j in range(2):
            p = result.pairs[i][j]
            assert abs(p.gain - GAINS[i, j]) <= 0.03 * row_max, (method, i, j, p.gain)
            assert p.dead_time == DEAD[i, j], (method, i, j, p.dead_time)
            assert abs(p.time_constant - TAUS[i]) <= 0.15 * TAUS[i], (method, i, j)
            rms = np.sqrt(
                np.mean((result.model.step_response(40)[:, i, j] - truth_steps[:, i, j]) ** 2)
            )
            assert rms <= 0.03 * row_max, (method, i, j, rms)
            assert p.gain_band[0] <= p.gain <= p.gain_band[1]
    assert np.allclose(result.model.steady_state_gain(), GAINS, atol=0.03 * 2.0)
    assert min(result.fit_identification.values()) > 85.0
    m = result.model  # the tested unit's variables, the test's operating point
    assert m.input_names == ("F", "Q") and m.outputs[0].unit == "K" and m.outputs[1].upper == 14.0
    assert m.sample_time == 1.0 and abs(m.inputs[0].nominal - data.u[:, 0].mean()) < 1e-12


def test_fir_bands_cover_the_truth(data):
    result = identify(data, IdentificationSettings(method="fir", fir_length=40))
    covered = sum(
        p.gain_band[0] <= GAINS[i, j] <= p.gain_band[1]
        for i, row in enumerate(result.pairs)
        for j, p in enumerate(row)
    )
    assert covered >= 3  # 95 % bands: 4 of 4 expected, one miss tolerated


def test_refuses_an_mv_that_never_moved(data):
    u = data.u.copy()
    u[:, 1] = 50.0
    still = StepTestData(data.t, u, simulate_truth(u), INPUTS, OUTPUTS, 1.0)
    with pytest.raises(IdentificationRefused, match="MV 'Q' never moved"):
        identify(still, IdentificationSettings(fir_length=40))


def test_refuses_a_saturated_cv(data):
    y = data.y.copy()
    y[:, 0] = np.minimum(y[:, 0], 350.5)  # a clipped transmitter
    clipped = StepTestData(data.t, data.u, y, INPUTS, OUTPUTS, 1.0)
    with pytest.raises(IdentificationRefused, match="CV 'T' is saturated"):
        identify(clipped, IdentificationSettings(fir_length=40))
    at_limit = StepTestData(
        data.t,
        data.u,
        y,
        INPUTS,
        (Variable("T", "K", 300.0, 350.5, 350.0), OUTPUTS[1]),
        1.0,
    )
    with pytest.raises(IdentificationRefused, match="upper limit 350.5"):
        identify(at_limit, IdentificationSettings(fir_length=40))


def test_refuses_too_few_samples(data):
    with pytest.raises(IdentificationRefused, match="too few samples: 200"):
        identify(data.segment(0, 200), IdentificationSettings(fir_length=40))


def _write_bag(path, data: StepTestData, scenario: str) -> None:
    """The test's data as plant_sim_node records it: measurement y[k] at t_k, readback
    at t_k the input of the interval that ended (u[k-1]); 60 s per model minute."""
    with BagWriter(path) as bag:
        bag.add_topic("/unit/measurements", "std_msgs/msg/Float64MultiArray")
        bag.add_topic("/unit/mv_applied", "std_msgs/msg/Float64MultiArray")
        bag.set_custom_data(SCENARIO_KEY, scenario)
        for k in range(len(data)):
            stamp = int(60e9 * (k + 1))
            bag.write_message("/unit/measurements", stamp, named_array_msg(["T", "L"], data.y[k]))
            previous = data.u[k - 1] if k else data.u[0]
            bag.write_message("/unit/mv_applied", stamp, named_array_msg(["F", "Q"], previous))
        last = int(60e9 * (len(data) + 1))
        bag.write_message("/unit/mv_applied", last, named_array_msg(["F", "Q"], data.u[-1]))


def _scenario(tmp_path) -> str:
    model_path = write_model_file(truth(), tmp_path / "truth.json")
    doc = {"/unit/plant_sim_node": {"ros__parameters": {"model_file": str(model_path)}}}
    return yaml.safe_dump(doc)


def test_command_identifies_from_a_bag_and_writes_model_and_report(tmp_path, data):
    scenario = _scenario(tmp_path)
    _write_bag(tmp_path / "test_bag", data.segment(0, 1000), scenario)
    _write_bag(tmp_path / "validation_bag", data.segment(1000, 1500), scenario)
    read = from_bag(tmp_path / "test_bag", "/unit")
    assert np.allclose(read.u, data.u[:999]) and np.allclose(read.y, data.y[:999])
    assert read.outputs[0].unit == "K" and read.time_unit == "min" and read.sample_time == 1.0
    out = tmp_path / "ident"
    code = ident_main(
        [
            str(tmp_path / "test_bag"),
            "--namespace",
            "/unit",
            "--out",
            str(out),
            "--validation",
            str(tmp_path / "validation_bag"),
            "--name",
            "unit_model",
            "--fir-length",
            "40",
        ]
    )
    assert code == 0
    doc = json.loads((out / "unit_model.json").read_text())
    assert doc["name"] == "unit_model" and doc["outputs"][0]["unit"] == "K"
    fits = doc["identification"]["fit_validation_percent"]
    assert min(fits.values()) > 85.0
    for name in ("report.md", "step_responses.png", "fit.png"):
        assert (out / name).stat().st_size > 1000
    assert "| T | F |" in (out / "report.md").read_text()


def test_command_refuses_with_exit_2(tmp_path, data, capsys):
    u = data.u.copy()
    u[:, 0] = 5.0
    still = StepTestData(data.t, u, simulate_truth(u), INPUTS, OUTPUTS, 1.0)
    _write_bag(tmp_path / "bag", still.segment(0, 800), _scenario(tmp_path))
    code = ident_main(
        [
            str(tmp_path / "bag"),
            "--namespace",
            "/unit",
            "--out",
            str(tmp_path / "o"),
            "--fir-length",
            "40",
        ]
    )
    assert code == 2
    assert "MV 'F' never moved" in capsys.readouterr().err
    assert not (tmp_path / "o" / "identified.json").exists()
