"""Everything outside chem_apc/ros imports with rclpy (and ROS message packages) blocked."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]

BLOCKER = r"""
import importlib.abc, pkgutil, sys
BLOCKED = ("rclpy", "std_msgs", "diagnostic_msgs", "rosgraph_msgs", "builtin_interfaces",
           "rcl_interfaces", "ament_index_python")
class Block(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in BLOCKED:
            raise ImportError(f"blocked ROS import: {name}")
        return None
sys.meta_path.insert(0, Block())
import chem_apc
names = [m.name for m in pkgutil.walk_packages(chem_apc.__path__, "chem_apc.")
         if not m.name.startswith("chem_apc.ros")]
for name in names:
    importlib.import_module(name)
print(len(names))
"""


def test_core_imports_without_ros():
    out = subprocess.run(
        [sys.executable, "-c", BLOCKER], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert out.returncode == 0, out.stderr
    assert int(out.stdout.strip().splitlines()[-1]) >= 20


def test_blocker_really_blocks_ros_modules():
    code = BLOCKER.replace("import chem_apc\n", "import chem_apc.ros.messages\nimport chem_apc\n")
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=120
    )
    assert out.returncode != 0 and "blocked ROS import" in out.stderr
