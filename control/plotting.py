"""Figures of a control-loop log (``stewart plot LOG``)."""

from __future__ import annotations

from pathlib import Path

import numpy as np


def plot_log(log: dict[str, np.ndarray], path: str | Path, title: str = "") -> Path:
    """Ball vs reference, plate angles, disturbance estimate and per-part tick times (PNG)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = log["t"]
    fig, axes = plt.subplots(2, 2, figsize=(11, 7), constrained_layout=True)
    ax = axes[0, 0]
    for j, name in enumerate(("x_b", "y_b")):
        ax.plot(t, log["measurement"][:, j] * 1e3, lw=0.8, alpha=0.6, label=f"{name} measured")
        ax.plot(t, log["estimate"][:, 2 * j] * 1e3, lw=1.5, label=f"{name} estimated")
        ax.plot(t, log["reference"][:, j] * 1e3, "k--", lw=1, label=f"{name} reference")
    outliers = log["outlier"] > 0.5
    if outliers.any():
        ax.plot(t[outliers], log["measurement"][outliers, 0] * 1e3, "rx", ms=4,
                label="rejected")
    ax.set_ylabel("ball [mm]")
    ax.legend(fontsize=7, ncol=2)
    ax = axes[0, 1]
    ax.plot(log["measurement"][:, 0] * 1e3, log["measurement"][:, 1] * 1e3, lw=0.8)
    ax.plot(log["reference"][:, 0] * 1e3, log["reference"][:, 1] * 1e3, "k--", lw=1)
    ax.set_xlabel("x_b [mm]")
    ax.set_ylabel("y_b [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[1, 0]
    ax.plot(t, np.degrees(log["plate_angles"][:, 0]), label="beta")
    ax.plot(t, np.degrees(log["plate_angles"][:, 1]), label="alpha")
    if np.any(log["disturbance"]):
        ax.plot(t, np.degrees(log["disturbance"][:, 0]), "--", label="d_beta estimate")
        ax.plot(t, np.degrees(log["disturbance"][:, 1]), "--", label="d_alpha estimate")
    ax.set_ylabel("plate angle [deg]")
    ax.set_xlabel("t [s]")
    ax.legend(fontsize=7)
    ax = axes[1, 1]
    for key in ("observer_time", "controller_time", "ik_time", "tick_time"):
        us = log[key] * 1e6
        ax.hist(us[np.isfinite(us)], bins=60, histtype="step", label=key.replace("_", " "))
    ax.set_xlabel("time per tick [us]")
    ax.set_yscale("log")
    ax.legend(fontsize=7)
    fig.suptitle(title or "control-loop log", fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
