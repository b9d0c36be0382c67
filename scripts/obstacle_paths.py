"""The obstacle MPC's paths round the keep-out circle, braking vs detour (docs/obstacle.md).

Runs the thesis study's obstacle experiment (V-A3, Fig. 10: from (70, 20) mm to (-70, -20)
mm, a line through the centre of the 50 mm keep-out circle) on the reduced plant and the
full model for three controllers: the MPC without the circle, the obstacle MPC that only
brakes at the circle (``planner="direct"``, no offset estimate) and the settings file's
obstacle MPC (the detour round the circle, the offset estimate). Prints the study's table
(Markdown) with the tick's CPU time (observer, controller and IK in the loop's thread:
median / p99 / max; the thread's clock, which other processes on a loaded machine disturb
less than the wall clock), and draws the paths.

Run: ``python scripts/obstacle_paths.py [--out docs/obstacle_paths.png]`` (about 20 s).
"""

from __future__ import annotations

import argparse
import os

import numpy as np

from stewart.params import load_params
from stewart.validation.thesis.analysis import analyse_obstacle
from stewart.validation.thesis.report import LABELS
from stewart.validation.thesis.study import (
    OBSTACLE_GOAL,
    OBSTACLE_START,
    RunSpec,
    run_one,
)

CONTROLLERS = ("mpc-unconstrained-obstacle", "obstacle-mpc-direct", "obstacle-mpc")
NAMES = {"mpc-unconstrained-obstacle": "unconstrained"}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="docs/obstacle_paths.png")
    parser.add_argument("--duration", type=float, default=6.0)
    args = parser.parse_args()
    params = load_params()
    runs = {}
    for plant in ("reduced", "full"):
        observer = "kf" if plant == "full" else "truth"
        for c in CONTROLLERS:
            spec = RunSpec("obstacle", NAMES.get(c, c), plant, c, observer, "setpoint",
                           OBSTACLE_START, OBSTACLE_GOAL, args.duration)
            runs[plant, c] = run_one(params, spec)
    print("| plant | controller | closest to centre mm | deepest intrusion mm | "
          "within 2 mm of goal s | final error mm | tick CPU ms median / p99 / max |")
    print("|---|---|---|---|---|---|---|")
    for (plant, _), r in runs.items():
        row = analyse_obstacle([r])[0]
        ms = 1e3 * np.percentile(r.log["tick_cpu_time"], [50, 99, 100])
        print(f"| {plant} | {LABELS.get(r.spec.label, r.spec.label)} | "
              f"{row['closest to centre mm']:.1f} | {row['deepest intrusion mm']:.1f} | "
              f"{row['within 2 mm of goal s']:.2f} | {row['final error mm']:.1f} | "
              f"{ms[0]:.2f} / {ms[1]:.2f} / {ms[2]:.2f} |")
    print(f"(load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores)")
    _plot(runs, args.out)
    print(f"wrote {args.out}")


def _plot(runs: dict, out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    styles = {"mpc-unconstrained-obstacle": ("0.55", ":"), "obstacle-mpc-direct": ("C3", "-"),
              "obstacle-mpc": ("C0", "-")}
    fig, axes = plt.subplots(1, 2, figsize=(12, 5.6), constrained_layout=True)
    for ax, plant in zip(axes, ("reduced", "full"), strict=True):
        ax.add_patch(plt.Circle((0, 0), 50, color="0.85", label="keep-out circle (50 mm)"))
        ax.add_patch(plt.Circle((0, 0), 65, fill=False, ls="--", color="0.6",
                                label="detour circle (65 mm)"))
        for c in CONTROLLERS:
            r = runs[plant, c]
            p = 1e3 * r.true_state[:, [0, 2]]
            colour, ls = styles[c]
            ax.plot(p[:, 0], p[:, 1], color=colour, ls=ls, lw=1.6,
                    label=LABELS.get(r.spec.label, r.spec.label))
        ax.plot(*(1e3 * np.array(OBSTACLE_START)), "ko", label="start")
        ax.plot(*(1e3 * np.array(OBSTACLE_GOAL)), "kx", ms=10, label="set point")
        ax.set_aspect("equal")
        ax.set_xlim(-100, 100)
        ax.set_ylim(-100, 100)
        ax.set_xlabel("x_b [mm]")
        ax.set_ylabel("y_b [mm]")
        ax.set_title(f"{plant} plant")
    axes[0].legend(fontsize=8, loc="lower right")
    fig.suptitle("Fig. 10's move across the keep-out circle: braking at it vs the detour")
    fig.savefig(out, dpi=110)


if __name__ == "__main__":
    main()
