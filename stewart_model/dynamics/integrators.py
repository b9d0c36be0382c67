"""Explicit Runge-Kutta steps on the mechanism's configuration space (joints, free-flyers).

The model's configuration is not a vector space: the plate and the ball are free-flyers
(position and unit quaternion). Applying a Runge-Kutta method to Pinocchio's
``integrate(q, v dt)`` (an SE(3) exponential of a constant body twist) with the stages'
twists averaged is only second order: the twists of different stages live at different
points, and for a rolling ball the screw motion of the averaged twist misses the position
by ``h^3 |w|^2 |v| / 12`` per step, a systematic lag (0.3 mm per second at a 5 ms step for a
ball rolling at 0.4 m/s with 20 rad/s of spin).

:class:`ConfigurationChart` removes that: around the configuration ``q0`` at the start of a
step, every state is written in coordinates ``X`` (size nv) in which the motion is an
ordinary ODE in a vector space (a chart), and the Runge-Kutta method runs on ``X`` and the
velocity ``v``:

* revolute joints: the angle, ``X' = v``;
* a free-flyer: its origin in the world, ``X_p' = R v_lin`` (Pinocchio's free-flyer
  velocity is the body twist ``[R^T p', w_body]``), and its rotation ``R = R0 exp([X_r])``,
  ``X_r' = J_r(X_r)^{-1} w_body`` with ``J_r`` the right Jacobian of SO(3) (closed form).

The result is the Runge-Kutta method's own order (4 for :func:`rk4_step`) on the manifold:
it is the classical method applied to a smooth ODE in those coordinates (the
Munthe-Kaas construction with the exact ``dexp^{-1}``).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import numpy as np

from stewart.fastpath import FAST
from stewart.model import StewartModel


def quaternion_exp(theta: Sequence[float]) -> tuple[float, float, float, float]:
    """Unit quaternion ``(x, y, z, w)`` of the rotation vector ``theta`` [rad], (3,)."""
    t0, t1, t2 = theta
    angle2 = t0 * t0 + t1 * t1 + t2 * t2
    if angle2 < 1e-12:
        s = 0.5 - angle2 / 48.0          # sin(a/2) / a
        c = 1.0 - angle2 / 8.0
    else:
        angle = math.sqrt(angle2)
        s = math.sin(0.5 * angle) / angle
        c = math.cos(0.5 * angle)
    return (s * t0, s * t1, s * t2, c)


def quaternion_multiply(a: Sequence[float], b: Sequence[float]
                        ) -> tuple[float, float, float, float]:
    """Hamilton product ``a b`` of quaternions stored ``(x, y, z, w)``."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by,
            aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw,
            aw * bw - ax * bx - ay * by - az * bz)


def quaternion_matrix(quat: Sequence[float]) -> list[list[float]]:
    """Rotation matrix (3, 3), nested lists, of a unit quaternion ``(x, y, z, w)``."""
    x, y, z, w = quat
    return [[1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - z * w), 2.0 * (x * z + y * w)],
            [2.0 * (x * y + z * w), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - x * w)],
            [2.0 * (x * z - y * w), 2.0 * (y * z + x * w), 1.0 - 2.0 * (x * x + y * y)]]


def right_jacobian_inverse_apply(theta: Sequence[float], omega: Sequence[float]
                                 ) -> list[float]:
    """``J_r(theta)^{-1} omega`` for SO(3): the rate of ``theta`` with ``R = R0 exp(theta)``.

    ``J_r^{-1} = I + [theta]/2 + (1/a^2 - (1 + cos a) / (2 a sin a)) [theta]^2``, ``a =
    |theta|`` (a series below 1e-3 rad). Both (3,).
    """
    t0, t1, t2 = theta
    w0, w1, w2 = omega
    angle2 = t0 * t0 + t1 * t1 + t2 * t2
    if angle2 < 1e-6:
        c2 = 1.0 / 12.0 + angle2 / 720.0
    else:
        angle = math.sqrt(angle2)
        c2 = 1.0 / angle2 - (1.0 + math.cos(angle)) / (2.0 * angle * math.sin(angle))
    x0, x1, x2 = t1 * w2 - t2 * w1, t2 * w0 - t0 * w2, t0 * w1 - t1 * w0      # theta x w
    y0, y1, y2 = t1 * x2 - t2 * x1, t2 * x0 - t0 * x2, t0 * x1 - t1 * x0      # theta x (.)
    return [w0 + 0.5 * x0 + c2 * y0, w1 + 0.5 * x1 + c2 * y1, w2 + 0.5 * x2 + c2 * y2]


def _as_slice(index: np.ndarray) -> slice | np.ndarray:
    index = np.asarray(index, dtype=int)
    if index.size and np.all(np.diff(index) == 1):
        return slice(int(index[0]), int(index[-1]) + 1)
    return index


