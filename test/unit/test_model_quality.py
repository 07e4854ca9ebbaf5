"""Model quality in operation: the controller's model open loop on a bag's MVs.

The bag holds a scenario whose mpc_node loads a model file (the known 2x2 system of
test_identification.py) and the plant's measurements and readbacks. Driven by the same
MVs, a plant equal to the model gives windowed fits near 100 % (noise aside, "ok"); a
plant whose gains are 2.5 times the model's (a model gone stale after a change on the
unit) gives fits far below the 50 % threshold ("re-identify"). An added constant offset (an
unmeasured disturbance the bias takes) does not count as mismatch.
"""

from __future__ import annotations

import numpy as np
import yaml
from test_identification import truth

from chem_apc.bags import BagWriter
from chem_apc.bags.kpis import SCENARIO_KEY
from chem_apc.bags.reader import read_bag
from chem_apc.bags.report import write_report
from chem_apc.bags.report_model_quality import REIDENTIFY_FIT, model_quality_kpis
from chem_apc.bags.writer import named_array_msg
from chem_apc.identification.signals import gbn_design
from chem_apc.models.model_file import write_model_file


def _bag(tmp_path, gain_factor: float, offset: float = 0.0):
    model = truth()
    path = write_model_file(model, tmp_path / "controller_model.json")
    scenario = {
        "/unit/plant_sim_node": {"ros__parameters": {"model_file": str(path)}},
        "/unit/mpc_node": {"ros__parameters": {"model_file": str(path), "cv_names": ["T", "L"]}},
    }
    u = gbn_design(["F", "Q"], [5.0, 50.0], [1.0, 1.0], 8.0, 400.0, 1.0, seed=5).values
    m = model.matrices()
    x = np.zeros(model.nx)
    rng = np.random.default_rng(1)
    bag_path = tmp_path / f"bag_{gain_factor}"
    with BagWriter(bag_path) as bag:
        bag.add_topic("/unit/measurements", "std_msgs/msg/Float64MultiArray")
        bag.add_topic("/unit/mv_applied", "std_msgs/msg/Float64MultiArray")
        bag.set_custom_data(SCENARIO_KEY, yaml.safe_dump(scenario))
        for k in range(len(u)):
            stamp = int(60e9 * (k + 1))
            y = model.evaluate_outputs(x, u[k], []) + 0.02 * rng.standard_normal(2)
            y = y + (offset if k > 200 else 0.0)
            bag.write_message("/unit/measurements", stamp, named_array_msg(["T", "L"], y))
            previous = u[k - 1] if k else u[0]
            bag.write_message("/unit/mv_applied", stamp, named_array_msg(["F", "Q"], previous))
            x = m["A"] @ x + gain_factor * (m["B"] @ (u[k] - model.nominal_input()))
    return bag_path


def test_a_matching_model_is_ok_and_an_offset_is_not_mismatch(tmp_path):
    q = model_quality_kpis(read_bag(_bag(tmp_path, 1.0, offset=3.0)), "/unit")
    for name in ("T", "L"):
        assert q["cvs"][name]["verdict"] == "ok"
        assert q["cvs"][name]["median_fit_percent"] > 90.0
        assert q["cvs"][name]["windows"] >= 10


def test_a_stale_model_says_re_identify_in_the_report(tmp_path):
    bag = _bag(tmp_path, 2.5)
    q = model_quality_kpis(read_bag(bag), "/unit")
    for name in ("T", "L"):
        assert q["cvs"][name]["verdict"] == "re-identify"
        assert q["cvs"][name]["median_fit_percent"] < REIDENTIFY_FIT
    report = write_report(bag, tmp_path / "report", namespace="/unit")
    text = report.markdown.read_text()
    assert "Model quality" in text and "| T |" in text and "re-identify" in text
