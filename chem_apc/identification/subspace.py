"""Subspace identification (N4SID of nfoursid) with the dead times as shift registers.

One MISO model per CV: each pair's dead time (estimated from the FIR fit) is taken out of
the data by delaying that MV's samples for this CV. nfoursid's N4SID (one QR and SVD of
the block Hankel matrices) gives ``A`` and ``C`` for each order ``1 .. max_order``;
``B`` is then the least-squares fit of the open-loop simulation error with ``D = 0`` (the
model core's strictly proper ``y = y0 + C x``; nfoursid itself always fits a ``D`` and a
one-step predictor). The order is the one with the smallest AIC of the simulation error,
``N sum_i ln(SSE_i/N) + 2 n (nu + ny)``, among the stable ones. The removed dead times
return as the model's shift-register states (``B_taps``), the CVs' blocks on the diagonal.
(Why per CV, why nfoursid and not SIPPY: docs/identification.md.)

Bands: the model is re-identified at the same order on three overlapping segments (each
two thirds of the data); the band of a gain or a time constant is the range over the full
data and the segments.
"""

from __future__ import annotations

import math
import warnings

import numpy as np

from chem_apc.identification.data import IdentificationRefused


def _subspace(y: np.ndarray, u: np.ndarray, horizon: int):
    """nfoursid's N4SID decomposition of the data (the QR and SVD, done once)."""
    import pandas as pd
    from nfoursid.nfoursid import NFourSID

    ny, nu = y.shape[1], u.shape[1]
    frame = pd.DataFrame(
        np.hstack([u, y]), columns=[f"u{j}" for j in range(nu)] + [f"y{i}" for i in range(ny)]
    )
    sid = NFourSID(frame, [f"y{i}" for i in range(ny)], [f"u{j}" for j in range(nu)], horizon)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        sid.subspace_identification()
        sid.chem_apc_decomposition = _observability_svd(sid)
    return sid


def _observability_svd(sid):
    """nfoursid's observability-matrix SVD, computed once for every order (nfoursid 1.0.2
    recomputes it per order as a full SVD with an N x N factor; the thin SVD has the same
    leading singular vectors). Uses nfoursid's own ``Utils`` and ``Decomposition``."""
    from nfoursid.utils import Decomposition, Utils

    u_hankel = Utils.block_hankel_matrix(sid.u_array, sid.num_block_rows)
    y_hankel = Utils.block_hankel_matrix(sid.y_array, sid.num_block_rows)
    observability = sid.R32 @ np.linalg.pinv(sid.R22) @ np.concatenate([u_hankel, y_hankel])
    left, values, right = np.linalg.svd(observability, full_matrices=False)
    return Decomposition(left, np.diag(values), right)


