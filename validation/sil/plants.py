"""Software-in-the-loop plants: the full Pinocchio model, and a fast reduced-model plant.

Both implement :class:`stewart.control.interfaces.Plant`: they take six servo angles per 5 ms tick
and return a touch-film measurement, with optional measurement noise and outliers (bad
readings, section VI-A). The full plant is :class:`stewart.dynamics.simulator.Simulator`
(servo model, loops, rolling ball, base tilt); the fast plant integrates the exact reduced
ball model on the plate pose that forward kinematics gives for the commanded servo angles
(the servos follow instantly), for quick studies.

Noise levels (section V): the thesis writes sigma_v = [2.5, 2.5] * 10e-4. Read literally,
10e-4 = 1e-3, so sigma_v = 2.5e-3 m per axis; its square, 6.3e-6 m^2, is close to the Kalman
filter's R = 5e-6 m^2 (2.2 mm rms), which supports the literal reading (10e-4 meaning 1e-4
would give 0.25 mm and a variance 80 times smaller than R). :data:`THESIS_MEASUREMENT_NOISE`
is that value; SIL runs switch it on explicitly.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stewart import geometry as geo
from stewart.ball.base import BallParams
from stewart.ball.plant import ReducedBallStepper
from stewart.control.interfaces import Measurement, Plant
from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.dynamics.simulator import Simulator
from stewart.exceptions import InputError, plain
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import StewartModel

#: The thesis's measurement noise, sigma_v per axis [m] (see the module docstring).
THESIS_MEASUREMENT_NOISE = 2.5e-3


@dataclass(frozen=True)
class SensorSettings:
    """The touch film as the controllers see it.

    Attributes:
        noise: measurement noise standard deviation per axis [m] (the thesis's level:
            :data:`THESIS_MEASUREMENT_NOISE`).
        outlier_probability: probability that a reading is a bad one (VI-A).
        outlier_size: how far a bad reading is off [m] (uniform in +- this, per axis).
        seed: random seed.
        film_map: the film's own affine map, rows ``[a11, a12, b1]``, ``[a21, a22, b2]``:
            it reads ``A [x, y] + b`` (the error a calibration's ``touch_film_map``
            finds; the loop corrects it with the parameter file's map). Default: exact.
    """

    noise: float = 0.0
    outlier_probability: float = 0.0
    outlier_size: float = 0.03
    seed: int = 0
    film_map: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))

    def __post_init__(self) -> None:
        if not 0.0 <= self.noise <= 0.01:
            raise InputError(f"noise = {plain(self.noise)} m: allowed [0, 0.01]")
        if not 0.0 <= self.outlier_probability <= 0.5:
            raise InputError(f"outlier_probability = {plain(self.outlier_probability)}: allowed "
                             "[0, 0.5]")


class _Sensor:
    def __init__(self, settings: SensorSettings) -> None:
        self.settings = settings
        self.rng = np.random.default_rng(settings.seed)
        film = np.array(settings.film_map, dtype=float)
        if film.shape != (2, 3) or not np.all(np.isfinite(film)):
            raise InputError(f"film_map = {plain(settings.film_map)}: allowed two rows of "
                             "three numbers")
        self.film = None if np.array_equal(film, np.eye(2, 3)) else film

    def read(self, t: float, ball: np.ndarray, valid: bool) -> Measurement:
        s = self.settings
        reading = np.array(ball, dtype=float)
        if self.film is not None:
            reading = self.film[:, :2] @ reading + self.film[:, 2]
        if s.noise:
            reading = reading + self.rng.normal(0.0, s.noise, 2)
        if s.outlier_probability and self.rng.random() < s.outlier_probability:
            reading = reading + self.rng.uniform(-s.outlier_size, s.outlier_size, 2)
        return Measurement(t=t, ball=reading, valid=valid)


class FullModelPlant(Plant):
    """The full Pinocchio model as a plant (see :mod:`stewart.dynamics.simulator`).

    ``simulation``: its settings; the default is the simulator's (RK4, steps of at most
    2.5 ms ending at the servo events).
    """

    def __init__(self, stewart: StewartModel, simulation: SimulationSettings | None = None,
                 sensor: SensorSettings | None = None) -> None:
        self.simulator = Simulator(stewart, simulation or SimulationSettings())
        self.control_dt = self.simulator.settings.control_dt
        self.sensor = _Sensor(sensor or SensorSettings())
        self.home = geo.home_pose(stewart.params)

    def reset(self, ball: tuple[float, float] = (0.0, 0.0),
              plate_pose: np.ndarray | None = None) -> Measurement:
        """Start at rest, the plate at home or at ``plate_pose`` (6,).

        (A plate already off by a static disturbance starts there.)
        """
        pose = self.home if plate_pose is None else plate_pose
        obs = self.simulator.reset(pose, ball=ball)
        return self.sensor.read(obs.t, obs.ball, obs.contact)

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        obs = self.simulator.step(servo_angles)
        return self.sensor.read(obs.t, obs.ball, obs.contact)

    def true_state(self) -> np.ndarray:
        """The ball's true ``[x_b, x_b', y_b, y_b']`` in the plate frame, (4,)."""
        obs = self.simulator.observe()
        return np.array([obs.ball[0], obs.ball_velocity[0], obs.ball[1],
                         obs.ball_velocity[1]])


