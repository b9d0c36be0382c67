"""The thesis's hardware experiments (section VI) as ``stewart hil --experiment NAME``.

Each :class:`Experiment` sets the controller, the observer, the reference and the duration
of a run (the usual flags and the settings file change them), and measures the run's log
with :mod:`stewart.control.log_metrics` (the step-response functions ``stewart study
thesis`` uses, on the observer's ball estimate: a platform has no true state). The figures
are printed as a table beside the thesis's (:func:`format_metrics`) and written as JSON
beside the log (:func:`write_metrics`), so that a run on the emulator, on the firmware in
the loop and on a real platform can be put beside the thesis's numbers.

* ``stabilise``: the ball, released off-centre, to the centre (Table I's HIL columns).
* ``square``: the square of Fig. 18 (side and time per side from the settings file).
* ``offset-free``: the offset-free MPC on a Kalman filter with VI-C1's time-varying
  disturbance weight (:data:`stewart.control.observers.kalman_platform.VI_C1_SCHEDULE`,
  from the start of the run), to the centre (Fig. 17).
* ``obstacle``: the obstacle MPC with setpoints hopping across the keep-out circle
  (:data:`stewart.control.setpoint_hops.FIG19_HOPS`, Fig. 19).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.log_metrics import (
    obstacle_row,
    offset_free_row,
    square_row,
    stabilisation_row,
)
from stewart.control.observers.kalman_platform import VI_C1_SCHEDULE, ScheduledKalmanFilter
from stewart.control.references import Reference
from stewart.control.setpoint_hops import SetpointHops
from stewart.control.settings_file import DEFAULT_SETTINGS, ControlSettings, settings_from_dict
from stewart.control.ticklog import load_log
from stewart.exceptions import InputError
from stewart.hil.runner import RunResult, RunSettings, run_hil
from stewart.hil.servo_map import ServoMap
from stewart.params import PlatformParams


class RunClock(Observer):
    """An observer that sees time from the run's first measurement.

    A plant's time stamps need not start with the loop (the serial-link plant counts from
    the first reading of its start-up checks); a schedule in run time (VI-C1's 1.5 s and
    3 s) needs them from the loop's first measurement.
    """

    def __init__(self, inner: Observer) -> None:
        self.inner = inner
        self.t0 = 0.0

    def reset(self, measurement: Measurement) -> Estimate:
        self.t0 = measurement.t
        return self.inner.reset(replace(measurement, t=0.0))

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray) -> Estimate:
        return self.inner.update(replace(measurement, t=measurement.t - self.t0),
                                 plate_angles, plate_rates)


@dataclass(frozen=True)
class Experiment:
    """One hardware experiment of the thesis.

    Attributes:
        name: the ``--experiment`` name.
        title: the table's title.
        controller, observer: names of :mod:`stewart.control.factory`.
        reference: a name of :data:`stewart.control.factory.REFERENCES`, or None for the
            experiment's own (:meth:`build_reference`).
        duration: run length [s].
        thesis: the thesis's hardware figures, per controller (column name -> value).
        note: what the figures are and how the thesis's were taken.
    """

    name: str
    title: str
    controller: str
    observer: str
    reference: str | None
    duration: float
    thesis: dict
    note: str

    def build_observer(self, settings: ControlSettings) -> Observer | None:
        """The experiment's own observer (None: the named one)."""
        if self.name == "offset-free":
            return RunClock(ScheduledKalmanFilter(settings.kalman, VI_C1_SCHEDULE))
        return None

    def build_reference(self) -> Reference | None:
        """The experiment's own reference (None: the named one)."""
        return SetpointHops() if self.name == "obstacle" else None

    def measure(self, log: dict, settings: ControlSettings) -> dict:
        """The experiment's figures of a run's loop log (one row)."""
        if self.name == "stabilise":
            return stabilisation_row(log)
        if self.name == "square":
            return square_row(log, 4 * settings.reference.side_time)
        if self.name == "offset-free":
            return offset_free_row(log)
        return obstacle_row(log, settings.obstacle.centre, settings.obstacle.radius)


