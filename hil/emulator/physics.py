"""The emulator's physics: the ball on the plate that the servos put in place.

:class:`ReducedBall` integrates the exact reduced ball model (RK4) on the plate pose that
the closed-loop forward kinematics gives for the cranks; the cranks follow their command
at most at the servos' ``max_speed``, and within a period the plate moves along a
fifth-order profile (:class:`stewart.ball.plant.ReducedBallStepper`, which the SIL's reduced
plant steps too). :class:`FullBall` is the
full Pinocchio model with its servo model. Both expose ``step(crank_target)``,
``hold(start)`` (a hand holds the ball at rest, and puts it back at ``start`` if it is off
the film), ``position`` (2,), ``on_plate``, ``crank`` (6,) and ``plate_angles`` (2,); the
reduced one also ``push(velocity)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from stewart import geometry as geo
from stewart.ball.base import BallParams
from stewart.ball.plant import ReducedBallStepper
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.params import PlatformParams

if TYPE_CHECKING:
    from stewart.hil.emulator.settings import EmulatorSettings


class ReducedBall:
    """The exact reduced ball model on the plate the (rate-limited) cranks put in place.

    One period is a :class:`stewart.ball.plant.ReducedBallStepper` step; a ball past the
    plate's edge is off it and no longer integrated.
    """

    def __init__(self, params: PlatformParams, kin: Kinematics, s: EmulatorSettings,
                 dt: float) -> None:
        self.stepper = ReducedBallStepper(kin, BallParams.from_platform(params), dt,
                                          s.substeps, params.servo.max_speed * dt,
                                          s.base_tilt)
        self.plate_half = 0.5 * np.array(params.plate_size)
        self.film_half = np.array(params.touch_film_half_size)
        crank = analytic_ik(params, geo.home_pose(params)).servo_angles[0].copy()
        fk = kin.forward(crank)
        self.stepper.place(crank, fk.q, fk.pose, s.ball)
        self.on_plate = True

    @property
    def crank(self) -> np.ndarray:
        """The crank angles [rad], (6,)."""
        return self.stepper.crank

    def step(self, target_crank: np.ndarray | None) -> None:
        stepper = self.stepper
        start = stepper.pose
        if target_crank is not None:
            crank = stepper.limited(target_crank)
            if np.any(crank != stepper.crank):
                # Assembly only: the plate goes where the cranks put it; whether that is
                # reachable is the SafetyMonitor's verdict (the same rule as the guard's).
                stepper.move(crank)
        if not self.on_plate:
            return
        x = stepper.roll(start)
        if abs(x[0]) > self.plate_half[0] or abs(x[2]) > self.plate_half[1]:
            self.on_plate = False

    def hold(self, start: tuple[float, float]) -> None:
        """A hand holds the ball at rest (at ``start`` [m] if it is off the film)."""
        state = self.stepper.state
        if not self.on_plate or np.any(np.abs(state[[0, 2]]) > self.film_half):
            state[:] = [start[0], 0.0, start[1], 0.0, 0.0]
            self.on_plate = True
        state[[1, 3, 4]] = 0.0

    def push(self, velocity: tuple[float, float]) -> None:
        """Give the ball the velocity ``(vx, vy)`` [m/s] on the plate (a knock)."""
        if self.on_plate:
            self.stepper.state[[1, 3]] = velocity

    @property
    def position(self) -> np.ndarray:
        return self.stepper.state[[0, 2]].copy()

    @property
    def plate_angles(self) -> np.ndarray:
        """The plate's alpha and beta [rad], (2,)."""
        return np.asarray(self.stepper.pose, float)[3:5].copy()


class FullBall:
    """The full Pinocchio model (servo model, loops, rolling ball, base tilt)."""

    def __init__(self, params: PlatformParams, stewart, s: EmulatorSettings, dt: float) -> None:
        from stewart.dynamics.platform import DynamicsSettings
        from stewart.dynamics.simulation_settings import SimulationSettings
        from stewart.dynamics.simulator import Simulator

        self.sim = Simulator(stewart, SimulationSettings(
            control_dt=dt, servo_offsets=tuple(s.servo_offsets),
            dynamics=DynamicsSettings(base_tilt=tuple(s.base_tilt))))
        self.home = geo.home_pose(params)
        self.film_half = np.array(params.touch_film_half_size)
        self.obs = self.sim.reset(self.home, ball=s.ball)
        self._held = True

    def step(self, target_crank: np.ndarray | None) -> None:
        # The simulator adds the true offsets itself: give it the command.
        self._held = False
        self.obs = self.sim.step(target_crank)

    def hold(self, start: tuple[float, float]) -> None:
        """A hand holds the ball at rest (at ``start`` [m] if it is off the film).

        The platform is put at rest at home and nothing is integrated meanwhile.
        """
        if self._held:
            return
        ball = self.obs.ball
        if not self.obs.contact or np.any(np.abs(ball) > self.film_half):
            ball = np.asarray(start, float)
        self.obs = self.sim.reset(self.home, ball=(float(ball[0]), float(ball[1])))
        self._held = True

    @property
    def on_plate(self) -> bool:
        return bool(self.obs.contact)

    @property
    def crank(self) -> np.ndarray:
        return self.obs.servo_angles.copy()

    @property
    def position(self) -> np.ndarray:
        return self.obs.ball.copy()

    @property
    def plate_angles(self) -> np.ndarray:
        """The plate's alpha and beta [rad], (2,)."""
        return np.asarray(self.obs.plate_pose, float)[3:5].copy()
