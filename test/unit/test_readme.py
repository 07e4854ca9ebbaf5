"""The Python examples of docs/core.md and docs/user_plant.md (once in the README) run as
written."""

from __future__ import annotations

import re
from pathlib import Path

DOCS = Path(__file__).resolve().parents[2] / "docs"
CORE = (DOCS / "core.md").read_text()
USER_PLANT = (DOCS / "user_plant.md").read_text()


def _block_after(heading: str, text: str) -> str:
    section = text.split(heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_core_example_runs_and_controls():
    namespace: dict = {}
    exec(compile(_block_after("# Using the core without ROS", CORE), "docs", "exec"), namespace)
    result, step = namespace["result"], namespace["step"]
    assert result.success
    assert abs(step.x[1] - 360.0) < 3.0  # T is brought to its setpoint region in 20 min


def test_user_plant_example_matches_the_shipped_module():
    shipped = Path(__file__).resolve().parents[2] / "examples/user_plant/heated_tank.py"
    text = shipped.read_text()
    for line in ('name = "heated_tank"', "rate_limit=200.0", "278.7"):
        assert line in text and line in USER_PLANT


def test_discrete_dead_time_example_has_its_gain_and_dead_time():
    """docs/user_plant.md's first-order-plus-dead-time plant, against its closed form
    ``T - T0 = 0.8 * (1 - a**(k - 3))`` per % of valve, zero up to sample 3 inclusive."""
    import math

    import numpy as np

    from chem_apc.sim import PlantSimulator

    section = USER_PLANT.split("# Add your own plant", 1)[1]
    namespace: dict = {}
    exec(compile(_block_after_in(section, "DiscreteLinearModel"), "docs", "exec"), namespace)
    model = namespace["model"]
    a = math.exp(-1.0 / 5.0)
    expected = [0.0] * 4 + [0.8 * (1.0 - a ** (k - 3)) for k in range(4, 31)]
    assert np.allclose(model.step_response(30)[:, 0, 0], expected, atol=1e-12)
    assert np.allclose(model.steady_state_gain(), 0.8)
    assert model.dead_time_matrix().tolist() == [[3.0]]
    sim = PlantSimulator(model)  # the simulator steps it like any discrete model
    temps = [sim.step([50.0]).y[0] for _ in range(60)]
    assert temps[2] == 350.0 and temps[3] > 350.0  # a move at k=0 is seen at y[4]
    assert abs(temps[-1] - 358.0) < 1e-3  # +10 % valve, 0.8 K/%


def _block_after_in(section: str, marker: str) -> str:
    """The first python block of ``section`` after the text ``marker``."""
    rest = section.split(marker, 1)[1]
    return re.search(r"```python\n(.*?)```", rest, re.S).group(1)
