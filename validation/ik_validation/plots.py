"""The IK validation's error maps: every variant of eq. 6 over the box and the wide grid."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stewart.kinematics.analytic import Variant
from stewart.validation.ik_validation.result import IKValidationResult


def write_plots(result: IKValidationResult, folder: str | Path) -> list[Path]:
    """Error maps of every variant over the box and the wide grid, as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ps in result.pose_sets:
        if ps.grid_shape is None:
            continue
        n_a, n_b = ps.grid_shape
        extent_deg = np.degrees([ps.poses[:, 4].min(), ps.poses[:, 4].max(),
                                 ps.poses[:, 3].min(), ps.poses[:, 3].max()])
        fig, axes = plt.subplots(1, len(Variant), figsize=(4.2 * len(Variant), 4.0),
                                 constrained_layout=True)
        for ax, variant in zip(axes, Variant, strict=True):
            err = ps.errors(variant.value).reshape(n_a, n_b)
            with np.errstate(divide="ignore"):
                image = np.log10(np.maximum(err, 1e-16))
            ax.set_facecolor("0.85")  # grey: the loops do not close
            shown = ax.imshow(image, origin="lower", extent=extent_deg, vmin=-16, vmax=1,
                              cmap="viridis", aspect="auto")
            closed = ps.closed.reshape(n_a, n_b)
            missing = closed & ~np.isfinite(err)
            if missing.any():
                ax.contourf(np.linspace(*extent_deg[:2], n_b), np.linspace(*extent_deg[2:], n_a),
                            missing.astype(float), levels=[0.5, 1.5], colors=["red"],
                            alpha=0.35)
            ax.contour(np.linspace(*extent_deg[:2], n_b), np.linspace(*extent_deg[2:], n_a),
                       closed.astype(float), levels=[0.5], colors="white", linewidths=1.5)
            if ps.name == "wide_grid":
                box = np.degrees(0.2)
                ax.plot([-box, box, box, -box, -box], [-box, -box, box, box, -box], "w--",
                        lw=1)
            ax.set_title(f"{variant.value}\nmax err {_fmt_err(err)}")
            ax.set_xlabel("beta [deg]")
            ax.set_ylabel("alpha [deg]")
        fig.colorbar(shown, ax=axes, label="log10 max |q - q_pinocchio| [rad]")
        fig.suptitle(f"Eq. 6 vs Pinocchio IK, {ps.name} (grey: the loops do not close; red: "
                     "they close but the variant gives no angle; dashed: operating box)")
        path = folder / f"ik_errors_{ps.name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def _fmt_err(err: np.ndarray) -> str:
    finite = err[np.isfinite(err)]
    return f"{finite.max():.2e} rad" if finite.size else "n/a"
