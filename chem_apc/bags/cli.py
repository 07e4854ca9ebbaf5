"""chem_apc_bag: look at, report on, compare and recover bags from the command line.

    chem_apc_bag info BAG                       topics, counts, QoS, how the run ended
    chem_apc_bag report BAG --out DIR [--namespace /cstr] [--scenario YAML]
    chem_apc_bag compare BAG REFERENCE          the determinism comparison (exit 1 if differ)
    chem_apc_bag recover BAG [--out NEW]        rebuild a bag left without metadata.yaml

(``python -m chem_apc.bags.cli ...`` is the same.) Exit codes: 0 done / equal, 1 bags
differ, 2 bad arguments or a bag that cannot be read (the message says why).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from chem_apc.bags.reader import BagError, read_bag
from chem_apc.errors import ChemApcError


def _info(args: argparse.Namespace) -> int:
    data = read_bag(args.bag)
    print(f"run status: {data.run_status or 'not recorded'}")
    print(f"bag {data.path}:")
    for topic, summary in data.topics.items():
        durabilities = sorted({q.durability.name.lower() for q in data.offered_qos.get(topic, [])})
        print(f"  {topic:32s} {summary.msgtype:40s} {summary.count:7d}  {','.join(durabilities)}")
    if data.problems:
        print(f"{sum(data.left_out.values())} messages left out:")
        for problem in data.problems[:20]:
            print(f"  {problem}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from chem_apc.bags.report import write_report

    rep = write_report(
        args.bag, args.out, namespace=args.namespace, title=args.title, scenario=args.scenario
    )
    print(f"wrote {rep.markdown}, {rep.png}, {rep.kpis_json}")
    return 0


def _compare(args: argparse.Namespace) -> int:
    from chem_apc.bags.report import compare_bags

    result = compare_bags(args.bag, args.reference, rtol=args.rtol, atol=args.atol)
    print(result.summary())
    return 0 if result.passed else 1


def _recover(args: argparse.Namespace) -> int:
    from chem_apc.bags.recover import recover_bag

    result = recover_bag(args.bag, args.out)
    total = sum(result.counts.values())
    print(f"recovered {total} messages from {result.source} into {result.path}")
    for topic, count in sorted(result.counts.items()):
        print(f"  {topic:32s} {count:7d}")
    if result.stopped:
        print(f"reading stopped early: {result.stopped}")
    return 0


def _recover_hint(args: argparse.Namespace) -> str:
    """What to do with a bag directory that has a storage file but no metadata.yaml (a
    killed recording)."""
    bag = Path(getattr(args, "bag", "") or "")
    if args.command == "recover" or not bag.is_dir() or (bag / "metadata.yaml").exists():
        return ""
    if not (any(bag.glob("*.mcap")) or any(bag.glob("*.db3"))):
        return ""
    return (
        f"\n{bag} has a storage file but no metadata.yaml: the recording was killed before "
        f"it could close the bag. Rebuild it with: chem_apc_bag recover {bag}"
    )


def parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(prog="chem_apc_bag", description=__doc__.splitlines()[0])
    sub = top.add_subparsers(dest="command", required=True)
    info = sub.add_parser("info", help="topics, counts, QoS, run status")
    info.add_argument("bag", type=Path)
    info.set_defaults(run=_info)
    report = sub.add_parser("report", help="plot, KPIs and report.md of one unit")
    report.add_argument("bag", type=Path)
    report.add_argument("--out", type=Path, required=True, help="folder for the report")
    report.add_argument("--namespace", default="/cstr", help="the unit, e.g. /cstr")
    report.add_argument("--title", default="")
    report.add_argument(
        "--scenario", type=Path, default=None, help="scenario YAML (units, limits, time unit)"
    )
    report.set_defaults(run=_report)
    compare = sub.add_parser("compare", help="compare a bag with a reference bag")
    compare.add_argument("bag", type=Path)
    compare.add_argument("reference", type=Path)
    compare.add_argument("--rtol", type=float, default=1e-6)
    compare.add_argument("--atol", type=float, default=1e-9)
    compare.set_defaults(run=_compare)
    recover = sub.add_parser("recover", help="rebuild a bag that has no metadata.yaml")
    recover.add_argument("bag", type=Path, help="bag directory or its .mcap / .db3 file")
    recover.add_argument("--out", type=Path, default=None, help="new bag (<bag>-recovered)")
    recover.set_defaults(run=_recover)
    return top


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        return args.run(args)
    except (BagError, ChemApcError, OSError) as exc:
        print(f"error: {exc}{_recover_hint(args)}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
