"""The exact reduced model: a ball rolling without slipping on a plate in any motion.

The plate's motion as the ball sees it (:class:`PlateKinematics`), the closed-form
Newton-Euler solution (:func:`exact_rhs`, with the spin about the plate normal as a true
state), the contact forces and :class:`ExactBallModel`. The derivation behind it is
:mod:`stewart.ball.derivation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stewart.ball.base import BallModel, BallParams, PlateMotion, ball_params
from stewart.params import PlatformParams


@dataclass(frozen=True)
class PlateKinematics:
    """The plate's motion as the rolling ball sees it (plate frame components).

    Attributes:
        rotation: R, plate to base, shape (3, 3).
        omega: angular velocity [rad/s], shape (3,).
        omega_dot: angular acceleration [rad/s^2], shape (3,) (the derivative of
            ``omega``'s plate-frame components, equal to the base-frame derivative
            expressed in the plate frame).
        accel: acceleration of the plate frame origin [m/s^2], shape (3,).
    """

    rotation: np.ndarray
    omega: np.ndarray
    omega_dot: np.ndarray
    accel: np.ndarray


def _kinematics_lists(motion: PlateMotion) -> tuple[list, list, list, list]:
    """Gravity direction row of R, omega, omega_dot, origin accel: plain floats."""
    _, _, _, a, b, c = motion.pose.tolist()
    ad, bd, cd = motion.pose_dot.tolist()[3:]
    ax, ay, az, add, bdd, cdd = motion.pose_ddot.tolist()
    sa, ca, sb, cb, sc, cc = (math.sin(a), math.cos(a), math.sin(b), math.cos(b),
                              math.sin(c), math.cos(c))
    # omega = E(alpha, beta) [alpha', beta', gamma'] for R = Rz Ry Rx (body frame).
    w = [ad - sb * cd, ca * bd + sa * cb * cd, -sa * bd + ca * cb * cd]
    wd = [add - sb * cdd - cb * bd * cd,
          ca * bdd + sa * cb * cdd - sa * ad * bd + (ca * cb * ad - sa * sb * bd) * cd,
          -sa * bdd + ca * cb * cdd - ca * ad * bd - (sa * cb * ad + ca * sb * bd) * cd]
    rot = [[cc * cb, cc * sb * sa - sc * ca, cc * sb * ca + sc * sa],
           [sc * cb, sc * sb * sa + cc * ca, sc * sb * ca - cc * sa],
           [-sb, cb * sa, cb * ca]]
    acc = [rot[0][j] * ax + rot[1][j] * ay + rot[2][j] * az for j in range(3)]
    return rot, w, wd, acc


def plate_kinematics(motion: PlateMotion) -> PlateKinematics:
    """Rotation, angular velocity/acceleration and origin acceleration of the plate."""
    rot, w, wd, acc = _kinematics_lists(motion)
    return PlateKinematics(np.array(rot), np.array(w), np.array(wd), np.array(acc))


def _rolling(x: float, xd: float, y: float, yd: float, wn: float, grav: list, acc: list,
             w: list, wd: list, r: float, h: float, k: float) -> tuple[float, ...]:
    """Closed-form Newton-Euler solution: ``(x'', y'', omega_n', F/m (3))``."""
    wx, wy, wz = w
    # Acceleration of the plate-fixed point at the ball centre rho = (x, y, h), plus the
    # Coriolis term 2 omega x rho': f = a_o + w' x rho + w x (w x rho) + 2 w x rho'.
    px, py, pz = wy * h - wz * y, wz * x - wx * h, wx * y - wy * x          # w x rho
    fx = acc[0] + wd[1] * h - wd[2] * y + wy * pz - wz * py - 2.0 * wz * yd
    fy = acc[1] + wd[2] * x - wd[0] * h + wz * px - wx * pz + 2.0 * wz * xd
    fz = acc[2] + wd[0] * y - wd[1] * x + wx * py - wy * px + 2.0 * (wx * yd - wy * xd)
    spin_x, spin_y = wx - yd / r, wy + xd / r          # rolling: Omega_x, Omega_y
    c = 1.0 / (1.0 + k)
    xdd = c * (grav[0] - fx - k * r * (wd[1] + wz * spin_x - wx * wn))
    ydd = c * (grav[1] - fy + k * r * (wd[0] + wy * wn - wz * spin_y))
    wn_dot = -(wx * xd + wy * yd) / r
    return xdd, ydd, wn_dot, xdd + fx - grav[0], ydd + fy - grav[1], fz - grav[2]


def _exact(state: np.ndarray, motion: PlateMotion | PlateKinematics, ball: BallParams
           ) -> tuple[float, ...]:
    x, xd, y, yd, wn = np.asarray(state, float).tolist()
    if isinstance(motion, PlateKinematics):
        rot, w, wd, acc = (motion.rotation.tolist(), motion.omega.tolist(),
                           motion.omega_dot.tolist(), motion.accel.tolist())
    else:
        rot, w, wd, acc = _kinematics_lists(motion)
    g = ball.gravity
    grav = [-g * rot[2][0], -g * rot[2][1], -g * rot[2][2]]      # R^T [0, 0, -g]
    return xd, yd, _rolling(x, xd, y, yd, wn, grav, acc, w, wd, ball.radius, ball.height,
                            ball.inertia_factor)


def exact_rhs(state: np.ndarray, plate_motion: PlateMotion | PlateKinematics,
              params: BallParams | PlatformParams) -> np.ndarray:
    """Exact rolling dynamics of the ball on an arbitrarily moving plate.

    Newton-Euler in the plate frame with the fictitious forces, rolling without slipping,
    no assumption on the plate's motion (translation, all three angles and their rates and
    accelerations) and the ball centre at height h above the plate frame origin. With
    ``k = 2/5``, ``rho = [x_b, y_b, h]``, ``g_p = R^T [0, 0, -g]`` and the plate's
    ``omega``, ``omega'`` and origin acceleration ``a_o`` in plate components:

    ``f = a_o + omega' x rho + omega x (omega x rho) + 2 omega x [x_b', y_b', 0]``,
    ``Omega = [omega_x - y_b'/r, omega_y + x_b'/r, omega_n]`` (rolling),

    ``x_b'' = (g_px - f_x - k r (omega'_y + omega_z Omega_x - omega_x omega_n)) / (1 + k)``,
    ``y_b'' = (g_py - f_y + k r (omega'_x + omega_y omega_n - omega_z Omega_y)) / (1 + k)``,
    ``omega_n' = -(omega_x x_b' + omega_y y_b') / r``.

    The spin couples: the Euler equation about the normal has no contact torque, so
    ``omega_n`` changes as soon as the normal turns while the ball rolls, and it enters
    the tangential equations through ``omega_x omega_n`` and ``omega_y omega_n``. It
    decouples only when ``omega_x = omega_y = 0`` (plate spinning about its normal or
    still). The accelerations do not depend on the ball mass.

    Args:
        state: ``[x_b, x_b', y_b, y_b', omega_n]`` (:data:`STATE_LAYOUT`), shape (5,).
        plate_motion: pose and derivatives, or the plate's kinematics directly.
        params: the ball (or the platform parameters it is read from).

    Returns:
        State derivative, shape (5,).
    """
    xd, yd, out = _exact(state, plate_motion, ball_params(params))
    return np.array([xd, out[0], yd, out[1], out[2]])


def exact_step_quintic(state: np.ndarray, pose_start: np.ndarray, pose_end: np.ndarray,
                       dt: float, params: BallParams, substeps: int = 5) -> np.ndarray:
    """Integrate :func:`exact_rhs` over one tick while the plate moves between two poses.

    The plate goes from ``pose_start`` to ``pose_end`` (6,) along ``10 s^3 - 15 s^4 +
    6 s^5`` (zero rate and acceleration at both ends, as servos that move and stop within
    the tick), which gives the ball its exact transport and angular-acceleration terms
    without the spikes of finite differences; RK4 with ``substeps`` steps.

    Returns:
        The state after ``dt`` (5,), layout :data:`STATE_LAYOUT`.
    """
    p1 = np.asarray(pose_start, dtype=float)
    delta = np.asarray(pose_end, dtype=float) - p1
    h = dt / substeps
    x = np.asarray(state, dtype=float)

    def motion(s: float) -> PlateMotion:
        pos = s**3 * (10 - 15 * s + 6 * s * s)
        vel = 30 * s * s * (1 - s) ** 2
        acc = 60 * s * (1 - s) * (1 - 2 * s)
        return PlateMotion(p1 + delta * pos, delta * vel / dt, delta * acc / dt**2)

    for k in range(substeps):
        s0, half = k / substeps, 0.5 / substeps
        mid = motion(s0 + half)
        k1 = exact_rhs(x, motion(s0), params)
        k2 = exact_rhs(x + 0.5 * h * k1, mid, params)
        k3 = exact_rhs(x + 0.5 * h * k2, mid, params)
        k4 = exact_rhs(x + h * k3, motion(s0 + 2 * half), params)
        x = x + h * (k1 + 2 * k2 + 2 * k3 + k4) / 6
    return x


@dataclass(frozen=True)
class ContactForces:
    """Contact force on the ball, plate frame components.

    Attributes:
        normal: along the plate normal [N]; ``<= 0`` means the ball lifts off.
        friction: tangential force needed for rolling [N], shape (2,).
    """

    normal: float
    friction: np.ndarray

    @property
    def in_contact(self) -> bool:
        return self.normal > 0.0

    @property
    def required_friction_coefficient(self) -> float:
        """``|friction| / normal`` (``inf`` without contact): rolling needs ``mu`` above it."""
        if self.normal <= 0.0:
            return math.inf
        return float(np.hypot(*self.friction) / self.normal)


def contact_forces(state: np.ndarray, plate_motion: PlateMotion | PlateKinematics,
                   params: BallParams | PlatformParams) -> ContactForces:
    """Normal and friction force on the ball for the exact model (see :func:`exact_rhs`)."""
    ball = ball_params(params)
    _, _, out = _exact(state, plate_motion, ball)
    return ContactForces(normal=ball.mass * out[5],
                         friction=np.array([ball.mass * out[3], ball.mass * out[4]]))


class ExactBallModel(BallModel):
    """The exact reduced model (:func:`exact_rhs`), with contact forces."""

    name = "exact"

    def __init__(self, params: BallParams | PlatformParams) -> None:
        self.ball = ball_params(params)

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        return exact_rhs(state, plate_motion, self.ball)

    def forces(self, t: float, state: np.ndarray, plate_motion: PlateMotion
               ) -> ContactForces:
        return contact_forces(state, plate_motion, self.ball)
