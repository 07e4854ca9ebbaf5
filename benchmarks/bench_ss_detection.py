"""Steady-state detection on known-truth first-order responses: false-steady rate before
98 % settling and the delay after it, over time constants and noise levels.

Each case is a unit step response ``y = 1 - exp(-k / tau)`` from its first sample (the
detector fresh at the step), plus white noise of ``noise`` times the step, 10 seeds, with
``max_drift = 0.02 / tau * (window - 1)`` (the change over a window of a response 98 %
settled: its slope there is 0.02 / tau per sample) and ``noise_floor = (0.01 step)^2``.
Pass: in every case and seed, fewer than 5 % of the samples before 98 % settling are
called steady, and steady is reached within 2 windows (the window the detector uses,
lengthened under noise) after it. Default settings of :class:`SteadyStateSettings`.

    python benchmarks/bench_ss_detection.py [--write]   # --write: into docs/benchmarks.md
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from chem_apc.optimization.ss_detection import (  # noqa: E402
    SteadyStateDetector,
    SteadyStateSettings,
)

TAUS = (5, 10, 20, 35, 50, 75, 100)
NOISES = (0.0, 0.02, 0.05, 0.1, 0.2)
FLOOR = 1e-4


def run_case(tau: float, noises, seeds: int = 10, settings=None, horizon: int = 1800):
    """(false-steady fraction, delay in windows) arrays (noise x seed) for one tau; all
    noises and seeds are variables of one detector."""
    s = settings or SteadyStateSettings()
    t98 = int(np.ceil(-tau * np.log(0.02)))
    n = t98 + max(12 * s.window, horizon)
    k = np.arange(n)
    truth = 1.0 - np.exp(-k / tau)
    rng = np.random.default_rng(int(tau))
    sigma = np.repeat(np.asarray(noises, float), seeds)
    y = truth[:, None] + sigma[None, :] * rng.standard_normal((n, sigma.size))
    det = SteadyStateDetector(
        np.full(sigma.size, FLOOR), np.full(sigma.size, 0.02 / tau * (s.window - 1)), s
    )
    steady = np.zeros((n, sigma.size), bool)
    windows = np.zeros((n, sigma.size))
    for i in range(n):
        st = det.update(y[i])
        steady[i] = st.variable_steady & ~st.undetermined
        windows[i] = st.windows
    false = steady[:t98].mean(axis=0)
    after = steady[t98:]
    first = np.where(after.any(axis=0), after.argmax(axis=0), n)
    at = t98 + np.minimum(first, after.shape[0] - 1)
    delay = first / windows[at, np.arange(sigma.size)]
    shape = (len(noises), seeds)
    return false.reshape(shape), delay.reshape(shape)


def table(taus=TAUS, noises=NOISES) -> tuple[str, bool]:
    lines = [
        "| tau [samples] | noise [step] | false steady before t98, worst seed | "
        "delay after t98, worst seed [windows] |",
        "|---|---|---|---|",
    ]
    ok = True
    for tau in taus:
        false, delay = run_case(tau, noises)
        for i, noise in enumerate(noises):
            good = false[i].max() < 0.05 and delay[i].max() <= 2.0
            ok &= bool(good)
            lines.append(
                f"| {tau} | {noise:g} | {100 * false[i].max():.1f} % | {delay[i].max():.2f} |"
            )
    return "\n".join(lines), ok


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument(
        "--write-docs", action="store_true", help="write the figures into docs/benchmarks.md"
    )
    args = parser.parse_args(argv)
    text, ok = table()
    print(text)
    print("all cases pass" if ok else "SOME CASES FAIL")
    if args.write_docs:
        from benchmarks.report import machine_line, write_section

        write_section(
            "ss_detection",
            "## Steady-state detection on first-order responses\n\n"
            f"{machine_line()}\n\n`python benchmarks/bench_ss_detection.py --write-docs`; "
            "10 seeds per case, default settings.\n\n" + text,
        )
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
