"""Closed-loop forward and inverse kinematics with Pinocchio's constraint Jacobians.

Both solvers are the same damped Newton / Levenberg-Marquardt iteration on the 18 loop
residuals (six 3-D point constraints, ``PointAnchorConstraintModel``), over a different
set of unknowns:

* forward kinematics: the servo angles are fixed; the 12 universal-joint angles and the
  plate's 6 free-flyer coordinates are solved for;
* inverse kinematics: the plate pose is fixed; the 6 servo and 12 universal-joint angles
  are solved for.

Steps are capped (a trust region in v-space) and a step that does not reduce the residual
is retried with more damping, so the iteration stays in the assembly mode it starts from.
The solvers check that it did (the sign of the Jacobian's determinant per leg is kept, no
universal joint flips) and report ``found=False`` otherwise, never a pose of another mode.

Whether a configuration is *reachable* is decided by one function,
:meth:`Kinematics.check_configuration`, which both solvers call on their result (with
``SolverSettings.check_limits``), and which the workspace study and the hardware's command
guard call too: the first rule a configuration violates, in the order loop closure (in the
home assembly mode, leg by leg), servo limits, universal-joint limits, spherical-joint
limits, collision (:class:`Rule`).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from enum import IntEnum, IntFlag

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.calibration.kinematics import leg_length_forward
from stewart.checks import finite_vector
from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.kinematics.collision import (
    BASE_PAIR_CATEGORIES,
    DEFAULT_PAIR_CATEGORIES,
    CollisionChecker,
)
from stewart.model import StewartModel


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

# The solver's reason for a closed solution with a universal joint past 90 degrees; with
# the limits checked this is a universal-joint violation, not a loop failure.
_FOLDED = "converged with a universal joint folded over"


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


@dataclass
class _Workspace:
    data: pin.Data
    constraint_datas: list
    dv: np.ndarray
    jacobian: np.ndarray
    residual: np.ndarray = field(default_factory=lambda: np.zeros(18))


class Kinematics:
    """Forward/inverse kinematics and Jacobians of one :class:`StewartModel`.

    Holds its own Pinocchio data: one instance per thread.

    Args:
        stewart: the platform model.
        settings: solver settings.
        collision_checker: the collision checker :meth:`check_configuration` uses (default:
            one built on first use with :data:`REACHABILITY_PAIR_CATEGORIES`).
    """

    def __init__(self, stewart: StewartModel, settings: SolverSettings | None = None,
                 collision_checker: CollisionChecker | None = None) -> None:
        self.stewart = stewart
        self.settings = settings or SolverSettings()
        self.model = stewart.model
        data, cds = stewart.create_data()
        self._ws = _Workspace(data=data, constraint_datas=cds, dv=np.zeros(self.model.nv),
                              jacobian=np.zeros((18, self.model.nv)))
        legs = np.arange(6)
        self._ik_block_rows = (3 * legs[:, None, None] + np.arange(3)[None, :, None])
        self._ik_block_cols = np.stack([legs, 6 + 2 * legs, 7 + 2 * legs], 1)[:, None, :]
        self._arange = np.arange(18)
        self._near_singular = False
        self._rod_joints = [self.model.getJointId(f"ujoint_{i}_b") for i in range(1, 7)]
        self._pairs = list(zip(stewart.constraint_models, cds, strict=True))
        p = stewart.params
        self._servo_limits = (p.servo.angle_min, p.servo.angle_max)
        # Home rod directions in the plate frame, for the spherical-joint cone check.
        rods0 = self._rod_directions(stewart.q_home)
        self._rod_home_in_plate = rods0 @ self._plate_rotation(stewart.q_home)
        self._checker = collision_checker
        idx = stewart.index
        cols = np.stack([idx.servo_v, idx.ujoint_v[0::2], idx.ujoint_v[1::2]], axis=1)
        self._leg_block_cols = cols[:, None, :]
        self._home_leg_signs = self._leg_mode_signs(stewart.q_home)
        if np.any(self._home_leg_signs == 0):
            raise InputError("the home configuration is singular for a leg (a zero "
                             "determinant of its IK Jacobian block)")

    # ------------------------------------------------------------------ residuals
    def residual(self, q: np.ndarray) -> np.ndarray:
        """Loop residuals (18,) [m]: per loop, the plate anchor seen from the rod tip.

        Leg ``i`` is rows ``3(i-1) .. 3i-1``, expressed in the rod-tip frame.
        """
        ws = self._ws
        pin.forwardKinematics(self.model, ws.data, q)
        return self._read_residual()

    def _read_residual(self) -> np.ndarray:
        ws = self._ws
        out = ws.residual
        for k, (cm, cd) in enumerate(self._pairs):
            cm.calc(self.model, ws.data, cd)
            out[3 * k:3 * k + 3] = cd.constraint_position_error
        return out

    def constraint_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Jacobian of :meth:`residual` with respect to ``v`` (18, nv).

        Columns follow Pinocchio's tangent space (free-flyer velocities in the local frame),
        the derivative being ``d residual(integrate(q, v)) / dv`` at ``v = 0``.
        """
        ws = self._ws
        pin.computeJointJacobians(self.model, ws.data, q)
        self._read_residual()
        return self._jacobian_rows()

    def _jacobian_rows(self) -> np.ndarray:
        """Constraint Jacobian (18, nv) at the configuration last evaluated."""
        ws = self._ws
        out = ws.jacobian
        for k, (cm, cd) in enumerate(self._pairs):
            out[3 * k:3 * k + 3] = cm.jacobian(self.model, ws.data, cd)
        return out

    def _evaluate(self, q: np.ndarray, with_jacobians: bool = True
                  ) -> tuple[np.ndarray, float]:
        """Residual (18,) and its Euclidean norm at ``q``; joint Jacobians on request."""
        if with_jacobians:
            pin.computeJointJacobians(self.model, self._ws.data, q)
        else:
            pin.forwardKinematics(self.model, self._ws.data, q)
        r = self._read_residual().copy()
        return r, math.sqrt(float(r @ r))

    # ------------------------------------------------------------------ the solver
    def _solve(self, q0: np.ndarray, unknowns_v: np.ndarray,
               reference: np.ndarray | None = None) -> tuple[np.ndarray, float, int, str]:
        """Damped Newton on the loop residuals over ``unknowns_v``.

        Newton steps reuse an LU factorisation while the residual contracts by 10x or more
        per step (chord steps); otherwise the Jacobian is refactorised at the current point,
        and a step that still fails is retried with Levenberg-Marquardt damping.

        Args:
            q0: the starting configuration, with the fixed coordinates at their targets.
            unknowns_v: the v-indices solved for.
            reference: the assembled configuration the solve starts from (before the
                targets were written into ``q0``): its assembly mode is the one the result
                must have, and its Jacobian serves the first Newton step. If it does not
                close its loops (residual above 1e-6 m), ``q0`` is the reference.

        Returns:
            ``(q, residual norm, iterations, reason)``, reason "" when converged.
        """
        s = self.settings
        model = self.model
        dv_full = self._ws.dv
        q = q0.copy()
        signs0 = None
        lu = piv = None
        self._near_singular = False
        if reference is not None and self._evaluate(reference)[1] <= 1e-6:
            jac = self._jacobian_rows()[:, unknowns_v]
            lu, piv, info = lapack.dgetrf(jac)
            signs0 = self._mode_signs(jac, lu, piv, unknowns_v, reference)
            pivots = np.abs(np.diag(lu))
            self._near_singular = bool(pivots.min() < 1e-6 * pivots.max())
            if info != 0:
                lu = None
        else:
            reference = q0
        r, err = self._evaluate(q, with_jacobians=lu is None)
        at_q = lu is None  # whether the Pinocchio data (with joint Jacobians) is at q
        new_factors = lu is not None  # factors not used for a step yet
        iterations = 0
        while err > s.tolerance and iterations < s.max_iterations:
            iterations += 1
            fresh = lu is None or new_factors
            new_factors = False
            if lu is None:
                if not at_q:
                    self._evaluate(q)
                jac = self._jacobian_rows()[:, unknowns_v]
                lu, piv, info = lapack.dgetrf(jac)
                if signs0 is None:
                    signs0 = self._mode_signs(jac, lu, piv, unknowns_v, q)
                    pivots = np.abs(np.diag(lu))
                    self._near_singular = bool(pivots.min() < 1e-6 * pivots.max())
                if info != 0:  # singular: go straight to damped steps
                    lu = None
            if lu is not None:
                step = lapack.dgetrs(lu, piv, -r)[0]
                q_try, r_try, err_try = self._try_step(q, step, unknowns_v, dv_full)
                at_q = False
                if err_try <= s.tolerance or err_try < (0.1 if not fresh else 1.0) * err:
                    # Keep the factors (a chord step next) only where one chord step is
                    # predicted to finish (it contracts about as much as this step did);
                    # a fresh Newton step converges quadratically and costs little more.
                    contraction = err_try / err
                    if err_try * contraction > s.tolerance or contraction > 0.1:
                        lu = None
                    q, r, err = q_try, r_try, err_try
                    continue
                if not fresh:  # the chord step failed: refactorise at q
                    lu = None
                    continue
            # Levenberg-Marquardt: damped normal equations with growing damping.
            self._evaluate(q)
            self._near_singular = True  # a hard solve: always check the mode at the end
            jac = self._jacobian_rows()[:, unknowns_v]
            jt_j, jt_r = jac.T @ jac, jac.T @ r
            damping = s.damping * max(1.0, float(np.max(np.diag(jt_j))))
            for _ in range(30):
                step = np.linalg.solve(jt_j + damping * np.eye(jt_j.shape[0]), -jt_r)
                q_try, r_try, err_try = self._try_step(q, step, unknowns_v, dv_full)
                if err_try < err:
                    q, r, err = q_try, r_try, err_try
                    break
                damping *= 10.0
            else:
                return q, err, iterations, "the iteration stalled (no step reduces the residual)"
            lu = None
            at_q = False
        if err > s.tolerance:
            return q, err, iterations, f"no convergence in {iterations} iterations"
        moved = (np.max(np.abs(pin.difference(model, reference, q)[unknowns_v]))
                 if signs0 is not None else 0.0)
        is_ik = unknowns_v[0] == self.stewart.index.servo_v[0]
        if signs0 is not None and (is_ik or moved > s.mode_check_distance
                                   or self._near_singular):
            self._evaluate(q)
            jac = self._jacobian_rows()[:, unknowns_v]
            lu, piv, _ = lapack.dgetrf(jac)
            flipped = np.flatnonzero(self._mode_signs(jac, lu, piv, unknowns_v, q) != signs0)
            if flipped.size:
                return q, err, iterations, (
                    "converged to another assembly mode (the Jacobian's sign flipped"
                    + (f" for leg {int(flipped[0]) + 1})" if flipped.size < 6 else ")"))
        if np.any(np.abs(q[self.stewart.index.ujoint_q]) > np.pi / 2):
            return q, err, iterations, "converged with a universal joint folded over"
        return q, err, iterations, ""

    def _try_step(self, q: np.ndarray, step: np.ndarray, unknowns_v: np.ndarray,
                  dv_full: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        biggest = float(np.max(np.abs(step)))
        if biggest > self.settings.max_step:
            step = step * (self.settings.max_step / biggest)
        dv_full[:] = 0.0
        dv_full[unknowns_v] = step
        q_try = pin.integrate(self.model, q, dv_full)
        r_try, err_try = self._evaluate(q_try, with_jacobians=False)
        return q_try, r_try, err_try

    def _mode_signs(self, jac: np.ndarray, lu: np.ndarray, piv: np.ndarray,
                    unknowns_v: np.ndarray, q: np.ndarray) -> np.ndarray:
        """Assembly-mode signature: determinant signs, per leg for IK, global for FK.

        IK unknowns are ``[servo (6), ujoint (12)]`` and the Jacobian is block diagonal, one
        3x3 block per leg; FK couples every leg through the plate, so one global sign
        (from the LU factors) is repeated for every leg. Both are made blind to a folded
        universal joint (see :meth:`_fold_signs`): a fold is a universal-joint limit, not
        another working mode.
        """
        folds = self._fold_signs(q)
        if unknowns_v[0] == self.stewart.index.servo_v[0]:
            return folds * np.sign(np.linalg.det(jac[self._ik_block_rows,
                                                     self._ik_block_cols]))
        negatives = np.count_nonzero(np.diag(lu) < 0) + np.count_nonzero(piv != self._arange)
        return np.full(6, (-1.0 if negatives % 2 else 1.0) * float(np.prod(folds)))

    def _canonical(self, q: np.ndarray, reason: str) -> tuple[np.ndarray, str]:
        """``q`` with every universal joint as ``|b| <= pi/2`` (see :meth:`_fold_signs`).

        ``(a, b)`` and ``(a + pi, pi - b)`` are one physical state of the joint (the cross
        turned over, the rod rolled half a turn about its own axis): the solvers report the
        one with ``|b| <= pi/2``, on which the universal-joint limit is judged. A solver's
        "folded over" reason stays only where that one still bends past 90 degrees.
        """
        idx = self.stewart.index
        ia, ib = idx.ujoint_q[0::2], idx.ujoint_q[1::2]
        flip = np.cos(q[ib]) < 0.0
        if np.any(flip):
            q = q.copy()
            q[ia[flip]] = wrap_angle(q[ia[flip]] + np.pi)
            q[ib[flip]] = wrap_angle(np.pi - q[ib[flip]])
        if reason == _FOLDED and not np.any(np.abs(q[idx.ujoint_q]) > np.pi / 2):
            reason = ""
        return q, reason

    def _fold_signs(self, q: np.ndarray) -> np.ndarray:
        """Per leg, the sign of ``cos`` of its universal joint's second angle, shape (6,).

        The universal joint ``Rx(a) Ry(b)`` points the rod the same way at ``(a, b)`` and
        at ``(a + pi, pi - b)`` (the cross turned over): the same rods, cranks and plate.
        The leg's IK block determinant is ``cos(b)`` times the crank-rod factor, so it
        flips with the fold; multiplied by this sign it flips only where the crank and
        the rod pass their alignment, the leg's real change of working mode.
        """
        return np.sign(np.cos(q[self.stewart.index.ujoint_q[1::2]]))

    # ------------------------------------------------------------------ FK / IK
    def forward(self, servo_angles: np.ndarray | list, q_init: np.ndarray | None = None,
                check_limits: bool | None = None) -> FKResult:
        """Plate pose from six servo angles.

        Args:
            servo_angles: crank angles [rad], shape (6,).
            q_init: warm start (nq,), e.g. the ``q`` of the previous result; default home.
            check_limits: judge the result with :meth:`check_configuration` (default:
                ``SolverSettings.check_limits``); False for callers that need only the
                assembly (a simulator closing its loops again), never to judge a command.
        """
        t0 = time.perf_counter()
        q_servo = geo.check_servo_angles(servo_angles)[0]
        idx = self.stewart.index
        reference = self._start(q_init)
        q = reference.copy()
        q[idx.servo_q] = q_servo
        q, err, it, reason = self._solve(q, idx.fk_unknowns_v, reference)
        if reason and reason != _FOLDED and q_init is None:
            q, err, it_path, reason = self._forward_continuation(q_servo)
            it += it_path
            if reason and reason != _FOLDED:
                seeded = self._forward_from_leg_lengths(q_servo)
                if seeded is not None:
                    q, err, it_seed, reason = seeded
                    it += it_seed
        q, reason = self._canonical(q, reason)
        closed = not reason or reason == _FOLDED
        leg, rule = None, (Rule.REACHABLE if closed else Rule.LOOP)
        if closed and (self.settings.check_limits if check_limits is None else check_limits):
            verdict = self.check_configuration(q)
            leg, reason, rule = verdict.leg, verdict.reason, verdict.rule
        return FKResult(found=not reason, pose=self.stewart.plate_pose(q), q=q, residual=err,
                        iterations=it, reason=reason, solve_time=time.perf_counter() - t0,
                        loops_closed=closed, leg=leg, rule=rule)

    def _forward_continuation(self, q_servo: np.ndarray) -> tuple[np.ndarray, float, int, str]:
        """Cold FK by path following: servo angles from home to the target in adaptive steps.

        Each step is a warm-started solve checked against the assembled configuration it
        starts from, so the path stays in the home assembly mode; a failed step is halved.
        """
        idx = self.stewart.index
        q = self.stewart.q_home.copy()
        start = q[idx.servo_q].copy()
        span = float(np.max(np.abs(q_servo - start)))
        t, h, iterations = 0.0, min(1.0, 0.05 / max(span, 1e-12)), 0
        err, reason = float("inf"), "no continuation step"
        while t < 1.0:
            t_next = min(1.0, t + h)
            trial = q.copy()
            trial[idx.servo_q] = start + (q_servo - start) * t_next
            q_new, err, it, reason = self._solve(trial, idx.fk_unknowns_v, q)
            iterations += it
            if reason:
                h /= 2.0
                if h * span < 1e-4:
                    return q_new, err, iterations, (
                        f"no assembly in the home mode along the path from home ({reason} at "
                        f"{100 * t_next:.0f}% of the way)")
                continue
            q, t, h = q_new, t_next, min(1.0, 1.5 * h)
        return q, err, iterations, ""

    def _forward_from_leg_lengths(self, q_servo: np.ndarray
                                  ) -> tuple[np.ndarray, float, int, str] | None:
        """Cold FK where the path in crank space fails: seeded by the leg constraints.

        The straight path from home's crank angles can leave the assembled set although
        its end assembles (seen beyond 0.6 rad of tilt). A damped Newton on the six leg
        constraints (:func:`~stewart.calibration.kinematics.leg_length_forward`)
        gives a pose; inverse kinematics reaches it from home in pose space (every leg in
        its home working mode), and when its crank angles are the target's, a warm FK
        closes the loops there. Accepted only on home's side of every forward-kinematic
        (type II) singularity (the FK Jacobian's determinant keeps home's sign), as the
        path in crank space would be: ``None`` otherwise.
        """
        p = self.stewart.params
        pose = leg_length_forward(p, geo.commanded_servo_angles(p, q_servo))
        if pose is None:
            return None
        ik = self.inverse(pose, check_limits=False)
        if not ik.loops_closed or np.max(np.abs(ik.servo_angles - q_servo)) > 1e-6:
            return None
        idx = self.stewart.index
        q = ik.q.copy()
        q[idx.servo_q] = q_servo
        q, err, it, reason = self._solve(q, idx.fk_unknowns_v, ik.q)
        if reason and reason != _FOLDED:
            return None
        if self._fk_sign(q) != self._fk_sign(self.stewart.q_home):
            return None
        return q, err, it + ik.iterations, reason

    def _fk_sign(self, q: np.ndarray) -> float:
        """Sign of the determinant of the FK Jacobian at ``q`` (type II side)."""
        jac = self.constraint_jacobian(q)[:, self.stewart.index.fk_unknowns_v]
        return float(np.sign(np.linalg.det(jac)))

    def inverse(self, pose: np.ndarray | list, q_init: np.ndarray | None = None,
                check_limits: bool | None = None) -> IKResult:
        """Six servo angles for a plate pose.

        Args:
            pose: ``[x, y, z, alpha, beta, gamma]`` of the plate frame in the base frame,
                metres and radians, shape (6,).
            q_init: warm start (nq,); default home.
            check_limits: judge the result with :meth:`check_configuration` (default:
                ``SolverSettings.check_limits``).
        """
        t0 = time.perf_counter()
        pose_arr = geo.check_poses(pose)[0]
        reference = self._start(q_init)
        q = reference.copy()
        self.stewart.set_plate_pose(q, pose_arr)
        q, err, it, reason = self._solve(q, self.stewart.index.ik_unknowns_v, reference)
        reach = None
        if reason and reason != _FOLDED and q_init is None:
            reach = leg_reach(self.stewart.params, pose_arr)
            if np.max(reach) == 0.0:  # every rod can close: try a path from home
                q, err, it_path, reason = self._inverse_continuation(pose_arr)
                it += it_path
        q, reason = self._canonical(q, reason)
        leg = None
        closed = not reason or reason == _FOLDED
        rule = Rule.REACHABLE if closed else Rule.LOOP
        if not closed:
            if reach is None:
                reach = leg_reach(self.stewart.params, pose_arr)
            worst = int(np.argmax(reach))
            if reach[worst] > 0:
                leg = worst + 1
                short = geo.plate_points_in_base(self.stewart.params, pose_arr[None])[0][worst]
                reason = (f"leg {leg} cannot reach its plate joint: the rod misses the arm-tip "
                          f"circle by {reach[worst] * 1e3:.3f} mm "
                          f"(plate joint at {np.round(short, 4).tolist()} m); " + reason)
        elif self.settings.check_limits if check_limits is None else check_limits:
            verdict = self.check_configuration(q)
            leg, reason, rule = verdict.leg, verdict.reason, verdict.rule
        servo = q[self.stewart.index.servo_q].copy()
        return IKResult(found=not reason, servo_angles=servo, q=q, residual=err, iterations=it,
                        reason=reason, leg=leg, solve_time=time.perf_counter() - t0,
                        loops_closed=closed, rule=rule)

    def _inverse_continuation(self, pose: np.ndarray) -> tuple[np.ndarray, float, int, str]:
        """Cold IK by path following: the pose from home to the target in adaptive steps.

        As :meth:`_forward_continuation`: each step is a warm-started solve checked
        against the configuration it starts from (every leg keeps its home working mode);
        a failed step is halved. Translations count in units of ``r_p`` for the step size.
        """
        q = self.stewart.q_home.copy()
        start = self.stewart.plate_pose(q)
        delta = pose - start
        scale = np.r_[np.full(3, 1.0 / self.stewart.params.plate_joint_radius), np.ones(3)]
        span = float(np.max(np.abs(delta * scale)))
        t, h, iterations = 0.0, min(1.0, 0.05 / max(span, 1e-12)), 0
        err, reason = float("inf"), "no continuation step"
        unknowns = self.stewart.index.ik_unknowns_v
        while t < 1.0:
            t_next = min(1.0, t + h)
            trial = q.copy()
            self.stewart.set_plate_pose(trial, start + delta * t_next)
            q_new, err, it, reason = self._solve(trial, unknowns, q)
            iterations += it
            if reason and reason != _FOLDED:
                h /= 2.0
                if h * span < 1e-4:
                    return q_new, err, iterations, (
                        f"no assembly in the home mode along the path from home ({reason} at "
                        f"{100 * t_next:.0f}% of the way)")
                continue
            q, t, h = q_new, t_next, min(1.0, 1.5 * h)
        return q, err, iterations, reason

    def _start(self, q_init: np.ndarray | None) -> np.ndarray:
        if q_init is None:
            return self.stewart.q_home.copy()
        return finite_vector("q_init", q_init, self.model.nq, "configuration entries").copy()

    # ------------------------------------------------------------------ reachability
    @property
    def collision_checker(self) -> CollisionChecker:
        """The collision checker of :meth:`check_configuration` (built on first use)."""
        if self._checker is None:
            self._checker = CollisionChecker(self.stewart, REACHABILITY_PAIR_CATEGORIES)
        return self._checker

    def _rod_directions(self, q: np.ndarray) -> np.ndarray:
        """Unit rod directions (arm tip to plate joint) in the base frame, (6, 3).

        The rod runs along the z axis of its joint frame (the universal joint's second
        axis, see the URDF), so this is the third column of each rod joint's rotation.
        """
        pin.forwardKinematics(self.model, self._ws.data, q)
        return self._rod_directions_at_data()

    def _rod_directions_at_data(self) -> np.ndarray:
        """:meth:`_rod_directions` at the configuration last evaluated."""
        oMi = self._ws.data.oMi
        return np.array([oMi[jid].rotation[:, 2] for jid in self._rod_joints])

    def _plate_rotation(self, q: np.ndarray) -> np.ndarray:
        """Rotation of the plate in the base frame (3, 3), from its unit quaternion in ``q``."""
        x, y, z, w = q[self.stewart.index.plate_q[3:]].tolist()
        n = x * x + y * y + z * z + w * w
        x, y, z, w = (c / math.sqrt(n) for c in (x, y, z, w))
        return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
                         [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
                         [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])

    def _leg_mode_signs(self, q: np.ndarray) -> np.ndarray:
        """Per leg, the sign of its IK Jacobian block's determinant at ``q``, shape (6,).

        The block holds leg ``i``'s three loop rows and its servo and two universal-joint
        columns; with the fold sign (:meth:`_fold_signs`) its sign changes only where the
        leg passes a serial singularity (crank and rod aligned), so it tells the working
        mode.
        """
        jac = self.constraint_jacobian(q)
        return self._fold_signs(q) * np.sign(np.linalg.det(
            jac[self._ik_block_rows, self._leg_block_cols]))

    def _usage_at_data(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """:meth:`joint_usage` with the Pinocchio data already at ``q``."""
        idx = self.stewart.index
        rods_in_plate = self._rod_directions_at_data() @ self._plate_rotation(q)
        cosang = np.clip(np.einsum("ij,ij->i", rods_in_plate, self._rod_home_in_plate),
                         -1.0, 1.0)
        return {"servo": q[idx.servo_q].copy(),
                "universal": self._canonical(q, "")[0][idx.ujoint_q].reshape(6, 2),
                "spherical": np.arccos(cosang)}

    def joint_usage(self, q: np.ndarray) -> dict[str, np.ndarray]:
        """Angles that the joint limits apply to, at configuration ``q`` (nq,).

        Returns:
            ``servo`` (6,), ``universal`` (6, 2) (each joint as ``|b| <= pi/2``, the
            representative the limit is judged on, see :meth:`_canonical`) and
            ``spherical`` (6,) cone angles between each rod and its home direction in the
            plate frame [rad].
        """
        pin.forwardKinematics(self.model, self._ws.data, q)
        return self._usage_at_data(q)

    def check_configuration(self, q: np.ndarray, collisions: bool | None = None
                            ) -> Reachability:
        """Whether configuration ``q`` (nq,) is reachable: THE reachability rule.

        Every caller that judges a configuration uses this: inverse and forward kinematics
        (with ``check_limits``), the workspace study, the hardware's command guard. Rules,
        in order (:class:`Rule`):

        1. loop closure: every loop residual at most :data:`CLOSURE_TOLERANCE`, and every
           leg in its home working mode (the sign of its IK Jacobian block's determinant,
           blind to a folded universal joint, is home's): a configuration of another
           assembly mode is not the platform's;
        2. servo limits ``[angle_min, angle_max]``;
        3. universal joints: each axis within ``universal_joint_max_angle``, judged on the
           joint's representative with ``|b| <= pi/2`` (``(a, b)`` and ``(a + pi, pi - b)``
           are one physical state);
        4. spherical joints: each rod within ``spherical_joint_max_angle`` of its home
           direction in the plate frame;
        5. collision between bodies that must not touch (:attr:`collision_checker`).

        Args:
            q: the configuration (nq,).
            collisions: check rule 5 (default: ``SolverSettings.check_collisions``).

        Returns:
            A :class:`Reachability`; ``flags`` holds every violated rule (all of 2-5 are
            evaluated when the loops close in the home mode).
        """
        q = finite_vector("q", q, self.model.nq, "configuration entries")
        pin.computeJointJacobians(self.model, self._ws.data, q)
        residual = float(np.abs(self._read_residual()).max())
        closed = residual <= CLOSURE_TOLERANCE
        if not closed:
            return Reachability(Rule.LOOP, int(RuleFlag.LOOP), (
                f"the loops do not close (largest residual {residual:.3g} m)"), None,
                closed=False, home_mode=False, residual=residual)
        jac = self._jacobian_rows()
        signs = self._fold_signs(q) * np.sign(np.linalg.det(
            jac[self._ik_block_rows, self._leg_block_cols]))
        if not np.array_equal(signs, self._home_leg_signs):
            k = int(np.flatnonzero(signs != self._home_leg_signs)[0]) + 1
            return Reachability(Rule.LOOP, int(RuleFlag.LOOP), (
                f"leg {k} is in another working mode than at home (its crank and rod passed "
                "their alignment: the sign of its Jacobian's determinant flipped)"),
                k, closed=True, home_mode=False, residual=residual)
        usage = self._usage_at_data(q)
        p = self.stewart.params
        low, high = self._servo_limits
        lim_u, lim_s = p.universal_joint_max_angle, p.spherical_joint_max_angle
        servo, cone = usage["servo"], usage["spherical"]
        bend = np.abs(usage["universal"]).max(axis=1)
        flags = 0
        first: dict[Rule, tuple[int | None, str]] = {}
        # The common case (every joint within its limits) costs three reductions.
        if servo.min() < low or servo.max() > high:
            k = int(np.flatnonzero((servo < low) | (servo > high))[0])
            a = float(servo[k])
            flags |= RuleFlag.SERVO
            first[Rule.SERVO] = (k + 1, (
                f"servo {k + 1} would need {a:.4f} rad ({math.degrees(a):.2f} deg), outside "
                f"its limits [{low:.4f}, {high:.4f}] rad ([{math.degrees(low):.2f}, "
                f"{math.degrees(high):.2f}] deg)"))
        if bend.max() > lim_u:
            k = int(np.flatnonzero(bend > lim_u)[0])
            a = float(bend[k])
            flags |= RuleFlag.UNIVERSAL
            first[Rule.UNIVERSAL] = (k + 1, (
                f"universal joint {k + 1} would bend {a:.4f} rad ({math.degrees(a):.2f} deg), "
                f"beyond its limit {lim_u:.4f} rad ({math.degrees(lim_u):.2f} deg)"))
        if cone.max() > lim_s:
            k = int(np.flatnonzero(cone > lim_s)[0])
            a = float(cone[k])
            flags |= RuleFlag.SPHERICAL
            first[Rule.SPHERICAL] = (k + 1, (
                f"spherical joint {k + 1} would tilt {a:.4f} rad ({math.degrees(a):.2f} deg), "
                f"beyond its cone limit {lim_s:.4f} rad ({math.degrees(lim_s):.2f} deg)"))
        colliding = None
        if self.settings.check_collisions if collisions is None else collisions:
            checker = self.collision_checker
            if checker.in_collision(q):
                pairs = checker.colliding_pairs(q)
                colliding = pairs[0] if pairs else ("?", "?")
                flags |= RuleFlag.COLLISION
                first[Rule.COLLISION] = (None, (
                    f"{colliding[0]} and {colliding[1]} would collide"
                    + (f" ({len(pairs)} colliding pairs)" if len(pairs) > 1 else "")))
        if not first:
            return Reachability(Rule.REACHABLE, 0, "", None, closed=True, home_mode=True,
                                residual=residual, usage=usage)
        rule = min(first)
        leg, reason = first[rule]
        return Reachability(rule, int(flags), reason, leg, closed=True, home_mode=True,
                            residual=residual, usage=usage, colliding=colliding)

    def limit_violation(self, q: np.ndarray) -> tuple[int | None, str]:
        """The first rule of :meth:`check_configuration` that ``q`` (nq,) violates.

        Returns:
            ``(leg, reason)``: the thesis number of the leg (``None`` for a rule of no one
            leg) and a sentence with the angle and the limit, or ``(None, "")`` when the
            configuration is reachable.
        """
        verdict = self.check_configuration(q)
        return verdict.leg, verdict.reason

    # ------------------------------------------------------------------ Jacobian
    def platform_jacobian(self, q: np.ndarray) -> np.ndarray:
        """Map from servo rates to the plate twist, at an assembled configuration ``q``.

        Returns:
            ``J`` (6, 6) with ``[v; omega] = J @ dq_servo``: ``v`` the velocity of the plate
            frame's origin and ``omega`` the plate's angular velocity, both in the base
            frame [m/s, rad/s per rad/s].
        """
        idx = self.stewart.index
        jac = self.constraint_jacobian(q)
        j_servo = jac[:, idx.servo_v]
        j_unknown = jac[:, idx.fk_unknowns_v]
        d_unknown = -np.linalg.solve(j_unknown, j_servo)
        twist_local = d_unknown[-6:]  # plate free-flyer: linear and angular, local frame
        rot = pin.Quaternion(*np.roll(q[idx.plate_q][3:], 1)).toRotationMatrix()
        return np.vstack([rot @ twist_local[:3], rot @ twist_local[3:]])

    def servo_torques(self, q: np.ndarray, wrench_on_plate: np.ndarray) -> np.ndarray:
        """Servo torques that balance a wrench applied to the plate (massless legs).

        By virtual work, ``tau = J^T w`` with ``J`` from :meth:`platform_jacobian`.

        Args:
            q: an assembled configuration (nq,).
            wrench_on_plate: ``[f; m]`` (6,): force [N] and moment [N m] about the plate
                frame's origin, both in the base frame, that the servos must hold.

        Returns:
            Torques [N m] (6,) the servos must exert (positive along their axes) so that
            the plate stays in equilibrium under the wrench.
        """
        w = finite_vector("wrench_on_plate", wrench_on_plate, 6)
        return -self.platform_jacobian(q).T @ w


def condition_number(jacobian: np.ndarray, length_scale: float) -> float:
    """Condition number of a platform Jacobian with translations divided by a length [m].

    ``cond(diag(1/L, 1/L, 1/L, 1, 1, 1) J)``: a plate translation of ``L`` weighs as much as
    a rotation of 1 rad.
    """
    scale = np.array([1 / length_scale] * 3 + [1.0] * 3)
    return float(np.linalg.cond(scale[:, None] * jacobian))


def leg_reach(params, pose: np.ndarray) -> np.ndarray:
    """How far each rod is from being able to close its loop, in closed form.

    For leg ``i`` the arm tip moves on a circle (centre ``b_i``, radius ``r_m``, in the plane
    normal to the servo axis); the rod closes the loop iff ``d`` lies between the nearest
    and the farthest distance from the plate joint to that circle.

    Args:
        params: platform parameters.
        pose: plate pose (6,).

    Returns:
        Per leg, the amount [m] by which ``d`` falls outside that interval (0 if inside),
        shape (6,).
    """
    joints = geo.plate_points_in_base(params, np.asarray(pose, float)[None])[0]
    w = joints - geo.base_points(params)
    axes = geo.servo_axes(params)
    along = np.sum(w * axes, axis=1)
    rho = np.linalg.norm(w - along[:, None] * axes, axis=1)
    nearest = np.hypot(along, rho - params.arm_lengths_array)
    farthest = np.hypot(along, rho + params.arm_lengths_array)
    d = params.rod_lengths_array
    return np.maximum.reduce([nearest - d, d - farthest, np.zeros(6)])
