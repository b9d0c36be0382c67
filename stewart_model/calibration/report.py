"""The calibration's report folder: parameter file, URDF, tables, plots, summary.json.

Files written by :func:`write_report`:

* ``<name>.toml``: the calibrated parameter file (the default's format plus its
  ``[calibration]`` section); every command takes it with ``--params``;
* ``stewart_<name>.urdf``: the URDF regenerated from it;
* ``estimates.csv``: per parameter nominal, estimate, change, standard deviation, status;
* ``residuals.csv``: per experiment the residuals before and after (mm, deg);
* ``residuals.png``, ``identifiability.png``: plots;
* ``summary.json``: the key figures; ``report.md``: a page that shows them.
"""

from __future__ import annotations

import csv
import json
import math
from pathlib import Path

import numpy as np

from stewart.calibration.data import CalibrationData, Kind
from stewart.calibration.identify import CalibrationResult, residual_summary
from stewart.description.urdf import write_urdf
from stewart.params import dump_params, load_params


def _residual_rows(result: CalibrationResult, data: CalibrationData) -> list[dict]:
    rows = []
    for i in range(len(data)):
        mask = result.row_of_residual == i
        kind = data.kinds[i]
        factor = np.ones(int(mask.sum())) * (1e3 if kind in (Kind.FILM, Kind.POSE) else
                                             math.degrees(1.0))
        if kind == Kind.POSE:
            factor[3:] = math.degrees(1.0)
        before = result.residuals_before[mask] * factor
        after = result.residuals_after[mask] * factor
        sig = result.sigmas[mask]
        rows.append({"row": data.labels[i], "kind": kind,
                     "before": before.tolist(), "after": after.tolist(),
                     "weighted_before": float(np.linalg.norm(result.residuals_before[mask] / sig)),
                     "weighted_after": float(np.linalg.norm(result.residuals_after[mask] / sig))})
    return rows


def _plot(result: CalibrationResult, data: CalibrationData, folder: Path) -> list[str]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows = _residual_rows(result, data)
    fig, ax = plt.subplots(figsize=(9, 4))
    x = np.arange(len(rows))
    kinds = [r["kind"] for r in rows]
    colors = {"pose": "tab:blue", "tilt": "tab:orange", "level": "tab:green",
              "film": "tab:purple"}
    for kind, color in colors.items():
        sel = [i for i, k in enumerate(kinds) if k == kind]
        if sel:
            ax.semilogy(x[sel], [rows[i]["weighted_before"] for i in sel], "x", color=color,
                        alpha=0.5, label=f"{kind} before")
            ax.semilogy(x[sel], [rows[i]["weighted_after"] for i in sel], "o", color=color,
                        label=f"{kind} after")
    ax.axhline(math.sqrt(2), color="k", lw=0.8, ls="--", label="noise (2 values)")
    ax.axhline(math.sqrt(6), color="k", lw=0.8, ls=":", label="noise (6 values: pose)")
    ax.set_xlabel("experiment (file order)")
    ax.set_ylabel("|residual| / noise [-]")
    ax.set_title("Residuals before and after calibration")
    ax.legend(fontsize=7, ncol=4)
    fig.tight_layout()
    fig.savefig(folder / "residuals.png", dpi=110)
    plt.close(fig)

    ident = result.identifiability
    fig, ax = plt.subplots(figsize=(7, 3.5))
    ax.semilogy(np.arange(1, ident.singular_values.size + 1),
                np.maximum(ident.singular_values, 1e-16), "o-")
    ax.axhline(1.0, color="tab:red", ls="--", label="identifiable above (default)")
    ax.set_xlabel("combination (singular vector)")
    ax.set_ylabel("singular value (noise deviations per typical error)")
    ax.set_title("Identifiability of the freed parameters")
    ax.legend()
    fig.tight_layout()
    fig.savefig(folder / "identifiability.png", dpi=110)
    plt.close(fig)
    return ["residuals.png", "identifiability.png"]


