"""What the closed-loop solvers take and return: settings, results, the reachability verdict.

:class:`SolverSettings` configures the damped Newton of :mod:`stewart.kinematics.loops`;
:class:`FKResult` and :class:`IKResult` are what :meth:`~stewart.kinematics.closed_loop.
Kinematics.forward` and :meth:`~stewart.kinematics.closed_loop.Kinematics.inverse` return;
:class:`Reachability` is the verdict of the one reachability rule,
:meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration`, over the rules of
:class:`Rule`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum, IntFlag

import numpy as np

from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.kinematics.collision import BASE_PAIR_CATEGORIES, DEFAULT_PAIR_CATEGORIES


class Rule(IntEnum):
    """The rules of reachability, in the order :meth:`Kinematics.check_configuration` applies.

    A verdict names the first one violated (``REACHABLE``: none).
    """

    REACHABLE = 0
    LOOP = 1             #: the loops do not close in the home assembly mode
    SERVO = 2            #: a crank angle is outside [angle_min, angle_max]
    UNIVERSAL = 3        #: a universal-joint axis bends beyond its limit
    SPHERICAL = 4        #: a rod-end ball joint tilts beyond its cone
    COLLISION = 5        #: two bodies that must not touch intersect


class RuleFlag(IntFlag):
    """Bit mask of every rule a configuration violates.

    ``LOOP`` stands alone when the loops do not close in the home mode (the joint limits
    are then meaningless).
    """

    NONE = 0
    LOOP = 1
    SERVO = 2
    UNIVERSAL = 4
    SPHERICAL = 8
    COLLISION = 16


#: Short names of the rules 1..5, as the CLI's JSON and the workspace study print them.
RULE_NAMES = ("reachable", "loop", "servo", "universal", "spherical", "collision")

#: Largest loop residual [m] at which a configuration counts as assembled (the solvers
#: converge to 1e-11 m; the workspace study's threshold).
CLOSURE_TOLERANCE = 1e-9

#: Collision pairs checked by default: the workspace study's default set (its
#: ``check_base_contacts`` on), so that a solver and the study agree.
REACHABILITY_PAIR_CATEGORIES = DEFAULT_PAIR_CATEGORIES + BASE_PAIR_CATEGORIES


@dataclass(frozen=True)
class Reachability:
    """Verdict of :meth:`Kinematics.check_configuration` on one configuration.

    Attributes:
        rule: the first rule violated (:class:`Rule`), ``Rule.REACHABLE`` when none.
        flags: every rule violated (:class:`RuleFlag` bits; ``LOOP`` alone when the loops
            do not close in the home mode).
        reason: a sentence naming the rule, the leg, the angle and the limit ("" when
            reachable).
        leg: thesis number (1-6) of the first offending leg, or ``None`` (reachable, or a
            rule without one leg: the loops do not close at all).
        closed: the loops close to :data:`CLOSURE_TOLERANCE`, whatever the mode.
        home_mode: every leg is in its home working mode (the sign of its IK Jacobian
            block's determinant is home's); False when not closed.
        residual: largest loop residual [m].
        usage: the angles the limits apply to (see :meth:`Kinematics.joint_usage`), or
            ``None`` when the loops do not close in the home mode.
        colliding: the first colliding pair of geometry names, or ``None``.
    """

    rule: Rule
    flags: int
    reason: str
    leg: int | None
    closed: bool
    home_mode: bool
    residual: float
    usage: dict[str, np.ndarray] | None = None
    colliding: tuple[str, str] | None = None

    @property
    def reachable(self) -> bool:
        """No rule is violated."""
        return self.rule == Rule.REACHABLE


@dataclass(frozen=True)
class SolverSettings:
    """Settings of the loop-closure Newton solver.

    Attributes:
        tolerance: convergence threshold on the Euclidean norm of the 18 loop residuals,
            which bounds every loop's residual [m].
        max_iterations: iteration cap (each iteration is one Jacobian and one solve).
        max_step: largest step in any coordinate of v per iteration [rad or m].

        damping: initial Levenberg-Marquardt damping when a Newton step is rejected.
        check_limits: IK and FK report configurations that
            :meth:`Kinematics.check_configuration` rejects (home assembly mode, servo and
            passive-joint limits, collisions) as not found; off, ``found`` means only that
            the loops closed in the starting mode.
        check_collisions: with ``check_limits``, also reject collisions between bodies
            that must not touch (coal, the pairs of :data:`REACHABILITY_PAIR_CATEGORIES`;
            about 50 us a configuration, see the README).
        mode_check_distance: forward kinematics checks its assembly mode at the end when
            the unknowns moved more than this from the start [rad or m], or when the start
            was close to singular; a smaller move cannot cross a singularity of a
            well-conditioned start (0 checks every solve). Inverse kinematics checks every
            leg's working mode on every solve (six 3x3 determinants, cheap).
    """

    tolerance: float = 1e-11
    max_iterations: int = 60
    max_step: float = 0.15
    damping: float = 1e-6
    check_limits: bool = True
    mode_check_distance: float = 0.02
    check_collisions: bool = True

    def __post_init__(self) -> None:
        if not 0 < self.tolerance < 1e-3:
            raise InputError(f"tolerance = {plain(self.tolerance)} m: allowed (0, 1e-3)")
        if not 1 <= self.max_iterations <= 10_000:
            raise InputError(f"max_iterations = {plain(self.max_iterations)}: allowed [1, 10000]")
        if not 0 < self.max_step <= 1.0:
            raise InputError(f"max_step = {plain(self.max_step)}: allowed (0, 1]")


@dataclass(frozen=True)
class FKResult:
    """Result of forward kinematics.

    Attributes:
        found: the servo angles are reachable: the loops closed in the starting assembly
            mode and, with ``SolverSettings.check_limits``, the configuration passes
            :meth:`Kinematics.check_configuration` (as :class:`IKResult`'s ``found``).
        pose: plate pose ``[x, y, z, alpha, beta, gamma]`` in the base frame (6,) (where
            the loops closed even when not found; the best attempt otherwise).
        q: full configuration (nq,), usable as the next warm start.
        residual: largest loop-closure residual [m].
        iterations: Newton iterations used.
        reason: why not found ("" when found).
        solve_time: wall time of the solve [s].
        loops_closed: the six loops closed (in the starting assembly mode), whatever the
            joint limits say; ``found`` adds the limits.
        leg: thesis number (1-6) of the first offending leg, or ``None``.
        rule: the first rule violated (:class:`Rule`), ``Rule.REACHABLE`` when found.
    """

    found: bool
    pose: np.ndarray
    q: np.ndarray
    residual: float
    iterations: int
    reason: str = ""
    solve_time: float = 0.0
    loops_closed: bool = False
    leg: int | None = None
    rule: Rule = Rule.REACHABLE


@dataclass(frozen=True)
class IKResult:
    """Result of inverse kinematics.

    Attributes:
        found: the pose is reachable: loops closed, within servo and passive-joint limits.
        servo_angles: crank angles (6,) [rad] in the project convention; NaN-free even when
            not found (then the best attempt, never to be sent to a servo).
        q: full configuration (nq,).
        residual: largest loop-closure residual [m].
        iterations: Newton iterations used.
        reason: why not found, naming the leg and by how much ("" when found).
        leg: thesis number (1-6) of the first offending leg, or ``None``.
        solve_time: wall time of the solve [s].
        loops_closed: the six loops closed (in the starting assembly mode), whatever the
            joint limits say; ``found`` adds the limits.
        rule: the first rule violated (:class:`Rule`), ``Rule.REACHABLE`` when found.
    """

    found: bool
    servo_angles: np.ndarray
    q: np.ndarray
    residual: float
    iterations: int
    reason: str = ""
    leg: int | None = None
    solve_time: float = 0.0
    loops_closed: bool = False
    rule: Rule = Rule.REACHABLE

    def raise_if_not_found(self) -> IKResult:
        """Return ``self`` when found, else raise :class:`UnreachablePoseError`."""
        if not self.found:
            raise UnreachablePoseError(self.reason)
        return self
