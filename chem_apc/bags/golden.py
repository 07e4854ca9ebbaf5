"""The golden bags of the regression tests: where they live and how they are regenerated.

    python -m chem_apc.bags.golden regenerate [SCENARIO ...]   # all of GOLDEN_SCENARIOS
    python -m chem_apc.bags.golden list

Run it after ``scripts/setup.sh``: the runs use the installed nodes, and the command
refuses to run while the installed package differs from the source tree. Each golden
directory ``test/data/bags/<scenario>/`` holds ``bag/`` (a lockstep run of
``config/<scenario>.yaml``, or ``test/data/scenarios/<scenario>.yaml`` for a test-only
one, recorded by the scenario runner) and ``scenario.yaml`` (the YAML
it ran with, which the regression test starts the controllers with). Regenerating runs
the scenario through the scenario runner (separate node processes, as a user runs it),
refuses a run that was cut short, lost a message or had a lockstep timeout (the
controller's or the RTO's acknowledgement), and replaces
the directory. Regenerate on purpose only: when a controller's behaviour is meant to
change (new weights, a tighter solver tolerance), never to make a failing test pass
without reading its message.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

from chem_apc.bags.reader import BagError, read_bag

REPO = Path(__file__).resolve().parents[2]
GOLDEN_ROOT = REPO / "test" / "data" / "bags"
SCENARIO_DIRS = (REPO / "config", REPO / "test" / "data" / "scenarios")
"""Where a golden scenario's YAML is looked up, in order (the second holds test-only ones)."""
GOLDEN_SCENARIOS = (
    "cstr_nmpc",
    "distillation_mpc",
    "cstr_rl",
    "cstr_rl_mpc",
    "batch_rl",
    "reactor_column_hierarchy_short",
    "cstr_feedforward",
)
"""Scenarios with a controller whose lockstep run is deterministic: each gets a golden bag.
``reactor_column_hierarchy_short`` (test/data/scenarios/) is a hierarchy, RTO -> MPC ->
plant in lockstep through the RTO's handshake, with a measured feed step: its replay
runs rto_node and mpc_node together; ``cstr_feedforward`` replays the measured
disturbances (``disturbances``) with the rest of the plant side. Not golden: the full
``cstr_rto_hierarchy`` and ``reactor_column_hierarchy`` (deterministic too, but the
short one covers the same path in a fraction of the bag) and ``cstr_pid_hierarchy`` (a
1.1 MB bag; the replay feeds a unit's controllers and RTO, not a regulatory layer
between them and the plant)."""
RUN_TIMEOUT_S = 600


def golden_dir(scenario: str) -> Path:
    return GOLDEN_ROOT / scenario


def _check_run(bag: Path) -> None:
    data = read_bag(bag)
    if data.run_status != "complete":
        raise BagError(f"{bag}: the run did not complete ({data.run_status!r}); not a golden bag")
    plant = [r for r in data.diagnostics if r.name.endswith(": plant")]
    for key, who in (("lockstep_timeouts", "the controller"), ("rto_ack_timeouts", "the RTO")):
        timeouts = [r.values.get(key, "0") for r in plant]
        if timeouts and timeouts[-1] != "0":
            raise BagError(
                f"{bag}: the plant timed out waiting for {who} {timeouts[-1]} times; a golden "
                "run must be pure lockstep (raise the timeout or unload the machine)"
            )


def stale_install() -> list[str]:
    """Package files whose installed copy (what the runner and the replay start) differs
    from the source tree: a golden bag made from them would not be the code's."""
    from ament_index_python.packages import PackageNotFoundError, get_package_prefix

    try:
        prefix = Path(get_package_prefix("chem_apc"))
    except PackageNotFoundError:
        return ["chem_apc is not installed (run scripts/setup.sh)"]
    installed = next(prefix.glob("lib/python3*/site-packages/chem_apc"), None)
    if installed is None:
        return [f"no installed chem_apc package under {prefix}"]
    source = REPO / "chem_apc"
    stale = []
    for path in sorted(source.rglob("*.py")):
        copy = installed / path.relative_to(source)
        if not copy.is_file() or copy.read_bytes() != path.read_bytes():
            stale.append(str(path.relative_to(REPO)))
    return stale


def scenario_path(scenario: str, dirs: tuple[Path, ...] = SCENARIO_DIRS) -> Path:
    """The YAML of a golden scenario: ``<dir>/<scenario>.yaml`` in the first of ``dirs``."""
    for folder in dirs:
        path = folder / f"{scenario}.yaml"
        if path.is_file():
            return path
    raise BagError(
        f"no scenario '{scenario}.yaml' in {[str(d) for d in dirs]}; golden scenarios are "
        f"{GOLDEN_SCENARIOS}"
    )


def regenerate(scenario: str, config_dir: Path | None = None) -> Path:
    """Run the scenario's YAML (config/ or test/data/scenarios/, or ``config_dir``) and make
    it the golden bag; return its directory."""
    yaml_path = scenario_path(scenario, (config_dir,) if config_dir else SCENARIO_DIRS)
    with tempfile.TemporaryDirectory(prefix=f"golden_{scenario}_") as tmp:
        out = Path(tmp) / "run"
        env = dict(os.environ)
        cmd = [sys.executable, "-m", "chem_apc.ros.scenario_runner", str(yaml_path)]
        cmd += ["--out", str(out), "--no-report"]
        proc = subprocess.run(
            cmd, cwd=REPO, env=env, timeout=RUN_TIMEOUT_S, text=True, capture_output=True
        )
        if proc.returncode != 0:
            raise BagError(
                f"{scenario}: the scenario runner exited {proc.returncode}:\n"
                f"{proc.stdout}{proc.stderr}"
            )
        _check_run(out / "bag")
        target = golden_dir(scenario)
        staging = target.with_name(target.name + ".new")
        shutil.rmtree(staging, ignore_errors=True)
        staging.mkdir(parents=True)
        shutil.copytree(out / "bag", staging / "bag")
        shutil.copy(yaml_path, staging / "scenario.yaml")
        shutil.rmtree(target, ignore_errors=True)
        staging.rename(target)
    return target


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    regen = sub.add_parser("regenerate", help="run the scenarios and replace their golden bags")
    regen.add_argument("scenarios", nargs="*", default=list(GOLDEN_SCENARIOS))
    regen.add_argument(
        "--stale-install-ok",
        action="store_true",
        help="regenerate although the installed package differs from the source tree",
    )
    sub.add_parser("list", help="the golden directories and their sizes")
    args = parser.parse_args(argv)
    if args.command == "list":
        for name in GOLDEN_SCENARIOS:
            d = golden_dir(name)
            size = sum(f.stat().st_size for f in d.rglob("*") if f.is_file()) if d.exists() else 0
            print(f"{d.relative_to(REPO)}: {size / 1024:.0f} kB" if d.exists() else f"{d}: missing")
        return 0
    stale = stale_install()
    if stale and not args.stale_install_ok:
        print(
            f"error: the installed package differs from the source tree in {len(stale)} "
            f"file(s) ({', '.join(stale[:5])}{', ...' if len(stale) > 5 else ''}): run "
            "scripts/setup.sh first (the golden runs use the installed nodes)",
            file=sys.stderr,
        )
        return 2
    try:
        for name in args.scenarios:
            target = regenerate(name)
            print(f"{name}: golden bag written to {target.relative_to(REPO)}")
    except (BagError, subprocess.TimeoutExpired) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
