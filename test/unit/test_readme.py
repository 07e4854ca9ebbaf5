"""The README's Python examples run as written."""

from __future__ import annotations

import re
from pathlib import Path

README = (Path(__file__).resolve().parents[2] / "README.md").read_text()


def _block_after(heading: str) -> str:
    section = README.split(heading, 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S).group(1)


def test_core_example_runs_and_controls():
    namespace: dict = {}
    exec(compile(_block_after("## Using the core without ROS"), "README", "exec"), namespace)
    result, step = namespace["result"], namespace["step"]
    assert result.success
    assert abs(step.x[1] - 360.0) < 3.0  # T is brought to its setpoint region in 20 min


def test_user_plant_example_matches_the_shipped_module():
    shipped = Path(__file__).resolve().parents[2] / "examples/user_plant/heated_tank.py"
    text = shipped.read_text()
    for line in ('name = "heated_tank"', "rate_limit=200.0", "278.7"):
        assert line in text and line in README
