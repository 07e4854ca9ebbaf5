"""Loss-free, deterministic recording: two real runs of the CSTR NMPC scenario through the
scenario runner, one recorded to MCAP and one to sqlite3.

Each bag is decoded by a reader that is not the package's (mcap + mcap-ros2-support for
MCAP, rosbags for sqlite3) and its counts are checked against what the nodes say they
published; the two bags are equal message for message (wall-time fields excepted), every
answer of step k carries step k's stamp, and the metadata holds the offered QoS (latched
setpoints latched) and the ROS distro.
"""

from __future__ import annotations

import re
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader
from rosharness import CONFIG, run_scenario

from chem_apc.bags.reader import DIAGNOSTIC_ARRAY, read_bag, typestore
from chem_apc.bags.report import compare_bags

pytestmark = pytest.mark.ros
SCENARIO = CONFIG / "cstr_nmpc.yaml"


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """{storage: run folder} of two runs of the same lockstep scenario."""
    out = {}
    for storage in ("mcap", "sqlite3"):
        folder = tmp_path_factory.mktemp(f"run_{storage}")
        proc = run_scenario(SCENARIO, folder, "--storage", storage)
        assert proc.returncode == 0, proc.stdout + proc.stderr
        out[storage] = folder
    return out


NODES = ("/cstr/plant_sim_node", "/cstr/mpc_node")
PERIOD_STEPS = 10  # diagnostics_period_steps: the default, the scenario leaves it


def _check_diagnostics_rate(run: Path) -> None:
    """/diagnostics holds, of each node's status-topic statuses, every one whose level or
    message differs from the last one sent there, and never skips PERIOD_STEPS in a row:
    the rate rule, checked on the raw bag (rosbags), not by the package's reader."""
    by_topic: dict[str, list[tuple[int, str, int, str]]] = {}
    with Reader(run / "bag") as reader:
        for connection, _, raw in reader.messages():
            if connection.msgtype != DIAGNOSTIC_ARRAY:
                continue
            msg = typestore().deserialize_cdr(raw, connection.msgtype)
            stamp = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            for st in msg.status:
                level = st.level if isinstance(st.level, int) else st.level[0]
                by_topic.setdefault(connection.topic, []).append(
                    (stamp, st.name, level, st.message)
                )
    sent = set(by_topic["/diagnostics"])
    for node in NODES:
        own = by_topic[f"{node}/status"]
        assert {d for d in sent if d[1].startswith(node + ":")} <= set(own), node
        last, skipped = None, 0
        for status in own:
            key = status[2:]
            if key != last:
                assert status in sent, (node, status)  # a change: at once
            skipped = 0 if status in sent else skipped + 1
            assert skipped < PERIOD_STEPS, (node, status)
            last = key if status in sent else last
        ratio = len([d for d in sent if d[1].startswith(node + ":")]) / len(own)
        assert ratio <= 0.2, (node, ratio)  # a bounded rate: not every step


def _plant_steps(run: Path) -> int:
    log = (run / "logs" / "cstr_plant_sim_node.log").read_text()
    return int(re.findall(r"duration reached after (\d+) steps", log)[-1])


def _independent_counts(run: Path, storage: str) -> Counter:
    counts: Counter = Counter()
    if storage == "mcap":
        (mcap_file,) = (run / "bag").glob("*.mcap")
        with mcap_file.open("rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            for _, channel, _, decoded in reader.iter_decoded_messages():
                assert decoded is not None
                counts[channel.topic] += 1
    else:
        with Reader(run / "bag") as reader:
            for connection, _, raw in reader.messages():
                typestore().deserialize_cdr(raw, connection.msgtype)
                counts[connection.topic] += 1
    return counts


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_every_published_message_is_in_the_bag(runs, storage):
    run = runs[storage]
    steps = _plant_steps(run)
    assert steps == 100
    counts = _independent_counts(run, storage)
    assert counts["/clock"] == counts["/cstr/measurements"] == counts["/cstr/mv_applied"]
    assert counts["/cstr/measurements"] == steps + 1
    assert counts["/cstr/mv"] == counts["/cstr/mpc/prediction"] == steps + 1
    assert counts["/cstr/targets/operator"] == 1  # the setpoint_node publishes once, latched
    for node in NODES:  # every step's status on the node's own status topic
        assert counts[f"{node}/status"] == steps + 1
    _check_diagnostics_rate(run)
    assert "/cstr/disturbances" not in counts  # nothing publishes it: not recorded
    data = read_bag(run / "bag")
    plant = [r for r in data.diagnostics if r.name.endswith(": plant")]
    assert plant[-1].values["mv_received"] == str(steps)  # answers to steps 0..N-1
    assert plant[-1].values["lockstep_timeouts"] == "0"
    assert {t: s.count for t, s in data.topics.items()} == dict(counts)


def test_two_runs_give_equal_bags(runs):
    result = compare_bags(runs["mcap"] / "bag", runs["sqlite3"] / "bag", rtol=0.0, atol=0.0)
    assert result.passed, result.summary()


def test_every_answer_carries_its_steps_stamp(runs):
    data = read_bag(runs["mcap"] / "bag")
    steps = data["/cstr/measurements"].t_ns
    assert np.array_equal(data["/cstr/mv"].t_ns, steps)
    assert np.array_equal(data["/cstr/mv_applied"].t_ns, steps)
    prediction = np.array([round(p.t_s * 1e9) for p in data.predictions["/cstr/mpc/prediction"]])
    assert np.array_equal(prediction, steps)
    for who in (": mpc", ": plant"):
        stamps = np.array([round(r.t_s * 1e9) for r in data.diagnostics if r.name.endswith(who)])
        assert np.array_equal(stamps, steps), who
    assert np.array_equal(data.clock.t_ns, steps)


@pytest.mark.parametrize("storage", ["mcap", "sqlite3"])
def test_metadata_holds_offered_qos_and_distro(runs, storage):
    meta = yaml.safe_load((runs[storage] / "bag" / "metadata.yaml").read_text())
    info = meta["rosbag2_bagfile_information"]
    assert info["version"] == 9 and info["ros_distro"] == "jazzy"
    assert info["custom_data"]["chem_apc.run_status"] == "complete"
    topics = {
        t["topic_metadata"]["name"]: t["topic_metadata"] for t in info["topics_with_message_count"]
    }
    setpoints = topics["/cstr/targets/operator"]["offered_qos_profiles"]
    assert [p["durability"] for p in setpoints] == ["transient_local"]
    assert setpoints[0]["reliability"] == "reliable"
    for name in ("/cstr/measurements", "/cstr/mv", "/clock"):
        profiles = topics[name]["offered_qos_profiles"]
        assert profiles and all(p["durability"] == "volatile" for p in profiles), name
    assert topics["/diagnostics"]["offered_qos_profiles"]
    for key in ("deadline", "lifespan", "liveliness_lease_duration"):
        assert set(setpoints[0][key]) == {"sec", "nsec"}
