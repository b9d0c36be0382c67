"""``stewart bench control``: the real-time budget of the control tick, part by part.

Closed loops on the fast reduced-model plant (the plant is not timed) tracking the square
of Fig. 11 with the thesis's measurement noise, for at least 10,000 ticks each:

* ``kf_mpc``: Kalman filter + MPC;
* ``mhe_offset_free_mpc``: MHE + offset-free MPC (the thesis's heaviest combination);
* ``kf_obstacle_mpc``: Kalman filter + the obstacle-avoiding MPC, setpoints across the
  keep-out circle;
* ``kf_mpc_osqp``, ``kf_mpc_daqp``: the first case with OSQP or DAQP solving the same
  QPs (if installed).

Per case and part (observer, controller, IK, whole tick): median, p99 and max in
microseconds, and a histogram like the thesis's Fig. 14. Timings on a shared machine are
noisy; nothing asserts them.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from control.kalman import KalmanFilter
from control.loop import ControlLoop
from control.mhe import MovingHorizonEstimator
from control.mpc import MPC, MPCSettings, OffsetFreeMPC
from control.obstacle import ObstacleMPC, ObstacleSettings
from control.references import Reference, Setpoint, Square
from stewart_model.bench import machine_info, machine_line, timing_stats
from stewart_model.model import build_model
from stewart_model.params import PlatformParams

from .sil import THESIS_MEASUREMENT_NOISE, ReducedModelPlant, SensorSettings

PARTS = ("observer_time", "controller_time", "ik_time", "tick_time")


class _Hopping(Reference):
    """Setpoints that alternate across the obstacle every 2 s."""

    def __init__(self) -> None:
        self._a = Setpoint((0.07, 0.01))
        self._b = Setpoint((-0.07, -0.01))

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        first = (np.floor(t / 2.0) % 2 == 0)[:, None]
        return np.where(first, self._a.position(t), self._b.position(t))


def _cases() -> dict:
    square = Square(side=0.1, side_time=1.0)
    cases = {
        "kf_mpc": (KalmanFilter, lambda: MPC(), square),
        "mhe_offset_free_mpc": (MovingHorizonEstimator, lambda: OffsetFreeMPC(), square),
        "kf_obstacle_mpc": (KalmanFilter, lambda: ObstacleMPC(
            obstacle=ObstacleSettings(centre=(0.0, 0.0), radius=0.05)), _Hopping()),
    }
    from control.qp import HAVE_DAQP, HAVE_OSQP

    if HAVE_OSQP:
        cases["kf_mpc_osqp"] = (KalmanFilter, lambda: MPC(MPCSettings(solver="osqp")),
                                square)
    if HAVE_DAQP:
        cases["kf_mpc_daqp"] = (KalmanFilter, lambda: MPC(MPCSettings(solver="daqp")),
                                square)
    return cases


def run_control_benchmark(params: PlatformParams, ticks: int = 10_000,
                          progress: bool = True) -> dict:
    """Run every case for ``ticks`` ticks; returns the figures (microseconds)."""
    stewart = build_model(params)
    figures: dict = {"ticks": ticks}
    logs = {}
    for name, (observer_cls, make_controller, reference) in tqdm(
            _cases().items(), desc="bench control", disable=not progress):
        plant = ReducedModelPlant(stewart, SensorSettings(noise=THESIS_MEASUREMENT_NOISE,
                                                          seed=0))
        loop = ControlLoop(params, plant, observer_cls(), make_controller(), reference)
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
        logs[name] = log
        entry = {}
        for part in PARTS:
            entry[part.removesuffix("_time")] = timing_stats(log[part])
        entry["controller_failures"] = int(np.sum(log["controller_ok"] < 0.5))
        entry["ik_failures"] = int(np.sum(log["ik_ok"] < 0.5))
        figures[name] = entry
    figures["machine"] = machine_info()
    figures["_logs"] = logs
    return figures


def format_table(figures: dict) -> str:
    lines = [f"{figures['ticks']} closed-loop ticks per case (reduced-model plant, not "
             "timed); microseconds"]
    lines.append(f"{'case':22s} {'part':11s} {'median':>8s} {'p99':>8s} {'max':>9s}")
    for name, entry in figures.items():
        if not isinstance(entry, dict) or "tick" not in entry:
            continue
        for part in ("observer", "controller", "ik", "tick"):
            f = entry[part]
            lines.append(f"{name:22s} {part:11s} {f['median_us']:8.0f} {f['p99_us']:8.0f} "
                         f"{f['max_us']:9.0f}")
        lines.append(f"{'':22s} controller fallbacks: {entry['controller_failures']}, "
                     f"IK refusals: {entry['ik_failures']}")
    lines.append(machine_line(figures["machine"]))
    return "\n".join(lines)


def plot_distributions(figures: dict, path: str | Path) -> Path:
    """Distributions of the controller and whole-tick times per case (cf. Fig. 14)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, log in figures["_logs"].items():
        for ax, part in zip(axes, ("controller_time", "tick_time"), strict=True):
            us = log[part] * 1e6
            ax.hist(us, bins=np.logspace(1, 4, 80), histtype="step", density=True,
                    label=name)
    for ax, title in zip(axes, ("controller (QP update + solve)", "whole tick"),
                         strict=True):
        ax.set_xscale("log")
        ax.set_xlabel("time [us]")
        ax.set_title(title)
        ax.axvline(500, color="k", ls=":", lw=1)
        ax.axvline(4000, color="r", ls=":", lw=1)
    axes[0].legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
