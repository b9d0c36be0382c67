"""The workspace study's classifier: one plate pose judged with the Pinocchio model.

:class:`Classifier` closes the loops at a pose (warm-started, else from home, else from
eq. 6's closed form as a last-resort starting guess) and judges the configuration with the
kinematics' own rule, adding that the plate sits at the requested pose; it counts its IK
evaluations. :class:`ClassifiedPose` is its verdict on one pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.collision import CollisionChecker
from stewart.kinematics.inverse import leg_reach
from stewart.kinematics.loops import condition_number
from stewart.kinematics.results import (
    CLOSURE_TOLERANCE,  # noqa: F401 (re-exported: the study's closure threshold)
    SolverSettings,
)
from stewart.model import StewartModel
from stewart.validation.workspace.reasons import Flag


@dataclass
class ClassifiedPose:
    closed: bool
    flags: int
    q: np.ndarray | None
    servo_max: float = math.nan
    universal_max: float = math.nan
    spherical_max: float = math.nan
    deficit: float = 0.0
    condition: float = math.nan
    fk_sign: int = 0


class Classifier:
    """Classifies poses with the Pinocchio model; counts its IK evaluations.

    The verdict on the configuration the solver returns is the kinematics' own,
    :meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration` (the rule IK, FK and
    the hardware's command guard apply): its loops count as closed only when (1) every
    loop residual is below :data:`CLOSURE_TOLERANCE` and (2) every leg is in its home
    assembly mode (the sign of the determinant of each leg's 3x3 block of the IK
    constraint Jacobian, servo and two universal-joint columns, equals its sign at home);
    this class adds (3) that the plate sits at the requested pose. The solver's own mode
    check compares with its start, so a chain of warm starts that slipped past a leg
    singularity would otherwise carry the other mode along.
    """

    def __init__(self, sm: StewartModel, checker: CollisionChecker,
                 condition_limit: float = math.inf) -> None:
        self.sm = sm
        self.condition_limit = condition_limit
        self.params = sm.params
        # The solver's own verdict is not used (check_limits off): evaluate() judges every
        # solution with check_configuration, with this study's collision checker.
        self.kin = Kinematics(sm, SolverSettings(check_limits=False), collision_checker=checker)
        self.checker = checker
        self.n_evaluations = 0
        self.n_other_mode = 0
        self._analytic_start = np.zeros(0)  # marker of the eq. 6 start in evaluate()
        self._data = sm.model.createData()
        self._ujoint_a_ids = [sm.model.getJointId(f"ujoint_{k + 1}_a") for k in range(6)]
        self.home_fk_sign = self.conditioning(sm.q_home)[1]

    def _closed_form_start(self, pose: np.ndarray) -> np.ndarray | None:
        """A configuration (nq,) at ``pose`` from eq. 6, or None where eq. 6 has none.

        The crank angles are eq. 6's home branch; each universal joint's two angles
        point its rod at the plate joint: with the joint frame ``R0`` (first axis x,
        second y, rod along z at zero angles) and the rod direction ``d`` in that frame,
        ``Rx(a) Ry(b) z = d`` gives ``b = asin(d_x)``, ``a = atan2(-d_y, d_z)``.
        """
        servo = analytic_ik(self.params, pose).servo_angles[0]
        if not np.all(np.isfinite(servo)):
            return None
        sm, data = self.sm, self._data
        q = sm.q_home.copy()
        sm.set_plate_pose(q, pose)
        q[sm.index.servo_q] = servo
        pin.forwardKinematics(sm.model, data, q)
        joints = geo.plate_points_in_base(self.params, pose[None])[0]
        for k in range(6):
            placement = data.oMi[self._ujoint_a_ids[k]]
            d = placement.rotation.T @ (joints[k] - placement.translation)
            d /= np.linalg.norm(d)
            i_a, i_b = sm.index.ujoint_q[2 * k], sm.index.ujoint_q[2 * k + 1]
            q[i_b] = math.asin(max(-1.0, min(1.0, d[0])))
            q[i_a] = math.atan2(-d[1], d[2])
        return q

    def evaluate(self, pose: np.ndarray, q_init: np.ndarray | None,
                 with_condition: bool = False) -> ClassifiedPose:
        """Close the loops at ``pose`` (6,) from ``q_init`` and check every limit.

        With ``with_condition`` the condition number and the FK-Jacobian sign are added.
        """
        deficit = float(np.max(leg_reach(self.params, pose)))
        starts: list[np.ndarray | None] = [None] if q_init is None else [q_init, None]
        starts.append(self._analytic_start)
        q = None
        for k, start in enumerate(starts):
            if k and deficit > 0.0:
                break  # a rod cannot reach: no retry
            if start is self._analytic_start:
                # Last resort: eq. 6's crank angles of the home branch with the matching
                # universal-joint angles (only a starting guess; the Pinocchio solve and
                # the checks below decide).
                start = self._closed_form_start(pose)
                if start is None:
                    break
            self.n_evaluations += 1
            res = self.kin.inverse(pose, start)
            # The solver's verdict is not used: a solve that it rejects because a
            # universal joint bent past 90 degrees still closed the loops (the pose is
            # then beyond the universal-joint limit), and its mode check is relative.
            if not np.allclose(self.sm.plate_pose(res.q), pose, rtol=0.0, atol=1e-9):
                continue
            verdict = self.kin.check_configuration(res.q, collisions=True)
            if verdict.home_mode:
                q = res.q
                break
            if verdict.closed:
                self.n_other_mode += 1
        if q is None:
            return ClassifiedPose(closed=False, flags=int(Flag.LOOP), q=None, deficit=deficit)
        usage = verdict.usage
        servo, uni, sph = usage["servo"], np.abs(usage["universal"]), usage["spherical"]
        pt = ClassifiedPose(closed=True, flags=verdict.flags, q=q,
                    servo_max=float(np.max(np.abs(servo))), universal_max=float(uni.max()),
                    spherical_max=float(sph.max()), deficit=deficit)
        if with_condition:
            pt.condition, pt.fk_sign = self.conditioning(q)
        return pt

    def conditioning(self, q: np.ndarray) -> tuple[float, int]:
        """Condition number of the platform Jacobian and the sign of det(FK Jacobian)."""
        cond = condition_number(self.kin.platform_jacobian(q), self.params.plate_joint_radius)
        jac = self.kin.constraint_jacobian(q)[:, self.sm.index.fk_unknowns_v]
        return cond, int(np.sign(np.linalg.det(jac)))

    def ill_conditioned(self, pt: ClassifiedPose) -> bool:
        """Closed but beyond the condition limit or across a type II singularity."""
        return pt.closed and (pt.condition > self.condition_limit
                              or pt.fk_sign != self.home_fk_sign)
