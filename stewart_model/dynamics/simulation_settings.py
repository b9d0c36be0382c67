"""The settings of the full model's simulator: steps, integrator, servo events, projections.

:class:`SimulationSettings` is a frozen dataclass validated in ``__post_init__``; its
fields are explained one by one below, the methods they select in
:mod:`stewart.dynamics.simulator`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from stewart.dynamics.platform import DynamicsSettings
from stewart.exceptions import InputError, plain

#: The integration methods of the simulator (see :class:`SimulationSettings`).
INTEGRATORS = ("rk4", "euler")
#: Where the steps end besides the control ticks (see :class:`SimulationSettings`).
SERVO_EVENTS = ("switches", "all", "ticks")


@dataclass(frozen=True)
class SimulationSettings:
    """Settings of :class:`~stewart.dynamics.simulator.Simulator`.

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
