"""The report of the full hierarchy (RTO -> MPC -> PID -> plant) on a recorded run: its
steady-state profit and constraint margins against an independent closed-form evaluation
of the CSTR at the recorded MVs, its solve times against the recorded diagnostics.

One shortened run of config/cstr_pid_hierarchy.yaml (8 h: two RTO executions) is recorded
once for the module by the scenario runner (real nodes, real bag).
"""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml

from chem_apc.bags.golden import golden_dir
from chem_apc.bags.kpis import compute_kpis, context_for, topic_in
from chem_apc.bags.reader import read_bag
from chem_apc.bags.report import write_report
from chem_apc.bags.report_economics import economics_series

REPO = Path(__file__).resolve().parents[2]
HOURS = 8.0


@pytest.fixture(scope="module")
def hierarchy_bag(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("hierarchy")
    doc = yaml.safe_load((REPO / "config" / "cstr_pid_hierarchy.yaml").read_text())
    doc["/cstr/plant/plant_sim_node"]["ros__parameters"]["duration"] = HOURS
    scenario = out / "cstr_pid_hierarchy.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(scenario)]
    done = subprocess.run(
        [*cmd, "--out", str(out / "run"), "--no-report"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stdout[-3000:] + done.stderr[-3000:]
    return out / "run" / "bag"


def closed_form(T: np.ndarray, F: np.ndarray, c_in: float, T_feed: float):
    """The chapter's CSTR at steady state, written out here (section 3.2): profit [$/h]
    and conversion [-] at reactor temperature T [K] and feed flow F [m3/h]."""
    k1 = 1.2e10 * np.exp(-75000.0 / (8.314 * T))
    k2 = 3.5e9 * np.exp(-68000.0 / (8.314 * T))
    tau = 10.0 / F
    c_a = c_in / (1.0 + (k1 + k2) * tau)
    c_b, c_c = k1 * tau * c_a, k2 * tau * c_a
    heating_kw = F * 1000.0 * 4.18 * (T - T_feed) / 3600.0
    profit = 150.0 * F * c_b + 40.0 * F * c_c - 50.0 * F * c_in - 0.08 * heating_kw
    return profit, 1.0 - c_a / c_in


def test_profit_and_margins_match_the_closed_form_at_the_recorded_mvs(hierarchy_bag, tmp_path):
    data = read_bag(hierarchy_bag)
    mv = data["/cstr/mv_applied"]
    plant = [r for r in data.diagnostics if r.name == "/cstr/plant/plant_sim_node: plant"]
    assert {r.values["disturbances"] for r in plant} == {"1000,298"}
    profit, conversion = closed_form(mv.column("T"), mv.column("F"), 1000.0, 298.0)

    econ = economics_series(data, "/cstr", context_for(data, "/cstr"))
    assert econ is not None and econ.unsolved == 0
    np.testing.assert_allclose(econ.t_s, mv.t_s)
    np.testing.assert_allclose(econ.profit, profit, rtol=1e-6, atol=1e-3)
    expected_margin = np.minimum(conversion - 0.85, 1.0 - conversion)
    np.testing.assert_allclose(econ.margins["conversion"], expected_margin, atol=1e-7)
    t_meas, measured = econ.measured_margins["conversion"]
    x_meas = data["/cstr/measurements"].column("conversion")
    np.testing.assert_allclose(measured, np.minimum(x_meas - 0.85, 1.0 - x_meas))
    np.testing.assert_allclose(
        econ.margins["F"], np.minimum(mv.column("F") - 0.5, 5.0 - mv.column("F"))
    )

    report = write_report(hierarchy_bag, tmp_path / "report", "/cstr", title="hierarchy")
    kpis = report.kpis["economics"]
    hours = mv.t_s / 3600.0
    assert kpis["profit_last"] == pytest.approx(profit[-1], rel=1e-6)
    mean = np.trapezoid(profit, hours) / (hours[-1] - hours[0])
    assert kpis["profit_mean"] == pytest.approx(mean, rel=1e-6)
    rto = data["/cstr/rto/economics"]
    assert len(rto) == 2  # the RTO ran at steps 0 and 30
    assert kpis["rto_optimum_last"] == pytest.approx(rto.column("profit")[-1])
    # the RTO's optimum is the best steady state: no recorded MV sample beats it
    assert np.max(profit) <= rto.column("profit")[-1] + 1e-3
    c = kpis["constraints"]["conversion"]
    assert c["min_margin"] == pytest.approx(expected_margin.min(), abs=1e-7)
    assert c["samples_violated"] == int(np.sum(expected_margin < 0))
    assert c["samples_violated_measured"] == int(np.sum(np.minimum(x_meas - 0.85, 1 - x_meas) < 0))
    assert len(t_meas) == len(x_meas)
    text = report.markdown.read_text()
    assert "Steady-state profit rate" in text and "| conversion [-] | model constraint" in text
    assert report.png.stat().st_size > 0


def test_solve_times_per_solver_match_the_diagnostics(hierarchy_bag):
    data = read_bag(hierarchy_bag)
    kpis = compute_kpis(data, "/cstr", context=context_for(data, "/cstr"))
    for name in ("/cstr/mpc_node: mpc", "/cstr/rto_node: rto"):
        times = [
            float(r.values["solve_time_ms"])
            for r in data.diagnostics
            if r.name == name and r.values.get("status") != "not_solved"
        ]
        got = kpis["solve_times"][name]
        assert got["n"] == len(times) > 0
        assert got["max"] == max(times)
        assert got["p50"] == pytest.approx(float(np.median(times)))
    assert "/cstr/plant/plant_sim_node: plant" not in kpis["solve_times"]
    # the controller row is the MPC's alone: the RTO's statuses are not counted in it
    mpc = [r for r in data.diagnostics if r.name == "/cstr/mpc_node: mpc"]
    assert kpis["controller"]["statuses"] == len(mpc)
    # the regulatory unit below has no RTO: no steady-state economics drawn for it
    assert (
        compute_kpis(data, "/cstr/plant", context=context_for(data, "/cstr/plant"))["economics"]
        is None
    )


def test_a_unit_without_an_rto_reports_solve_times_but_no_economics(tmp_path):
    bag = golden_dir("cstr_nmpc") / "bag"
    report = write_report(bag, tmp_path, "/cstr")
    assert report.kpis["economics"] is None
    assert [n for n in report.kpis["solve_times"] if n.startswith(topic_in("/cstr", ""))]
    assert all(math.isfinite(t["max"]) for t in report.kpis["solve_times"].values())


def test_the_rtos_mv_targets_and_the_loop_setpoint_are_drawn_and_q_once(hierarchy_bag):
    """The MPC's report draws the RTO's MV targets (T, F, as the controller tracked them);
    the plant's report draws the temperature loop's setpoint (the PID node's) and Q on one
    panel (the plant reports Q twice: its measured duty and its heating power)."""
    from chem_apc.bags.report_plot import report_figure

    data = read_bag(hierarchy_bag)
    ctx = context_for(data, "/cstr")
    axes = {ax.get_ylabel(): ax for ax in report_figure(data, "/cstr", "", ctx, {}).axes}
    rto = data[topic_in("/cstr", "targets/rto")]
    for name, label in (("T", "T [K]"), ("F", "F [m3/h]")):
        (target,) = [ln for ln in axes[label].get_lines() if ln.get_label() == "MV target"]
        assert target.get_ydata()[-1] == pytest.approx(rto.column(name)[-1])
    plant = context_for(data, "/cstr/plant")
    fig = report_figure(data, "/cstr/plant", "", plant, {})
    labels = [ax.get_ylabel() for ax in fig.axes]
    assert sum("Q" in label for label in labels) == 1, labels
    (t_axis,) = [ax for ax in fig.axes if ax.get_ylabel() == "T [K]"]
    (sp,) = [ln for ln in t_axis.get_lines() if ln.get_label() == "setpoint"]
    pid = [r for r in data.diagnostics if "T.setpoint" in r.values]
    assert sp.get_ydata()[-1] == pytest.approx(float(pid[-1].values["T.setpoint"]))
    assert sp.get_ydata()[-1] == pytest.approx(rto.column("T")[-1], abs=1.0)


def test_the_temperature_peak_docs_rto_quotes_is_the_runs(hierarchy_bag):
    """docs/rto.md: the loop overshoots 380 K on the way up (in the first 8 h, which this
    shortened run shares with the 20 h one: same seed, lockstep)."""
    plant = read_bag(hierarchy_bag)[topic_in("/cstr/plant", "measurements")]
    t_peak = float(plant.column("T").max())
    text = " ".join((REPO / "docs" / "rto.md").read_text().split())
    assert f"T peaks at {t_peak:.2f} K" in text and t_peak > 380.0
    assert "without overshooting" not in text
