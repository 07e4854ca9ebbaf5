"""After colcon build: the package is found through ament_index as ros2 run finds it, its
executables and config files are installed, and the plant executable runs."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

from ament_index_python.packages import get_package_prefix, get_package_share_directory

REPO = Path(__file__).resolve().parents[2]
NODES = (
    "plant_sim_node",
    "mpc_node",
    "setpoint_node",
    "scenario_runner",
    "step_test_node",
    "chem_apc_ident",
    "apc_view_node",
)


def test_ament_index_finds_package_and_executables():
    prefix = Path(get_package_prefix("chem_apc"))
    assert prefix.resolve() == (REPO / "install" / "chem_apc").resolve()
    for name in NODES:
        exe = prefix / "lib" / "chem_apc" / name
        assert exe.is_file() and os.access(exe, os.X_OK), exe


def test_the_operator_pages_assets_are_installed():
    prefix = Path(get_package_prefix("chem_apc"))
    (static,) = prefix.glob("lib/python3*/site-packages/chem_apc/view/static")
    assert {"index.html", "app.js", "style.css"} <= {p.name for p in static.iterdir()}


def test_config_and_manifest_are_installed():
    share = Path(get_package_share_directory("chem_apc"))
    assert (share / "package.xml").is_file()
    installed = {p.name for p in (share / "config").glob("*.yaml")}
    assert installed == {p.name for p in (REPO / "config").glob("*.yaml")}
    marker = Path(get_package_prefix("chem_apc")) / "share/ament_index/resource_index/packages"
    assert (marker / "chem_apc").is_file()


def test_installed_plant_executable_runs(tmp_path):
    share = Path(get_package_share_directory("chem_apc"))
    exe = Path(get_package_prefix("chem_apc")) / "lib" / "chem_apc" / "plant_sim_node"
    env = dict(
        os.environ,
        ROS_DOMAIN_ID=str(100 + os.getpid() % 100),
        ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
    )
    out = subprocess.run(
        [
            str(exe),
            "--ros-args",
            "-r",
            "__ns:=/cstr",
            "--params-file",
            str(share / "config" / "cstr_open_loop.yaml"),
            "-p",
            "duration:=2.0",
            "-p",
            "real_time_factor:=6000.0",
        ],
        capture_output=True,
        text=True,
        timeout=120,
        env=env,
        cwd=tmp_path,
    )
    assert out.returncode == 0, out.stdout + out.stderr
    assert "duration reached after 4 steps" in out.stdout + out.stderr


def test_installed_ident_command_refuses_a_missing_bag_with_exit_2(tmp_path):
    exe = Path(get_package_prefix("chem_apc")) / "lib" / "chem_apc" / "chem_apc_ident"
    out = subprocess.run(
        [str(exe), str(tmp_path / "missing"), "--namespace", "/unit", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=tmp_path,
    )
    assert out.returncode == 2, out.stdout + out.stderr
    assert out.stderr.startswith("chem_apc_ident: error:") and "missing" in out.stderr
