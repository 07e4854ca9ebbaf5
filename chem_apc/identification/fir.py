"""FIR identification with parameter covariance, dead times, and a low-order fit per pair.

Per CV ``i`` an ordinary least-squares fit of the finite impulse response

    y_i[k] = c_i + sum_{j} sum_{l=1..n} h_ij[l] u_j[k - l] + e_i[k]

on the detrended data (SIPPY's FIR is the same estimator and gives the same coefficients,
see docs/identification.md, but has no covariance and is 20-40x slower here). The
coefficient covariance is ``s^2 (Phi' Phi)^-1`` with ``s^2`` the residual variance (white
residuals assumed: coloured noise makes the bands too narrow).

Per pair then:

* a first estimate of the dead time ``theta`` [samples]: the earlier of the first lag
  whose coefficient is significant (``|h[l]| > 3 sigma[l]`` and ``> 5 %`` of the pair's
  largest coefficient) and the first sample whose step response is above 3 sigma, minus
  one (``theta = 0``: the response starts one sample after the move, the hold's);
* a first-order, second-order or lead-lag (a direct path beside a first-order lag, as
  ``product_rate = F C_B`` responds to F) plus-dead-time model fitted to the impulse
  coefficients by
  generalised least squares (weighted with the FIR covariance; ``scipy.optimize``),
  ``theta`` searched on 8 values from 0 to the estimate + 2 and refined +-3 around the
  best; the structure per pair is the one with the smallest AIC, ``m ln(WSSE/m) + 2 p``
  (m coefficients, p = 3 or 4 parameters with the dead time); a pair whose FIR gain is
  within 3 sigma of 0 and no coefficient above 4.5 sigma is a zero of the model (no
  states);
* bands: gain and time constant +-2 sigma from the fitted parameters' covariance
  ``(J' J)^-1`` (which carries the FIR covariance through the whitening; the time
  constant's capped at the FIR horizon); dead time: the 2.5 and 97.5 percentiles of the
  first estimate's rule applied to 200 coefficient vectors drawn from the FIR covariance;
  step response +-2 sigma from the FIR covariance.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.optimize import least_squares

SIGNIFICANCE_SIGMAS = 3.0
SIGNIFICANCE_FRACTION = 0.05
DRAWS = 200


@dataclass
class FirFit:
    """The FIR coefficients of every pair and their covariance.

    Attributes:
        h: impulse coefficients ``[ny, nu, n]`` (lag 1..n) [output unit / input unit].
        cov: per CV the covariance of its ``nu * n`` coefficients (input-major).
        residual_std: per CV the residual standard deviation [output unit].
        length: n.
    """

    h: np.ndarray
    cov: list[np.ndarray]
    residual_std: np.ndarray
    length: int

    def pair_cov(self, i: int, j: int) -> np.ndarray:
        n = self.length
        return self.cov[i][j * n : (j + 1) * n, j * n : (j + 1) * n]

    def step(self, i: int, j: int) -> tuple[np.ndarray, np.ndarray]:
        """Step response samples 0..n and their standard deviation."""
        c = np.tril(np.ones((self.length, self.length)))
        s = np.concatenate([[0.0], c @ self.h[i, j]])
        sd = np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", c, self.pair_cov(i, j), c), 0.0))
        return s, np.concatenate([[0.0], sd])


def fit_fir(u: np.ndarray, y: np.ndarray, length: int) -> FirFit:
    """Least-squares FIR of ``length`` lags (``u``, ``y`` detrended, shape (N, nu/ny))."""
    n_samples, nu = u.shape
    rows = n_samples - length
    phi = np.ones((rows, nu * length + 1))
    for j in range(nu):
        for lag in range(1, length + 1):
            phi[:, j * length + lag - 1] = u[length - lag : n_samples - lag, j]
    gram_inv = np.linalg.pinv(phi.T @ phi)
    coef = gram_inv @ phi.T @ y[length:]
    resid = y[length:] - phi @ coef
    dof = max(rows - phi.shape[1], 1)
    var = np.sum(resid**2, axis=0) / dof
    ny = y.shape[1]
    h = coef[:-1].T.reshape(ny, nu, length)
    cov = [var[i] * gram_inv[:-1, :-1] for i in range(ny)]
    return FirFit(h, cov, np.sqrt(var), length)


def responds(h: np.ndarray, cov: np.ndarray) -> bool:
    """Whether a pair has a response at all: its FIR gain ``sum(h)`` above 3 sigma, or one
    coefficient above 4.5 sigma (an inverse or integrating response with a small sum).
    A pair without is a zero of the model matrix, as APC engineers zero such curves."""
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    gain_sd = math.sqrt(max(float(np.sum(cov)), 1e-300))
    return abs(float(np.sum(h))) > 3.0 * gain_sd or bool(np.any(np.abs(h) > 4.5 * sd))


def step_sd(cov: np.ndarray) -> np.ndarray:
    """Standard deviation of the step response samples 1..n from the FIR covariance."""
    c = np.tril(np.ones((len(cov), len(cov))))
    return np.sqrt(np.maximum(np.einsum("ij,jk,ik->i", c, cov, c), 1e-300))


def step_onset(h: np.ndarray, cov: np.ndarray, sd: np.ndarray | None = None) -> int:
    """First sample whose step response is above 3 sigma (and of its final sign), minus
    one [samples]: sees slow responses whose single coefficients stay in the noise."""
    s = np.cumsum(h)
    sd = step_sd(cov) if sd is None else sd
    hits = np.flatnonzero((np.abs(s) > 3.0 * sd) & (np.sign(s) == np.sign(s[-1])))
    return int(hits[0]) if hits.size else len(h) - 1


def dead_time_rule(h: np.ndarray, sd: np.ndarray) -> int:
    """First significant lag minus one [samples]; the last lag when none is significant."""
    peak = float(np.max(np.abs(h))) if h.size else 0.0
    significant = (np.abs(h) > SIGNIFICANCE_SIGMAS * sd) & (
        np.abs(h) > SIGNIFICANCE_FRACTION * peak
    )
    hits = np.flatnonzero(significant)
    return int(hits[0]) if hits.size else len(h) - 1


def lag_impulse(gain: float, taus: tuple[float, ...], theta: int, n: int, dt: float):
    """Impulse coefficients (lags 1..n) of ``gain`` behind first-order lags ``taus``
    [time unit] (0 = no lag) and ``theta`` samples of dead time, zero-order hold; each
    lag after the first adds its sample of delay, exactly as :func:`pair_state_space`."""
    step = np.zeros(n + 1)
    x = np.zeros(len(taus))
    poles = [math.exp(-dt / t) if t > 1e-9 else 0.0 for t in taus]
    for k in range(1, n + 1):  # x[m](k) from x[m-1](k-1): the states in series
        drive = np.concatenate([[1.0 if k - 1 >= theta else 0.0], x[:-1]])
        x = np.array(poles) * x + (1.0 - np.array(poles)) * drive
        step[k] = gain * x[-1]
    return np.diff(step)


@dataclass
class PairModel:
    """The low-order model of one CV/MV pair with its bands.

    Attributes:
        gain: steady-state gain [output unit / input unit]; ``gain_band`` (low, high).
        dead_time: samples; ``dead_time_band`` (low, high) samples.
        taus: time constants [time unit] (one or two); ``tau_band`` of the dominant one.
        order: 1 or 2; aic: of the chosen order.
    """

    gain: float
    gain_band: tuple[float, float]
    dead_time: int
    dead_time_band: tuple[int, int]
    taus: tuple[float, ...]
    tau_band: tuple[float, float]
    order: int
    aic: float
    aics: dict[int, float] = field(default_factory=dict)
    paths: tuple = ()
    """(gain, lags) of each parallel path; empty: one path (``gain``, ``taus``)."""

    def path_list(self) -> tuple:
        return self.paths or (((self.gain, self.taus),) if self.taus else ())


PARAMETERS = {1: 2, 2: 3, 3: 3}
"""Parameters per structure (dead time aside): 1 first order (K, tau), 2 second order
(K, tau1, tau2), 3 lead-lag (K_direct, K_lag, tau: a direct path in parallel with a lag)."""


def _structure_impulse(p, order: int, theta: int, n: int, dt: float, tau_max: float):
    if order == 3:
        tau = min(abs(p[2]), tau_max)
        return lag_impulse(p[0], (0.0,), theta, n, dt) + lag_impulse(p[1], (tau,), theta, n, dt)
    taus = tuple(min(abs(t), tau_max) for t in p[1:])
    return lag_impulse(p[0], taus, theta, n, dt)


def _fit_order(h, whiten, order, theta, dt, gain0, tau0):
    n = len(h)
    tau_max = n * dt  # one FIR horizon: a slower lag is not resolved by this FIR length

    def residual(p):
        return whiten @ (_structure_impulse(p, order, theta, n, dt, tau_max) - h)

    first = float(h[theta]) if theta < n else 0.0
    start = {
        1: [gain0, tau0],
        2: [gain0, 0.7 * tau0, 0.3 * tau0],
        3: [first, gain0 - first, tau0],
    }[order]
    return least_squares(residual, start, method="lm", max_nfev=400)


def fit_pair(fir: FirFit, i: int, j: int, dt: float, rng: np.random.Generator) -> PairModel:
    """The first- or second-order-plus-dead-time model of pair (i, j) (module docstring)."""
    h = fir.h[i, j]
    cov = fir.pair_cov(i, j)
    sd = np.sqrt(np.maximum(np.diag(cov), 1e-300))
    if not responds(h, cov):
        band = 2.0 * math.sqrt(max(float(np.sum(cov)), 0.0))
        return PairModel(0.0, (-band, band), 0, (0, 0), (), (math.nan, math.nan), 0, math.nan)
    theta0 = min(dead_time_rule(h, sd), step_onset(h, cov))
    chol = np.linalg.cholesky(cov + 1e-12 * np.max(np.diag(cov)) * np.eye(len(h)))
    whiten = np.linalg.inv(chol)
    gain0 = float(np.sum(h)) or 1e-6
    s = np.cumsum(h)
    reach = np.flatnonzero(np.abs(s - s[theta0]) >= 0.632 * abs(s[-1] - s[theta0]))
    tau0 = max(dt * (reach[0] - theta0) if reach.size else dt, 0.5 * dt)
    best: dict[int, tuple] = {}
    m = len(h)
    coarse = sorted({int(t) for t in np.round(np.linspace(0, min(m - 1, theta0 + 2), 8))})
    for order in (1, 2, 3):
        tried: set[int] = set()

        def attempt(theta: int, order: int = order, tried: set = tried) -> None:
            if theta in tried or not 0 <= theta < m:
                return
            tried.add(theta)
            res = _fit_order(h, whiten, order, theta, dt, gain0, tau0)
            wsse = float(np.sum(res.fun**2))
            aic = m * math.log(max(wsse, 1e-300) / m) + 2 * (PARAMETERS[order] + 1)
            if order not in best or aic < best[order][0]:
                best[order] = (aic, theta, res)

        for theta in coarse:
            attempt(theta)
        centre = best[order][1]
        for theta in range(centre - 3, centre + 4):  # refine around the coarse best
            attempt(theta)
    order = min(best, key=lambda o: best[o][0])
    aic, theta, res = best[order]
    p = res.x
    try:
        pcov = np.linalg.inv(res.jac.T @ res.jac)
    except np.linalg.LinAlgError:
        pcov = np.full((len(p), len(p)), np.inf)
    psd = np.sqrt(np.maximum(np.diag(pcov), 0.0))
    tau_max = m * dt
    if order == 3:
        gain = float(p[0] + p[1])
        gain_sd = math.sqrt(max(float(pcov[0, 0] + pcov[1, 1] + 2 * pcov[0, 1]), 0.0))
        tau = min(abs(float(p[2])), tau_max)
        taus, dominant = (tau,), 2
        paths = ((float(p[0]), (0.0,)), (float(p[1]), (tau,)))
    else:
        gain, gain_sd = float(p[0]), float(psd[0])
        taus = tuple(sorted((min(abs(float(t)), tau_max) for t in p[1:]), reverse=True))
        dominant = 1 + int(np.argmax(np.abs(p[1:])))
        paths = ()
    draws = rng.multivariate_normal(h, cov, size=DRAWS, method="cholesky")
    s_sd = step_sd(cov)
    thetas = [min(dead_time_rule(d, sd), step_onset(d, cov, s_sd)) for d in draws]
    return PairModel(
        gain=gain,
        gain_band=(gain - 2 * gain_sd, gain + 2 * gain_sd),
        dead_time=int(theta),
        dead_time_band=(int(np.percentile(thetas, 2.5)), int(np.percentile(thetas, 97.5))),
        taus=taus,
        tau_band=(  # capped at the FIR horizon, beyond which no lag is resolved
            min(max(0.0, abs(float(p[dominant])) - 2 * psd[dominant]), tau_max),
            min(abs(float(p[dominant])) + 2 * psd[dominant], tau_max),
        ),
        order=order,
        aic=aic,
        aics={o: best[o][0] for o in best},
        paths=paths,
    )


def pair_state_space(pairs: list[list[PairModel]], dt: float):
    """``A``, ``B_taps``, ``C`` of the model whose states are every pair's lags.

    Each pair (i, j) contributes, per path, its first-order lags in series (one state
    each, a lag of 0 being a one-sample state), fed by ``u_j`` delayed ``dead_time``
    samples; ``y_i`` sums its paths' last states times their gains.
    """
    ny, nu = len(pairs), len(pairs[0])
    blocks = []
    for i in range(ny):
        for j in range(nu):
            blocks.append((i, j, pairs[i][j]))
    n = sum(len(lags) for _, _, p in blocks for _, lags in p.path_list())
    delay = max((p.dead_time for _, _, p in blocks if p.path_list()), default=0)
    a = np.zeros((n, n))
    taps = [np.zeros((n, nu)) for _ in range(delay + 1)]
    c = np.zeros((ny, n))
    row = 0
    for i, j, p in blocks:
        for gain, lags in p.path_list():  # none for a zero of the model matrix
            poles = [math.exp(-dt / t) if t > 1e-9 else 0.0 for t in lags]
            for m, pole in enumerate(poles):
                a[row + m, row + m] = pole
                if m == 0:
                    taps[p.dead_time][row, j] = 1.0 - pole
                else:
                    a[row + m, row + m - 1] = 1.0 - pole
            c[i, row + len(poles) - 1] = gain
            row += len(poles)
    return a, taps, c
