"""Static figures of the mechanism (matplotlib), for reports and the README."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.model import StewartModel


def mechanism_points(sm: StewartModel, q: np.ndarray) -> dict[str, np.ndarray]:
    """Key points of the mechanism at configuration ``q`` (nq,), in the base frame [m].

    Returns:
        ``servo`` (6, 3) servo centres, ``tip`` (6, 3) arm tips, ``rod_top`` (6, 3) rod
        ends, ``anchor`` (6, 3) plate joints, ``plate_corners`` (4, 3) the plate's top
        surface outline, ``ball`` (3,) the ball centre (resting on the plate centre).
    """
    model, data = sm.model, sm.model.createData()
    pin.forwardKinematics(model, data, q)
    pin.updateFramePlacements(model, data)
    fid = sm.frame_ids
    p = sm.params

    def pos(name: str) -> np.ndarray:
        return data.oMf[model.getFrameId(name)].translation.copy()

    surface = data.oMf[fid["plate_surface"]]
    half_x, half_y = p.plate_size[0] / 2, p.plate_size[1] / 2
    corners = np.array([surface.act(np.array([sx * half_x, sy * half_y, 0.0]))
                        for sx, sy in ((1, 1), (-1, 1), (-1, -1), (1, -1))])
    return {
        "servo": geo.base_points(p),
        "tip": np.array([data.oMi[model.getJointId(f"ujoint_{i}_a")].translation
                         for i in range(1, 7)]),
        "rod_top": np.array([pos(f"rod_{i}_tip") for i in range(1, 7)]),
        "anchor": np.array([pos(f"plate_anchor_{i}") for i in range(1, 7)]),
        "plate_corners": corners,
        "ball": surface.act(np.array([0.0, 0.0, p.ball_radius])),
    }


def draw_platform(sm: StewartModel, q: np.ndarray, path: str | Path,
                  title: str = "") -> Path:
    """Draw the mechanism at ``q`` in 3-D (matplotlib) and save a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    pts = mechanism_points(sm, q)
    fig = plt.figure(figsize=(6.5, 5.5))
    ax = fig.add_subplot(projection="3d")
    mm = 1e3
    base = geo.base_points(sm.params)
    ring = np.vstack([base, base[:1]])
    ax.plot(*(ring * mm).T, color="0.5", lw=1)
    for i in range(6):
        ax.plot(*np.vstack([pts["servo"][i], pts["tip"][i]]).T * mm, color="tab:orange", lw=3)
        ax.plot(*np.vstack([pts["tip"][i], pts["rod_top"][i]]).T * mm, color="0.4", lw=2)
        ax.text(*(pts["servo"][i] * mm - [0, 0, 8]), str(i + 1), fontsize=9, ha="center")
    corners = np.vstack([pts["plate_corners"], pts["plate_corners"][:1]])
    ax.plot(*(corners * mm).T, color="tab:green", lw=2)
    anchors = np.vstack([pts["anchor"], pts["anchor"][:1]])
    ax.plot(*(anchors * mm).T, color="tab:green", lw=1, ls=":")
    ax.scatter(*(pts["ball"] * mm), s=180, color="tab:red")
    ax.set_xlabel("x [mm]")
    ax.set_ylabel("y [mm]")
    ax.set_zlabel("z [mm]")
    span = 0.13 * mm
    ax.set_xlim(-span, span)
    ax.set_ylim(-span, span)
    ax.set_zlim(-20, 2 * span - 20)
    ax.set_box_aspect((1, 1, 1))
    ax.view_init(elev=22, azim=-60)
    ax.set_title(title or f"{sm.params.name} platform")
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path