EXPERIMENTS: dict[str, Experiment] = {e.name: e for e in (
    Experiment(
        "stabilise", "Stabilisation: the ball released off-centre to the centre (VI, Table I)",
        "mpc", "kf", "center", 5.0,
        {"pid": {"RT x s": 0.45, "ST x s": 2.2}, "mpc": {"RT x s": 0.38, "ST x s": 1.8}},
        "Per axis, from where the ball was released to the centre: overshoot (% of the "
        "release distance), 10-90 % rise time, 2 % settling time, MSE (Table I's NMSE is "
        "this MSE divided by the worst of the compared runs). The thesis gives RT and ST "
        "of its HIL runs only (PO and NMSE: '-')."),
    Experiment(
        "square", "Square tracking (VI-C2, Fig. 18)", "mpc", "kf", "square", 12.0,
        {"pid": {"mean |e| mm": 13.8}, "mpc": {"mean |e| mm": 9.9},
         "offset-free-mpc": {"mean |e| mm": 10.5}},
        "Distance of the estimated ball from the reference after the first lap. The thesis "
        "gives the mean absolute tracking error of each controller."),
    Experiment(
        "offset-free", "Offset-free stabilisation, VI-C1's disturbance weights (Fig. 17)",
        "offset-free-mpc", "kf", "center", 8.0,
        {"offset-free-mpc": {"d settled s": 2.0, "|e| < 2 mm from s": 2.5,
                             "mean |e| mm": 1.5},
         "pid": {"|e| < 2 mm from s": 5.0, "mean |e| mm": 0.7}},
        "The Kalman filter's disturbance weight is a tenth from 1.5 s and a hundredth "
        "from 3 s of the run (VI_C1_SCHEDULE; the thesis gives the times, not the "
        "factors). 'd settled': the offset estimate (0.2 s average) stays within 10 % of "
        "its final value (mean of the last 1 s), at least 2 mrad. The thesis's times are "
        "read off Fig. 17 (estimate ~2 s, settling 2.5 s; PID ~5 s); it gives the mean "
        "absolute errors."),
    Experiment(
        "obstacle", "Setpoints hopping across the keep-out circle (VI-C3, Fig. 19)",
        "obstacle-mpc", "kf", None, 18.0, {},
        "Six setpoints held 3 s each, all but the return on the far side of the circle "
        "(radius and centre from [obstacle]). The thesis gives no numbers: in Fig. 19 the "
        "ball cuts into the circle on the hops across it."),
)}


def experiment(name: str) -> Experiment:
    """The experiment called ``name`` (see :data:`EXPERIMENTS`)."""
    if name not in EXPERIMENTS:
        raise InputError(f"experiment {name!r}: allowed {list(EXPERIMENTS)}")
    return EXPERIMENTS[name]


def _cell(value: object) -> str:
    if isinstance(value, float):
        return "n/a" if not math.isfinite(value) else f"{value:.3g}"
    if isinstance(value, list):
        return ", ".join(_cell(float(v)) for v in value)
    return str(value)


def format_metrics(exp: Experiment, row: dict, label: str) -> str:
    """The run's row beside the thesis's, as ``stewart study thesis`` prints its tables."""
    keys = [k for k in row if k != "note"]
    lines = [exp.title, "  " + " | ".join(["run", "controller", *keys, "note"])]
    lines.append("  " + " | ".join(["this run", label, *[_cell(row[k]) for k in keys],
                                    row.get("note", "")]))
    for controller, figures in exp.thesis.items():
        lines.append("  " + " | ".join(["thesis (HIL)", controller,
                                        *[_cell(figures.get(k, "")) for k in keys],
                                        "printed"]))
    lines.append(f"  ({exp.note})")
    return "\n".join(lines) + "\n"


