"""The NMPC beside the linear MPC: closed loops on both plants, three experiments.

The nonlinear MPC (:mod:`stewart.control.controllers.nmpc`; ``nmpc``: the plate's motion
within a tick as the reduced plant's, ``nmpc-cr``: at a constant rate, eq. 21's
assumption) and the linear MPC on eq. 21 (:class:`stewart.control.controllers.mpc.MPC`),
the same weights, bounds and backend, each
with the noise-free Kalman filter, on the reduced-model plant (which the NMPC predicts
exactly) and on the full model (servos, lag, compliance):

* ``stabilise``: the ball at rest at ``(0.05, 0)``, the centre as the set-point, 3 s;
* ``square``: the square of Fig. 11 with preview, 1.5 laps, errors after the first 3 s;
* ``square_stiff``: the same square with stiff weights (per axis 500 on the position, 5
  on the velocity), where the feedback is fast enough for the model to matter;
* ``corner``: the ball at rest at ``(0.08, -0.10)`` (the film's corner), stiff weights
  (per axis 500 on the position, 5 on the velocity) so that the plan reaches the angle and
  rate bounds: large angles and fast plate rates with the ball far out, where the
  centripetal and transport terms that eq. 21 drops are largest; 3 s.

:func:`run_comparison` gives the figures, :func:`format_table` the table and
:func:`plot_comparison` the figure; ``scripts/nmpc_compare.py`` runs all three.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from tqdm import tqdm

from stewart.control.controllers.mpc import MPC
from stewart.control.controllers.mpc_settings import MPCSettings, q_per_axis
from stewart.control.controllers.nmpc import NMPC, NMPCSettings
from stewart.control.loop import ControlLoop
from stewart.control.metrics import step_metrics
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Setpoint, Square
from stewart.model import build_model
from stewart.params import PlatformParams
from stewart.validation.sil.plants import FullModelPlant, ReducedModelPlant

#: The experiments: (start [m], duration [s], square reference?, MPC settings).
STIFF = MPCSettings(q=q_per_axis((500.0, 5.0, 0.0, 500.0, 5.0, 0.0)))
EXPERIMENTS = {
    "stabilise": ((0.05, 0.0), 3.0, False, MPCSettings()),
    "square": ((0.05, -0.05), 6.0, True, MPCSettings()),
    "square_stiff": ((0.05, -0.05), 6.0, True, STIFF),
    "corner": ((0.08, -0.10), 3.0, False, STIFF),
}
PLANTS = ("reduced", "full")
CONTROLLERS = ("mpc", "nmpc", "nmpc-cr")
_POSITION_BOUND = np.array([STIFF.state_bound[0], STIFF.state_bound[2]])
#: The square's errors count from here [s] (the start's transient excluded).
SQUARE_FROM = 3.0


def _controller(name: str, settings: MPCSettings, params: PlatformParams) -> MPC | NMPC:
    if name == "mpc":
        return MPC(settings)
    motion = "constant_rate" if name == "nmpc-cr" else "quintic"
    return NMPC(NMPCSettings(settings, plate_motion=motion), params)


class _PhaseTimes:
    """The NMPC's two phases per tick (``NMPC.last_timing``), recorded around ``compute``."""

    def __init__(self, controller: NMPC) -> None:
        self.controller, self.feedback, self.preparation = controller, [], []
        self._compute = controller.compute
        controller.compute = self                      # (the loop calls this instead)

    def __call__(self, *args: object) -> object:
        out = self._compute(*args)
        timing = self.controller.last_timing
        self.feedback.append(timing["feedback"])
        self.preparation.append(timing["preparation"])
        return out

    def figures(self) -> dict:
        """Median and p99 of each phase [us]."""
        out = {}
        for name in ("feedback", "preparation"):
            us = 1e6 * np.array(getattr(self, name))
            out[f"{name}_median_us"] = float(np.median(us))
            out[f"{name}_p99_us"] = float(np.percentile(us, 99))
        return out


def _metrics(log: dict, start: tuple[float, float], square: bool) -> dict:
    """The run's figures (module docstring) from its log's arrays."""
    t, pos, ref = log["t"], log["measurement"], log["reference"]
    ct = log["controller_time"] * 1e6
    out = {"controller_median_us": float(np.median(ct)),
           "controller_p99_us": float(np.percentile(ct, 99)),
           "max_angle_rad": float(np.abs(log["plate_angles"]).max()),
           "fallbacks": int(np.sum(log["controller_ok"] < 0.5)),
           "max_radius_m": float(np.hypot(pos[:, 0], pos[:, 1]).max()),
           "beyond_bounds_mm": 1e3 * float(np.max(np.abs(pos) - _POSITION_BOUND, initial=0.0))}
    err = np.hypot(*(pos - ref).T)
    if square:
        keep = t >= SQUARE_FROM
        out["max_error_mm"] = 1e3 * float(err[keep].max())
        out["mean_error_mm"] = 1e3 * float(err[keep].mean())
        return out
    direction = np.asarray(start) / np.hypot(*start)
    along = pos @ direction                      # (towards the start: the step's axis)
    m = step_metrics(t, along, 0.0, start=float(np.hypot(*start)))
    out.update(settling_s=m.settling_time, overshoot_pct=m.overshoot,
               rise_s=m.rise_time, rms_mm=1e3 * float(np.sqrt(np.mean(err**2))))
    return out