@dataclass
class _History:
    poses: list[np.ndarray] = field(default_factory=list)


class ReducedModelPlant(Plant):
    """The exact reduced ball model on the plate that the servo angles put in place.

    The plate pose comes from the Pinocchio FK of the commanded servo angles; within a
    tick the plate moves from the last pose to the new one along a fifth-order profile,
    and the ball is integrated with RK4 (``substeps`` per tick):
    :class:`stewart.ball.plant.ReducedBallStepper`. Much faster than the full model, but
    with no servo lag, compliance or lift-off.

    The servos' speed limit (``params.servo.max_speed``) is kept: each tick a crank moves at
    most ``max_speed * control_dt`` towards its command (``rate_limit=False``: at once).
    Without it a 0.2 rad step of the plate within one 5 ms tick would whip the ball by the
    exact model's transport terms, which no servo can do (the full model's servo model
    has the same limit).
    """

    def __init__(self, stewart: StewartModel, sensor: SensorSettings | None = None,
                 control_dt: float = 0.005, substeps: int = 5,
                 base_tilt: tuple[float, float] = (0.0, 0.0), rate_limit: bool = True
                 ) -> None:
        self.stewart = stewart
        self.kinematics = Kinematics(stewart)
        self.ball_params = BallParams.from_platform(stewart.params)
        self.control_dt = control_dt
        self.substeps = substeps
        self.sensor = _Sensor(sensor or SensorSettings())
        self.home = geo.home_pose(stewart.params)
        self.base_tilt = np.array(base_tilt, dtype=float)
        self.max_step = stewart.params.servo.max_speed * control_dt if rate_limit else np.inf
        self.stepper = ReducedBallStepper(self.kinematics, self.ball_params, control_dt,
                                          substeps, self.max_step, base_tilt)

    @property
    def servo(self) -> np.ndarray:
        """The servo angles [rad], (6,)."""
        return self.stepper.crank

    @property
    def q(self) -> np.ndarray:
        """The assembled configuration (nq,)."""
        return self.stepper.q

    @property
    def state(self) -> np.ndarray:
        """The ball's state (5,), layout :data:`stewart.ball.base.STATE_LAYOUT`."""
        return self.stepper.state

    def reset(self, ball: tuple[float, float] = (0.0, 0.0),
              plate_pose: np.ndarray | None = None) -> Measurement:
        """Start at rest, the plate at home or at ``plate_pose`` (6,).

        (A plate already off by a static disturbance starts there.)
        """
        self.t = 0.0
        if plate_pose is None:
            q = self.stewart.q_home.copy()
            pose = self.home.copy()
        else:
            ik = self.kinematics.inverse(np.asarray(plate_pose, float))
            if not ik.found:
                raise InputError(f"start pose {np.round(plate_pose, 4).tolist()} is not "
                                 f"reachable: {ik.reason}")
            q = ik.q
            pose = np.asarray(plate_pose, float).copy()
        self.stepper.place(q[self.stewart.index.servo_q].copy(), q, pose, ball)
        self.poses = [self.stepper.pose, self.stepper.pose.copy()]
        return self.sensor.read(self.t, self.state[[0, 2]], True)

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        target = geo.check_servo_angles(servo_angles)[0]
        stepper = self.stepper
        servo_angles = stepper.limited(target)
        start = stepper.pose
        # Assembly only: this plant has no command guard, and judging every tick (about
        # 0.1 ms) would slow every SIL run. A large jump of the command that the warm start
        # misses: the cold solve follows a path from home.
        fk = stepper.move(servo_angles, cold_retry=True)
        if not fk.found:
            raise InputError(f"servo angles {np.round(servo_angles, 4).tolist()} do not "
                             f"assemble: {fk.reason}")
        x = stepper.roll(start)
        self.poses = [start, stepper.pose]
        self.t += self.control_dt
        return self.sensor.read(self.t, x[[0, 2]], True)

    def true_state(self) -> np.ndarray:
        """The ball's true ``[x_b, x_b', y_b, y_b']`` in the plate frame, (4,)."""
        return self.state[:4].copy()

    def kick(self, acceleration: np.ndarray) -> None:
        """Add the effect of a ball acceleration ``[a_x, a_y]`` [m/s^2] held for one tick.

        (Process noise: ``x += a Ts^2 / 2``, ``x' += a Ts`` per axis.)
        """
        a = np.asarray(acceleration, float)
        dt = self.control_dt
        self.state[[0, 2]] += 0.5 * a * dt * dt
        self.state[[1, 3]] += a * dt
