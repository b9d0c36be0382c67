"""Plots of the workspace study (matplotlib, PNG)."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from stewart.validation.workspace.reasons import CRITERIA, REASON_LABELS, Flag, Reason
from stewart.validation.workspace.result import GridMap, WorkspaceResult

# ----------------------------------------------------------------------------------------
# Plots

#: Colour of each reason in the maps, indexed by :class:`Reason`.
REASON_COLORS = ("#3b9a4a", "#d9d9d9", "#e6a23c", "#5b8fd1", "#9b59b6", "#d62728")


def _cell_edges(axis: np.ndarray) -> np.ndarray:
    """Cell boundaries of a uniform grid axis (n,) -> (n + 1,)."""
    h = axis[1] - axis[0]
    return np.concatenate([axis - h / 2, [axis[-1] + h / 2]])


def _reason_axes(ax: Any, grid: GridMap, scale: float, title: str, home_fk_sign: int
                 ) -> None:
    from matplotlib.colors import BoundaryNorm, ListedColormap
    from matplotlib.patches import Patch

    cmap = ListedColormap(REASON_COLORS)
    norm = BoundaryNorm(np.arange(len(Reason) + 1) - 0.5, cmap.N)
    ax.pcolormesh(_cell_edges(grid.u) * scale, _cell_edges(grid.v) * scale, grid.reason.T,
                  cmap=cmap, norm=norm, shading="flat")
    counts = grid.counts()
    handles: list[Any] = [
        Patch(color=REASON_COLORS[r], label=f"{REASON_LABELS[r]} ({counts[REASON_LABELS[r]]})")
        for r in Reason]
    beyond = grid.reachable & (grid.fk_sign != home_fk_sign)
    if np.any(beyond):
        i, j = np.nonzero(beyond)
        (dots,) = ax.plot(grid.u[i] * scale, grid.v[j] * scale, "k.", ms=2.5,
                          label=f"reachable beyond a type II singularity ({i.size})")
        handles.append(dots)
    ax.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8)
    ax.set_title(title, fontsize=10)
    ax.set_aspect("equal")


def _box_and_circle(ax: Any, result: WorkspaceResult, radius: float | None) -> None:
    from matplotlib.patches import Circle, Rectangle

    b = math.degrees(result.settings.operating_box)
    ax.add_patch(Rectangle((-b, -b), 2 * b, 2 * b, fill=False, lw=1.8, ec="black",
                           label="operating box"))
    if radius is not None:
        ax.add_patch(Circle((0, 0), math.degrees(radius), fill=False, lw=1.2, ls="--",
                            ec="black"))
    ax.plot([0], [0], "k+", ms=8)


def write_plots(result: WorkspaceResult, folder: str | Path) -> list[Path]:
    """Write the study's figures as PNG files into ``folder`` (created if needed).

    Figures: the (alpha, beta) reachability map coloured by reason with the operating box
    and the largest full-circle tilt; the condition-number map; the largest-|servo-angle|
    map; the (x, y) reachability map; the per-limit boundaries along the tilt rays.

    Returns:
        The paths written, in that order.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import ListedColormap, LogNorm
    from matplotlib.patches import Circle

    out = Path(folder)
    out.mkdir(parents=True, exist_ok=True)
    deg = math.degrees(1.0)
    tilt = result.tilt
    full_tilt = result.tilt_rays.worst()[0]
    summary = result.summary()
    paths: list[Path] = []
    name = result.platform

    def save(fig: Any, filename: str) -> None:
        path = out / filename
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)

    def tilt_labels(ax: Any) -> None:
        ax.set_xlabel("alpha (roll about x) [deg]")
        ax.set_ylabel("beta (pitch about y) [deg]")

    # 1. Reachability by reason.
    fig, ax = plt.subplots(figsize=(10.0, 6.4))
    _reason_axes(ax, tilt, deg, f"{name}: reachable tilts at z = "
                 f"{result.home_pose[2] * 1e3:.1f} mm (x = y = yaw = 0)", result.home_fk_sign)
    _box_and_circle(ax, result, full_tilt)
    tilt_labels(ax)
    box_ok = "reachable" if summary["operating_box_reachable"] else "NOT reachable"
    ax.text(0.01, 0.01, f"box |alpha|,|beta| <= {math.degrees(result.settings.operating_box):.1f}"
            f" deg: {box_ok}\ndashed: full-circle tilt {math.degrees(full_tilt):.1f} deg "
            f"({summary['max_full_circle_tilt_binding']})", transform=ax.transAxes,
            fontsize=8, va="bottom", bbox={"fc": "white", "alpha": 0.85, "lw": 0})
    fig.tight_layout()
    save(fig, "workspace_tilt_reasons.png")

    # 2. Condition number.
    fig, ax = plt.subplots(figsize=(7.2, 6.0))
    cond = np.where(tilt.reachable, tilt.condition, np.nan)
    finite = cond[np.isfinite(cond)]
    grey = ListedColormap(["#e3e3e3"])
    ax.pcolormesh(_cell_edges(tilt.u) * deg, _cell_edges(tilt.v) * deg,
                  np.where(tilt.reachable, np.nan, 0.0).T, cmap=grey, shading="flat")
    if finite.size:
        mesh = ax.pcolormesh(_cell_edges(tilt.u) * deg, _cell_edges(tilt.v) * deg, cond.T,
                             norm=LogNorm(vmin=max(finite.min(), 1.0),
                                          vmax=max(finite.max(), finite.min() * 1.01)),
                             cmap="viridis", shading="flat")
        fig.colorbar(mesh, ax=ax, label="condition number (translations / r_p)")
    _box_and_circle(ax, result, None)
    well = result.tilt_rays.well_conditioned_worst()[0]
    ax.add_patch(Circle((0, 0), math.degrees(well), fill=False, lw=1.6, ls="--",
                        ec="orange"))
    side = np.where(tilt.fk_sign != 0, (tilt.fk_sign == result.home_fk_sign) * 1.0, np.nan)
    if np.any(side == 0) and np.any(side == 1):
        ax.contour(tilt.u * deg, tilt.v * deg, side.T, levels=[0.5], colors="red",
                   linewidths=1.0)
    tilt_labels(ax)
    worst = summary["operating_box_worst_condition_number"]
    ax.set_title(f"{name}: platform-Jacobian condition number (reachable poses)\nhome "
                 f"{result.home_condition:.1f}, worst in box "
                 f"{worst if worst is None else round(worst, 1)}; red line: type II "
                 f"singularity,\norange: well-conditioned full circle (cond <= "
                 f"{result.settings.condition_limit:g}) {math.degrees(well):.1f} deg",
                 fontsize=9)
    ax.set_aspect("equal")
    fig.tight_layout()
    save(fig, "workspace_tilt_condition.png")

    # 3. Largest |servo angle|.
    fig, ax = plt.subplots(figsize=(7.2, 6.0))
    servo = np.where(tilt.reachable, tilt.servo_max, np.nan) * deg
    ax.pcolormesh(_cell_edges(tilt.u) * deg, _cell_edges(tilt.v) * deg,
                  np.where(tilt.reachable, np.nan, 0.0).T, cmap=grey, shading="flat")
    limit = max(abs(result.servo_limits[0]), abs(result.servo_limits[1])) * deg
    mesh = ax.pcolormesh(_cell_edges(tilt.u) * deg, _cell_edges(tilt.v) * deg, servo.T,
                         vmin=0.0, vmax=limit, cmap="magma_r", shading="flat")
    fig.colorbar(mesh, ax=ax, label="largest |servo angle| [deg]")
    closed = np.where((tilt.flags & Flag.LOOP) == 0, tilt.servo_max * deg, np.nan)
    if np.sum(np.isfinite(closed)) > 3:
        cs = ax.contour(tilt.u * deg, tilt.v * deg, closed.T, levels=[10, 20, 30, 40, 50, 60],
                        colors="k", linewidths=0.6)
        ax.clabel(cs, fontsize=7, fmt="%d")
    _box_and_circle(ax, result, full_tilt)
    tilt_labels(ax)
    ms = summary["operating_box_max_abs_servo_angle_deg"]
    ax.set_title(f"{name}: largest |servo angle| (reachable poses; contours: all closed "
                 f"poses)\nlimits [{result.servo_limits[0] * deg:.0f}, "
                 f"{result.servo_limits[1] * deg:.0f}] deg, max in box "
                 f"{'-' if ms is None else f'{ms:.1f}'} deg", fontsize=10)
    ax.set_aspect("equal")
    fig.tight_layout()
    save(fig, "workspace_tilt_servo.png")

    # 4. Translations.
    fig, ax = plt.subplots(figsize=(10.0, 6.4))
    tr = result.translation
    _reason_axes(ax, tr, 1e3, f"{name}: reachable translations at z = "
                 f"{result.home_pose[2] * 1e3:.1f} mm, zero tilt", result.home_fk_sign)
    r_tr = result.translation_rays.worst()[0]
    ax.add_patch(Circle((0, 0), r_tr * 1e3, fill=False, ls="--", ec="black"))
    ax.plot([0], [0], "k+", ms=8)
    z0, z1 = summary["z_range_m"]
    ax.text(0.01, 0.01, f"dashed: full-circle translation {r_tr * 1e3:.1f} mm "
            f"({summary['max_full_circle_translation_binding']})\nz range at x = y = 0: "
            f"{z0 * 1e3:.1f} .. {z1 * 1e3:.1f} mm (home {result.home_pose[2] * 1e3:.1f})",
            transform=ax.transAxes, fontsize=8, va="bottom",
            bbox={"fc": "white", "alpha": 0.85, "lw": 0})
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    fig.tight_layout()
    save(fig, "workspace_xy_reasons.png")

    # 5. Per-limit boundaries along the tilt rays.
    fig = plt.figure(figsize=(8.6, 6.0))
    ax = fig.add_axes((0.05, 0.08, 0.58, 0.78), projection="polar")
    rays = result.tilt_rays
    closed_dirs = np.append(rays.directions, rays.directions[0])
    for c, crit in enumerate(CRITERIA):
        r = rays.first_failure[:, c]
        if not np.any(np.isfinite(r)):
            continue
        ax.plot(closed_dirs, np.append(r, r[0]) * deg, lw=1.3, color=REASON_COLORS[c + 1]
                if crit != "loop" else "#555555", label=REASON_LABELS[c + 1])
    ax.plot(closed_dirs, np.append(rays.limit, rays.limit[0]) * deg, "k--", lw=1.0,
            label="reachable up to")
    ax.plot(closed_dirs, np.append(rays.well_conditioned, rays.well_conditioned[0]) * deg,
            "r:", lw=1.4, label=f"and cond <= {result.settings.condition_limit:g}, "
            "no singularity")
    b = result.settings.operating_box
    box_t = np.linspace(0, 2 * np.pi, 361)
    box_r = b / np.maximum(np.abs(np.cos(box_t)), np.abs(np.sin(box_t)))
    ax.plot(box_t, box_r * deg, color="black", lw=1.8, label="operating box")
    fig.suptitle(f"{name}: tilt [deg] at which each limit alone ends a ray from home\n"
                 "(ray direction = atan2(beta, alpha))", fontsize=10)
    ax.legend(loc="center left", bbox_to_anchor=(1.08, 0.5), fontsize=8)
    save(fig, "workspace_tilt_rays.png")
    return paths
