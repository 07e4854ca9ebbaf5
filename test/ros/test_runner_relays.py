"""A regulatory layer relays measurements: the runner waits for its readers and the
recorder records every relayed topic, or the run fails (never a silently missing topic)."""

from __future__ import annotations

import pytest
import yaml
from rosharness import CONFIG, run_scenario

from chem_apc.ros.scenario_runner import parse_scenario

pytestmark = pytest.mark.ros

STEPS = 60


def test_each_measurement_reader_of_the_plant_is_counted():
    from chem_apc.ros.scenario_runner import _measurement_readers

    scenario = parse_scenario(CONFIG / "cstr_pid_hierarchy.yaml")
    readers = {n.executable: n.reads_measurements_of() for n in scenario.nodes}
    assert readers == {
        "rto_node": None,  # it reads pid_node's relay on rto/measurements
        "mpc_node": "/cstr",
        "pid_node": "/cstr/plant",
        "plant_sim_node": None,
    }
    assert _measurement_readers(scenario, "/cstr/plant") == 1


def test_setpoint_node_is_not_counted_as_a_reader_of_measurements():
    """It reads nothing: counted, the plant waited out startup_timeout_s for it (issue 18)."""
    from chem_apc.ros.scenario_runner import _measurement_readers

    scenario = parse_scenario(CONFIG / "cstr_nmpc.yaml")
    readers = {n.executable: n.reads_measurements_of() for n in scenario.nodes}
    assert readers == {"setpoint_node": None, "mpc_node": "/cstr", "plant_sim_node": None}
    assert _measurement_readers(scenario, "/cstr") == 1


def test_pid_hierarchy_bag_holds_every_relayed_topic(tmp_path):
    doc = yaml.safe_load((CONFIG / "cstr_pid_hierarchy.yaml").read_text())
    plant = doc["/cstr/plant/plant_sim_node"]["ros__parameters"]
    plant["duration"] = STEPS * 0.025  # h: 1.5 min steps
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(doc, sort_keys=False))
    proc = run_scenario(path, tmp_path / "out")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    meta = yaml.safe_load((tmp_path / "out" / "bag" / "metadata.yaml").read_text())
    counts = {
        t["topic_metadata"]["name"]: t["message_count"]
        for t in meta["rosbag2_bagfile_information"]["topics_with_message_count"]
    }
    steps = counts["/cstr/plant/measurements"]
    assert steps == STEPS + 1
    # pid_node relays each MPC-interval measurement to the RTO and to the MPC.
    assert counts["/cstr/measurements"] == counts["/cstr/rto/measurements"] > 0
    assert counts["/cstr/measurements"] == counts["/cstr/mv"]