def jsonable(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: jsonable(v) for k, v in value.items()}
    if isinstance(value, list):
        return [jsonable(v) for v in value]
    return value


def metrics_path(log: Path) -> Path:
    """Where the figures of the run logged at ``log`` go: ``<log>.metrics.json``."""
    return log.with_suffix(".metrics.json")


def write_metrics(path: Path, exp: Experiment, row: dict, run: dict) -> Path:
    """Write the figures (NaN as null), the thesis's and the run's settings as JSON."""
    body = {"experiment": exp.name, "title": exp.title, "run": run, "metrics": row,
            "thesis_hil": exp.thesis, "note": exp.note}
    path.write_text(json.dumps(jsonable(body), indent=2) + "\n")
    return path


@dataclass
class ExperimentResult:
    """The outcome of :func:`run_experiment`.

    Attributes:
        run: the run (:class:`stewart.hil.runner.RunResult`).
        metrics: the experiment's figures (:meth:`Experiment.measure`).
        table: :func:`format_metrics`'s text.
        metrics_path: the JSON file written (None without a log).
    """

    run: RunResult
    metrics: dict
    table: str
    metrics_path: Path | None


def run_experiment(params: PlatformParams, s: RunSettings, exp: Experiment,
                   servo_map: ServoMap | None = None, own_observer: bool = True,
                   own_reference: bool = True, **run_kw: object) -> ExperimentResult:
    """Run ``s`` (the experiment's names and duration already in it) and measure it.

    ``own_observer`` / ``own_reference``: use the experiment's own observer and reference
    where it has one (False: the user named another). The figures are computed on the
    saved log when there is one (what ``stewart replay LOG --metrics`` reads), on the
    run's arrays otherwise. ``run_kw`` go to :func:`stewart.hil.runner.run_hil`.
    """
    observer = exp.build_observer(s.control) if own_observer else None
    reference = exp.build_reference() if own_reference else None
    result = run_hil(params, replace(s, experiment=exp.name), servo_map, observer=observer,
                     reference=reference, **run_kw)  # type: ignore[arg-type]
    log = load_log(result.log_paths[0]) if result.log_paths else result.loop
    try:
        row = exp.measure(log, s.control)
    except InputError as exc:  # a run cut short (a lost link): the run's result stands
        row = {"note": f"not measured: {exc}"}
    label = f"{s.controller} ({s.observer}{', VI-C1 weights' if observer else ''})"
    path = None
    if result.log_paths:
        run = {"controller": s.controller, "observer": s.observer,
               "reference": s.reference if reference is None else type(reference).__name__,
               "duration": s.duration, "reason": result.reason,
               "log": str(result.log_paths[0])}
        path = write_metrics(metrics_path(result.log_paths[0]), exp, row, run)
    return ExperimentResult(result, row, format_metrics(exp, row, label), path)


def measure_log(log: dict, name: str | None = None,
                settings: ControlSettings | None = None) -> tuple[Experiment, dict, str]:
    """The figures of a saved log (``stewart replay LOG --metrics``).

    ``name``: the experiment (None: the one the log's metadata records). ``settings``:
    the control settings (None: the ones the log recorded, the defaults if it has none).

    Returns:
        ``(experiment, figures, table text)``.
    """
    meta = json.loads(str(log["meta"])) if "meta" in log else {}
    name = name or meta.get("experiment")
    if not name:
        raise InputError("the log records no experiment: name one (--metrics "
                         f"{'|'.join(EXPERIMENTS)})")
    exp = experiment(name)
    if settings is None:
        settings = (settings_from_dict(meta["settings"], "the log's settings")
                    if meta.get("settings") else DEFAULT_SETTINGS)
    row = exp.measure(log, settings)
    label = f"{meta.get('controller', '?')} ({meta.get('observer', '?')})"
    return exp, row, format_metrics(exp, row, label)