class ConfigurationChart:
    """Coordinates around a configuration in which the motion is a vector-space ODE.

    See the module docstring. Built once per model from its index maps: the revolute
    joints (one q and one v entry each) and the two free-flyers (plate, ball).

    Args:
        stewart: the platform model.
    """

    def __init__(self, stewart: StewartModel) -> None:
        idx = stewart.index
        model = stewart.model
        self.nv = model.nv
        free = [(np.asarray(idx.plate_q), np.asarray(idx.plate_v)),
                (np.asarray(idx.ball_q), np.asarray(idx.ball_v))]
        free_v = np.concatenate([v for _, v in free])
        lin_v, lin_q = [], []
        for j in range(1, model.njoints):
            joint = model.joints[j]
            if joint.idx_v in free_v:
                continue
            if joint.nq != 1 or joint.nv != 1:
                raise NotImplementedError(f"joint {model.names[j]}: only revolute joints "
                                          "and the two free-flyers have a chart")
            lin_q.append(joint.idx_q)
            lin_v.append(joint.idx_v)
        order = np.argsort(lin_v)
        self.lin_q = _as_slice(np.array(lin_q)[order])
        self.lin_v = _as_slice(np.array(lin_v)[order])
        for iq, iv in free:
            if not (isinstance(_as_slice(iq), slice) and isinstance(_as_slice(iv), slice)):
                raise NotImplementedError("a free-flyer's entries must be contiguous")
        #: Per free-flyer: its slice of q (7) and of v (6), and their first indices.
        self.free = [(_as_slice(iq), _as_slice(iv), int(iq[0]), int(iv[0]))
                     for iq, iv in free]
        self._fast = FAST if isinstance(self.lin_q, slice) else None
        if isinstance(self.lin_q, slice):
            self._fast_layout = (
                self.lin_q.start, self.lin_v.start, self.lin_q.stop - self.lin_q.start,
                np.array([f[2] for f in self.free], dtype=float),
                np.array([f[3] for f in self.free], dtype=float), len(self.free))

    def configuration(self, q0: np.ndarray, x: np.ndarray
                      ) -> tuple[np.ndarray, list[list[list[float]]]]:
        """The configuration (nq,) at chart coordinates ``x`` (nv,) around ``q0`` (nq,).

        Also returns each free-flyer's rotation matrix there (3, 3), for :meth:`rate`.
        """
        q = q0.copy()
        q[self.lin_q] += x[self.lin_v]
        q0_list, x_list = q0.tolist(), x.tolist()
        rotations = []
        for sq, _, i, j in self.free:
            quat = quaternion_multiply(q0_list[i + 3:i + 7], quaternion_exp(x_list[j + 3:j + 6]))
            norm = math.sqrt(quat[0] ** 2 + quat[1] ** 2 + quat[2] ** 2 + quat[3] ** 2)
            quat = (quat[0] / norm, quat[1] / norm, quat[2] / norm, quat[3] / norm)
            q[sq] = (q0_list[i] + x_list[j], q0_list[i + 1] + x_list[j + 1],
                     q0_list[i + 2] + x_list[j + 2], *quat)
            rotations.append(quaternion_matrix(quat))
        return q, rotations

    def rate(self, x: np.ndarray, rotations: list[list[list[float]]], v: np.ndarray
             ) -> np.ndarray:
        """``dx/dt`` (nv,) for the velocity ``v`` (nv,) at chart coordinates ``x`` (nv,)."""
        u = v.copy()
        v_list, x_list = v.tolist(), x.tolist()
        for (_, sv, _, j), rot in zip(self.free, rotations, strict=True):
            v0, v1, v2 = v_list[j:j + 3]
            u[sv] = (rot[0][0] * v0 + rot[0][1] * v1 + rot[0][2] * v2,
                     rot[1][0] * v0 + rot[1][1] * v1 + rot[1][2] * v2,
                     rot[2][0] * v0 + rot[2][1] * v1 + rot[2][2] * v2,
                     *right_jacobian_inverse_apply(x_list[j + 3:j + 6], v_list[j + 3:j + 6]))
        return u

    def stage(self, q0: np.ndarray, x: np.ndarray, v: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray]:
        """The configuration (nq,) at ``x`` (nv,) around ``q0`` and ``dx/dt`` (nv,) for ``v``.

        :meth:`configuration` and :meth:`rate` in one (the C fast path's ``chart_stage``
        when it was built: the same arithmetic).
        """
        if self._fast is not None:
            q, u = np.empty_like(q0), np.empty_like(v)
            self._fast.chart_stage(q0, x, v, q, u, *self._fast_layout)
            return q, u
        q, rotations = self.configuration(q0, x)
        return q, self.rate(x, rotations, v)

    def rotations(self, q: np.ndarray) -> list[list[list[float]]]:
        """The free-flyers' rotation matrices (3, 3) at ``q`` (nq,)."""
        q_list = q.tolist()
        return [quaternion_matrix(q_list[i + 3:i + 7]) for _, _, i, _ in self.free]


#: ``(q (nq,), v (nv,), stage) -> a (nv,)``: the accelerations at RK4 stage 0..3 (at the
#: step's start, its middle twice and its end).
Acceleration = Callable[[np.ndarray, np.ndarray, int], np.ndarray]


def rk4_step(chart: ConfigurationChart, accel: Acceleration, q0: np.ndarray, v0: np.ndarray,
             h: float, a0: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """One classical RK4 step of length ``h`` [s] from ``(q0 (nq,), v0 (nv,))``.

    ``a0``: the accelerations at the start if already known (the previous step's last
    evaluation: first same as last). Returns the configuration and velocity after ``h``.
    The right-hand side must be smooth over the step for the fourth order (put the steps'
    ends at the events).
    """
    half = 0.5 * h
    a1 = a0 if a0 is not None else accel(q0, v0, 0)
    _, u1 = chart.stage(q0, np.zeros(chart.nv), v0)
    x2, v2 = half * u1, v0 + half * a1
    q2, u2 = chart.stage(q0, x2, v2)
    a2 = accel(q2, v2, 1)
    x3, v3 = half * u2, v0 + half * a2
    q3, u3 = chart.stage(q0, x3, v3)
    a3 = accel(q3, v3, 2)
    x4, v4 = h * u3, v0 + h * a3
    q4, u4 = chart.stage(q0, x4, v4)
    a4 = accel(q4, v4, 3)
    sixth = h / 6.0
    q_end, _ = chart.stage(q0, sixth * (u1 + 2.0 * (u2 + u3) + u4), v0)
    return q_end, v0 + sixth * (a1 + 2.0 * (a2 + a3) + a4)
