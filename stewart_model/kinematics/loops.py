"""The damped Newton on the six loop closures that both solvers share, and the Jacobians.

:class:`LoopSolver` evaluates the 18 loop residuals (six 3-D point constraints,
``PointAnchorConstraintModel``) and their Jacobian with Pinocchio, and solves them over a
set of unknowns with a capped, damped Newton / Levenberg-Marquardt iteration that stays in
the assembly mode it starts from (the sign of each leg's Jacobian block is kept, no
universal joint flips). Forward and inverse kinematics differ only in the unknowns
(:mod:`stewart.kinematics.forward`, :mod:`stewart.kinematics.inverse`). It is a part of
:class:`~stewart.kinematics.closed_loop.Kinematics`, whose ``__init__`` sets the
attributes it reads (``stewart``, ``model``, ``settings``, ``_ws``, the leg index arrays).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import pinocchio as pin
from scipy.linalg import lapack

from stewart.angles import wrap_angle
from stewart.checks import finite_vector

# The solver's reason for a closed solution with a universal joint past 90 degrees; with
# the limits checked this is a universal-joint violation, not a loop failure.
FOLDED = "converged with a universal joint folded over"


@dataclass
class Workspace:
    """The Pinocchio data and the buffers of one solver (one per thread)."""

    data: pin.Data
    constraint_datas: list
    dv: np.ndarray
    jacobian: np.ndarray
    residual: np.ndarray = field(default_factory=lambda: np.zeros(18))


class LoopSolver:
    """Loop residuals, their Jacobian and the damped Newton on them (module docstring)."""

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
        if reason == FOLDED and not np.any(np.abs(q[idx.ujoint_q]) > np.pi / 2):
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

    def _start(self, q_init: np.ndarray | None) -> np.ndarray:
        if q_init is None:
            return self.stewart.q_home.copy()
        return finite_vector("q_init", q_init, self.model.nq, "configuration entries").copy()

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

    def _follow_path(self, q: np.ndarray, span: float,
                     place: Callable[[np.ndarray, float], None], unknowns_v: np.ndarray,
                     tolerated: tuple[str, ...] = ()) -> tuple[np.ndarray, float, int, str]:
        """Path following from an assembled ``q`` to a target, in adaptive steps.

        The fraction ``t`` of the way runs from 0 to 1, in steps of at first ``0.05 / span``
        of it; each step writes its targets into a copy of the current configuration
        (``place(trial, t)``) and solves the loops warm-started from there, checked against
        the configuration it starts from, so the path keeps its assembly mode. A failed step
        is halved (down to ``1e-4`` of ``span``), a good one lengthened by half.

        Args:
            q: an assembled configuration (nq,) at the path's start.
            span: the path's length in the units of its largest coordinate [rad] or [r_p].
            place: writes the targets at fraction ``t`` into a configuration, in place.
            unknowns_v: the v-indices solved for.
            tolerated: reasons of :meth:`_solve` that do not fail a step.

        Returns:
            ``(q, residual, iterations, reason)``: the end of the path and the last step's
            reason (empty, or one of ``tolerated``); or, where a step cannot be made, where
            it stopped and why.
        """
        t, h, iterations = 0.0, min(1.0, 0.05 / max(span, 1e-12)), 0
        err, reason = float("inf"), "no continuation step"
        while t < 1.0:
            t_next = min(1.0, t + h)
            trial = q.copy()
            place(trial, t_next)
            q_new, err, it, reason = self._solve(trial, unknowns_v, q)
            iterations += it
            if reason and reason not in tolerated:
                h /= 2.0
                if h * span < 1e-4:
                    return q_new, err, iterations, (
                        f"no assembly in the home mode along the path from home ({reason} at "
                        f"{100 * t_next:.0f}% of the way)")
                continue
            q, t, h = q_new, t_next, min(1.0, 1.5 * h)
        return q, err, iterations, reason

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