def input_responses(a: np.ndarray, c: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Regressors of ``B``: the outputs [N, ny, n*nu] of ``x+ = A x + E_sj u_j``, ``y = C x``
    for each state s and input j, from the zero state (Markov parameters ``C A^(m-1)``
    convolved with each input)."""
    from scipy.signal import fftconvolve

    samples, n, nu = len(u), a.shape[0], u.shape[1]
    markov = np.zeros((samples, c.shape[0], n))  # markov[m] = C A^(m-1), markov[0] = 0
    power = c.copy()
    for m in range(1, samples):
        markov[m] = power
        power = power @ a
    out = np.zeros((samples, c.shape[0], n * nu))
    for j in range(nu):
        conv = fftconvolve(markov, u[:, j][:, None, None], axes=0)[:samples]
        out[:, :, j * n : (j + 1) * n] = conv
    return out


def _fit_order(sid, y: np.ndarray, u: np.ndarray, order: int):
    """A and C of nfoursid at ``order``; B by least squares on the simulation error
    (D = 0: the model core's ``y = y0 + C x``); returns (A, B, C, SSE per CV)."""
    from nfoursid.utils import Utils

    sid.x_dim = order
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        reduced = Utils.reduce_decomposition(sid.chem_apc_decomposition, order)
        ss, _ = sid._identify_state_space(reduced)  # what system_identification(rank) does
    a, c = np.asarray(ss.a, float), np.asarray(ss.c, float)
    n, nu = order, u.shape[1]
    reg = input_responses(a, c, u)  # [N, ny, n*nu]
    phi = reg.transpose(1, 0, 2).reshape(-1, n * nu)
    theta, *_ = np.linalg.lstsq(phi, y.T.reshape(-1), rcond=None)
    b = theta.reshape(nu, n).T
    resid = y - np.einsum("kiq,q->ki", reg, theta)
    return a, b, c, np.sum(resid**2, axis=0)


def _aic(sse: np.ndarray, samples: int, order: int, nu: int, ny: int) -> float:
    """``N sum_i ln(SSE_i / N) + 2 n (nu + ny)``: AIC of the simulation error."""
    fit = samples * np.sum(np.log(np.maximum(sse, 1e-300) / samples))
    return float(fit + 2 * order * (nu + ny))


def _stable(a: np.ndarray) -> bool:
    return bool(np.all(np.abs(np.linalg.eigvals(a)) < 1.0))


def shifted(u: np.ndarray, shifts: list[int]) -> np.ndarray:
    """``u_j`` delayed by ``shifts[j]`` samples (the first samples repeat the first value)."""
    out = np.empty_like(u)
    for j, s in enumerate(shifts):
        out[:, j] = np.concatenate([np.full(s, u[0, j]), u[: len(u) - s, j]]) if s else u[:, j]
    return out


def _identify_cv(u, y, shifts, max_order, horizon, order=None):
    """One CV's MISO model on data whose MVs are shifted by the pairs' dead times:
    (A, B, C, order, aics); ``order`` fixed, or chosen by AIC among the stable ones."""
    us = shifted(u, shifts)
    start = max(shifts)
    ys, us = y[start:, None], us[start:]
    sid = _subspace(ys, us, horizon)
    aics, fits = {}, {}
    for n in [order] if order else range(1, max_order + 1):
        a, b, c, sse = _fit_order(sid, ys, us, n)
        if _stable(a) or order:
            aics[n] = _aic(sse, len(ys), n, us.shape[1], 1)
            fits[n] = (a, b, c)
    if not aics:
        raise IdentificationRefused(
            "the subspace method found no open-loop-stable model of order 1.."
            f"{max_order}; test longer, or use the FIR method"
        )
    best = min(aics, key=aics.get)
    return (*fits[best], best, aics)


def _assemble(blocks, dead: np.ndarray):
    """Block-diagonal A, C and per-pair B_taps of the CVs' MISO models."""
    ny, nu = dead.shape
    n = sum(b[0].shape[0] for b in blocks)
    a, c = np.zeros((n, n)), np.zeros((ny, n))
    taps = [np.zeros((n, nu)) for _ in range(int(dead.max()) + 1)]
    row = 0
    for i, (ai, bi, ci) in enumerate(blocks):
        m = ai.shape[0]
        a[row : row + m, row : row + m] = ai
        c[i, row : row + m] = ci[0]
        for j in range(nu):
            taps[int(dead[i, j])][row : row + m, j] = bi[:, j]
        row += m
    return a, taps, c


def identify_n4sid(
    u: np.ndarray, y: np.ndarray, dead: np.ndarray, max_order: int, horizon: int
) -> dict:
    """A, B_taps, C of the subspace model, one MISO block per CV (its MVs shifted by the
    pairs' dead times ``dead`` [samples], ny x nu), and the segment re-identifications.

    Returns a dict with ``A``, ``B_taps``, ``C``, ``orders`` (per CV), ``aic`` (per CV and
    order tried) and ``segments`` (a list of (A, B_taps, C) identified on three segments
    at the same orders).
    """
    ny = y.shape[1]
    found = [_identify_cv(u, y[:, i], list(dead[i]), max_order, horizon) for i in range(ny)]
    orders = [f[3] for f in found]
    segments = []
    n = len(u)
    length = 2 * n // 3
    for first in (0, n // 6, n // 3):
        part = slice(first, first + length)
        blocks = [
            _identify_cv(u[part], y[part, i], list(dead[i]), 0, horizon, orders[i])[:3]
            for i in range(ny)
        ]
        segments.append(_assemble(blocks, dead))
    a, taps, c = _assemble([f[:3] for f in found], dead)
    return {
        "A": a,
        "B_taps": taps,
        "C": c,
        "orders": orders,
        "aic": [f[4] for f in found],
        "segments": segments,
    }


def taps_from_shifts(b: np.ndarray, shifts: list[int]) -> list[np.ndarray]:
    """``B_theta`` with column j of ``b`` at lag ``shifts[j]``."""
    taps = [np.zeros_like(b) for _ in range(max(shifts, default=0) + 1)]
    for j, s in enumerate(shifts):
        taps[s][:, j] = b[:, j]
    return taps


def state_space_step(a, taps, c, samples: int) -> np.ndarray:
    """Unit step responses ``[samples + 1, ny, nu]`` of ``(A, B_taps, C)``."""
    n, nu = a.shape[0], taps[0].shape[1]
    out = np.zeros((samples + 1, c.shape[0], nu))
    x = np.zeros((n, nu))
    for k in range(1, samples + 1):
        drive = sum(taps[lag] * (1.0 if k - 1 - lag >= 0 else 0.0) for lag in range(len(taps)))
        x = a @ x + drive
        out[k] = c @ x
    return out


def step_metrics(step: np.ndarray, dt: float) -> tuple[float, int, float]:
    """Gain, dead time [samples] and time constant [time unit] read off one step
    response (samples 0..n): final value, first sample above 2 % of it minus one, time
    from the dead time to 63.2 %."""
    gain = float(step[-1])
    if abs(gain) < 1e-15:
        return 0.0, 0, 0.0
    rel = step / gain
    above = np.flatnonzero(rel > 0.02)
    theta = int(above[0]) - 1 if above.size else 0
    theta = max(theta, 0)
    reach = np.flatnonzero(rel >= 0.632)
    if not reach.size or reach[0] == 0:
        return gain, theta, math.nan
    k = int(reach[0])
    fraction = (0.632 - rel[k - 1]) / (rel[k] - rel[k - 1])  # linear between samples
    return gain, theta, max(dt * (k - 1 + fraction - theta), 0.0)
