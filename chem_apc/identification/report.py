"""The identification report: the step-response matrix, the pair table and the fits.

``step_responses.png`` is the model view of DMC3-like tools: one panel per CV (row) and
MV (column) with the model's step response, its band and the FIR step response, titled
with gain, dead time and time constant. ``fit.png`` overlays measured and simulated CVs
(open-loop simulation driven by the recorded MVs) on the identification data and, when
given, the validation data. ``report.md`` says the same in numbers.
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from chem_apc.identification.data import StepTestData  # noqa: E402
from chem_apc.identification.identify import (  # noqa: E402
    IdentificationResult,
    detrended,
    simulate,
)


def _unit(v) -> str:
    return f" [{v.unit}]" if v.unit else ""


def plot_step_matrix(result: IdentificationResult, path: Path) -> Path:
    """One panel per CV/MV pair: model step (line), band (shaded), FIR step (dashed)."""
    model = result.model
    ny, nu = model.ny, model.nu
    dt = model.sample_time
    fig, axes = plt.subplots(ny, nu, figsize=(3.2 * nu + 0.5, 2.4 * ny + 0.5), squeeze=False)
    for i in range(ny):
        for j in range(nu):
            ax, p = axes[i][j], result.pairs[i][j]
            t = dt * np.arange(len(p.step))
            ax.fill_between(t, p.step_low, p.step_high, color="tab:blue", alpha=0.25, lw=0)
            ax.plot(t, p.step, color="tab:blue", lw=1.5, label="model")
            ax.plot(t, result.fir_step[:, i, j], "k--", lw=0.8, label="FIR")
            ax.axhline(0.0, color="grey", lw=0.5)
            mark = "" if p.significant else " (n.s.)"
            ax.set_title(
                f"K={p.gain:.3g}{mark} θ={p.dead_time:g} τ={p.time_constant:.3g}", fontsize=8
            )
            ax.tick_params(labelsize=7)
            if i == ny - 1:
                ax.set_xlabel(
                    f"{model.inputs[j].name}{_unit(model.inputs[j])}\nt [{model.time_unit}]",
                    fontsize=8,
                )
            if j == 0:
                ax.set_ylabel(f"{model.outputs[i].name}{_unit(model.outputs[i])}", fontsize=8)
    axes[0][0].legend(fontsize=6)
    fig.suptitle(f"{model.name}: unit step responses ({result.method})", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_fits(result: IdentificationResult, datasets: dict[str, StepTestData], path: Path):
    """Measured against simulated CVs on each data set (columns) per CV (rows)."""
    model = result.model
    names = list(datasets)
    fig, axes = plt.subplots(
        model.ny, len(names), figsize=(5 * len(names), 2.2 * model.ny + 0.5), squeeze=False
    )
    for c, key in enumerate(names):
        data = datasets[key]
        u, y = detrended(data, result.settings.detrend)
        order = [data.input_names.index(n) for n in model.input_names]
        sim = simulate(model, u[:, order])
        for i, name in enumerate(data.output_names):
            col = model.output_names.index(name)
            ax = axes[i][c]
            base = data.y[:, i] - y[:, i]
            ax.plot(data.t, data.y[:, i], color="grey", lw=0.7, label="measured")
            ax.plot(
                data.t,
                base + sim[:, col] - sim[:, col].mean(),
                "tab:red",
                lw=1.0,
                label="simulated",
            )
            ax.set_title(f"{key}: {name}", fontsize=8)
            ax.tick_params(labelsize=7)
    axes[0][0].legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def markdown(result: IdentificationResult, model_path: Path | None) -> str:
    """report.md: method, order, fits, and one row per pair with its bands."""
    m = result.model
    lines = [
        f"# Identified model `{m.name}`",
        "",
        f"Method: {result.method} ({result.order}); {result.samples} samples of "
        f"{m.sample_time:g} {m.time_unit}; identified in {result.seconds:.2f} s.",
        f"Model file: `{model_path}`" if model_path else "",
        "",
        "Bands: " + _band_text(result.method),
        "",
        "| CV | MV | gain | gain band | dead time | band | time constant | band |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for row in result.pairs:
        for p in row:
            flag = "" if p.significant else " (not significant)"
            lines.append(
                f"| {p.cv} | {p.mv} | {p.gain:.4g}{flag} | {p.gain_band[0]:.4g} .. "
                f"{p.gain_band[1]:.4g} | {p.dead_time:g} | {p.dead_time_band[0]:g} .. "
                f"{p.dead_time_band[1]:g} | {p.time_constant:.3g} | "
                f"{p.time_constant_band[0]:.3g} .. {p.time_constant_band[1]:.3g} |"
            )
    lines += ["", "Simulation fit (open loop, driven by the recorded MVs) [%]:", ""]
    lines += ["| CV | identification data | validation data |", "|---|---|---|"]
    for name, fit in result.fit_identification.items():
        lines.append(
            f"| {name} | {fit:.1f} | {result.fit_validation.get(name, float('nan')):.1f} |"
        )
    lines += ["", "![step responses](step_responses.png)", "", "![fit](fit.png)", ""]
    return "\n".join(line for line in lines if line is not None) + "\n"


def _band_text(method: str) -> str:
    if method == "fir":
        return (
            "gain and time constant +-2 sigma from the fitted parameters' covariance (through "
            "the FIR covariance); dead time 2.5-97.5 % of the dead-time rule on 200 draws "
            "from the FIR covariance; step response +-2 sigma of the FIR step response."
        )
    return "range over the full data and three re-identifications on overlapping segments."


def write_report(
    result: IdentificationResult,
    out: str | Path,
    datasets: dict[str, StepTestData],
    model_path: Path | None = None,
) -> Path:
    """Write report.md, step_responses.png and fit.png into ``out``; returns report.md."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    plot_step_matrix(result, out / "step_responses.png")
    plot_fits(result, datasets, out / "fit.png")
    path = out / "report.md"
    path.write_text(markdown(result, model_path))
    return path
