"""Forward kinematics: the plate pose for six servo angles, on the loop closures.

The servo angles are fixed; the 12 universal-joint angles and the plate's 6 free-flyer
coordinates are solved for. A cold start that fails from home follows a path in crank
space from home, and where that path leaves the assembled set, a damped Newton on the
leg constraints (:func:`stewart.calibration.kinematics.leg_length_forward`) seeds it.
:class:`ForwardSolver` is a part of :class:`~stewart.kinematics.closed_loop.Kinematics`.
"""

from __future__ import annotations

import time

import numpy as np

from stewart import geometry as geo
from stewart.calibration.kinematics import leg_length_forward
from stewart.kinematics.loops import FOLDED, LoopSolver
from stewart.kinematics.results import FKResult, Rule


class ForwardSolver(LoopSolver):
    """:meth:`forward` and its cold starts (module docstring)."""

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
        if reason and reason != FOLDED and q_init is None:
            q, err, it_path, reason = self._forward_continuation(q_servo)
            it += it_path
            if reason and reason != FOLDED:
                seeded = self._forward_from_leg_lengths(q_servo)
                if seeded is not None:
                    q, err, it_seed, reason = seeded
                    it += it_seed
        q, reason = self._canonical(q, reason)
        closed = not reason or reason == FOLDED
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

        def place(trial: np.ndarray, t: float) -> None:
            trial[idx.servo_q] = start + (q_servo - start) * t

        return self._follow_path(q, span, place, idx.fk_unknowns_v)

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
        if reason and reason != FOLDED:
            return None
        if self._fk_sign(q) != self._fk_sign(self.stewart.q_home):
            return None
        return q, err, it + ik.iterations, reason

    def _fk_sign(self, q: np.ndarray) -> float:
        """Sign of the determinant of the FK Jacobian at ``q`` (type II side)."""
        jac = self.constraint_jacobian(q)[:, self.stewart.index.fk_unknowns_v]
        return float(np.sign(np.linalg.det(jac)))
