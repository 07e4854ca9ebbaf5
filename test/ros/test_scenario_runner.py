"""The scenario runner fails loudly when a node fails, and records what a plant-only run
publishes."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from rosharness import CONFIG, REPO, run_scenario, write_yaml

from chem_apc.bags.reader import read_bag

pytestmark = pytest.mark.ros


def run(scenario, out):
    env = dict(os.environ)
    env.pop("ROS_DOMAIN_ID", None)
    return subprocess.run(
        [
            sys.executable,
            "-m",
            "chem_apc.ros.scenario_runner",
            str(scenario),
            "--out",
            str(out),
            "--timeout",
            "120",
        ],
        cwd=REPO,
        env=env,
        capture_output=True,
        text=True,
        timeout=300,
    )


def test_a_failing_node_fails_the_run_and_is_named(tmp_path):
    text = (
        (CONFIG / "distillation_mpc.yaml")
        .read_text()
        .replace("    controller: linear\n", "    controller: linear\n    bogus_key: 1.0\n")
    )
    proc = run(write_yaml(tmp_path / "bad.yaml", text), tmp_path / "out")
    assert proc.returncode == 1
    # the runner configures its nodes over the lifecycle service: a refused configure
    # names the node and the reason its log gives
    failed = "column_mpc_node configure failed: configuration error: "
    assert failed in proc.stderr and "unknown parameter(s) ['bogus_key']" in proc.stderr
    log = (tmp_path / "out" / "logs" / "column_mpc_node.log").read_text()
    assert "unknown parameter(s) ['bogus_key']" in log
    status = read_bag(tmp_path / "out" / "bag").run_status  # what exit 1 says, never complete
    assert status.startswith(f"failed: {failed}"), status


def test_an_out_folder_that_holds_files_is_refused_with_one_line(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / "report.md").write_text("an earlier run's\n")
    proc = run_scenario(CONFIG / "cstr_open_loop.yaml", out)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert proc.stderr.count("\n") == 1 and proc.stderr.startswith(f"[FATAL] --out {out} exists")
    assert sorted(p.name for p in out.iterdir()) == ["report.md"]


def test_open_loop_scenario_is_recorded_with_plot(tmp_path):
    proc = run(CONFIG / "cstr_open_loop.yaml", tmp_path)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    data = read_bag(tmp_path / "bag")
    meas = data["/cstr/measurements"]
    assert len(meas) == 101 and meas.t_s[-1] == pytest.approx(3000.0)
    assert (tmp_path / "report_cstr" / "report.png").stat().st_size > 10_000
    c_in = [r.values["disturbances"] for r in data.diagnostics if r.name.endswith(": plant")]
    assert c_in[0].startswith("10,") and c_in[-1].startswith("12,")


def test_a_run_cut_short_by_the_timeout_says_so(tmp_path):
    """--timeout stops the run in order: exit 4, the bag complete as far as it goes, its
    run status and the report saying the run was cut short."""
    from chem_apc.ros.scenario_runner import EXIT_TIMEOUT

    long_run = REPO / "test" / "data" / "scenarios" / "long_column.yaml"
    out = tmp_path / "out"
    proc = run_scenario(long_run, out, "--timeout", "10")
    assert proc.returncode == EXIT_TIMEOUT, proc.stdout + proc.stderr
    assert "CUT SHORT: cut short: the plant did not finish within 10 s" in proc.stderr
    assert "FAILED" not in proc.stderr
    data = read_bag(out / "bag")
    assert data.cut_short and "did not finish within 10 s" in data.run_status
    steps = len(data["/column/measurements"])
    assert 1 <= steps < 100_001 and len(data["/column/mv"]) == steps
    report = (out / "report_column" / "report.md").read_text()
    assert "**Cut short**: cut short: the plant did not finish within 10 s" in report
    kpis = (out / "report_column" / "kpis.json").read_text()
    assert '"cut_short": true' in kpis and '"time_unit": "min"' in kpis


WILDCARD = """/**:
  ros__parameters:
    model: distillation_column
/column/plant_sim_node:
  ros__parameters:
    mode: lockstep
    duration: 5.0
/column/mpc_node:
  ros__parameters:
    controller: linear
    setpoints: [-1.0, 0.5]
"""


def test_a_wildcard_block_gives_every_node_its_parameters(tmp_path):
    proc = run_scenario(
        write_yaml(tmp_path / "wild.yaml", WILDCARD), tmp_path / "out", "--storage", "none"
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    for node in ("column_plant_sim_node", "column_mpc_node"):
        assert "distillation_column" in (tmp_path / "out" / "logs" / f"{node}.log").read_text()


def test_a_wildcard_namespace_is_refused_with_one_line(tmp_path):
    text = WILDCARD.replace("/column/mpc_node:", "/**/mpc_node:")
    proc = run_scenario(write_yaml(tmp_path / "wild.yaml", text), tmp_path / "out")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr
    fatal = [line for line in proc.stderr.splitlines() if line.startswith("[FATAL]")]
    assert len(fatal) == 1 and "'/**/mpc_node'" in fatal[0], proc.stderr


def test_a_boolean_word_as_a_name_is_refused_before_any_node_starts(tmp_path):
    """``[on]`` would reach the node as ``[True]``: the runner reads its YAML text first."""
    text = WILDCARD.replace("/column/mpc_node:", "/column/mpc_node:\n  extra: [on]")
    proc = run_scenario(write_yaml(tmp_path / "bool.yaml", text), tmp_path / "out")
    assert proc.returncode == 2, proc.stdout + proc.stderr
    fatal = [line for line in proc.stderr.splitlines() if line.startswith("[FATAL]")]
    assert len(fatal) == 1 and "'on'" in fatal[0] and "quote" in fatal[0], proc.stderr
    assert not (tmp_path / "out" / "logs").exists() or not any(
        (tmp_path / "out" / "logs").iterdir()
    )