def run_comparison(params: PlatformParams, experiments: list[str] | None = None,
                   plants: tuple[str, ...] = PLANTS, progress: bool = True) -> dict:
    """Every experiment on every plant with both controllers; figures and logs.

    Returns ``{"runs": {(experiment, plant, controller): metrics}, "logs": {...}}``.
    """
    stewart = build_model(params)
    names = list(EXPERIMENTS) if experiments is None else experiments
    jobs = [(e, p, c) for e in names for p in plants for c in CONTROLLERS]
    runs, logs = {}, {}
    for key in tqdm(jobs, desc="nmpc comparison", disable=not progress):
        experiment, plant_name, ctrl = key
        start, duration, square, settings = EXPERIMENTS[experiment]
        plant = (ReducedModelPlant(stewart) if plant_name == "reduced"
                 else FullModelPlant(stewart))
        reference = Square(side=0.1, side_time=1.0) if square else Setpoint((0.0, 0.0))
        controller = _controller(ctrl, settings, params)
        phases = _PhaseTimes(controller) if isinstance(controller, NMPC) else None
        loop = ControlLoop(params, plant, KalmanFilter(), controller, reference)
        log = loop.run(duration, ball=start).arrays()
        runs[key] = _metrics(log, start, square)
        if phases is not None:
            runs[key].update(phases.figures())
        logs[key] = log
    return {"runs": runs, "logs": logs}


def format_table(figures: dict) -> str:
    """One row per run: the experiment's figures and the controller's tick.

    ``beyond``: how far the ball went past the position bounds (0.09, 0.11 m) [mm].
    """
    lines = [f"{'experiment':12s} {'plant':8s} {'ctrl':7s} {'figures':62s} "
             f"{'beyond':>6s} {'max angle':>9s} {'ctrl med/p99 us':>16s} fallbacks"]
    for (experiment, plant, ctrl), m in figures["runs"].items():
        if "max_error_mm" in m:
            what = f"square error max {m['max_error_mm']:.2f} mm, mean {m['mean_error_mm']:.2f} mm"
        else:
            what = (f"settle {m['settling_s']:.3f} s, overshoot {m['overshoot_pct']:.1f} %, "
                    f"rms {m['rms_mm']:.1f} mm")
        lines.append(f"{experiment:12s} {plant:8s} {ctrl:7s} {what:62s} "
                     f"{m['beyond_bounds_mm']:6.1f} {m['max_angle_rad']:9.3f} "
                     f"{m['controller_median_us']:7.0f} / "
                     f"{m['controller_p99_us']:6.0f} {m['fallbacks']:9d}")
    phases = [m for m in figures["runs"].values() if "feedback_median_us" in m]
    if phases:
        lines.append("NMPC phases over its runs (median of the runs' medians / of their p99s): "
                     + ", ".join(f"{name} {np.median([m[f'{name}_median_us'] for m in phases]):.0f}"
                                 f" / {np.median([m[f'{name}_p99_us'] for m in phases]):.0f} us"
                                 for name in ("feedback", "preparation")))
    return "\n".join(lines)


def plot_comparison(figures: dict, path: str | Path) -> Path:
    """Per experiment (columns) and plant (rows): the ball's response, MPC beside NMPC."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    experiments = list(dict.fromkeys(k[0] for k in figures["logs"]))
    plants = list(dict.fromkeys(k[1] for k in figures["logs"]))
    fig, axes = plt.subplots(len(plants), len(experiments), squeeze=False,
                             figsize=(4.2 * len(experiments), 3.2 * len(plants)),
                             constrained_layout=True)
    for (experiment, plant, ctrl), log in figures["logs"].items():
        ax = axes[plants.index(plant), experiments.index(experiment)]
        pos, ref = log["measurement"], log["reference"]
        if experiment.startswith("square"):
            ax.plot(1e3 * log["t"], 1e3 * np.hypot(*(pos - ref).T), label=ctrl, lw=1)
            ax.set_ylabel("tracking error [mm]")
        else:
            ax.plot(1e3 * log["t"], 1e3 * np.hypot(pos[:, 0], pos[:, 1]), label=ctrl, lw=1)
            ax.set_ylabel("distance from the centre [mm]")
        ax.set_title(f"{experiment}, {plant} plant", fontsize=10)
        ax.set_xlabel("t [ms]")
        ax.legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
