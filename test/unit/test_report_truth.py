"""Reports that tell the truth (issue 21): references from whatever the controller tracked,
KPIs by their textbook definitions, units and deviation marks on every axis, recovery of a
killed run's bag. Every KPI of one golden bag is recomputed here from the MCAP file with
the ``mcap`` library alone (no chem_apc reader)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader

from chem_apc.bags import BagWriter
from chem_apc.bags.cli import main as bag_cli
from chem_apc.bags.kpis import SCENARIO_KEY, compute_kpis, context_for
from chem_apc.bags.reader import BagError, read_bag
from chem_apc.bags.report import write_report
from chem_apc.bags.report_economics import economics_series
from chem_apc.bags.report_plot import report_figure

GOLDEN = Path(__file__).resolve().parents[1] / "data" / "bags"
NMPC = GOLDEN / "cstr_nmpc" / "bag"


def _mcap_topics(bag: Path) -> dict[str, list]:
    """Every message of the bag's MCAP file: topic -> [(log_time_ns, decoded message)]."""
    seen: dict[str, list] = {}
    with open(next(bag.glob("*.mcap")), "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for _schema, channel, message, msg in reader.iter_decoded_messages():
            seen.setdefault(channel.topic, []).append((message.log_time, msg))
    return seen


def _array(messages: list) -> tuple[np.ndarray, list[str], np.ndarray]:
    t = np.array([stamp for stamp, _ in messages], dtype=np.int64)
    names = messages[0][1].layout.dim[0].label.split(",")
    return t, names, np.array([list(m.data) for _, m in messages], dtype=float)


def _axes_by_label(fig) -> dict[str, object]:
    return {ax.get_ylabel(): ax for ax in fig.axes}


def _line_labels(ax) -> list[str]:
    return [line.get_label() for line in ax.get_lines()]


def test_every_kpi_of_the_nmpc_bag_recomputed_from_the_mcap_file(tmp_path):
    """IAE, ISE, final-window error and std, overshoot (reached or not), settling in the
    stated band, MV travel from the MV in force before the first move, max move."""
    kpis = write_report(NMPC, tmp_path, "/cstr").kpis
    seen = _mcap_topics(NMPC)
    t_y, y_names, y = _array(seen["/cstr/measurements"])
    (t_r, r_msg), *_ = seen["/cstr/targets/operator"]
    r = dict(zip(r_msg.layout.dim[0].label.split(","), r_msg.data))
    scenario = yaml.safe_load(read_bag(NMPC).custom[SCENARIO_KEY])
    noise = scenario["/cstr/plant_sim_node"]["ros__parameters"]["measurement_noise_std"]
    d_step = 20.0  # min: C_in 10 -> 12, the plant's diagnostics
    t = t_y / 60e9
    for j, name in enumerate(y_names):
        e = y[:, j] - r[name]
        k = kpis["cv"][name]
        assert k["iae"] == pytest.approx(
            sum((abs(e[i]) + abs(e[i + 1])) / 2 * (t[i + 1] - t[i]) for i in range(len(e) - 1))
        )
        assert k["ise"] == pytest.approx(np.trapezoid(e**2, t))
        w = len(e) // 10
        assert k["final_mean_error"] == pytest.approx(e[-w:].mean())
        assert k["steady_state_std"] == pytest.approx(e[-w:].std())
        # step response: from t = 0 to the disturbance step
        window = t < d_step
        s = r[name] - y[0, j]
        signed = e[window] * np.sign(s)
        band = max(0.05 * abs(s), 3 * noise[j])
        assert k["settling_band"] == pytest.approx(band)
        if signed.max() >= 0:
            assert k["reached"] and k["overshoot_pct"] == pytest.approx(signed.max() / abs(s) * 100)
        else:
            assert not k["reached"] and k["overshoot_pct"] is None
        last_out = np.flatnonzero(np.abs(signed) > band)[-1]
        assert k["settling_time"] == pytest.approx(t[window][last_out + 1])
    # C never reaches the setpoint 5 (an offset, not an overshoot); T overshoots 360 K
    assert kpis["cv"]["C"]["overshoot_pct"] is None and kpis["cv"]["T"]["reached"]
    _, u_names, u = _array(seen["/cstr/mv"])
    _, _, applied = _array(seen["/cstr/mv_applied"])
    path = np.vstack([applied[:1], u])  # the MV in force before the first move, then each move
    for j, name in enumerate(u_names):
        moves = np.abs(np.diff(path[:, j]))
        assert kpis["mv"][name]["travel"] == pytest.approx(moves.sum())
        assert kpis["mv"][name]["max_abs_move"] == pytest.approx(moves.max())
        assert kpis["mv"][name]["min"] == u[:, j].min() and kpis["mv"][name]["max"] == u[:, j].max()
    assert kpis["mv"]["Q"]["max_abs_move"] == pytest.approx(4136.31, abs=0.01)  # 0 -> 4136
    text = (tmp_path / "report.md").read_text()
    assert "- (setpoint not reached)" in text and "(± 1.5 K)" in text


def _without_topic(source: Path, out: Path, drop: str) -> Path:
    """A copy of a recorded bag without one topic: the bag of the same run had its
    setpoints been given as mpc_node parameters (the node's diagnostics, which carry the
    setpoints it tracks, are unchanged)."""
    with Reader(source) as reader, BagWriter(out) as writer:
        writer.set_custom_data(SCENARIO_KEY, read_bag(source).custom[SCENARIO_KEY])
        for conn in reader.connections:
            if conn.topic != drop:
                writer.add_topic(conn.topic, conn.msgtype, conn.ext.offered_qos_profiles)
        for conn, stamp, raw in reader.messages():
            if conn.topic != drop:
                writer.write_raw(conn.topic, stamp, raw)
    return out


def test_setpoints_given_only_as_parameters_are_drawn_and_scored(tmp_path):
    bag = _without_topic(NMPC, tmp_path / "bag", "/cstr/targets/operator")
    data = read_bag(bag)
    assert "/cstr/targets/operator" not in data.series
    kpis = compute_kpis(data, "/cstr", context=context_for(data, "/cstr"))
    original = compute_kpis(read_bag(NMPC), "/cstr", context=context_for(read_bag(NMPC), "/cstr"))
    assert set(kpis["cv"]) == {"C", "T"} and set(kpis["cv_vs_target"]) == {"C", "T"}
    assert kpis["cv"]["C"]["iae"] == pytest.approx(original["cv"]["C"]["iae"])
    assert kpis["cv"]["T"]["iae"] == pytest.approx(46.4935, abs=1e-4)
    assert "setpoints (/diagnostics" in kpis["reference_topic"]
    fig = report_figure(data, "/cstr", "", context_for(data, "/cstr"), {})
    axes = _axes_by_label(fig)
    assert "setpoint" in _line_labels(axes["C [kmol/m3]"])
    assert "setpoint" in _line_labels(axes["T [K]"])


def test_deviation_variables_are_marked_on_axes_and_tables(tmp_path):
    bag = GOLDEN / "distillation_mpc" / "bag"
    write_report(bag, tmp_path, "/column")
    data = read_bag(bag)
    fig = report_figure(data, "/column", "", context_for(data, "/column"), {})
    labels = set(_axes_by_label(fig))
    assert {"T_top [K], deviation", "reflux_flow [kg/min], deviation"} <= labels
    assert "| T_top [K], deviation |" in (tmp_path / "report.md").read_text()


def test_profit_axis_and_gap_carry_the_models_economics_unit(tmp_path):
    bag = GOLDEN / "reactor_column_hierarchy_short" / "bag"
    write_report(bag, tmp_path, "/unit")
    data = read_bag(bag)
    ctx = context_for(data, "/unit")
    fig = report_figure(data, "/unit", "", ctx, {}, economics_series(data, "/unit", ctx))
    assert "profit rate [$/h]" in _axes_by_label(fig)
    text = (tmp_path / "report.md").read_text()
    assert "Steady-state profit rate [$/h]" in text
    gap = json.loads((tmp_path / "kpis.json").read_text())["economics"]["gap_to_rto_last"]
    assert f"gap {gap:.6g} $/h" in text


_KILLED = """
import os, signal, sys
from chem_apc.bags import BagWriter, named_array_msg
bag = BagWriter(sys.argv[1]).open()
bag.set_custom_data("chem_apc.scenario", open(sys.argv[2]).read())
bag.add_topic("/cstr/measurements", "std_msgs/msg/Float64MultiArray")
for k in range(20):
    msg = named_array_msg(["C", "T"], [2.0, 350.0 + k])
    bag.write_message("/cstr/measurements", k * 30 * 10**9, msg)
bag.checkpoint()
os.kill(os.getpid(), signal.SIGKILL)
"""


def test_a_killed_runs_bag_names_recover_and_keeps_its_scenario(tmp_path, capsys):
    bag = tmp_path / "bag"
    scenario = NMPC.parent / "scenario.yaml"
    proc = subprocess.run([sys.executable, "-c", _KILLED, str(bag), str(scenario)], timeout=60)
    assert proc.returncode == -9
    assert bag_cli(["info", str(bag)]) == 2
    err = capsys.readouterr().err
    assert f"chem_apc_bag recover {bag}" in err and "killed" in err
    assert bag_cli(["recover", str(bag)]) == 0
    recovered = tmp_path / "bag-recovered"
    assert not list(recovered.glob("chem_apc_custom_data.yaml"))  # closed cleanly
    kpis = write_report(recovered, tmp_path / "report", "/cstr").kpis
    assert kpis["model"] == "nonlinear_cstr" and kpis["time_unit"] == "min"
    assert kpis["duration"] == pytest.approx(19 * 0.5)


def test_recover_of_a_bag_with_no_message_exits_2_and_writes_nothing(tmp_path, capsys):
    bag = tmp_path / "bag"
    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            _KILLED.replace("range(20)", "range(0)"),
            str(bag),
            str(NMPC.parent / "scenario.yaml"),
        ],
        timeout=60,
    )
    assert proc.returncode == -9
    assert bag_cli(["recover", str(bag)]) == 2
    assert "nothing written" in capsys.readouterr().err
    assert not (tmp_path / "bag-recovered").exists()
    with pytest.raises(BagError):
        read_bag(bag)


def test_the_docs_end_values_of_the_nmpc_run_are_the_golden_bags(tmp_path):
    """README and docs/control.md quote the end state of `chem_apc_bag report` on the golden
    cstr_nmpc bag (the scenario config/cstr_nmpc.yaml records)."""
    assert bag_cli(["report", str(NMPC), "--out", str(tmp_path), "--namespace", "/cstr"]) == 0
    end = json.loads((tmp_path / "kpis.json").read_text())["end_state"]
    q = end["mv"]["Q"]
    readme = (Path(__file__).resolve().parents[2] / "README.md").read_text()
    control = (Path(__file__).resolve().parents[2] / "docs" / "control.md").read_text()
    assert end["u_target"]["Q"] == -5000.0 and "puts Q on its -5000 kJ/min limit" in readme
    assert f"the last {q['last']:.0f}, the mean of the last 10 steps {q['final_mean']:.0f}" in (
        " ".join(readme.split())
    )
    y = end["y_target"]
    assert f"its last target C = {y['C']:.3f}, T = {y['T']:.3f} K, Q = -5000 kJ/min" in control
    assert f"the moves end at {q['last']:.0f} kJ/min" in control
    assert f"T peaks at {end['measurements']['T']['max']:.2f} K" in control
