"""The fail-safe between the controller and the wire: command guard and watchdog.

:class:`CommandGuard` is the last guard before the wire. Every servo command passes it:

1. not six finite numbers -> the last command is held;
2. clamped to the crank limits (the platform's and the firmware's, per servo);
3. slew-limited: the step from the last command is scaled down (same direction for all
   six servos) so that no servo moves faster than ``slew_fraction * max_speed``;
4. a command that steps 1-3 changed is checked by forward kinematics (warm-started) and
   the one reachability rule that IK, FK and the workspace study apply
   (:meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration`: assembly in the home
   mode, servo, universal- and spherical-joint limits, collisions): if the configuration
   is not reachable, the last command is held.

So only commands that are reachable, within the limits and the speed, reach the wire.

:class:`Watchdog` is the state machine of the link's health, fed once per measurement or
timeout: ``ARMED`` (the controller drives) -> ``HOLD`` (no valid measurement for
``watchdog_timeout``: the last command is held) -> ``LEVEL`` (after ``level_after`` more,
or when the ball is lost for ``contact_loss_ticks`` readings: the plate slews to level);
back to ``ARMED`` only after ``rearm_ticks`` good measurements in a row.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

import numpy as np

from stewart import geometry as geo
from stewart.control.calibrated import level_plate_angles
from stewart.exceptions import InputError
from stewart.hil.servo_map import ServoMap
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import SolverSettings
from stewart.model import build_model
from stewart.params import PlatformParams


@dataclass(frozen=True)
class FailSafeSettings:
    """Settings of :class:`CommandGuard` and :class:`Watchdog`.

    Attributes:
        watchdog_timeout: no valid measurement for this long -> hold [s].
        level_after: time in hold before the plate moves to level [s].
        rearm_ticks: good measurements in a row needed to re-arm (and to start).
        contact_loss_ticks: readings without contact in a row that count as ball lost.
        slew_fraction: fraction of the servos' ``max_speed`` the guard allows, (0, 1].
        film_margin: a position this far beyond the film's half size is not sane [m].
        verify_all: check every command by forward kinematics, not only modified ones.
    """

    watchdog_timeout: float = 0.020
    level_after: float = 0.100
    rearm_ticks: int = 40
    contact_loss_ticks: int = 3
    slew_fraction: float = 0.8
    film_margin: float = 0.005
    verify_all: bool = False

    def __post_init__(self) -> None:
        if not 0.006 <= self.watchdog_timeout <= 1.0:
            raise InputError(f"watchdog_timeout = {self.watchdog_timeout!r} s: allowed "
                             "[0.006, 1] s (more than one 5 ms period)")
        if not 0.0 <= self.level_after <= 10.0:
            raise InputError(f"level_after = {self.level_after!r} s: allowed [0, 10] s")
        if not 1 <= self.rearm_ticks <= 10_000:
            raise InputError(f"rearm_ticks = {self.rearm_ticks!r}: allowed 1 .. 10000")
        if not 1 <= self.contact_loss_ticks <= 1000:
            raise InputError(f"contact_loss_ticks = {self.contact_loss_ticks!r}: allowed "
                             "1 .. 1000")
        if not 0.0 < self.slew_fraction <= 1.0:
            raise InputError(f"slew_fraction = {self.slew_fraction!r}: allowed (0, 1]")
        if not 0.0 <= self.film_margin <= 0.05:
            raise InputError(f"film_margin = {self.film_margin!r} m: allowed [0, 0.05] m")


# Guard flags (bit mask, logged per tick).
NONFINITE, CLAMPED, SLEWED, UNREACHABLE = 1, 2, 4, 8


class CommandGuard:
    """Bounds, slew-limits and verifies servo commands (physical crank angles).

    Args:
        params: the platform (crank limits, max speed, geometry for the FK check).
        servo_map: the firmware mapping (its limits tighten the crank limits).
        settings: fail-safe settings.
        dt: time between commands [s] (the slew step is ``slew * max_speed * dt``).

    Attributes:
        level: servo angles of the pose that is level in the world [rad], (6,): home, with
            the plate angles that cancel the parameter file's base tilt
            (:func:`stewart.control.calibrated.level_plate_angles`; home itself on an
            untilted base): the pose a ball rests on, where the exit and the watchdog go.
        last: the last command that passed [rad], (6,) (starts at ``level``).
        low, high: per-servo crank limits [rad], (6,).
    """

    def __init__(self, params: PlatformParams, servo_map: ServoMap,
                 settings: FailSafeSettings | None = None, dt: float = 0.005) -> None:
        self.params = params
        self.settings = settings or FailSafeSettings()
        self.offsets = params.servo_zero_offsets_array
        self.low, self.high = servo_map.crank_limits(params, self.offsets)
        self.max_step = self.settings.slew_fraction * params.servo.max_speed * dt
        pose_level_in_base = geo.home_pose(params)
        pose_level_in_base[4], pose_level_in_base[3] = level_plate_angles(params)
        ik = analytic_ik(params, pose_level_in_base)
        if not ik.found[0]:
            raise InputError("the level pose (home, levelled against the base tilt "
                             f"{params.base_tilt} rad) is not reachable with these "
                             "parameters")
        self.level = ik.servo_angles[0].copy()
        # found = reachable: check_configuration with the limits and the collisions.
        self.kinematics = Kinematics(build_model(params),
                                     SolverSettings(check_limits=True, check_collisions=True))
        fk = self.kinematics.forward(self.level)
        self._q = fk.q
        self.last = self.level.copy()
        self.count = {"nonfinite": 0, "clamped": 0, "slewed": 0, "unreachable": 0}

    def reset(self, angles: np.ndarray | None = None) -> None:
        """Take ``angles`` (default level) as the servos' present command."""
        self.last = self.level.copy() if angles is None else np.array(angles, float)
        fk = self.kinematics.forward(self.last)
        if fk.found:
            self._q = fk.q

    def __call__(self, requested: np.ndarray) -> tuple[np.ndarray, int]:
        """The command to send for ``requested`` [rad], (6,), and the guard's flags."""
        flags = 0
        cmd = np.asarray(requested, dtype=float)
        if cmd.shape != (6,) or not np.all(np.isfinite(cmd)):
            self.count["nonfinite"] += 1
            return self.last.copy(), NONFINITE
        clipped = np.clip(cmd, self.low, self.high)
        if np.any(clipped != cmd):
            flags |= CLAMPED
            self.count["clamped"] += 1
        delta = clipped - self.last
        biggest = float(np.max(np.abs(delta)))
        if biggest > self.max_step:
            clipped = self.last + delta * (self.max_step / biggest)
            flags |= SLEWED
            self.count["slewed"] += 1
        if flags or self.settings.verify_all:
            fk = self.kinematics.forward(clipped, q_init=self._q)
            if not fk.found:
                self.count["unreachable"] += 1
                return self.last.copy(), flags | UNREACHABLE
            self._q = fk.q
        self.last = clipped
        return clipped.copy(), flags

    def toward_level(self) -> tuple[np.ndarray, int]:
        """One slew-limited step toward the level pose."""
        return self(self.level)


