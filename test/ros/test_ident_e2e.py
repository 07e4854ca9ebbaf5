"""End to end over ROS, shortened: the step test of reactor_column (plant_sim_node +
step_test_node through the scenario runner), identification from its bag, and mpc_node
on the identified model (``model_file:``) against mpc_node on the plant's own model, on
setpoint steps of 10 % of each CV's range and a disturbance step of 10 % of its range.

The full runs (reactor_column and cstr_rto_jacket, longer tests) are
benchmarks/bench_ident.py; the acceptance figures are the issue's: each gain within 10 %
of the true linearisation's or within 5 % of its CV row's largest gain, closed-loop IAE
at most 20 % above the exact model's, no limit violated.
"""

from __future__ import annotations

import os
import sys
from dataclasses import replace

import numpy as np
import pytest
from rosharness import REPO

sys.path.insert(0, str(REPO / "benchmarks"))

from ident_e2e import REACTOR_COLUMN, end_to_end  # noqa: E402

pytestmark = pytest.mark.ros

SHORT = replace(REACTOR_COLUMN, test_duration=800.0, settling_time=80.0, loop_duration=120.0)


def test_step_test_identify_and_control_reactor_column_over_ros(tmp_path):
    r = end_to_end(SHORT, tmp_path, domain=os.environ["ROS_DOMAIN_ID"])
    assert r["step_test_violations"] == []  # the test kept every CV inside its limits
    assert r["gains_ok"].all(), (r["identified_gains"], r["true_gains"])
    assert r["violations"] == []
    for cv, exact in r["iae_exact"].items():
        assert r["iae_identified"][cv] <= 1.2 * exact, (cv, r["iae_identified"], r["iae_exact"])
    model = r["result"].model  # the tested unit's variables and the test's interval
    assert model.sample_time == 1.0 and model.outputs[0].unit == "K"
    assert np.isfinite(model.steady_state_gain()).all()
