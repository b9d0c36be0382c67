"""Plate-angle disturbances and process noise for the SIL plants (thesis IV-C and V).

The thesis models its unmeasured disturbance as an offset of the plate angles (eq. 23:
the ball sees ``[beta + d_beta, alpha + d_alpha]`` when ``[beta, alpha]`` is commanded). A
:class:`DisturbedPlant` makes that true of any plant: each tick it finds the pose the
commanded servo angles give (closed-loop Pinocchio FK), adds the disturbance to its two
tilt angles, and sends the servo angles of the disturbed pose (the corrected analytic IK)
to the plant it wraps. The plate then really sits ``d`` away from the command, with the
servo model, loops and ball of the full model in between, which is what a miscalibrated
servo zero or a tilted base does to first order.

Process noise (section V: ``sigma_w = [0.01, 0.2, 0.01, 0.2]``). The thesis says the level
is "the servo resolution multiplied by the maximum ratio of servo angle to plate angle":
that is an angle, not a ball position. Read per axis as (plate angle [rad], plate rate
[rad/s]): the servo resolution (~0.1 deg, 1.6 mrad here) times a servo-to-plate ratio of a
few gives ~0.005-0.01 rad, which fits 0.01 rad; 0.2 rad/s held for one 5 ms tick is another
1 mrad. Read as ball states instead (0.01 m of position noise per 5 ms tick, 10 mm) it
would swamp the 0.25-2.5 mm touch-film noise and any tracking figure the thesis reports.
So process noise here is white plate-angle noise, per axis and tick, of standard
deviation ``hypot(0.01, 0.2 * Ts) = 0.01005 rad`` (:data:`THESIS_PROCESS_NOISE`).

How it reaches the ball depends on the plant. On the full model it is added to the
disturbance and goes through the servos, whose model (22 Hz, rate limit, quantisation)
filters it as real servos would. On the reduced plant the servos follow instantly, so an
angle step of 0.01 rad every 5 ms would whip the plate at up to 4 rad/s and throw the ball
outwards by the centrifugal term (about 1 m/s^2 at 70 mm, more than the 0.1 rad offset's
pull): there the noise acts as the linear model says it does, as a ball acceleration
``5/7 g w`` held for the tick (:meth:`stewart.validation.sil.plants.ReducedModelPlant.kick`),
without moving the plate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.ball.base import G
from stewart.control.interfaces import Estimate, Measurement, Observer, Plant
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import StewartModel

#: Section V's process noise as a plate-angle noise per axis and 5 ms tick [rad] (see the
#: module docstring): ``hypot(0.01 rad, 0.2 rad/s * 5 ms)``.
THESIS_PROCESS_NOISE = math.hypot(0.01, 0.2 * 0.005)


def _pair(name: str, value: object, bound: float) -> tuple[float, float]:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (2,) or not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > bound):
        raise InputError(f"{name} = {plain(value)}: allowed two finite angles within +-{bound} "
                         "rad ([d_beta, d_alpha])")
    return float(arr[0]), float(arr[1])


@dataclass(frozen=True)
class AngleDisturbance:
    """A plate-angle disturbance ``d(t) = [d_beta, d_alpha]`` [rad] and process noise.

    Attributes:
        constant: a static offset (section V-B: ``(0.1, -0.1)``).
        pulse: an offset added during ``[pulse_start, pulse_start + pulse_duration)``
            (section V-A2: ``(0.1, 0.1)`` for the first 0.1 s).
        pulse_start, pulse_duration: [s].
        process_noise: standard deviation of white plate-angle noise per axis and tick
            [rad] (:data:`THESIS_PROCESS_NOISE` for the thesis's level).
        seed: random seed of the process noise.
    """

    constant: tuple[float, float] = (0.0, 0.0)
    pulse: tuple[float, float] = (0.0, 0.0)
    pulse_start: float = 0.0
    pulse_duration: float = 0.0
    process_noise: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        object.__setattr__(self, "constant", _pair("constant", self.constant, 0.2))
        object.__setattr__(self, "pulse", _pair("pulse", self.pulse, 0.2))
        for name in ("pulse_start", "pulse_duration"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0):
                raise InputError(f"{name} = {plain(value)} s: allowed >= 0")
        if not 0.0 <= self.process_noise <= 0.05:
            raise InputError(f"process_noise = {plain(self.process_noise)} rad: allowed [0, 0.05]")

    @property
    def active(self) -> bool:
        """Whether this disturbs anything at all."""
        return bool(any(self.constant) or (any(self.pulse) and self.pulse_duration > 0)
                    or self.process_noise > 0)

    def deterministic(self, t: float) -> np.ndarray:
        """``d(t)`` without the noise, ``[d_beta, d_alpha]`` [rad], (2,)."""
        d = np.array(self.constant)
        if self.pulse_start <= t < self.pulse_start + self.pulse_duration:
            d = d + np.array(self.pulse)
        return d


class DisturbedPlant(Plant):
    """A plant whose plate sits ``d(t)`` away from the commanded tilt (module docstring).

    Attributes:
        unreachable: ticks whose disturbed pose the servos could not reach (the command
            was then passed through undisturbed).
        applied: the disturbance applied at each tick ``[d_beta, d_alpha]``, list of (2,).
    """

    def __init__(self, plant: Plant, stewart: StewartModel,
                 disturbance: AngleDisturbance) -> None:
        self.plant = plant
        self.params = stewart.params
        self.kinematics = Kinematics(stewart)
        self.disturbance = disturbance
        self.control_dt = plant.control_dt
        self._q = stewart.q_home.copy()

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        """Start at rest; with a static offset the plate starts at home + d.

        (As a miscalibrated plate would, instead of being thrown there in the first tick.)
        """
        self.t = 0.0
        self.unreachable = 0
        self.applied: list[np.ndarray] = []
        self._rng = np.random.default_rng(self.disturbance.seed)
        d = np.array(self.disturbance.constant)
        if np.any(d) and hasattr(self.plant, "true_state"):
            pose = geo.home_pose(self.params)
            pose[3] += d[1]
            pose[4] += d[0]
            ik = self.kinematics.inverse(pose)
            if ik.found:
                self._q = ik.q
            return self.plant.reset(ball, plate_pose=pose)
        return self.plant.reset(ball)

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        dist = self.disturbance
        d = dist.deterministic(self.t)
        if dist.process_noise:
            w = self._rng.normal(0.0, dist.process_noise, 2)
            if hasattr(self.plant, "kick"):
                # x'' = +5/7 g beta, y'' = -5/7 g alpha (project signs).
                self.plant.kick(5.0 / 7.0 * G * np.array([w[0], -w[1]]))
            else:
                d = d + w
        command = np.asarray(servo_angles, float)
        if np.any(d):
            fk = self.kinematics.forward(command, q_init=self._q, check_limits=False)
            if fk.found:
                self._q = fk.q
                pose = fk.pose.copy()
                pose[3] += d[1]            # pose = [x, y, z, alpha, beta, gamma]
                pose[4] += d[0]
                ik = analytic_ik(self.params, pose)
                if ik.found[0]:
                    command = ik.servo_angles[0]
                else:
                    self.unreachable += 1
            else:
                self.unreachable += 1
        self.applied.append(d)
        self.t += self.control_dt
        return self.plant.apply(command)

    def true_state(self) -> np.ndarray:
        """The wrapped plant's true ball state ``[x_b, x_b', y_b, y_b']``, (4,)."""
        return self.plant.true_state()


class TrueStateObserver(Observer):
    """The plant's true ball state: "observer effects turned off" (thesis V-A).

    Args:
        plant: a plant with ``true_state()`` (the SIL plants and :class:`DisturbedPlant`).
        disturbance: the ``d`` to report (the thesis's V-A runs have none).
    """

    def __init__(self, plant: Plant, disturbance: tuple[float, float] = (0.0, 0.0)) -> None:
        if not hasattr(plant, "true_state"):
            raise InputError(f"{type(plant).__name__} has no true_state(): the true-state "
                             "observer needs a simulated plant")
        self.plant = plant
        self.d = np.array(disturbance, float)

    def reset(self, measurement: Measurement) -> Estimate:
        return Estimate(x=self.plant.true_state(), d=self.d.copy())

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray) -> Estimate:
        return Estimate(x=self.plant.true_state(), d=self.d.copy())
