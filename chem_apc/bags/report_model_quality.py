"""Model quality in operation: the controller's model run open loop on the recorded MVs.

What vendors sell as model-plant mismatch monitoring. The offset-free estimator's residual
hides mismatch (it is what the bias absorbs); the open-loop simulation error does not.
From a closed-loop bag: the controller's model (the mpc_node block of the scenario the bag
carries: ``model``, ``model_module`` or ``model_file``), linearised at its nominal point
and discretised at the controller's interval, is driven by the recorded MV readbacks
(``mv_applied``: the readback at sample k+1 is the input of interval k) from the steady
state of the first recorded MVs, its outputs offset to the first measurement. Per CV over
a moving window of ``W`` samples (the model's settling time, at least 20 and at most a
third of the record), step W/2:

    fit_w = 100 (1 - |e_w - mean(e_w)| / |y_w - mean(y_w)|)   [%],  e = y - y_sim

(the window's mean error is left out: a constant offset is an unmeasured disturbance the
bias takes, not a model error). A window counts only where the CV moved: its standard
deviation above ``MOVED_NOISE_FACTOR`` x the measurement noise (estimated robustly from
the sample-to-sample differences: 1.4826 x their median absolute deviation / sqrt 2).
**Re-identify** when the median fit of the counted windows of a CV is below
``REIDENTIFY_FIT`` (50 %): then the model explains less than half of how the CV moved
with the MVs.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import yaml

from chem_apc.bags.kpis import SCENARIO_KEY, _block, topic_in
from chem_apc.bags.reader import BagData

REIDENTIFY_FIT = 50.0
"""Median windowed simulation fit [%] below which a CV's model is to be re-identified."""
MOVED_NOISE_FACTOR = 3.0
MIN_WINDOW = 20


def _controller_model(data: BagData, namespace: str):
    from chem_apc.models.registry import create_model

    text = data.custom.get(SCENARIO_KEY)
    if not text:
        return None, {}, "no scenario in the bag"
    block = _block(yaml.safe_load(text) or {}, namespace, "mpc_node")
    if not block:
        return None, {}, "no mpc_node in the scenario"
    overrides = dict(block.get("model_parameters") or {})
    overrides.update(
        {k.split(".", 1)[1]: v for k, v in block.items() if k.startswith("model_parameters.")}
    )
    model = create_model(
        str(block.get("model", "")),
        overrides,
        str(block.get("model_module", "")),
        str(block.get("model_file", "")),
    )
    return model, block, ""


def _linear(model, dt: float):
    from chem_apc.models.discretize import discrete_linearization

    u0, d0 = model.nominal_input(), model.nominal_disturbance()
    try:
        x0 = model.solve_steady_state(u0, d0)
    except Exception:  # noqa: BLE001 - the nominal point then
        x0 = model.nominal_state()
    return discrete_linearization(model, x0, u0, d0, dt)


def _settling(a: np.ndarray) -> int:
    radius = float(np.max(np.abs(np.linalg.eigvals(a)))) if a.size else 0.0
    if radius <= 0.0 or radius >= 1.0:
        return MIN_WINDOW
    return max(MIN_WINDOW, int(math.ceil(math.log(0.02) / math.log(radius))))


def simulate_open_loop(lin: dict, u: np.ndarray) -> np.ndarray:
    """Outputs of the deviation model on the absolute inputs ``u`` [N, nu], from the
    steady state of ``u[0]``; shape [N, ny], absolute (``y0`` added)."""
    a, b, c, d = lin["A"], lin["B"], lin["C"], lin["D"]
    du = u - lin["u0"]
    x = np.linalg.solve(np.eye(a.shape[0]) - a, b @ du[0])
    out = np.zeros((len(u), c.shape[0]))
    for k in range(len(u)):
        out[k] = lin["y0"] + c @ x + d @ du[k]
        x = a @ x + b @ du[k]
    return out


