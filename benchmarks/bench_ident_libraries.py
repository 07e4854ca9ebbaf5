"""The identification libraries measured on one known MIMO system with dead times.

The system of test/unit/test_identification.py (two first-order CVs, time constants 4 and
8 min, gains [[1.5, -0.5], [0.8, 2.0]], dead times [[2, 4], [1, 3]] samples, 5 % output
noise, two GBN MVs, 1500 samples). Each method identifies it once, in this process, one
BLAS thread; per method: wall time, the largest gain error and the largest step-response
RMS error over 40 samples (both in % of the largest gain of the CV's row).

    python -m benchmarks.bench_ident_libraries [--write]

``--write`` puts the table into docs/benchmarks.md (section ident_libraries).
"""

from __future__ import annotations

import argparse
import contextlib
import io
import sys
import time
import warnings
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "test" / "unit"))

from test_identification import DEAD, GAINS, make_data, truth  # noqa: E402

from benchmarks.report import machine_line, write_section  # noqa: E402
from chem_apc.blas import limit_blas_threads  # noqa: E402
from chem_apc.identification import IdentificationSettings, identify  # noqa: E402
from chem_apc.identification.identify import detrended  # noqa: E402

H = 40


def _errors(steps: np.ndarray, gains: np.ndarray, true_steps: np.ndarray) -> tuple[float, float]:
    row = np.abs(GAINS).max(axis=1, keepdims=True)
    gain_err = float(np.max(np.abs(gains - GAINS) / row)) * 100
    rms = np.sqrt(np.mean((steps - true_steps) ** 2, axis=0)) / row
    return gain_err, float(rms.max()) * 100


def _ss_steps(a, b, c, d=None) -> np.ndarray:
    """Steps of x+ = A x + B u, y = C x + D u (sample 0 before the step's effect)."""
    out = np.zeros((H + 1, c.shape[0], b.shape[1]))
    x = np.zeros((a.shape[0], b.shape[1]))
    for k in range(H + 1):
        out[k] = c @ x + (0 if d is None else d)
        x = a @ x + b
    return out


def _tf_steps(model) -> np.ndarray:
    import control

    out = np.zeros((H + 1, 2, 2))
    for i in range(2):
        for j in range(2):
            g = control.tf(model.NUMERATOR[i][j], model.DENOMINATOR[i][j], 1.0)
            _, r = control.step_response(g, T=np.arange(H + 1))
            out[:, i, j] = np.ravel(r)
    return out


def _ss_gain(a, b, c, d=None):
    g = c @ np.linalg.solve(np.eye(a.shape[0]) - a, b)
    return g + (0 if d is None else d)


def run() -> list[tuple[str, float, float, float]]:
    from nfoursid.nfoursid import NFourSID
    from sippy_unipi import system_identification

    limit_blas_threads()
    data = make_data()
    u, y = detrended(data, "mean")
    true_steps = truth().step_response(H)
    rows = []

    def quiet(call):
        with contextlib.redirect_stdout(io.StringIO()), warnings.catch_warnings():
            warnings.simplefilter("ignore")
            start = time.perf_counter()
            out = call()
            return out, time.perf_counter() - start

    m, t = quiet(
        lambda: system_identification(y.T, u.T, "FIR", FIR_orders=[[[H] * 2] * 2, [[0] * 2] * 2])
    )
    s = _tf_steps(m)
    rows.append(("SIPPY FIR, 40 coefficients (no covariance)", t, *_errors(s, s[-1], true_steps)))
    m, t = quiet(
        lambda: system_identification(
            y.T, u.T, "ARX", ARX_orders=[[1, 1], [[1, 1]] * 2, DEAD.tolist()]
        )
    )
    s = _tf_steps(m)
    rows.append(("SIPPY ARX(1,1), the true dead times given", t, *_errors(s, s[-1], true_steps)))
    for order in (None, 8):
        kwargs = {"SS_fixed_order": order} if order else {"IC": "AIC", "SS_orders": [1, 10]}
        m, t = quiet(lambda kw=kwargs: system_identification(y.T, u.T, "N4SID", SS_f=20, **kw))
        s, g = _ss_steps(m.A, m.B, m.C, m.D), _ss_gain(m.A, m.B, m.C, m.D)
        label = (
            f"SIPPY N4SID, order {'by its AIC' if order is None else order} (order {m.A.shape[0]})"
        )
        rows.append((label, t, *_errors(s, g, true_steps)))
    import pandas as pd

    frame = pd.DataFrame(np.hstack([u, y]), columns=["u1", "u2", "y1", "y2"])
    for rank in (2, 8):

        def nfour(rank=rank):
            sid = NFourSID(frame, ["y1", "y2"], ["u1", "u2"], num_block_rows=20)
            sid.subspace_identification()
            return sid.system_identification(rank=rank)[0]

        ss, t = quiet(nfour)
        s, g = _ss_steps(ss.a, ss.b, ss.c, ss.d), _ss_gain(ss.a, ss.b, ss.c, ss.d)
        rows.append((f"nfoursid N4SID, rank {rank}", t, *_errors(s, g, true_steps)))
    for method in ("fir", "n4sid"):
        r, t = quiet(
            lambda m=method: identify(data, IdentificationSettings(method=m, fir_length=H))
        )
        s = r.model.step_response(H)
        rows.append(
            (
                f"chem_apc {method} ({r.order})",
                t,
                *_errors(s, r.model.steady_state_gain(), true_steps),
            )
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--write", action="store_true", help="write docs/benchmarks.md")
    args = parser.parse_args(argv)
    rows = run()
    lines = [
        "## Identification libraries on a known 2x2 system with dead times",
        "",
        f"`python -m benchmarks.bench_ident_libraries --write`; {machine_line()}.",
        "",
        "| method | wall time [s] | largest gain error [% of row] "
        "| largest step RMS error [% of row] |",
        "|---|---|---|---|",
    ]
    lines += [f"| {n} | {t:.2f} | {g:.1f} | {s:.1f} |" for n, t, g, s in rows]
    text = "\n".join(lines)
    print(text)
    if args.write:
        write_section("ident_libraries", text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
