"""The one reachability rule: whether a configuration is the platform's and within limits.

:meth:`ReachabilityRules.check_configuration` applies the rules of
:class:`~stewart.kinematics.results.Rule` in order (loop closure in the home assembly mode,
servo limits, universal-joint limits, spherical-joint limits, collision); both solvers
call it on their result, and the workspace study and the hardware's command guard call it
too. :class:`ReachabilityRules` is a part of
:class:`~stewart.kinematics.closed_loop.Kinematics`.
"""

from __future__ import annotations

import math

import numpy as np
import pinocchio as pin

from stewart.checks import finite_vector
from stewart.kinematics.collision import CollisionChecker
from stewart.kinematics.loops import LoopSolver
from stewart.kinematics.results import (
    CLOSURE_TOLERANCE,
    REACHABILITY_PAIR_CATEGORIES,
    Reachability,
    Rule,
    RuleFlag,
)


class ReachabilityRules(LoopSolver):
    """:meth:`check_configuration` and the joint angles its limits apply to."""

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