def model_quality_kpis(data: BagData, namespace: str) -> dict[str, Any] | None:
    """Per CV the windowed open-loop fits and the verdict; None without a controller model
    (a note says why under ``note``)."""
    try:
        model, block, note = _controller_model(data, namespace)
    except Exception as exc:  # noqa: BLE001 - a report never fails over this section
        return {"note": f"controller model unknown ({type(exc).__name__}: {exc})"}
    if model is None:
        return None
    meas = data.get(topic_in(namespace, "measurements"))
    readback = data.get(topic_in(namespace, "mv_applied"))
    if meas is None or readback is None or len(meas) < 2 * MIN_WINDOW:
        return {"note": "too few measurements for the model-quality windows"}
    dt_s = float(np.median(np.diff(meas.t_s)))
    lin = _linear(model, dt_s / model.seconds_per_time_unit)
    if lin["A"].size and float(np.max(np.abs(np.linalg.eigvals(lin["A"])))) >= 1.0:
        return {
            "note": "not judged: the controller's model is not open-loop stable at its "
            "nominal point, so its open-loop simulation diverges by itself"
        }
    u = readback.hold_at(meas.t_s + 1.5e-6 * dt_s + dt_s)[:-1]  # input of interval k
    u = u[:, [readback.names.index(n) for n in model.input_names]]
    y = meas.values[:-1][:, [meas.names.index(n) for n in model.output_names]]
    ok = np.all(np.isfinite(u), axis=1)
    u, y = u[ok], y[ok]
    sim = simulate_open_loop(lin, u)
    sim += y[0] - sim[0]
    window = max(MIN_WINDOW, min(_settling(lin["A"]), len(y) // 3))
    cvs = list(block.get("cv_names") or model.output_names)
    result = {"window_samples": window, "threshold_percent": REIDENTIFY_FIT, "cvs": {}}
    for name in cvs:
        col = model.output_names.index(name)
        result["cvs"][name] = _windows(y[:, col], sim[:, col], window)
    result["t_s"] = meas.t_s[:-1][ok].tolist()
    return result


def _windows(y: np.ndarray, sim: np.ndarray, window: int) -> dict[str, Any]:
    diff = np.diff(y)  # robust noise: MAD of the differences (moves are the outliers)
    mad = float(np.median(np.abs(diff - np.median(diff)))) if len(diff) else 0.0
    noise = 1.4826 * mad / math.sqrt(2.0)
    fits, ends = [], []
    for start in range(0, len(y) - window + 1, max(window // 2, 1)):
        yw, sw = y[start : start + window], sim[start : start + window]
        spread = float(np.std(yw))
        if spread <= MOVED_NOISE_FACTOR * noise or spread == 0.0:
            continue
        e = (yw - sw) - np.mean(yw - sw)
        fits.append(
            100.0 * (1.0 - float(np.linalg.norm(e)) / float(np.linalg.norm(yw - yw.mean())))
        )
        ends.append(start + window)
    median = float(np.median(fits)) if fits else math.nan
    verdict = (
        "not judged (the CV did not move)"
        if not fits
        else ("re-identify" if median < REIDENTIFY_FIT else "ok")
    )
    return {
        "windows": len(fits),
        "median_fit_percent": median,
        "worst_fit_percent": float(min(fits)) if fits else math.nan,
        "verdict": verdict,
        "fits": fits,
        "window_ends": ends,
        "rms_error": float(np.sqrt(np.mean((y - sim) ** 2))),
    }


def model_quality_lines(quality: dict[str, Any] | None) -> list[str]:
    """The report's section (markdown lines); nothing without a controller model."""
    if not quality:
        return []
    if "note" in quality:
        return [f"Model quality: {quality['note']}.", ""]
    lines = [
        "Model quality (the controller's model open loop on the recorded MVs, windows of "
        f"{quality['window_samples']} samples; re-identify below a median fit of "
        f"{quality['threshold_percent']:g} %):",
        "",
        "| CV | windows | median fit [%] | worst fit [%] | verdict |",
        "|---|---|---|---|---|",
    ]
    for name, q in quality["cvs"].items():
        lines.append(
            f"| {name} | {q['windows']} | {q['median_fit_percent']:.1f} | "
            f"{q['worst_fit_percent']:.1f} | {q['verdict']} |"
        )
    return lines + [""]
