"""Test-signal design: generalised binary noise (GBN) or PRBS per MV, from a seed.

A GBN signal is ``mean +- amplitude``; at each sample it switches sign with probability
``sample_time / switching_time``, so ``switching_time`` is its mean time between switches
(Tulleken's GBN, as used by Zhu's ASYM tests). Defaults from the expected settling time
``T_s`` of the slowest pair: mean switching time ``T_s / 3`` (energy at the frequencies that
decide the gain and the time constant) and duration ``10 T_s``. Each MV draws from its own
stream of one seeded ``numpy.random.SeedSequence``, so the MVs are independent and the
design is the same for the same seed; :func:`max_cross_correlation` reports how
uncorrelated they came out.

A PRBS is a maximum-length sequence (``scipy.signal.max_len_seq``), each bit held
``switching_time / 2`` (its runs average two bits, so switches come every
``switching_time`` on average); MV j uses the sequence shifted by ``j / nu`` of its
period, which makes the
MVs' cross-correlation -1/period (practically zero).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.signal import max_len_seq

from chem_apc.errors import ConfigError

SWITCHING_PER_SETTLING = 1.0 / 3.0
DURATION_PER_SETTLING = 10.0


@dataclass(frozen=True)
class SignalDesign:
    """A test-signal design.

    Attributes:
        names: the MVs.
        values: the MV values per sample [input units], shape (N, nu).
        sample_time: [time unit]; kind: 'gbn' or 'prbs'; seed: the seed used.
    """

    names: tuple[str, ...]
    values: np.ndarray
    sample_time: float
    kind: str
    seed: int

    def at(self, k: int) -> np.ndarray:
        """The MVs of sample ``k`` (the last sample is held after the end)."""
        return self.values[min(max(k, 0), len(self.values) - 1)]


def default_timing(settling_time: float) -> tuple[float, float]:
    """(mean switching time, duration) [time unit] for an expected settling time."""
    if not settling_time > 0:
        raise ConfigError(f"settling_time must be positive, got {settling_time}")
    return SWITCHING_PER_SETTLING * settling_time, DURATION_PER_SETTLING * settling_time


def _check(names, means, amplitudes, switching_time, duration, sample_time) -> int:
    if not (len(names) == len(means) == len(amplitudes)) or not names:
        raise ConfigError(
            f"one mean and one amplitude per MV: {len(names)} MVs, {len(means)} means, "
            f"{len(amplitudes)} amplitudes"
        )
    if any(not a > 0 for a in amplitudes):
        raise ConfigError(f"amplitudes must be positive, got {list(amplitudes)}")
    if not sample_time > 0 or not switching_time >= sample_time:
        raise ConfigError(
            f"switching_time ({switching_time}) must be at least sample_time ({sample_time}) > 0"
        )
    samples = int(round(duration / sample_time))
    if samples < 2:
        raise ConfigError(f"duration {duration} gives {samples} samples; make it longer")
    return samples


def gbn_design(
    names,
    means,
    amplitudes,
    switching_time: float,
    duration: float,
    sample_time: float,
    seed: int = 0,
) -> SignalDesign:
    """A GBN design, ``mean +- amplitude`` per MV (units of each MV, times in time unit)."""
    samples = _check(names, means, amplitudes, switching_time, duration, sample_time)
    probability = sample_time / switching_time
    streams = np.random.SeedSequence(seed).spawn(len(names))
    values = np.empty((samples, len(names)))
    for j, stream in enumerate(streams):
        rng = np.random.default_rng(stream)
        flips = rng.random(samples) < probability
        flips[0] = False
        sign = np.where(np.cumsum(flips) % 2 == 0, 1.0, -1.0) * rng.choice([-1.0, 1.0])
        values[:, j] = means[j] + amplitudes[j] * sign
    return SignalDesign(tuple(names), values, sample_time, "gbn", seed)


def prbs_design(
    names,
    means,
    amplitudes,
    switching_time: float,
    duration: float,
    sample_time: float,
    seed: int = 0,
) -> SignalDesign:
    """A PRBS design (maximum-length sequence, mean time between switches
    ``switching_time``)."""
    samples = _check(names, means, amplitudes, switching_time, duration, sample_time)
    hold = max(int(round(switching_time / (2.0 * sample_time))), 1)  # runs average 2 bits
    bits_needed = math.ceil(samples / hold)
    nbits = max(int(math.ceil(math.log2(bits_needed + 1))), 3)
    rng = np.random.default_rng(seed)
    state = rng.integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    sequence = max_len_seq(nbits, state=state)[0].astype(float) * 2.0 - 1.0
    period = len(sequence)
    values = np.empty((samples, len(names)))
    for j in range(len(names)):
        shifted = np.roll(sequence, -(j * period) // len(names))
        bits = np.resize(shifted, bits_needed)
        values[:, j] = means[j] + amplitudes[j] * np.repeat(bits, hold)[:samples]
    return SignalDesign(tuple(names), values, sample_time, "prbs", seed)


def max_cross_correlation(values: np.ndarray) -> float:
    """The largest |correlation coefficient| between two different MVs (0 for one MV)."""
    if values.shape[1] < 2:
        return 0.0
    c = np.corrcoef(values.T)
    return float(np.max(np.abs(c - np.diag(np.diag(c)))))
