"""``chem_apc_study``: run a sensitivity sweep or a Pareto study and write its results.

Usage::

    chem_apc_study run config/studies/cstr_feed_price.yaml [--out DIR] [--executor pool]
    chem_apc_study sweep --model cstr_rto --parameter feed_price --range 40 70 7
    chem_apc_study sweep --model my_tank --model-module my_tank.py --parameter price \\
        --values 1 2 3
    chem_apc_study pareto --model yield_energy --objectives productivity operating_cost \\
        [--exact-points 201] [--population 200] [--generations 200] [--seed 1] \\
        [--no-refine] [--weights productivity=1 operating_cost=1]

A sweep writes ``<name>.csv``, ``<name>.png`` and ``<name>.md``; a Pareto study writes
``<name>_front.csv``, ``<name>_front.png``, ``<name>.md`` and ``<name>_targets.yaml`` (the
chosen point's inputs and outputs, for the RTO). Exit status: 0 done, 2 bad study
(one line naming the key), 1 a solver gave no usable result (a sweep whose every point
is infeasible or failed: its table is still written, with each point's status).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from chem_apc.errors import ConfigError, SolverError
from chem_apc.optimization.executor import make_executor
from chem_apc.studies.pareto import run_pareto, write_pareto
from chem_apc.studies.spec import StudyConfig, load_study, study_from_dict
from chem_apc.studies.sweep import run_sweep, write_sweep


def run_study(
    config: StudyConfig, outdir: str | Path, executor: str = "", workers: int | None = None
) -> dict:
    """Run a checked study on its (or the given) executor; return the written paths."""
    with make_executor(executor or config.executor, workers or config.workers) as ex:
        if config.kind == "sweep":
            result = run_sweep(config.sweep, ex)
            paths = write_sweep(result, Path(outdir), config.name, config.title)
            _require_a_usable_point(result.rows, paths["csv"])
            return paths
        result = run_pareto(config.problem, config.pareto, ex)
        return write_pareto(result, Path(outdir), config.name, config.title)


def _require_a_usable_point(rows: list[dict], table: Path) -> None:
    """SolverError (exit 1) when no point of a sweep is optimal: nothing to plot or use."""
    if any(r["status"] == "optimal" for r in rows):
        return
    statuses = sorted({f"{r['status']} ({r['solver_status']})" for r in rows})
    raise SolverError(
        f"no point of the sweep is usable: all {len(rows)} are {', '.join(statuses)}; "
        f"relax the limits or change the range (the statuses are in {table})"
    )


def _assignments(items: list[str], what: str) -> dict[str, float]:
    out = {}
    for item in items or []:
        key, sep, value = item.partition("=")
        if not sep:
            raise ConfigError(f"{what}: '{item}' must be NAME=VALUE")
        try:
            out[key] = float(value)
        except ValueError as exc:
            raise ConfigError(f"{what}.{key}: '{value}' is not a number") from exc
    return out


def _common(doc: dict, args) -> dict:
    doc.update(
        model=args.model,
        model_module=args.model_module or "",
        parameters=_assignments(args.set, "parameters"),
    )
    if args.name:
        doc["name"] = args.name
    return doc


def _sweep_doc(args) -> dict:
    sweep: dict = {"parameter": args.parameter, "multistart": args.multistart}
    if args.values is not None:
        sweep["values"] = args.values
    elif args.range is not None:
        start, stop, points = args.range
        sweep.update(
            start=start, stop=stop, points=int(points) if points == int(points) else points
        )
    return _common({"study": "sweep", "sweep": sweep}, args)


def _pareto_doc(args) -> dict:
    pareto: dict = {
        "objectives": args.objectives,
        "exact_points": args.exact_points,
        "refine": not args.no_refine,
        "nsga2": {
            "population": args.population,
            "generations": args.generations,
            "seed": args.seed,
        },
    }
    if args.weights:
        pareto["choose"] = {"weights": _assignments(args.weights, "pareto.choose.weights")}
    return _common({"study": "pareto", "pareto": pareto}, args)


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="chem_apc_study", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    run = sub.add_parser("run", help="run a study YAML file")
    run.add_argument("file")
    sweep = sub.add_parser("sweep", help="economic optimum against one parameter")
    pareto = sub.add_parser("pareto", help="Pareto front of two declared objectives")
    for p in (sweep, pareto):
        p.add_argument("--model", required=True, help="registry name of the model")
        p.add_argument("--model-module", help="path to your own model's .py file")
        p.add_argument("--set", nargs="*", metavar="NAME=VALUE", help="parameter overrides")
        p.add_argument("--name", help="stem of the output files")
    sweep.add_argument("--parameter", required=True, help="parameter or disturbance to sweep")
    group = sweep.add_mutually_exclusive_group(required=True)
    group.add_argument("--values", nargs="+", type=float)
    group.add_argument("--range", nargs=3, type=float, metavar=("START", "STOP", "POINTS"))
    sweep.add_argument("--multistart", type=int, default=0)
    pareto.add_argument("--objectives", nargs=2, required=True, metavar=("F1", "F2"))
    pareto.add_argument("--exact-points", type=int, default=201)
    pareto.add_argument("--population", type=int, default=200)
    pareto.add_argument("--generations", type=int, default=200)
    pareto.add_argument("--seed", type=int, default=1)
    pareto.add_argument("--no-refine", action="store_true")
    pareto.add_argument("--weights", nargs=2, metavar="NAME=W", help="choose by weights")
    for p in (run, sweep, pareto):
        p.add_argument("--out", default="study_results", help="output folder")
        p.add_argument("--executor", default="", help="inprocess | pool | ray | ray:<address>")
        p.add_argument("--workers", type=int, help="pool / local Ray workers")
    return parser


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.command == "run":
            config = load_study(args.file)
        elif args.command == "sweep":
            config = study_from_dict(_sweep_doc(args), args.name or f"sweep_{args.parameter}")
        else:
            config = study_from_dict(_pareto_doc(args), args.name or "_vs_".join(args.objectives))
        paths = run_study(config, args.out, args.executor, args.workers)
    except ConfigError as exc:
        print(f"chem_apc_study: error: {exc}", file=sys.stderr)
        return 2
    except SolverError as exc:
        print(f"chem_apc_study: solver error: {exc}", file=sys.stderr)
        return 1
    for kind, path in paths.items():
        print(f"{kind}: {path}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