class State(IntEnum):
    """The watchdog's states (logged as numbers)."""

    STARTING = 0  #: waiting for the first run of good measurements; nothing moves
    ARMED = 1     #: the controller drives the servos
    HOLD = 2      #: measurements stopped: the last command is held
    LEVEL = 3     #: the plate slews to level and stays there until re-armed


class Watchdog:
    """Link and ball health -> whether the controller may drive (see the module docstring).

    Args:
        settings: fail-safe settings.

    Attributes:
        state: the current :class:`State`.
        good_run: good measurements in a row.
        trips: how often the controller was taken off (HOLD or LEVEL from ARMED).
        rearms: how often it was given back.
    """

    def __init__(self, settings: FailSafeSettings | None = None) -> None:
        self.settings = settings or FailSafeSettings()
        self.state = State.STARTING
        self.good_run = 0
        self.no_contact = 0
        self.last_good: float | None = None
        self.trips = 0
        self.rearms = 0
        self.rearmed = False

    def trip(self, to: State) -> None:
        """Take the servos from the controller: to HOLD or LEVEL (counted once from ARMED).

        The run of good measurements starts again: whatever took the servos away, the
        controller gets them back only after ``rearm_ticks`` good measurements from now.
        """
        if self.state == State.ARMED:
            self.trips += 1
        self.state = to
        self.good_run = 0

    def measurement(self, now: float, good: bool, contact: bool) -> State:
        """A measurement arrived at ``now`` [s]: ``good`` (sane and with contact) or not."""
        s = self.settings
        self.no_contact = 0 if contact else self.no_contact + 1
        if good:
            self.last_good = now
            self.good_run += 1
            if self.state != State.ARMED and self.good_run >= s.rearm_ticks:
                if self.state != State.STARTING:
                    self.rearms += 1
                self.rearmed = True
                self.state = State.ARMED
        else:
            self.good_run = 0
            if self.no_contact >= s.contact_loss_ticks and self.state != State.STARTING:
                self.trip(State.LEVEL)
        return self.check(now)

    def check(self, now: float) -> State:
        """Advance on time alone (no measurement): hold, then level."""
        s = self.settings
        if self.state in (State.ARMED, State.HOLD) and self.last_good is not None:
            quiet = now - self.last_good
            if quiet >= s.watchdog_timeout + s.level_after:
                self.trip(State.LEVEL)
            elif quiet >= s.watchdog_timeout and self.state == State.ARMED:
                self.trip(State.HOLD)
        return self.state

    def take_rearmed(self) -> bool:
        """True once after each change to ARMED."""
        out, self.rearmed = self.rearmed, False
        return out
