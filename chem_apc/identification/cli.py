"""chem_apc_ident: a step test's bag in, a model file and a report out.

    chem_apc_ident BAG --namespace /cstr --out ident/ [--validation BAG2]
                   [--method fir|n4sid] [--name cstr_identified] [--sample-time 0.5]
                   [--mvs F Q] [--cvs C T] [--settling-time 30] [--fir-length 60]

Writes ``<out>/<name>.json`` (the model: ``model_file:`` in a node's YAML), ``report.md``,
``step_responses.png`` and ``fit.png``. Exit status 0 on success, 2 when the data cannot
identify a model or an argument is wrong (the message says which and what to change).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from chem_apc.blas import limit_blas_threads
from chem_apc.errors import ChemApcError
from chem_apc.identification.data import from_bag
from chem_apc.identification.identify import (
    METHODS,
    IdentificationSettings,
    identify,
    model_document,
    simulation_fit,
)
from chem_apc.identification.report import write_report


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="chem_apc_ident",
        description="Identify a linear model with dead times from a step test's bag.",
    )
    p.add_argument("bag", help="the step test's bag folder")
    p.add_argument("--namespace", required=True, help="the unit's namespace, e.g. /cstr")
    p.add_argument("--out", required=True, help="output folder (model file and report)")
    p.add_argument("--validation", help="a second bag for the validation fit")
    p.add_argument("--method", choices=METHODS, default="fir")
    p.add_argument("--name", default="identified", help="the model's name (default: identified)")
    p.add_argument(
        "--sample-time",
        type=float,
        default=0.0,
        help="controller interval [model time unit]; default the plant's",
    )
    p.add_argument("--mvs", nargs="*", default=[], help="MVs to use (default: all)")
    p.add_argument("--cvs", nargs="*", default=[], help="CVs to use (default: all)")
    p.add_argument(
        "--settling-time",
        type=float,
        default=0.0,
        help="expected settling time [model time unit]: the FIR length",
    )
    p.add_argument("--fir-length", type=int, default=0, help="FIR lags (overrides settling)")
    p.add_argument("--max-order", type=int, default=8, help="largest N4SID order")
    p.add_argument("--detrend", choices=("linear", "mean"), default="linear")
    p.add_argument("--scenario", help="scenario YAML naming the plant (default: the bag's)")
    p.add_argument("--seed", type=int, default=0)
    return p


def run(args: argparse.Namespace) -> dict:
    """Identify, write model and report; returns the model file's summary."""
    if args.sample_time < 0 or args.fir_length < 0 or args.settling_time < 0:
        raise ChemApcError("--sample-time, --fir-length and --settling-time must be >= 0")
    common = dict(
        namespace=args.namespace,
        sample_time=args.sample_time or None,
        mvs=tuple(args.mvs),
        cvs=tuple(args.cvs),
        scenario=args.scenario,
    )
    data = from_bag(args.bag, **common)
    settings = IdentificationSettings(
        method=args.method,
        name=args.name,
        fir_length=args.fir_length,
        settling_time=args.settling_time,
        max_order=args.max_order,
        detrend=args.detrend,
        seed=args.seed,
    )
    result = identify(data, settings)
    datasets = {"identification": data}
    if args.validation:
        common["sample_time"] = data.sample_time
        validation = from_bag(args.validation, **common)
        result.fit_validation = simulation_fit(result.model, validation, settings.detrend)
        datasets["validation"] = validation
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    model_path = out / f"{args.name}.json"
    doc = model_document(result)
    model_path.write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    write_report(result, out, datasets, model_path)
    return doc["identification"]


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    limit_blas_threads()  # small dense algebra: one BLAS thread, as in every node
    try:
        summary = run(args)
    except (ChemApcError, OSError, ValueError) as exc:
        print(f"chem_apc_ident: error: {exc}", file=sys.stderr)
        return 2
    print(
        f"model '{args.name}' ({summary['method']}, {summary['order']}) written to "
        f"{Path(args.out) / (args.name + '.json')}; fit {summary['fit_identification_percent']}"
        + (f", validation {summary['fit_validation_percent']}" if args.validation else "")
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
