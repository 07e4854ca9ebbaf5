"""The scenario runner runs a plant behind OPC UA: scripts/opcua_demo.sh (certificates,
the virtual DCS at a real-time factor of 60, config/cstr_opcua_demo.yaml) with the gateway
in the plant role, its lifecycle driven like any node's, the run ended by its duration on
the DCS's clock, the bag complete and the loop at the operator's targets."""

from __future__ import annotations

import os
import subprocess

import numpy as np
import pytest
from rosharness import REPO

from chem_apc.bags.reader import read_bag

pytestmark = pytest.mark.ros

TARGETS = {"C": 4.5, "T": 365.0}  # the demo's setpoint_node (targets/operator)


def test_the_runner_runs_the_gateway_scenario_to_its_duration(tmp_path):
    out = tmp_path / "run"
    proc = subprocess.run(
        [str(REPO / "scripts" / "opcua_demo.sh"), str(out)],
        cwd=REPO,
        env=dict(os.environ),
        capture_output=True,
        text=True,
        timeout=400,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    bag = read_bag(out / "bag")
    assert bag.run_status == "complete"
    for node in ("opcua_gateway_node", "mpc_node", "setpoint_node"):
        # configure and activate, driven by the runner over the lifecycle services
        assert bag.other.get(f"/cstr/{node}/transition_event", 0) >= 2, sorted(bag.other)
    meas = bag["/cstr/measurements"]
    t_end = meas.t_s[-1]
    assert t_end >= 1170.0, t_end  # 'duration: 1200.0' s of the DCS clock, 30 s intervals
    # the gateway switches the controller on after 'reengage_after_good_cycles' (3) good
    # cycles; off, it publishes no move
    assert bag["/cstr/mv"].values.shape[0] >= meas.values.shape[0] - 5
    last = meas.t_s >= t_end - 150.0  # the last five intervals
    for name, target in TARGETS.items():
        column = meas.values[last, meas.names.index(name)]
        scale = 0.05 if name == "C" else 1.0  # mol/L, K
        assert np.all(np.abs(column - target) < scale), (name, column)
