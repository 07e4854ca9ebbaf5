"""The golden bags of the regression tests: where they live and how they are regenerated.

    python -m chem_apc.bags.golden regenerate [SCENARIO ...]   # all of GOLDEN_SCENARIOS
    python -m chem_apc.bags.golden list

Run it after ``scripts/setup.sh``: the runs use the installed nodes, and the command
refuses to run while the installed package differs from the source tree. Each golden
directory ``test/data/bags/<scenario>/`` holds ``bag/`` (a lockstep run of
``config/<scenario>.yaml`` recorded by the scenario runner) and ``scenario.yaml`` (the YAML
it ran with, which the regression test starts the controllers with). Regenerating runs
the scenario through the scenario runner (separate node processes, as a user runs it),
refuses a run that was cut short, lost a message or had a lockstep timeout, and replaces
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
GOLDEN_SCENARIOS = ("cstr_nmpc", "distillation_mpc", "cstr_rl", "cstr_rl_mpc", "batch_rl")
"""Scenarios of config/ with a controller whose lockstep run is deterministic: each gets a
golden bag. Not (yet): ``cstr_rto_hierarchy`` and ``reactor_column_hierarchy`` (the plant
advances on the MPC's move without waiting for the RTO, so the step at which the MPC sees
new RTO targets depends on timing) and ``cstr_pid_hierarchy`` (a 1.1 MB bag)."""
RUN_TIMEOUT_S = 600


def golden_dir(scenario: str) -> Path:
    return GOLDEN_ROOT / scenario


def _check_run(bag: Path) -> None:
    data = read_bag(bag)
    if data.run_status != "complete":
        raise BagError(f"{bag}: the run did not complete ({data.run_status!r}); not a golden bag")
    timeouts = [
        r.values.get("lockstep_timeouts", "0")
        for r in data.diagnostics
        if r.name.endswith(": plant")
    ]
    if timeouts and timeouts[-1] != "0":
        raise BagError(
            f"{bag}: the plant timed out waiting for the controller {timeouts[-1]} times; "
            "a golden run must be pure lockstep (raise lockstep_timeout_s or unload the machine)"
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


def regenerate(scenario: str, config_dir: Path = REPO / "config") -> Path:
    """Run ``config/<scenario>.yaml`` and make it the golden bag; return its directory."""
    yaml_path = config_dir / f"{scenario}.yaml"
    if not yaml_path.is_file():
        raise BagError(f"{yaml_path}: no such scenario; golden scenarios are {GOLDEN_SCENARIOS}")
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
