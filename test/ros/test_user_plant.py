"""A user's own plant: one model module plus one YAML file in a folder outside the
package, run by the installed plant_sim_node without touching node code."""

from __future__ import annotations

import shutil

import pytest
from std_msgs.msg import Float64MultiArray

from chem_apc.ros import qos
from chem_apc.ros.messages import names_of

pytestmark = pytest.mark.ros

from rosharness import REPO  # noqa: E402


def test_user_plant_runs_in_plant_sim_node(tmp_path, launch, probe, monkeypatch):
    folder = tmp_path / "my_plant"
    folder.mkdir()
    for name in ("heated_tank.py", "heated_tank.yaml"):
        shutil.copy(REPO / "examples" / "user_plant" / name, folder / name)
    monkeypatch.chdir(folder)  # model_module is given relative to the working directory
    meas = probe.subscribe(Float64MultiArray, "/tank/measurements", qos.MEASUREMENTS)
    plant = launch(
        "plant_sim_node",
        folder / "heated_tank.yaml",
        namespace="/tank",
        extra=["-p", "min_subscribers:=1"],
    )  # wait for this test's probe
    assert probe.spin_until(lambda: len(meas) >= 3, 30.0), plant.output()
    assert plant.wait(60.0) == 0, plant.output()
    assert names_of(meas[-1]) == ("h", "T")
    h, temp = meas[-1].data
    assert 0.05 < h < 3.0 and 273.0 < temp < 373.0
    assert "plant 'heated_tank' ready" in plant.output()
