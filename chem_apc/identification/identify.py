"""Identify a MIMO discrete model with dead times from step-test data.

Steps: remove the means of the MVs and the means and linear trends of the CVs; fit a FIR
model with covariance (:mod:`~chem_apc.identification.fir`), which gives every pair's
dead time; then either

* ``method="fir"``: a first- or second-order-plus-dead-time model per pair, fitted to the
  FIR coefficients (order per pair by AIC), bands from the parameter covariance; or
* ``method="n4sid"``: SIPPY's N4SID on the data with each MV's dead time removed, order
  by SIPPY's AIC, bands by re-identification on three segments;

and write the result as a :class:`~chem_apc.models.DiscreteLinearModel` whose inputs and
outputs are the tested unit's variables (names, units, limits; nominal values = the
test's mean operating point) with the test's sample time.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np

from chem_apc.identification.data import IdentificationRefused, StepTestData, check_identifiable
from chem_apc.identification.fir import (
    FirFit,
    fit_fir,
    fit_pair,
    pair_state_space,
    responds,
)
from chem_apc.identification.subspace import identify_n4sid, state_space_step, step_metrics
from chem_apc.models.base import Variable
from chem_apc.models.discrete_linear import DiscreteLinearModel
from chem_apc.models.model_file import model_class_from_dict, model_to_dict, variable_to_dict

METHODS = ("fir", "n4sid")


@dataclass(frozen=True)
class IdentificationSettings:
    """How to identify.

    Attributes:
        method: ``"fir"`` or ``"n4sid"``.
        name: the model's registry name (written into the model file).
        fir_length: FIR lags [samples]; 0: ``settling_time / sample_time``, else 60.
        settling_time: expected settling time of the slowest pair [time unit]; 0: unknown.
        max_order: largest N4SID order tried.
        horizon: N4SID block rows (SIPPY's ``SS_f``).
        detrend: ``"linear"`` (CV means and trends) or ``"mean"`` (CV means only).
        seed: seed of the random draws of the dead-time bands.
    """

    method: str = "fir"
    name: str = "identified"
    fir_length: int = 0
    settling_time: float = 0.0
    max_order: int = 8
    horizon: int = 10
    detrend: str = "linear"
    seed: int = 0

    def lags(self, sample_time: float) -> int:
        if self.fir_length:
            return int(self.fir_length)
        if self.settling_time > 0:
            return max(int(math.ceil(self.settling_time / sample_time)), 5)
        return 60


@dataclass
class PairReport:
    """One CV/MV pair of the identified model: step response, gain, dead time, time
    constant [time unit] and their bands (see the method's module for how)."""

    cv: str
    mv: str
    gain: float
    gain_band: tuple[float, float]
    dead_time: float
    dead_time_band: tuple[float, float]
    time_constant: float
    time_constant_band: tuple[float, float]
    step: np.ndarray
    step_low: np.ndarray
    step_high: np.ndarray
    significant: bool = True
    detail: str = ""


@dataclass
class IdentificationResult:
    """The identified model and what the report shows."""

    model: DiscreteLinearModel
    method: str
    pairs: list[list[PairReport]]
    fir_step: np.ndarray
    fir_step_sd: np.ndarray
    fit_identification: dict[str, float]
    fit_validation: dict[str, float] = field(default_factory=dict)
    seconds: float = 0.0
    order: str = ""
    settings: IdentificationSettings = field(default_factory=IdentificationSettings)
    samples: int = 0

    def summary(self) -> dict:
        """JSON-ready numbers of the result (kept in the model file; NaN as ``None``)."""
        return _finite(self._summary())

    def _summary(self) -> dict:
        return {
            "method": self.method,
            "order": self.order,
            "samples": self.samples,
            "identification_seconds": round(self.seconds, 3),
            "fit_identification_percent": self.fit_identification,
            "fit_validation_percent": self.fit_validation,
            "pairs": [
                {
                    "cv": p.cv,
                    "mv": p.mv,
                    "gain": p.gain,
                    "gain_band": list(p.gain_band),
                    "dead_time": p.dead_time,
                    "dead_time_band": list(p.dead_time_band),
                    "time_constant": p.time_constant,
                    "time_constant_band": list(p.time_constant_band),
                    "significant": p.significant,
                }
                for row in self.pairs
                for p in row
            ],
        }


def _finite(value):
    """``value`` with every non-finite float replaced by ``None`` (JSON has no NaN)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def detrended(data: StepTestData, kind: str) -> tuple[np.ndarray, np.ndarray]:
    """MVs and CVs minus their means, and with 'linear' minus their least-squares linear
    trends too (both sides alike, so that the detrending keeps their relation)."""
    u = data.u - data.u.mean(axis=0)
    y = data.y - data.y.mean(axis=0)
    if kind == "linear" and len(data) > 2:
        k = np.arange(len(data), dtype=float)
        k -= k.mean()
        y = y - np.outer(k, (k @ y) / (k @ k))
        u = u - np.outer(k, (k @ u) / (k @ k))
    return u, y


def min_samples(settings: IdentificationSettings, data: StepTestData) -> int:
    """The fewest samples that identify the FIR: three per coefficient, plus its length."""
    lags = settings.lags(data.sample_time)
    return 3 * lags * len(data.inputs) + lags + 1


def identify(data: StepTestData, settings: IdentificationSettings | None = None):
    """Identify the model of ``data`` (see the module docstring).

    Raises:
        IdentificationRefused: the data cannot identify it (MV never moved, CV saturated,
            too few samples) or the method failed (message says what to change).
    """
    settings = settings or IdentificationSettings()
    if settings.method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {settings.method!r}")
    check_identifiable(data, min_samples(settings, data))
    start = time.perf_counter()
    u, y = detrended(data, settings.detrend)
    lags = settings.lags(data.sample_time)
    fir = fit_fir(u, y, lags)
    rng = np.random.default_rng(settings.seed)
    fir_steps = np.zeros((lags + 1, len(data.outputs), len(data.inputs)))
    fir_sd = np.zeros_like(fir_steps)
    for i in range(len(data.outputs)):
        for j in range(len(data.inputs)):
            fir_steps[:, i, j], fir_sd[:, i, j] = fir.step(i, j)
    if settings.method == "fir":
        pairs, model_parts, order = _fir_method(data, fir, rng, fir_steps, fir_sd)
    else:
        pairs, model_parts, order = _n4sid_method(data, fir, u, y, settings, fir_steps)
    model = build_model(data, settings.name, *model_parts, settings.method)
    seconds = time.perf_counter() - start
    return IdentificationResult(
        model=model,
        method=settings.method,
        pairs=pairs,
        fir_step=fir_steps,
        fir_step_sd=fir_sd,
        fit_identification=simulation_fit(model, data, settings.detrend),
        seconds=seconds,
        order=order,
        settings=settings,
        samples=len(data),
    )


def _fir_method(data, fir: FirFit, rng, fir_steps, fir_sd):
    dt = data.sample_time
    lags = fir.length
    fitted = [
        [fit_pair(fir, i, j, dt, rng) for j in range(len(data.inputs))]
        for i in range(len(data.outputs))
    ]
    a, taps, c = pair_state_space(fitted, dt)
    if a.shape[0] == 0:
        raise IdentificationRefused(
            "no CV responds to any MV above the noise: the test moved the MVs too little "
            "for this noise; use larger amplitudes or a longer test"
        )
    steps = state_space_step(a, taps, c, lags)
    pairs = []
    for i, cv in enumerate(data.outputs):
        row = []
        for j, mv in enumerate(data.inputs):
            p = fitted[i][j]
            _, theta, tau = step_metrics(steps[:, i, j], dt)  # effective, as for N4SID
            if p.order == 3:  # lead-lag: not monotonic, so the structure's own figures
                theta, tau = p.dead_time, p.taus[0]
            half = 0.5 * (p.tau_band[1] - p.tau_band[0])
            row.append(
                PairReport(
                    cv.name,
                    mv.name,
                    p.gain,
                    p.gain_band,
                    theta * dt,
                    (p.dead_time_band[0] * dt, p.dead_time_band[1] * dt),
                    tau,
                    (max(tau - half, 0.0), tau + half),
                    steps[:, i, j],
                    fir_steps[:, i, j] - 2 * fir_sd[:, i, j],
                    fir_steps[:, i, j] + 2 * fir_sd[:, i, j],
                    significant=responds(fir.h[i, j], fir.pair_cov(i, j)),
                    detail=f"order {p.order} (AIC {p.aics})",
                )
            )
        pairs.append(row)
    order = "per pair: " + ", ".join(
        f"{data.outputs[i].name}/{data.inputs[j].name}={fitted[i][j].order}"
        for i in range(len(data.outputs))
        for j in range(len(data.inputs))
    )
    return pairs, (a, taps, c), order


def _n4sid_method(data, fir: FirFit, u, y, settings, fir_steps):
    dt = data.sample_time
    nu, ny = len(data.inputs), len(data.outputs)
    rng = np.random.default_rng(settings.seed)
    theta = np.zeros((ny, nu), int)  # the FIR method's dead times shift the MVs per CV
    for i in range(ny):
        for j in range(nu):
            theta[i, j] = fit_pair(fir, i, j, dt, rng).dead_time
    found = identify_n4sid(u, y, theta, settings.max_order, settings.horizon)
    lags = fir.length
    steps = state_space_step(found["A"], found["B_taps"], found["C"], lags)
    seg_steps = [state_space_step(*seg, lags) for seg in found["segments"]]
    model_gains = [
        c @ np.linalg.solve(np.eye(a.shape[0]) - a, sum(taps))
        for a, taps, c in [(found["A"], found["B_taps"], found["C"]), *found["segments"]]
    ]
    pairs = []
    for i, cv in enumerate(data.outputs):
        row = []
        for j, mv in enumerate(data.inputs):
            metrics = [step_metrics(s[:, i, j], dt) for s in [steps, *seg_steps]]
            allg = [float(g[i, j]) for g in model_gains]
            gain, th, tau = allg[0], metrics[0][1], metrics[0][2]
            allth = [m[1] * dt for m in metrics]
            allt = [m[2] for m in metrics if math.isfinite(m[2])] or [math.nan]
            stack = np.stack([steps[:, i, j]] + [s[:, i, j] for s in seg_steps])
            row.append(
                PairReport(
                    cv.name,
                    mv.name,
                    gain,
                    (min(allg), max(allg)),
                    th * dt,
                    (min(allth), max(allth)),
                    tau,
                    (min(allt), max(allt)),
                    steps[:, i, j],
                    stack.min(axis=0),
                    stack.max(axis=0),
                    significant=not (min(allg) <= 0.0 <= max(allg)),
                    detail=f"N4SID order {found['orders'][i]}",
                )
            )
        pairs.append(row)
    return (
        pairs,
        (found["A"], found["B_taps"], found["C"]),
        "N4SID per CV, orders "
        + ", ".join(f"{cv.name}={n}" for cv, n in zip(data.outputs, found["orders"]))
        + " (AIC of the simulation error)",
    )


def build_model(data: StepTestData, name: str, a, taps, c, method: str) -> DiscreteLinearModel:
    """The identified model as a registered :class:`DiscreteLinearModel` (units, limits
    of the tested unit; nominal values = the test's mean operating point)."""
    u0, y0 = data.u.mean(axis=0), data.y.mean(axis=0)

    def at(v: Variable, nominal: float) -> dict:
        doc = variable_to_dict(v)
        doc["nominal"] = float(nominal)
        return doc

    doc = {
        "format": "chem_apc.discrete_linear_model",
        "version": 1,
        "name": name,
        "description": f"identified ({method}) from {data.source or 'step-test data'}",
        "time_unit": data.time_unit,
        "seconds_per_time_unit": data.seconds_per_time_unit,
        "sample_time": data.sample_time,
        "inputs": [at(v, u0[j]) for j, v in enumerate(data.inputs)],
        "outputs": [at(v, y0[i]) for i, v in enumerate(data.outputs)],
        "A": np.asarray(a).tolist(),
        "B_taps": [np.asarray(t).tolist() for t in taps],
        "C": np.asarray(c).tolist(),
    }
    return model_class_from_dict(doc, "identified model")()


def simulate(model: DiscreteLinearModel, u: np.ndarray) -> np.ndarray:
    """Open-loop outputs (deviation from ``y0``) driven by ``u`` (deviation from ``u0``),
    from the zero state; shape (N, ny)."""
    m = model.matrices()
    x = np.zeros(model.nx)
    out = np.zeros((len(u), model.ny))
    for k in range(len(u)):
        out[k] = m["C"] @ x
        x = m["A"] @ x + m["B"] @ u[k]
    return out


def simulation_fit(
    model: DiscreteLinearModel, data: StepTestData, detrend: str, warmup: int = 0
) -> dict:
    """Per CV ``100 (1 - |y - y_sim| / |y - mean y|)`` [%], ``y_sim`` the open-loop
    simulation of the model driven by the data's MVs (not a one-step-ahead prediction),
    both detrended like the identification data. The simulation starts from the zero
    state, so the first ``warmup`` samples (default: the model's settling time, where the
    unknown initial state still shows) are simulated but not scored."""
    u, y = detrended(data, detrend)
    order = [data.input_names.index(n) for n in model.input_names]
    sim = simulate(model, u[:, order])
    skip = min(warmup or settling_samples(model), len(data) // 2)
    fits = {}
    for i, name in enumerate(data.output_names):
        col = model.output_names.index(name)
        scored = sim[skip:, col] - sim[skip:, col].mean()
        target = y[skip:, i] - y[skip:, i].mean()
        err = target - scored
        norm = float(np.linalg.norm(target))
        fits[name] = round(100.0 * (1.0 - float(np.linalg.norm(err)) / norm), 2) if norm else 0.0
    return fits


def settling_samples(model: DiscreteLinearModel, fraction: float = 0.02) -> int:
    """Samples until every unit step response stays within ``fraction`` of its final
    value (at most 2000)."""
    steps = model.step_response(2000)
    final = steps[-1]
    scale = np.maximum(np.abs(final), 1e-12)
    outside = np.abs(steps - final) > fraction * scale
    rows = np.flatnonzero(outside.any(axis=(1, 2)))
    return int(rows[-1]) + 1 if rows.size else 0


def model_document(result: IdentificationResult) -> dict:
    """The model file's content: the model and the identification's summary."""
    return model_to_dict(result.model, result.summary())
