"""Time stepping of the full model: servo commands at the control rate, physics finer.

:class:`Simulator` owns the state ``(t, q, v)`` of the whole mechanism and the ball, the
servo bank (:mod:`stewart.dynamics.servo`) and the constrained dynamics
(:mod:`stewart.dynamics.platform`). Each :meth:`Simulator.step` takes one servo command (six
crank angles, the firmware's job), integrates one control period and returns what the
sensors see.

Integration (:class:`SimulationSettings`): by default the classical fourth-order
Runge-Kutta method on the configuration space (:mod:`stewart.dynamics.integrators`: a chart
for the free-flyers, so that the plate and the ball move to fourth order too), steps of
at most ``physics_dt`` (2.5 ms). The servo model is not smooth in time: a delayed command
takes over at a known instant, and a rate-limited reference stops when it reaches its
command. Steps end at every takeover (with the default 4 ms delay and 5 ms period: steps
of 2, 2 and 1 ms); the stops inside a step are integrated with references chosen so that
the step integrates the reference exactly (:meth:`ServoBank.stage_references`), or the
steps end there too (``servo_events="all"``: the order of the method is kept for a smooth
motion, at about twice the cost). The deadband and the torque saturation are kinks in the
state (Lipschitz): with them the full model converges irregularly, at first to second
order (measured), not at fourth. The fourth order holds with the servos locked, or with
every kink a step end and neither deadband nor saturation (tests/stewart_model/test_dynamics.py).
Semi-implicit Euler (``integrator="euler"``, first order) is kept for comparison.

Accuracy of the default over 1 s, for tilts of 0.15 rad at 3 Hz, 10 mm of heave and
translation, yaw and their mixes: the ball within 1.2 um of the exact reduced ball model
driven by the plate motion the full model produced (:mod:`stewart.validation.exact_replay`;
semi-implicit Euler at 1 ms: 0.07 to 1.5 mm), and within 5 to 42 um of the converged
solution (every kink a step end, 0.25 ms).

Lift-off: when the rolling contact would have to pull the ball, the ball is released and
flies freely; the event is logged (:attr:`Simulator.events`), never hidden. When it comes
back to the surface, an inelastic impact re-attaches it. A ball that rolls over the
plate's edge is released for good ("off the plate"). Contact events are detected at the
ends of the steps.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin

from stewart.dynamics.integrators import ConfigurationChart, rk4_step
from stewart.dynamics.platform import DynamicsSettings, PlatformDynamics
from stewart.dynamics.servo import ServoBank
from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import StewartModel

#: The integration methods of :class:`Simulator` (see :class:`SimulationSettings`).
INTEGRATORS = ("rk4", "euler")
#: Where the steps end besides the control ticks (see :class:`SimulationSettings`).
SERVO_EVENTS = ("switches", "all", "ticks")


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of :class:`Simulator`.

    Attributes:
        control_dt: period of the servo commands [s] (5 ms: the thesis's 200 Hz).
        physics_dt: the longest integration step [s]: each control period is cut at the
            servo events (``servo_events``) and each piece into equal steps no longer
            than this.
        integrator: ``"rk4"`` (classical Runge-Kutta on the configuration space, fourth
            order) or ``"euler"`` (semi-implicit, first order; the servo reference of
            the step's end held over the step).
        servo_events: where steps end besides the ticks: ``"switches"`` (where a delayed
            command takes over; a rate-limited reference reaching its command inside a
            step is integrated exactly by :meth:`ServoBank.stage_references`), ``"all"``
            (there too: every kink of the servo references ends a step; the order of the
            method is kept, about twice the cost) or ``"ticks"`` (nowhere else: every kink
            by the stage references; a third cheaper, less accurate).
        servo_model: ``"servo"`` (the servo model drives the cranks), ``"free"`` (no
            torque: the mechanism is passive) or ``"locked"`` (servo joints keep their
            angle: huge armature, for tests).
        servo_offsets: per-servo zero offsets [rad], (6,): the crank sits at
            ``command + offset`` (a mis-calibrated servo horn).
        plate_angle_offset: constant offset ``(d_alpha, d_beta)`` [rad] that
            :meth:`Simulator.command_pose` adds to every commanded plate pose (the thesis's
            "static offset to the angles of the plate", section V-B).
        dynamics: settings of the constrained dynamics (base tilt, gravity, Baumgarte).
        contact_refresh: evaluations of the dynamics between updates of the contact's
            response matrix (three solves with the loops' factorisation). 1 (the default)
            is exact; 0 means about once per control period, not accurate: the ball's
            part of the response is expressed in the ball's own rotating frame and goes
            stale as it rolls (0.3 mm of drift over 0.1 s against the exact reduced model).
        project_every: physics steps between projections of the configuration onto the
            loop closures (a warm FK solve: the ball and servos stay, the passive joints
            and the plate move by the drift); 0: once per control period; -1: never
            (Baumgarte stabilisation only).
        project_tolerance: a projection happens only where the loop residual exceeds this
            [m]. Baumgarte stabilisation bounds the drift (RK4 at 5 ms: 0.2 um, at 2.5 ms:
            10 nm; semi-implicit Euler at 1 ms: 5 um); a projection moves the state and
            makes the next step evaluate the dynamics afresh.
    """

    control_dt: float = 0.005
    physics_dt: float = 0.0025
    integrator: str = "rk4"
    servo_events: str = "switches"
    servo_model: str = "servo"
    servo_offsets: tuple[float, ...] = (0.0,) * 6
    plate_angle_offset: tuple[float, float] = (0.0, 0.0)
    dynamics: DynamicsSettings = field(default_factory=DynamicsSettings)
    contact_refresh: int = 1
    project_every: int = 0
    project_tolerance: float = 1e-6

    def __post_init__(self) -> None:
        if not 1e-4 <= self.control_dt <= 0.1:
            raise InputError(f"control_dt = {plain(self.control_dt)} s: allowed [1e-4, 0.1]")
        if not 1e-5 <= self.physics_dt <= 0.1:
            raise InputError(f"physics_dt = {plain(self.physics_dt)} s: allowed [1e-5, 0.1]")
        if self.integrator not in INTEGRATORS:
            raise InputError(f"integrator = {plain(self.integrator)}: allowed "
                             f"{', '.join(map(repr, INTEGRATORS))}")
        if self.servo_events not in SERVO_EVENTS:
            raise InputError(f"servo_events = {plain(self.servo_events)}: allowed "
                             f"{', '.join(map(repr, SERVO_EVENTS))}")
        if self.servo_model not in ("servo", "free", "locked"):
            raise InputError(f"servo_model = {plain(self.servo_model)}: allowed 'servo', 'free', "
                             "'locked'")
        if not 0.0 <= self.project_tolerance <= 1e-3:
            raise InputError(f"project_tolerance = {self.project_tolerance!r} m: allowed "
                             "[0, 1e-3]")
        if len(self.servo_offsets) != 6 or not all(abs(o) < 0.2 for o in self.servo_offsets):
            raise InputError(f"servo_offsets = {plain(self.servo_offsets)}: allowed 6 angles in "
                             "(-0.2, 0.2) rad")

    @property
    def substeps(self) -> int:
        """Steps per control period without servo events."""
        return max(1, math.ceil(self.control_dt / self.physics_dt - 1e-9))

    @property
    def contact_refresh_steps(self) -> int:
        """Evaluations between contact-response updates (0: about one control period)."""
        return self.contact_refresh or self.substeps

    def describe(self) -> str:
        """The method and step in words, for CSV headers and reports."""
        method = ("RK4 (fourth order)" if self.integrator == "rk4"
                  else "semi-implicit Euler (first order)")
        events = {"all": "ending at every servo reference kink",
                  "switches": "ending at every servo command takeover",
                  "ticks": "ending at the ticks"}[self.servo_events]
        return (f"{method}, steps of at most {self.physics_dt * 1e3:g} ms {events}, control "
                f"period {self.control_dt * 1e3:g} ms")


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
        self._chart = ConfigurationChart(stewart)
        self._tau = np.zeros(stewart.model.nv)
        #: Evaluations of the dynamics so far (the cost of the integration).
        self.evaluations = 0
        self._ticks = 0
        self._steps = 0
        self._start: tuple | None = None
        #: When a list: every physics step appends ``(t, q (nq,), v (nv,), a (nv,))`` at its
        #: end (the state after the step and its accelerations), for replays
        #: (:mod:`validation.exact_replay`).
        self.step_log: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] | None = None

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
        self._ticks = self._steps = 0
        self._start = None
        return self.observe()

    # ------------------------------------------------------------------ stepping
    def _torques(self, q: np.ndarray, v: np.ndarray, reference: np.ndarray | None
                 ) -> np.ndarray:
        tau = self._tau             # (zero but at the servos; read by the next solve only)
        if self.settings.servo_model == "servo":
            servos = self.servos
            ref = servos.reference if reference is None else reference
            tau[self.idx.servo_v] = servos.torque_list(
                ref.tolist(), q[self.idx.servo_q].tolist(), v[self.idx.servo_v].tolist())
        return tau

    def _acceleration(self, q: np.ndarray, v: np.ndarray,
                      reference: np.ndarray | None = None, force: bool = True
                      ) -> np.ndarray:
        """Accelerations (nv,); the servos follow ``reference`` (default: the current one).

        ``force``: keep the contact force (``last_force``; the stages inside a step skip it).
        """
        a, contact_force = self.dynamics.accelerations(
            q, v, self._torques(q, v, reference), self.contact, force)
        if force:
            self.last_force = contact_force
        self.evaluations += 1
        return a

    def _physics_step(self, dt: float) -> None:
        """One step from ``t`` to ``t + dt``."""
        model = self.dynamics.model
        q, v, t = self.q, self.v, self.t
        servos = self.servos
        if self.settings.integrator == "euler":
            # Semi-implicit Euler, the servo reference of the step's end held over it.
            servos.advance_to(t + dt)
            a = self._acceleration(q, v)
            v = v + dt * a
            q = pin.integrate(model, q, dt * v)
            self._start = None
        else:
            start = self._start
            a0 = start[2] if start is not None and start[0] is q and start[1] is v else None
            refs = servos.stage_references(dt)
            stage_refs = (refs[0], refs[1], refs[1], refs[2])
            q, v = rk4_step(self._chart, lambda q_, v_, i: self._acceleration(
                q_, v_, stage_refs[i], force=False), q, v, dt, a0)
            servos.advance_to(t + dt)
            # The force at the step's end (lift-off) and the next step's first stage.
            self._start = (q, v, self._acceleration(q, v))
        self.q, self.v = q, v
        self.t = t + dt
        self._contact_events()
        if self.step_log is not None:
            if self._start is not None and self._start[0] is self.q and \
                    self._start[1] is self.v:
                a_end = self._start[2]
            else:       # (Euler, or after an event: one more evaluation)
                a_end = self.accelerations()
            self.step_log.append((self.t, self.q.copy(), self.v.copy(), a_end.copy()))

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
        else:
            return
        self._start = None          # the contact changed: the next step evaluates afresh

    def _off_plate(self) -> bool:
        rel = self.dynamics.ball_in_plate(self.q)
        half_x, half_y = 0.5 * np.array(self.stewart.params.plate_size)
        return bool(abs(rel[0]) > half_x or abs(rel[1]) > half_y)

    def _step_ends(self, t_end: float) -> list[float]:
        """The ends of the physics steps from ``t`` to ``t_end`` (no command takes over).

        With ``servo_events="all"`` the interval is split where a reference reaches its
        command, and each piece into equal steps of at most ``physics_dt``.
        """
        marks = [self.t]
        if self.settings.servo_events == "all" and self.settings.servo_model == "servo":
            for when in self.servos.arrivals(t_end).tolist():
                if when - marks[-1] > 1e-7 and t_end - when > 1e-7:  # (no 0.1 us steps)
                    marks.append(when)
        marks.append(t_end)
        ends = []
        h_max = self.settings.physics_dt
        for a, b in itertools.pairwise(marks):
            n = max(1, math.ceil((b - a) / h_max - 1e-9))
            ends += [a + (b - a) * k / n for k in range(1, n)] + [b]
        return ends

    def _integrate_to(self, t_end: float) -> None:
        """Integrate to ``t_end`` [s], stopping where a delayed servo command takes over."""
        self.servos.advance_to(self.t)
        split = self.settings.servo_model == "servo" and self.settings.servo_events != "ticks"
        while self.t < t_end - 1e-12:
            stop = min(t_end, self.servos.next_switch()) if split else t_end
            if stop <= self.t + 1e-12:
                stop = t_end
            for end in self._step_ends(stop):
                self._physics_step(end - self.t)
                self.t = end
                self._steps += 1
                every = self.settings.project_every
                if every > 0 and self._steps % every == 0:
                    self._project()

    def step(self, servo_command: np.ndarray | None = None) -> Observation:
        """Apply one servo command and integrate one control period.

        Args:
            servo_command: crank angles [rad], (6,), or None to keep the last command.
        """
        if servo_command is not None:
            # A servo with a zero offset puts its crank at command + offset.
            self.servos.command(self.t, np.asarray(servo_command, float) + self.offsets)
        self._ticks += 1
        self._integrate_to(self._ticks * self.settings.control_dt)
        if self.settings.project_every == 0:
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
        start = self._start
        if start is not None and start[0] is self.q:
            drift = self.dynamics.last_loop_residual()   # (the last evaluation was here)
        else:
            drift = self.loop_residual()
        if drift <= self.settings.project_tolerance:
            return
        # Assembly only: the projection restores the loops; judging limits is not its job.
        fk = self.kinematics.forward(self.q[self.idx.servo_q], q_init=self.q,
                                     check_limits=False)
        if fk.found:
            ball_q = self.q[self.idx.ball_q].copy()
            self.q = fk.q
            self.q[self.idx.ball_q] = ball_q
            self._start = None

    # ------------------------------------------------------------------ outputs
    def accelerations(self) -> np.ndarray:
        """Joint accelerations (nv,) in the current state (the last contact force kept)."""
        force = self.last_force
        a = self._acceleration(self.q, self.v)
        self.last_force = force
        return a

    def observe(self) -> Observation:
        q, v = self.q, self.v
        placement_plate = pin.XYZQUATToSE3(q[self.idx.plate_q])
        rot = placement_plate.rotation
        centre = placement_plate.actInv(q[self.idx.ball_q[:3]])
        v_plate = v[self.idx.plate_v]
        # d/dt of the ball centre's plate coordinates: R^T (v_ball - v_plate point).
        ball_rot = pin.XYZQUATToSE3(q[self.idx.ball_q]).rotation
        v_ball = ball_rot @ v[self.idx.ball_v[:3]]
        wx, wy, wz = v_plate[3:].tolist()
        cx, cy, cz = centre.tolist()
        v_point = rot @ (v_plate[:3] + np.array([wy * cz - wz * cy, wz * cx - wx * cz,
                                                 wx * cy - wy * cx]))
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
