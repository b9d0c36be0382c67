"""Time stepping of the full model: servo commands at the control rate, physics finer.

:class:`Simulator` owns the state ``(t, q, v)`` of the whole mechanism and the ball, the
servo bank (:mod:`stewart.dynamics.servo`) and the constrained dynamics
(:mod:`stewart.dynamics.platform`). Each :meth:`Simulator.step` takes one servo command (six
crank angles, the firmware's job) and integrates ``control_dt`` in ``physics_dt`` steps
(semi-implicit Euler, or RK4), then returns what the sensors see.

Lift-off: when the rolling contact would have to pull the ball, the ball is released and
flies freely; the event is logged (:attr:`Simulator.events`), never hidden. When it comes
back to the surface, an inelastic impact re-attaches it. A ball that rolls over the
plate's edge is released for good ("off the plate").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from stewart.dynamics.platform import DynamicsSettings, PlatformDynamics
from stewart.dynamics.servo import ServoBank
from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import StewartModel


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of :class:`Simulator`.

    Attributes:
        control_dt: period of the servo commands [s] (5 ms: the thesis's 200 Hz).
        physics_dt: integration step [s]; ``control_dt`` must be a whole multiple.
        integrator: ``"euler"`` (semi-implicit) or ``"rk4"``.
        servo_model: ``"servo"`` (the servo model drives the cranks), ``"free"`` (no
            torque: the mechanism is passive) or ``"locked"`` (servo joints keep their
            angle: huge armature, for tests).
        servo_offsets: per-servo zero offsets [rad], (6,): the crank sits at
            ``command + offset`` (a mis-calibrated servo horn).
        plate_angle_offset: constant offset ``(d_alpha, d_beta)`` [rad] that
            :meth:`Simulator.command_pose` adds to every commanded plate pose (the thesis's
            "static offset to the angles of the plate", section V-B).
        dynamics: settings of the constrained dynamics (base tilt, gravity, Baumgarte).
        contact_refresh: physics steps between updates of the contact's response matrix
            (three extra constrained solves). 1 (the default) is exact; 0 means once per
            control period, faster but not accurate: the ball's part of the response is
            expressed in the ball's own rotating frame and goes stale as it rolls (0.3 mm
            of drift over 0.1 s against the exact reduced model).
        project_every: physics steps between projections of the configuration onto the
            loop closures (a warm FK solve: the ball and servos stay, the passive joints
            and the plate move by the drift); 0: once per control period; -1: never
            (Baumgarte stabilisation only).
    """

    control_dt: float = 0.005
    physics_dt: float = 0.001
    integrator: str = "euler"
    servo_model: str = "servo"
    servo_offsets: tuple[float, ...] = (0.0,) * 6
    plate_angle_offset: tuple[float, float] = (0.0, 0.0)
    dynamics: DynamicsSettings = field(default_factory=DynamicsSettings)
    contact_refresh: int = 1
    project_every: int = 0

    def __post_init__(self) -> None:
        if not 1e-5 <= self.physics_dt <= self.control_dt <= 0.1:
            raise InputError(f"physics_dt = {plain(self.physics_dt)} s and control_dt = "
                             f"{plain(self.control_dt)} s: allowed 1e-5 <= physics_dt <= "
                             "control_dt <= 0.1")
        ratio = self.control_dt / self.physics_dt
        if abs(ratio - round(ratio)) > 1e-6:
            raise InputError(f"control_dt / physics_dt = {ratio:.6g}: must be a whole number")
        if self.integrator not in ("euler", "rk4"):
            raise InputError(f"integrator = {plain(self.integrator)}: allowed 'euler' or 'rk4'")
        if self.servo_model not in ("servo", "free", "locked"):
            raise InputError(f"servo_model = {plain(self.servo_model)}: allowed 'servo', 'free', "
                             "'locked'")
        if len(self.servo_offsets) != 6 or not all(abs(o) < 0.2 for o in self.servo_offsets):
            raise InputError(f"servo_offsets = {plain(self.servo_offsets)}: allowed 6 angles in "
                             "(-0.2, 0.2) rad")

    @property
    def substeps(self) -> int:
        return round(self.control_dt / self.physics_dt)

    @property
    def contact_refresh_steps(self) -> int:
        """Physics steps between contact-response updates (default: one control period)."""
        return self.contact_refresh or self.substeps

    @property
    def project_steps(self) -> int:
        """Physics steps between loop projections (0: never)."""
        if self.project_every < 0:
            return 0
        return self.project_every or self.substeps


@dataclass(frozen=True)
class Observation:
    """What the sensors see after a step (and what the simulation knows besides).

    Attributes:
        t: time [s].
        ball: ball centre in the plate frame (x, y) [m], (2,).
        ball_velocity: its velocity relative to the plate, in plate axes [m/s], (2,).
        plate_pose: plate pose in the base frame [m, rad], (6,).
        servo_angles: crank angles [rad], (6,).
        contact: the ball touches the plate.
        normal_force: plate on ball along the normal [N] (0 in flight).
    """

    t: float
    ball: np.ndarray
    ball_velocity: np.ndarray
    plate_pose: np.ndarray
    servo_angles: np.ndarray
    contact: bool
    normal_force: float


