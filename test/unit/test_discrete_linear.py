"""Discrete linear models with dead times: realisation, model files, use in the MPC."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from chem_apc.control import controller_from_config
from chem_apc.errors import ConfigError
from chem_apc.models import DiscreteLinearModel, Variable, create_model
from chem_apc.models.discrete_linear import taps_from_dead_times
from chem_apc.models.model_file import load_model_file, write_model_file
from chem_apc.sim import PlantSimulator


def _two_by_two() -> type[DiscreteLinearModel]:
    """Two first-order CVs, per-pair dead times 2, 4 / 1, 3 samples (block per CV)."""
    a1, a2 = math.exp(-1 / 4), math.exp(-1 / 8)
    gains = np.array([[1.5, -0.5], [0.8, 2.0]])
    dead = [[2, 4], [1, 3]]
    taps = [np.zeros((2, 2)) for _ in range(5)]
    for i, a in enumerate((a1, a2)):
        for j in range(2):
            taps[dead[i][j]][i, j] = gains[i, j] * (1 - a)

    class TwoByTwo(DiscreteLinearModel):
        name = "test_two_by_two"
        inputs = (
            Variable("F", "m3/h", 0.0, 10.0, 5.0, rate_limit=2.0),
            Variable("Q", "kW", 0.0, 100.0, 50.0, rate_limit=20.0),
        )
        outputs = (Variable("T", "K", 300.0, 400.0, 350.0), Variable("L", "m", 0.0, 4.0, 2.0))
        A = np.diag([a1, a2])
        B_taps = taps
        C = np.eye(2)
        sample_time = 1.0

    return TwoByTwo


def test_per_pair_dead_times_and_gains_are_those_written():
    model = _two_by_two()()
    assert model.dead_time_matrix().tolist() == [[2, 4], [1, 3]]
    assert np.allclose(model.steady_state_gain(), [[1.5, -0.5], [0.8, 2.0]])
    s = model.step_response(40)
    assert np.all(s[:3, 0, 0] == 0) and s[3, 0, 0] > 0  # dead time 2: first seen at k=3
    assert np.all(s[:5, 0, 1] == 0) and s[5, 0, 1] < 0
    assert model.nx == 2 + 2 * 4  # dynamic states + 4 lags of both inputs
    assert all(v.unit == "" and v.lower == -math.inf for v in model.states)


def test_dead_times_per_input_need_one_whole_number_each():
    with pytest.raises(ConfigError, match="one non-negative whole number"):
        taps_from_dead_times(np.ones((1, 2)), [1])
    with pytest.raises(ConfigError, match="one non-negative whole number"):
        taps_from_dead_times(np.ones((1, 1)), [-1])


def test_model_file_round_trip_and_loading_by_path(tmp_path):
    model = _two_by_two()()
    path = write_model_file(model, tmp_path / "m.json", {"method": "test"})
    doc = json.loads(path.read_text())
    doc["name"] = "from_file_2x2"
    path.write_text(json.dumps(doc))
    loaded = create_model("", None, "", str(path))
    assert loaded.name == "from_file_2x2"
    assert loaded.input_names == ("F", "Q") and loaded.outputs[0].unit == "K"
    assert loaded.inputs[1].rate_limit == 20.0 and loaded.outputs[1].upper == 4.0
    assert np.allclose(loaded.step_response(30), model.step_response(30))
    assert loaded.identification == {"method": "test"}
    with pytest.raises(ConfigError, match="differs from the name"):
        create_model("other", None, "", str(path))
    with pytest.raises(ConfigError, match="does not exist"):
        load_model_file(tmp_path / "missing.json")
    doc["C"] = [[1.0, 0.0]]
    path.write_text(json.dumps(doc))
    with pytest.raises(ConfigError, match="C is"):
        load_model_file(path)


def test_linear_mpc_on_a_dead_time_model_is_offset_free():
    """The MPC on the model itself with a +3 K output bias on the plant: reaches the
    setpoint (output-disturbance estimate), never moves an MV outside its limits."""
    cls = _two_by_two()
    model = cls()
    mpc = controller_from_config(
        model,
        {
            "model": model.name,
            "controller": "linear",
            "prediction_horizon": 30,
            "control_horizon": 8,
            "setpoints": [355.0, 2.2],
        },
    )
    sim = PlantSimulator(model)
    y, u = sim.measure() + [3.0, 0.0], sim.u
    mpc.initialize(y, u)
    for _ in range(80):
        result = mpc.step(y, [355.0, 2.2], u)
        step = sim.step(result.u)
        y, u = step.y + [3.0, 0.0], step.u_applied
        assert np.all(u >= [0.0, 0.0]) and np.all(u <= [10.0, 100.0])
    assert abs(y[0] - 355.0) < 0.01 and abs(y[1] - 2.2) < 1e-3
