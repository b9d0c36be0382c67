"""The emulator's physics: the ball on the plate that the servos put in place.

:class:`ReducedBall` integrates the exact reduced ball model (RK4) on the plate pose that
the closed-loop forward kinematics gives for the cranks; the cranks follow their command
at most at the servos' ``max_speed``, and within a period the plate moves along a
fifth-order profile (the same scheme as the SIL's reduced plant). :class:`FullBall` is the
full Pinocchio model with its servo model. Both expose ``step(crank_target)``,
``hold(start)`` (a hand holds the ball at rest, and puts it back at ``start`` if it is off
the film), ``position`` (2,), ``on_plate`` and ``crank`` (6,); the reduced one also
``push(velocity)``.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from stewart import geometry as geo
from stewart.ball.base import BallParams
from stewart.ball.exact import exact_step_quintic
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.params import PlatformParams

if TYPE_CHECKING:
    from stewart.hil.emulator.device import EmulatorSettings


class ReducedBall:
    """The exact reduced ball model on the plate the (rate-limited) cranks put in place."""

    def __init__(self, params: PlatformParams, kin: Kinematics, s: EmulatorSettings,
                 dt: float) -> None:
        self.kin, self.dt, self.substeps = kin, dt, s.substeps
        self.ball = BallParams.from_platform(params)
        self.max_step = params.servo.max_speed * dt
        self.tilt = np.array(s.base_tilt)
        self.plate_half = 0.5 * np.array(params.plate_size)
        self.film_half = np.array(params.touch_film_half_size)
        home = geo.home_pose(params)
        self.crank = analytic_ik(params, home).servo_angles[0].copy()
        fk = kin.forward(self.crank)
        self.q, self.pose = fk.q, fk.pose + np.r_[0, 0, 0, self.tilt, 0]
        self.state = np.array([s.ball[0], 0.0, s.ball[1], 0.0, 0.0])
        self.on_plate = True

    def step(self, target_crank: np.ndarray | None) -> None:
        p1 = self.pose
        if target_crank is not None:
            step = np.clip(target_crank - self.crank, -self.max_step, self.max_step)
            if np.any(step != 0):
                # Assembly only: the plate goes where the cranks put it; whether that is
                # reachable is the SafetyMonitor's verdict (the same rule as the guard's).
                fk = self.kin.forward(self.crank + step, q_init=self.q, check_limits=False)
                if fk.found:
                    self.crank, self.q = self.crank + step, fk.q
                    self.pose = fk.pose + np.r_[0, 0, 0, self.tilt, 0]
        if not self.on_plate:
            return
        x = exact_step_quintic(self.state, p1, self.pose, self.dt, self.ball, self.substeps)
        self.state = x
        if abs(x[0]) > self.plate_half[0] or abs(x[2]) > self.plate_half[1]:
            self.on_plate = False

    def hold(self, start: tuple[float, float]) -> None:
        """A hand holds the ball at rest (at ``start`` [m] if it is off the film)."""
        if not self.on_plate or np.any(np.abs(self.state[[0, 2]]) > self.film_half):
            self.state = np.array([start[0], 0.0, start[1], 0.0, 0.0])
            self.on_plate = True
        self.state[[1, 3, 4]] = 0.0

    def push(self, velocity: tuple[float, float]) -> None:
        """Give the ball the velocity ``(vx, vy)`` [m/s] on the plate (a knock)."""
        if self.on_plate:
            self.state[[1, 3]] = velocity

    @property
    def position(self) -> np.ndarray:
        return self.state[[0, 2]].copy()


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
