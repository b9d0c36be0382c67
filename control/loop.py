"""The control loop: reference -> observer -> controller -> plate angles -> IK -> plant.

One loop for the simulated platform and the hardware (DESIGN.md). Each tick: the plant's
measurement arrives, the observer updates its estimate with the input applied since the
last tick, the controller computes plate angles from the estimate and the reference
preview, the corrected analytic IK (eq. 6, validated against Pinocchio to 1e-12 rad) turns
them into servo angles, and the plant applies them. A pose the IK cannot reach is never
sent: the loop keeps the last servo command and logs it.

The parameter file's calibration acts here (:mod:`stewart.control.calibrated`): every
measurement goes through the touch film's map before the observer (and the log) sees it,
and the plate angles that level the plate on a tilted base are added to every commanded
plate angle (the controllers' zero is level in the world). Uncalibrated: no change.

Every tick is recorded in a :class:`stewart.control.ticklog.TickLog` (preallocated arrays,
no I/O in the tick), with the wall time of each part (``observer_time``,
``controller_time``, ``ik_time``, ``tick_time``) and the thread's CPU time of the whole
tick (``tick_cpu_time``: what the tick computed, without the time the thread was
preempted), saved as NPZ; ``stewart plot LOG`` turns it into figures. The log's formats
(shared memory, the chunked ``.tlog`` file) are in :mod:`stewart.control.ticklog`.

Send first, then prepare: a controller with a ``prepare()`` method (the NMPC's next
linearisation, :class:`stewart.control.interfaces.Controller`) has it called once a tick
after the command has gone out and before the loop waits for the next measurement: on a
plant with a ``send`` / ``receive`` pair (the serial link, the bench's paced plant)
between the two, on any other plant just before ``apply``. Its wall and CPU time are the
log's ``prepare_time`` and ``prepare_cpu_time`` (0 for a controller without it): the
tick (measurement to command, ``tick_time``) does not carry it, the period's CPU is
``tick_cpu_time + prepare_cpu_time``.

Optional plant hooks (duck typed, for plants that can refuse commands, e.g. the serial
link's fail-safe): a plant with a ``take_restart()`` method that returns True after a
measurement tells the loop that it held or levelled the plate on its own and has just
re-armed; the loop then restarts the observer and the controller from that measurement
and logs it. A plant with a ``controlling()`` method that returns False has taken the
servos from the controller (hold, level, a lost ball): the loop then runs neither the
observer nor the controller (their output would not be sent; an observer predicting a
ball that is gone runs away, and the controller's cost with it), logs the last estimate and
command, and waits for ``take_restart``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.control.calibrated import FilmCorrection, level_plate_angles
from stewart.control.interfaces import Controller, Estimate, Observer, Plant
from stewart.control.references import Reference
from stewart.control.ticklog import TickLog
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import CorrectedIK, analytic_ik
from stewart.params import PlatformParams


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
        self._ik = CorrectedIK(params)
        self.film = FilmCorrection(params)
        self.level = level_plate_angles(params)

    def servo_angles(self, plate_angles: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Servo angles for plate angles ``[beta, alpha]`` at the home height, or None.

        The angles are relative to the plate level in the world (:attr:`level` added).
        """
        beta = float(plate_angles[0]) + float(self.level[0])
        alpha = float(plate_angles[1]) + float(self.level[1])
        pose = self.home.copy()
        pose[3], pose[4] = alpha, beta
        if math.isfinite(alpha) and math.isfinite(beta):   # (not finite: analytic_ik says)
            angles = self._ik.servo_angles(pose)     # the fast single-pose path
            if angles is not None:
                return angles, ""
        result = analytic_ik(self.params, pose)     # unreachable (or bad): say why
        if not result.found[0]:
            return None, result.reasons(self.params)[0]
        return result.servo_angles[0], ""

    def run(self, duration: float, ball: tuple[float, float] = (0.0, 0.0), *,
            log: TickLog | None = None, stop: Callable[[], bool] | None = None) -> TickLog:
        """Run for ``duration`` seconds; returns the log.

        Args:
            duration: run length [s] (ticks = duration / control_dt).
            ball: the ball's start position for a simulated plant [m], (2,).
            log: a preallocated log to fill (its capacity caps the ticks), e.g. one that a
                :class:`ChunkedLogWriter` watches; default a new one.
            stop: polled once per tick; the run ends early when it returns True.
        """
        s = self.settings
        ticks = round(duration / s.control_dt)
        if not 1 <= ticks <= 10_000_000:
            raise InputError(f"duration = {plain(duration)} s: allowed one tick to 10^7 ticks")
        if log is None:
            log = TickLog(ticks)
        ticks = min(ticks, log.capacity)
        restart = getattr(self.plant, "take_restart", None)
        controlling = getattr(self.plant, "controlling", None)
        prepare = getattr(self.controller, "prepare", None)
        prepare = prepare if callable(prepare) else None
        send, receive = getattr(self.plant, "send", None), getattr(self.plant, "receive", None)
        if not (callable(send) and callable(receive)):
            send = receive = None
        paused = False
        # The controller first: its reset needs no measurement (the NMPC prepares its
        # first tick there, about a millisecond), and on the hardware the plant's reset
        # starts the link and returns the first measurement, which the first tick should
        # then act on at once, not after the controller's reset.
        self.controller.reset()
        measurement = self.film.measurement(self.plant.reset(ball))
        estimate: Estimate = self.observer.reset(measurement)
        angles = np.zeros(2)
        rates = np.zeros(2)
        servo, _ = self.servo_angles(angles)
        for k in range(ticks):
            if stop is not None and stop():
                log.statuses.append((k, "stopped"))
                break
            t0, c0 = time.perf_counter(), time.thread_time()
            t = k * s.control_dt
            if k > 0 and restart is not None and restart():
                estimate = self.observer.reset(measurement)
                self.controller.reset()
                angles, rates = np.zeros(2), np.zeros(2)
                servo, _ = self.servo_angles(angles)
                log.statuses.append((k, "plant re-armed: observer and controller restarted"))
            elif k > 0 and controlling is not None and not controlling():
                if not paused:
                    log.statuses.append((k, "plant took the servos: observer and controller "
                                            "paused"))
                paused = True
                preview = self.reference.preview(t, s.horizon, s.control_dt)
                t3, c3 = time.perf_counter(), time.thread_time()
                log.record(t=t, measurement=measurement.ball, valid=measurement.valid,
                           estimate=estimate.x, disturbance=estimate.d,
                           outlier=estimate.outlier, reference=preview[0],
                           plate_angles=angles, plate_rates=rates, servo_angles=servo,
                           ik_ok=True, controller_ok=False, iterations=0,
                           observer_time=0.0, controller_time=0.0, ik_time=0.0,
                           tick_time=t3 - t0, tick_cpu_time=c3 - c0, prepare_time=0.0,
                           prepare_cpu_time=0.0)
                measurement = self.film.measurement(self.plant.apply(servo))
                continue
            elif k > 0:
                estimate = self.observer.update(measurement, angles, rates)
            paused = False
            t1 = time.perf_counter()
            preview = self.reference.preview(t, s.horizon, s.control_dt)
            out = self.controller.compute(estimate, preview, angles)
            t2 = time.perf_counter()
            candidate, why = self.servo_angles(out.plate_angles)
            t3, c3 = time.perf_counter(), time.thread_time()
            if candidate is not None:
                servo = candidate
                angles, rates = out.plate_angles, out.plate_rates
            else:
                log.statuses.append((k, f"ik: {why}; last command kept"))
            if out.status != "ok":
                log.statuses.append((k, out.status))
            if send is not None:          # (the command goes out before the preparation)
                send(servo)
            t4 = t5 = c4 = c5 = 0.0
            if prepare is not None:
                t4, c4 = time.perf_counter(), time.thread_time()
                prepare()
                t5, c5 = time.perf_counter(), time.thread_time()
            log.record(t=t, measurement=measurement.ball, valid=measurement.valid,
                       estimate=estimate.x, disturbance=estimate.d, outlier=estimate.outlier,
                       reference=preview[0], plate_angles=angles, plate_rates=rates,
                       servo_angles=servo, ik_ok=candidate is not None,
                       controller_ok=out.status == "ok", iterations=out.iterations,
                       observer_time=t1 - t0, controller_time=t2 - t1, ik_time=t3 - t2,
                       tick_time=t3 - t0, tick_cpu_time=c3 - c0, prepare_time=t5 - t4,
                       prepare_cpu_time=c5 - c4)
            measurement = self.film.measurement(self.plant.apply(servo) if send is None
                                                else receive())
        return log