def summary(result: CalibrationResult, data: CalibrationData) -> dict:
    """The key figures as JSON-ready data (reported units, labelled)."""
    ident = result.identifiability
    return {
        "found": result.found,
        "message": result.message,
        "experiments": data.counts(),
        "free_parameters": list(ident.names),
        "estimated": [n for n, e in zip(result.names, result.estimated, strict=True) if e],
        "not_identifiable": list(ident.fixed),
        "unidentifiable_combinations": [
            [{"name": n, "coefficient": c} for n, c in combo] for combo in ident.combinations],
        "singular_values": ident.singular_values.tolist(),
        "condition_number": ident.condition_number,
        "noise_scale": result.noise_scale,
        "outliers": list(result.outliers),
        "cost_before": result.cost_before,
        "cost_after": result.cost_after,
        "evaluations": result.iterations,
        "solve_time_s": result.solve_time,
        "residuals": residual_summary(result, data),
        "estimates": [{k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                       for k, v in row.items()} for row in result.estimates_table()],
        "base_tilt_rad": [float(v) for v in result.params.base_tilt],
        "servo_zero_offsets_deg": [math.degrees(v) for v in result.params.servo_zero_offsets],
    }


def write_report(result: CalibrationResult, data: CalibrationData, folder: str | Path,
                 plots: bool = True) -> dict[str, Path]:
    """Write the report folder; returns the paths by role."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    p = result.params
    paths = {"params": folder / f"{p.name}.toml"}
    paths["params"].write_text(
        f"# Calibrated by `stewart calibrate` from {data.source} ({len(data)} experiments).\n"
        + dump_params(p), encoding="utf-8")
    # The URDF of the file as written (its angles are rounded to 1e-10 deg), so that
    # `stewart urdf --params <file> --check --out <folder>` agrees.
    paths["urdf"] = write_urdf(load_params(paths["params"]), folder)
    paths["estimates"] = folder / "estimates.csv"
    table = result.estimates_table()
    with paths["estimates"].open("w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(table[0]))
        writer.writeheader()
        for row in table:
            writer.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v)
                             for k, v in row.items()})
    paths["residuals"] = folder / "residuals.csv"
    with paths["residuals"].open("w", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh)
        writer.writerow(["row", "kind", "weighted_before", "weighted_after",
                         "before (mm|deg)", "after (mm|deg)"])
        for r in _residual_rows(result, data):
            writer.writerow([r["row"], r["kind"], f"{r['weighted_before']:.4g}",
                             f"{r['weighted_after']:.4g}",
                             " ".join(f"{v:.4g}" for v in r["before"]),
                             " ".join(f"{v:.4g}" for v in r["after"])])
    figures = _plot(result, data, folder) if plots else []
    info = summary(result, data)
    info["files"] = {k: v.name for k, v in paths.items()} | {"plots": figures}
    paths["summary"] = folder / "summary.json"
    paths["summary"].write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    paths["report"] = folder / "report.md"
    paths["report"].write_text(_markdown(result, data, info, figures), encoding="utf-8")
    return paths


def _markdown(result: CalibrationResult, data: CalibrationData, info: dict,
              figures: list[str]) -> str:
    lines = [f"# Calibration of `{result.params.name}`", "",
             f"Data: `{data.source}`, " + ", ".join(f"{n} {k}" for k, n in
                                                   data.counts().items() if n) + " rows.",
             f"Solver: {result.message} ({result.iterations} evaluations, "
             f"{result.solve_time:.1f} s); noise scale s = {result.noise_scale:.3f} "
             "(about 1 when the noise levels are right).", "",
             "## Residuals (RMS)", "", "| kind | quantity | before | after | noise |",
             "|---|---|---|---|---|"]
    for kind, parts in info["residuals"].items():
        for quantity, v in parts.items():
            lines.append(f"| {kind} | {quantity} [{v['unit']}] | {v['rms_before']:.4g} | "
                         f"{v['rms_after']:.4g} | {v['noise']:.4g} |")
    lines += ["", "## Identifiability", ""]
    described = result.identifiability.describe()
    lines += [f"- {d}" for d in described] or ["- every freed parameter is identifiable"]
    if result.identifiability.fixed:
        lines.append("- kept at nominal: " + ", ".join(result.identifiability.fixed))
    if result.outliers:
        lines.append("- outliers (beyond 5 noise deviations): " + ", ".join(result.outliers))
    lines += ["", "## Estimates", "", "| parameter | unit | nominal | estimate | std | status |",
              "|---|---|---|---|---|---|"]
    for row in result.estimates_table():
        if row["status"] == "fixed":
            continue
        lines.append(f"| {row['name']} | {row['unit']} | {row['nominal']:.5g} | "
                     f"{row['estimate']:.5g} | {row['std']:.3g} | {row['status']} |")
    lines += [""] + [f"![{f}]({f})" for f in figures]
    return "\n".join(lines) + "\n"
