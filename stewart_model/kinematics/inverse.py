"""Inverse kinematics: six servo angles for a plate pose, on the loop closures.

The plate pose is fixed; the 6 servo and 12 universal-joint angles are solved for. A cold
start that fails from home follows a path in pose space from home when every rod can close
its loop (:func:`leg_reach`, in closed form), and names the leg that cannot otherwise.
:class:`InverseSolver` is a part of :class:`~stewart.kinematics.closed_loop.Kinematics`.
"""

from __future__ import annotations

import time

import numpy as np

from stewart import geometry as geo
from stewart.kinematics.loops import FOLDED, LoopSolver
from stewart.kinematics.results import IKResult, Rule


class InverseSolver(LoopSolver):
    """:meth:`inverse` and its cold start (module docstring)."""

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
        if reason and reason != FOLDED and q_init is None:
            reach = leg_reach(self.stewart.params, pose_arr)
            if np.max(reach) == 0.0:  # every rod can close: try a path from home
                q, err, it_path, reason = self._inverse_continuation(pose_arr)
                it += it_path
        q, reason = self._canonical(q, reason)
        leg = None
        closed = not reason or reason == FOLDED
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

        def place(trial: np.ndarray, t: float) -> None:
            self.stewart.set_plate_pose(trial, start + delta * t)

        return self._follow_path(q, span, place, self.stewart.index.ik_unknowns_v,
                                 tolerated=(FOLDED,))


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