@dataclass
class Event:
    """Something the simulation reports: ``kind`` is "lift-off" or "touchdown"."""

    t: float
    kind: str
    detail: str = ""


class Simulator:
    """The full Pinocchio model of the platform and the ball, stepped in time.

    Args:
        stewart: the platform model.
        settings: simulation settings.
    """

    def __init__(self, stewart: StewartModel, settings: SimulationSettings | None = None
                 ) -> None:
        self.stewart = stewart
        self.settings = s = settings or SimulationSettings()
        self.dynamics = PlatformDynamics(stewart, s.dynamics)
        self.dynamics.contact_refresh = s.contact_refresh_steps
        if s.servo_model == "locked":
            armature = self.dynamics.model.armature.copy()
            armature[stewart.index.servo_v] = 1e9
            self.dynamics.model.armature = armature
            self.dynamics.armature = armature
        self.kinematics = Kinematics(stewart)
        self.idx = stewart.index
        self.offsets = np.array(s.servo_offsets, dtype=float)
        self.events: list[Event] = []
        self.t = 0.0
        self.q = stewart.q_home.copy()
        self.v = np.zeros(stewart.model.nv)
        self.contact = True
        self.off_plate = False
        self.last_force = None
        self.servos = ServoBank(stewart.params, self.q[self.idx.servo_q])
        self._ik_q = self.q.copy()

    # ------------------------------------------------------------------ set-up
    def reset(self, pose: np.ndarray | None = None, ball: tuple[float, float] = (0.0, 0.0),
              ball_velocity: tuple[float, float] = (0.0, 0.0)) -> Observation:
        """Put the platform at rest at a plate pose and the ball on the plate.

        Args:
            pose: plate pose (6,) [m, rad]; default home.
            ball: ball centre in the plate frame (x, y) [m], on the top surface.
            ball_velocity: its velocity relative to the plate (x, y) [m/s], rolling.
        """
        p = self.stewart.params
        if pose is None:
            pose = self.stewart.plate_pose(self.stewart.q_home)
        ik = self.kinematics.inverse(pose)
        if not ik.found:
            raise UnreachablePoseError(f"the start pose is not reachable: {ik.reason}")
        for axis, (value, half) in enumerate(zip(ball, p.plate_size, strict=True)):
            if abs(value) > half / 2:
                raise InputError(f"ball[{axis}] = {plain(value)} m is off the plate: allowed "
                                 f"[-{half / 2:g}, {half / 2:g}] m")
        q = ik.q.copy()
        placement_plate = pin.XYZQUATToSE3(q[self.idx.plate_q])
        centre = placement_plate.act(np.array([ball[0], ball[1],
                                               p.plate_surface_height + p.ball_radius]))
        q[self.idx.ball_q] = np.concatenate([centre, [0.0, 0.0, 0.0, 1.0]])
        v = np.zeros(self.stewart.model.nv)
        rot = placement_plate.rotation
        velocity = rot @ np.array([ball_velocity[0], ball_velocity[1], 0.0])
        omega = np.cross(rot[:, 2], velocity) / p.ball_radius   # rolling: v = w x (r n)
        v[self.idx.ball_v] = np.concatenate([velocity, omega])  # identity orientation
        self.t, self.q, self.v, self.contact = 0.0, q, v, True
        self.off_plate = False
        self.events = []
        self.servos = ServoBank(p, q[self.idx.servo_q])
        self.last_force = None
        self._ik_q = ik.q
        return self.observe()

    # ------------------------------------------------------------------ stepping
    def _torques(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        tau = np.zeros(self.stewart.model.nv)
        if self.settings.servo_model == "servo":
            tau[self.idx.servo_v] = self.servos.torques(q[self.idx.servo_q],
                                                        v[self.idx.servo_v])
        return tau

    def _acceleration(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        a, force = self.dynamics.accelerations(q, v, self._torques(q, v), self.contact)
        self.last_force = force
        return a

    def _physics_step(self, dt: float) -> None:
        model = self.dynamics.model
        q, v = self.q, self.v
        if self.settings.integrator == "euler":
            a = self._acceleration(q, v)
            v = v + dt * a
            q = pin.integrate(model, q, dt * v)
        else:
            k1v = self._acceleration(q, v)
            q2 = pin.integrate(model, q, 0.5 * dt * v)
            v2 = v + 0.5 * dt * k1v
            k2v = self._acceleration(q2, v2)
            q3 = pin.integrate(model, q, 0.5 * dt * v2)
            v3 = v + 0.5 * dt * k2v
            k3v = self._acceleration(q3, v3)
            q4 = pin.integrate(model, q, dt * v3)
            v4 = v + dt * k3v
            k4v = self._acceleration(q4, v4)
            dq = (v + 2 * v2 + 2 * v3 + v4) / 6.0
            v = v + dt * (k1v + 2 * k2v + 2 * k3v + k4v) / 6.0
            q = pin.integrate(model, q, dt * dq)
            self._acceleration(q, v)  # the force at the end of the step, for lift-off
        self.q, self.v = q, v
        self.t += dt
        self._contact_events()

    def _contact_events(self) -> None:
        force = self.last_force
        if self.contact and self._off_plate():
            self.contact = False
            rel = self.dynamics.ball_in_plate(self.q)
            self.events.append(Event(self.t, "off the plate",
                                     f"ball centre at ({rel[0]:.4f}, {rel[1]:.4f}) m"))
            self.off_plate = True
        elif self.contact and force is not None and force.normal <= 0.0:
            self.contact = False
            self.events.append(Event(self.t, "lift-off",
                                     f"normal force {force.normal:.4g} N <= 0"))
        elif (not self.contact and not self.off_plate
              and self.dynamics.ball_gap(self.q) <= 0.0 and not self._off_plate()):
            rel = self.dynamics.ball_in_plate(self.q)
            self.v = self.dynamics.impact(self.q, self.v)
            self.contact = True
            self.events.append(Event(self.t, "touchdown",
                                     f"at ({rel[0]:.4f}, {rel[1]:.4f}) m"))

    def _off_plate(self) -> bool:
        rel = self.dynamics.ball_in_plate(self.q)
        half_x, half_y = 0.5 * np.array(self.stewart.params.plate_size)
        return bool(abs(rel[0]) > half_x or abs(rel[1]) > half_y)

    def step(self, servo_command: np.ndarray | None = None) -> Observation:
        """Apply one servo command and integrate one control period.

        Args:
            servo_command: crank angles [rad], (6,), or None to keep the last command.
        """
        if servo_command is not None:
            # A servo with a zero offset puts its crank at command + offset.
            self.servos.command(self.t, np.asarray(servo_command, float) + self.offsets)
        dt = self.settings.physics_dt
        project = self.settings.project_steps
        for k in range(1, self.settings.substeps + 1):
            self.servos.advance(self.t + dt, dt)
            self._physics_step(dt)
            if project and k % project == 0:
                self._project()
        return self.observe()

    def command_pose(self, pose: np.ndarray) -> Observation:
        """Command a plate pose (6,) through the Pinocchio IK (warm-started) and step.

        The settings' ``plate_angle_offset`` is added to alpha and beta first. An
        unreachable pose raises :class:`UnreachablePoseError`: nothing is commanded.
        """
        target = np.array(pose, dtype=float)
        target[3:5] += self.settings.plate_angle_offset
        ik = self.kinematics.inverse(target, q_init=self._ik_q)
        if not ik.found:
            raise UnreachablePoseError(f"t = {self.t:.3f} s: {ik.reason}")
        self._ik_q = ik.q
        return self.step(ik.servo_angles)

    def _project(self) -> None:
        """Close the loops again (warm FK, servos and ball fixed) where they drifted."""
        if self.loop_residual() < 1e-10:
            return
        # Assembly only: the projection restores the loops; judging limits is not its job.
        fk = self.kinematics.forward(self.q[self.idx.servo_q], q_init=self.q,
                                     check_limits=False)
        if fk.found:
            ball_q = self.q[self.idx.ball_q].copy()
            self.q = fk.q
            self.q[self.idx.ball_q] = ball_q

    # ------------------------------------------------------------------ outputs
    def observe(self) -> Observation:
        q, v = self.q, self.v
        placement_plate = pin.XYZQUATToSE3(q[self.idx.plate_q])
        rot = placement_plate.rotation
        centre = placement_plate.actInv(q[self.idx.ball_q[:3]])
        v_plate = v[self.idx.plate_v]
        # d/dt of the ball centre's plate coordinates: R^T (v_ball - v_plate point).
        ball_rot = pin.XYZQUATToSE3(q[self.idx.ball_q]).rotation
        v_ball = ball_rot @ v[self.idx.ball_v[:3]]
        v_point = rot @ (v_plate[:3] + np.cross(v_plate[3:], centre))
        rel = rot.T @ (v_ball - v_point)
        force = self.last_force
        return Observation(
            t=self.t, ball=centre[:2].copy(), ball_velocity=rel[:2].copy(),
            plate_pose=self.stewart.plate_pose(q), servo_angles=q[self.idx.servo_q].copy(),
            contact=self.contact,
            normal_force=force.normal if (force is not None and self.contact) else 0.0)

    def loop_residual(self) -> float:
        """Largest loop-closure residual of the current state [m]."""
        return float(np.max(np.abs(self.kinematics.residual(self.q))))

    def energy(self) -> float:
        """Total mechanical energy [J] (kinetic, armature included, plus potential)."""
        kinetic, potential = self.dynamics.energy(self.q, self.v)
        return kinetic + potential

    @staticmethod
    def real_time_factor(sim_seconds: float, wall_seconds: float) -> float:
        """Simulated time per wall-clock time."""
        return sim_seconds / wall_seconds if wall_seconds > 0 else math.inf
