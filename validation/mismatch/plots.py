"""Plots of the mismatch study (matplotlib, PNG). Errors in mm, angles in degrees."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from stewart.validation.mismatch.models import MODEL_LABELS, MODELS
from stewart.validation.mismatch.summary import ABLATION_ROWS, LINEAR, MismatchResult

#: Colour range of the error maps [mm] (log scale).
MAP_RANGE_MM = (0.01, 100.0)
MODEL_COLORS = {"eq16": "#1f77b4", "eq14_printed": "#d62728", "eq14_corrected": "#2ca02c",
                "exact": "#9467bd"}


def _horizon_tag(horizon: float) -> str:
    return f"{horizon * 1e3:.0f}ms" if horizon < 1.0 else f"{horizon:g}s"


def _map_axes(ax: Any, result: MismatchResult, values_mm: np.ndarray, title: str,
              tolerance_mm: float | None, norm: Any, cmap: Any, fmt: str = "{:.2g}",
              dark_low: bool = True) -> Any:
    """One annotated amplitude x frequency heat map (categorical axes).

    ``dark_low``: the colour map is dark at its low end (text there is white).
    """
    s = result.settings
    n_a, n_f = values_mm.shape
    grey = np.where(np.isfinite(values_mm), np.nan, 0.0)
    ax.pcolormesh(np.arange(n_f + 1), np.arange(n_a + 1), grey, cmap="Greys", vmin=0, vmax=4,
                  shading="flat")
    mesh = ax.pcolormesh(np.arange(n_f + 1), np.arange(n_a + 1),
                         np.ma.masked_invalid(values_mm), norm=norm, cmap=cmap,
                         shading="flat")
    for i in range(n_a):
        for j in range(n_f):
            v = values_mm[i, j]
            text = ("-" if not math.isfinite(v) else f"{v:.0f}" if v >= 10 and fmt == "{:.2g}"
                    else fmt.format(v))
            bold = tolerance_mm is not None and math.isfinite(v) and v <= tolerance_mm
            ax.text(j + 0.5, i + 0.5, text, ha="center", va="center", fontsize=6.5,
                    fontweight="bold" if bold else "normal",
                    color="white" if math.isfinite(v) and (norm(v) < 0.4 if dark_low
                                                           else norm(v) > 0.6) else "black")
    ax.set_xticks(np.arange(n_f) + 0.5, [f"{f:g}" for f in s.frequencies], fontsize=7)
    ax.set_yticks(np.arange(n_a) + 0.5, [f"{math.degrees(a):.2g}" for a in s.amplitudes],
                  fontsize=7)
    ax.set_xlabel("frequency [Hz]", fontsize=8)
    ax.set_ylabel("amplitude [deg]", fontsize=8)
    ax.set_title(title, fontsize=9)
    return mesh


def write_plots(result: MismatchResult, folder: str | Path) -> list[Path]:
    """Write the study's figures as PNG files into ``folder`` (created if needed).

    Figures: per horizon, the error maps of the four models under both drives; the
    ablation maps over the MPC horizon; the ablation ranking; the verdict envelope with
    coverage; the closed-loop runs with the models' predictions.

    Returns:
        The paths written, in that order.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import LogNorm, Normalize

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    s = result.settings
    paths: list[Path] = []
    norm = LogNorm(*MAP_RANGE_MM, clip=True)
    cmap = matplotlib.colormaps["viridis"].copy()
    tol_mm = s.tolerance * 1e3
    stat = f"p{s.cell_percentile:g}"

    def save(fig: Any, filename: str) -> None:
        path = out / filename
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    # 1. Error maps per horizon: rows = drive, columns = model.
    for horizon in s.horizons:
        fig, axes = plt.subplots(2, 4, figsize=(17.0, 7.6), constrained_layout=True)
        for r, drive in enumerate(("commanded", "actual")):
            for c, model in enumerate(MODELS):
                values = result.sine_map(f"{model}@{drive}", horizon) * 1e3
                mesh = _map_axes(axes[r, c], result, values, f"{MODEL_LABELS[model]}\n"
                                 f"driven by the {drive} plate motion", tol_mm
                                 if horizon == s.horizons[0] else None, norm, cmap)
        fig.colorbar(mesh, ax=axes, shrink=0.8, label=f"position error over {horizon:g} s "
                     f"[mm] ({stat} of the windows)")
        bold = f"; bold: within {tol_mm:g} mm" if horizon == s.horizons[0] else ""
        fig.suptitle(f"{result.platform}: ball prediction error against the full model over "
                     f"{horizon:g} s, circular wobbles of the plate (amplitude A, frequency f)"
                     f"; -: no window counted{bold}", fontsize=10)
        save(fig, f"mismatch_maps_{_horizon_tag(horizon)}.png")

    # 2. Ablation maps over the MPC horizon.
    horizon = s.horizons[0]
    fig, axes = plt.subplots(2, 4, figsize=(17.0, 7.6), constrained_layout=True)
    rows = [(label, key) for label, (key, tilted, _) in ABLATION_ROWS.items() if not tilted]
    for ax, (label, key) in zip(axes.flat, rows, strict=False):
        mesh = _map_axes(ax, result, result.sine_map(key, horizon) * 1e3,
                         f"{label}\n({key})", tol_mm, norm, cmap)
    fig.colorbar(mesh, ax=axes, shrink=0.8,
                 label=f"position error over {horizon:g} s [mm] ({stat})")
    _map_axes(axes.flat[-1], result, result.coverage_map(horizon) * 100.0,
              f"coverage over {horizon:g} s [% of windows counted]\n(green scale)", None,
              Normalize(0, 100), "Greens", fmt="{:.0f}", dark_low=False)
    fig.suptitle(f"{result.platform}: the exact model with one simplification each, driven by "
                 f"the actual plate motion (servo: exact model driven by the commanded "
                 f"motion); error over {horizon:g} s", fontsize=10)
    save(fig, f"mismatch_ablations_{_horizon_tag(horizon)}.png")

    # 3. Ablation ranking.
    fig, axes = plt.subplots(1, 2, figsize=(14.0, 5.4), layout="constrained")
    columns = (("grid_median", "wobble grid, median"), ("square", "square reference (PD)"),
               ("disturbance", "disturbance rejection (PD)"))
    for ax, horizon in zip(axes, s.horizons, strict=True):
        table = result.ablation_table(horizon)
        labels = list(table)
        y = np.arange(len(labels))
        for k, (col, text) in enumerate(columns):
            vals = np.array([table[lab][col] for lab in labels]) * 1e3
            ax.barh(y + (k - 1) * 0.27, np.nan_to_num(vals, nan=0.0), height=0.26, label=text)
        ax.axvline(tol_mm, color="k", ls="--", lw=1)
        ax.set_xscale("log")
        ax.set_xlim(1e-3, 1e3)
        ax.set_yticks(y, labels, fontsize=8)
        ax.invert_yaxis()
        ax.set_xlabel(f"position error over {horizon:g} s [mm] ({stat}); dashed: "
                      f"{tol_mm:g} mm")
        ax.set_title(f"cost of each simplification over {horizon:g} s", fontsize=10)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=3, fontsize=8)
    save(fig, "mismatch_ranking.png")

    # 4. Envelope of the linear model, both drives, with coverage.
    fig, axes = plt.subplots(1, 2, figsize=(13.0, 5.8), layout="constrained")
    amps_deg = np.degrees(s.amplitudes)
    for ax, key in zip(axes, (LINEAR, "eq16@actual"), strict=True):
        env = result.envelope(key)
        err = result.sine_map(key, s.horizons[0])
        ff, aa = np.meshgrid(s.frequencies, amps_deg)
        sat = result.saturation_map()
        for mask, colour, text in ((np.isfinite(err) & (err <= s.tolerance), "#2ca02c",
                                    f"within {tol_mm:g} mm"),
                                   (np.isfinite(err) & (err > s.tolerance), "#d62728",
                                    f"beyond {tol_mm:g} mm"),
                                   (~np.isfinite(err), "#bbbbbb", "no window counted")):
            ax.scatter(ff[mask], aa[mask], s=140, c=colour, marker="s", label=text)
        ax.scatter(ff[sat > 0.2], aa[sat > 0.2], s=30, c="k", marker="x",
                   label="servos torque-saturated > 20% of the run")
        f_lo, f_hi = s.frequencies[0] / 1.5, s.frequencies[-1] * 1.5
        a_lo, a_hi = amps_deg[0] / 1.5, amps_deg[-1] * 1.5
        f_line = np.geomspace(f_lo, f_hi, 50)
        for rate in (0.03, 0.1, 0.3, 1.0, 3.0, 10.0):
            a_line = np.degrees(rate / (2 * math.pi * f_line))
            inside = (a_line >= a_lo) & (a_line <= a_hi)
            if not np.any(inside):
                continue
            ax.plot(f_line, a_line, "k:", lw=0.8)
            k = int(np.flatnonzero(inside)[0])
            ax.text(f_line[k], a_line[k], f"{rate:g} rad/s ", fontsize=7, ha="right",
                    va="top", rotation=-35)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlim(f_lo, f_hi)
        ax.set_ylim(a_lo, a_hi)
        ax.set_xlabel("wobble frequency [Hz]")
        ax.set_ylabel("amplitude [deg]")
        safe = env["safe_peak_rate_rad_s"]
        ax.set_title(f"{MODEL_LABELS['eq16']}, {key.split('@')[1]} drive: error over "
                     f"{s.horizons[0]:g} s ({stat})\n{env['cells_passing']} of "
                     f"{env['cells_covered']} covered cells within {tol_mm:g} mm; safe peak "
                     f"rate {'-' if safe is None else f'{safe:.3g}'} rad/s; dotted: peak "
                     "rate 2 pi f A", fontsize=9)
    handles, labels = axes[0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="outside lower center", ncol=4, fontsize=8)
    save(fig, "mismatch_envelope.png")

    # 5. Closed-loop runs: the ball, the plate, and 1-s predictions from one start.
    runs = [r for r in result.cases if r.case.closed_loop and not r.case.tilted]
    if runs:
        fig, axes = plt.subplots(2, len(runs), figsize=(7.0 * len(runs), 7.4),
                                 constrained_layout=True, squeeze=False)
        for c, res in enumerate(runs):
            run = res.run
            ax = axes[0, c]
            ax.plot(run.t, run.ball[:, 0] * 1e3, "k", lw=1.6, label="full model x_b")
            ax.plot(run.t, run.ball[:, 2] * 1e3, color="0.5", lw=1.6, label="full model y_b")
            long = max(s.horizons)
            if res.starts[long].size:
                t0 = res.starts[long][0]
                tt = t0 + np.arange(round(long / (run.t[1] - run.t[0])) + 1) * (
                    run.t[1] - run.t[0])
                for model in MODELS:
                    pred = res.examples.get(f"{model}@commanded")
                    if pred is not None:
                        ax.plot(tt, pred[:, 0] * 1e3, color=MODEL_COLORS[model], lw=1.0,
                                ls="--", label=f"{MODEL_LABELS[model]} (commanded), x_b")
                ax.axvline(t0, color="k", lw=0.6, ls=":")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("ball position [mm]")
            ax.set_title(f"{run.case.label}: the ball, and {long:g}-s predictions from "
                         f"t = {res.starts[long][0] if res.starts[long].size else 0:.2f} s",
                         fontsize=9)
            ax.legend(fontsize=7)
            ax = axes[1, c]
            for col, name, colour in ((4, "beta", "#1f77b4"), (3, "alpha", "#ff7f0e")):
                ax.plot(run.t, np.degrees(run.command[:, col]), color=colour, lw=1.0,
                        ls="--", label=f"{name} commanded")
                ax.plot(run.t, np.degrees(run.pose[:, col]), color=colour, lw=1.0,
                        label=f"{name} actual")
            ax.set_xlabel("t [s]")
            ax.set_ylabel("plate angle [deg]")
            ax.set_title("plate angles: command (PD + disturbance) and the full model's",
                         fontsize=9)
            ax.legend(fontsize=7)
        save(fig, "mismatch_closed_loop.png")
    return paths
