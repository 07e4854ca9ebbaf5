"""Step test, identification and control with the identified model, over ROS, measured.

For reactor_column and cstr_rto_jacket (open-loop stable at their operating points):
the scenario runner runs the step test (plant_sim_node + step_test_node), the bag is
identified (``fir`` and/or ``n4sid``), and mpc_node controls the plant on the identified
model (``model_file:``) and, for reference, on the plant's own model (the same linear MPC
on the exact linearisation), on setpoint steps of 10 % of each CV's range and a
disturbance step of 10 % of its range (benchmarks/ident_e2e.py). Figures: each gain
against the true linearisation (accepted within 10 %, or within 5 % of the CV row's largest
gain), the closed-loop IAE of both MPCs, limit violations, identification time.

    python -m benchmarks.bench_ident [--methods fir n4sid] [--plants reactor_column ...]
                                     [--write-docs]

``--write-docs`` writes docs/benchmarks.md (section ident) and the step-response figures
docs/figures/ident_<plant>_<method>.png.
"""

from __future__ import annotations

import argparse
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from ident_e2e import CSTR_RTO_JACKET, REACTOR_COLUMN, end_to_end  # noqa: E402

from benchmarks.report import machine_line, write_section  # noqa: E402
from chem_apc.blas import limit_blas_threads  # noqa: E402
from chem_apc.identification.report import plot_step_matrix  # noqa: E402

PLANTS = {"reactor_column": REACTOR_COLUMN, "cstr_rto_jacket": CSTR_RTO_JACKET}
FIGURES = Path(__file__).resolve().parents[1] / "docs" / "figures"


def _rows(r: dict) -> list[str]:
    p = PLANTS[r["plant"]]
    rows = []
    for i, cv in enumerate(p.cvs):
        for j, mv in enumerate(p.mvs):
            g, t = r["identified_gains"][i, j], r["true_gains"][i, j]
            rel = abs(g - t) / abs(t) * 100 if t else float("inf")
            row = abs(g - t) / np.abs(r["true_gains"][i]).max() * 100
            ok = "yes" if r["gains_ok"][i, j] else "**no**"
            rows.append(
                f"| {r['plant']} | {r['method']} | {cv}/{mv} | {g:.4g} | {t:.4g} | {rel:.1f} | "
                f"{row:.1f} | {ok} |"
            )
    return rows


def _iae_rows(r: dict) -> list[str]:
    out = []
    for cv, exact in r["iae_exact"].items():
        ident = r["iae_identified"][cv]
        out.append(
            f"| {r['plant']} | {r['method']} | {cv} | {ident:.4g} | {exact:.4g} | "
            f"{ident / exact:.3f} | {len(r['violations'])} |"
        )
    return out


def markdown(results: list[dict]) -> str:
    lines = [
        "## Identification end to end (bench_ident)",
        "",
        f"`python -m benchmarks.bench_ident --write-docs`; {machine_line()}. Step test over "
        "ROS (plant_sim_node + step_test_node, lockstep), identification from its bag, "
        "linear MPC on the identified model against the same MPC on the plant's own model "
        "(setpoint steps of 10 % of each CV's range, then a disturbance step of 10 % of its "
        "range). Gains: identified against the true linearisation at the operating point; "
        "accepted within 10 % or within 5 % of the CV row's largest gain.",
        "",
        "| plant | method | CV/MV | identified gain | true gain | error [%] | error [% of row] "
        "| accepted |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines += _rows(r)
    lines += [
        "",
        "| plant | method | CV | IAE identified | IAE exact | ratio | limit violations |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in results:
        lines += _iae_rows(r)
    lines += [
        "",
        "| plant | method | samples | step test wall [s] | identification [s] | order |",
        "|---|---|---|---|---|---|",
    ]
    for r in results:
        lines.append(
            f"| {r['plant']} | {r['method']} | {r['samples']} | {r['test_wall_s']:.1f} | "
            f"{r['identification_s']:.2f} | {r['order'][:120]} |"
        )
    lines.append("")
    for r in results:
        lines.append(f"![{r['plant']} {r['method']}](figures/ident_{r['plant']}_{r['method']}.png)")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--methods", nargs="+", default=["fir", "n4sid"])
    parser.add_argument("--plants", nargs="+", default=list(PLANTS), choices=list(PLANTS))
    parser.add_argument("--write-docs", action="store_true")
    args = parser.parse_args(argv)
    limit_blas_threads()
    work = Path(tempfile.mkdtemp(prefix="bench_ident_"))
    results = []
    try:
        for plant in args.plants:
            for method in args.methods:
                r = end_to_end(PLANTS[plant], work / f"{plant}_{method}", method=method)
                results.append(r)
                if args.write_docs:
                    FIGURES.mkdir(parents=True, exist_ok=True)
                    plot_step_matrix(r["result"], FIGURES / f"ident_{plant}_{method}.png")
                print("\n".join(_rows(r) + _iae_rows(r)), flush=True)
    finally:
        shutil.rmtree(work, ignore_errors=True)
    text = markdown(results)
    print(text)
    if args.write_docs:
        write_section("ident", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
