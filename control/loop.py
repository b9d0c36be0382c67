"""The control loop: reference -> observer -> controller -> plate angles -> IK -> plant.

One loop for the simulated platform and the hardware (DESIGN.md). Each tick: the plant's
measurement arrives, the observer updates its estimate with the input applied since the
last tick, the controller computes plate angles from the estimate and the reference
preview, the corrected analytic IK (eq. 6, validated against Pinocchio to 1e-12 rad) turns
them into servo angles, and the plant applies them. A pose the IK cannot reach is never
sent: the loop keeps the last servo command and logs it.

Every tick is recorded in a :class:`TickLog` (preallocated arrays, no I/O in the tick),
saved as NPZ; ``stewart plot LOG`` turns it into figures.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart_model import geometry as geo
from stewart_model.analytic_ik import analytic_ik
from stewart_model.exceptions import InputError
from stewart_model.params import PlatformParams

from .interfaces import Controller, Estimate, Observer, Plant
from .references import Reference

#: The per-tick channels of a log, with their widths.
CHANNELS = {
    "t": 1, "measurement": 2, "valid": 1, "estimate": 4, "disturbance": 2, "outlier": 1,
    "reference": 2, "plate_angles": 2, "plate_rates": 2, "servo_angles": 6, "ik_ok": 1,
    "controller_ok": 1, "iterations": 1, "observer_time": 1, "controller_time": 1,
    "ik_time": 1, "tick_time": 1,
}


class TickLog:
    """Preallocated per-tick arrays (see :data:`CHANNELS`); statuses kept as text."""

    def __init__(self, ticks: int) -> None:
        self.n = 0
        self.data = {k: np.full((ticks, w), np.nan) for k, w in CHANNELS.items()}
        self.statuses: list[tuple[int, str]] = []

    def record(self, **values: object) -> None:
        k = self.n
        for key, value in values.items():
            self.data[key][k] = value
        self.n += 1

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded ticks, (n, width) per channel (width-1 channels flattened)."""
        return {k: (v[: self.n, 0] if v.shape[1] == 1 else v[: self.n])
                for k, v in self.data.items()}

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        """Write an NPZ log (channels, statuses, metadata as JSON text)."""
        import json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **self.arrays(),
                 statuses=np.array([f"{k}:{s}" for k, s in self.statuses]),
                 meta=np.array(json.dumps(meta or {})))
        return path


def load_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a log written by :meth:`TickLog.save`."""
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read log {path}: {exc}") from None


@dataclass(frozen=True)
class LoopSettings:
    """Settings of :class:`ControlLoop`.

    Attributes:
        horizon: reference preview length N (the preview has N + 1 samples).
        control_dt: tick period [s].
    """

    horizon: int = 20
    control_dt: float = 0.005


class ControlLoop:
    """Runs a plant with an observer and a controller for a number of ticks."""

    def __init__(self, params: PlatformParams, plant: Plant, observer: Observer,
                 controller: Controller, reference: Reference,
                 settings: LoopSettings | None = None) -> None:
        self.params = params
        self.plant = plant
        self.observer = observer
        self.controller = controller
        self.reference = reference
        self.settings = settings or LoopSettings()
        self.home = geo.home_pose(params)

    def servo_angles(self, plate_angles: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Servo angles for plate angles ``[beta, alpha]`` at the home height, or None."""
        pose = self.home.copy()
        pose[3], pose[4] = plate_angles[1], plate_angles[0]
        result = analytic_ik(self.params, pose)
        if not result.found[0]:
            return None, result.reasons(self.params)[0]
        return result.servo_angles[0], ""

    def run(self, duration: float, ball: tuple[float, float] = (0.0, 0.0)) -> TickLog:
        """Run for ``duration`` seconds; returns the log."""
        s = self.settings
        ticks = round(duration / s.control_dt)
        if not 1 <= ticks <= 10_000_000:
            raise InputError(f"duration = {duration!r} s: allowed one tick to 10^7 ticks")
        log = TickLog(ticks)
        measurement = self.plant.reset(ball)
        estimate: Estimate = self.observer.reset(measurement)
        self.controller.reset()
        angles = np.zeros(2)
        rates = np.zeros(2)
        servo, _ = self.servo_angles(angles)
        for k in range(ticks):
            t0 = time.perf_counter()
            t = k * s.control_dt
            if k > 0:
                estimate = self.observer.update(measurement, angles, rates)
            t1 = time.perf_counter()
            preview = self.reference.preview(t, s.horizon, s.control_dt)
            out = self.controller.compute(estimate, preview, angles)
            t2 = time.perf_counter()
            candidate, why = self.servo_angles(out.plate_angles)
            t3 = time.perf_counter()
            if candidate is not None:
                servo = candidate
                angles, rates = out.plate_angles, out.plate_rates
            else:
                log.statuses.append((k, f"ik: {why}; last command kept"))
            if out.status != "ok":
                log.statuses.append((k, out.status))
            log.record(t=t, measurement=measurement.ball, valid=measurement.valid,
                       estimate=estimate.x, disturbance=estimate.d, outlier=estimate.outlier,
                       reference=preview[0], plate_angles=angles, plate_rates=rates,
                       servo_angles=servo, ik_ok=candidate is not None,
                       controller_ok=out.status == "ok", iterations=out.iterations,
                       observer_time=t1 - t0, controller_time=t2 - t1, ik_time=t3 - t2,
                       tick_time=t3 - t0)
            measurement = self.plant.apply(servo)
        return log
