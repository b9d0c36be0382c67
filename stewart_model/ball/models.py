"""Ball-on-plate models: the thesis's linear and nonlinear ones, corrected, and exact.

Conventions (the project's, DESIGN.md): SI units, radians; plate pose
``[x, y, z, alpha, beta, gamma]`` in the base frame with ``R = Rz(gamma) Ry(beta)
Rx(alpha)`` (eq. 3); the plate frame origin is at the plate centre in the plane of the
rod-to-plate joints; the ball (solid, ``I = 2/5 m r^2``) rolls without slipping on the top
surface, ``plate_surface_height`` above that plane, so its centre is at
``h = plate_surface_height + ball_radius`` along the plate normal; gravity is ``-G`` along
base z. ``(x_b, y_b)`` are the ball centre's plate-frame coordinates.

With these conventions a tilt ``beta > 0`` (right-handed about y) lowers the +x edge, so the
ball accelerates toward +x: ``x_b'' = +5/7 g sin(beta)`` and
``y_b'' = -5/7 g cos(beta) sin(alpha)``. The thesis's eqs. 14-16 carry the opposite signs
(its eq. 13 gives the potential energy the wrong sign); the ``signs`` argument of the linear
models selects ``"project"`` (right for eq. 3 and the full model) or ``"thesis"`` (as
printed). ``docs/eq14_discrepancies.md`` lists every discrepancy term by term.

Every :class:`BallModel` shares one state layout, :data:`STATE_LAYOUT`:
``[x_b, x_b', y_b, y_b', omega_n]`` with ``omega_n`` the ball's (inertial) angular velocity
about the plate normal [rad/s]. The spin is a true state of the exact model: when the
plate normal turns, the spin and the rolling couple (see :func:`exact_rhs`). Models
without it keep ``omega_n`` constant.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from scipy.integrate import solve_ivp

from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams

#: Gravitational acceleration [m/s^2] (Pinocchio's default too).
G = 9.81
#: Inertia factor ``k`` of a solid ball, ``I = k m r^2``.
SOLID_BALL = 0.4
#: State layout of every :class:`BallModel` (shape (5,)).
STATE_LAYOUT = ("x_b", "x_b_dot", "y_b", "y_b_dot", "omega_n")
SIGNS = ("project", "thesis")


# ---------------------------------------------------------------------------------------
# Linear models: eqs. 16, 21 and the disturbance matrices of section IV-C


class StateSpace(NamedTuple):
    """Continuous-time ``x' = A x + B u``, ``y = C x + D u`` (numpy arrays)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray


def _gain(signs: str, g: float) -> float:
    """``5/7 g`` with the sign of ``x_b''`` per unit ``beta`` in the chosen convention."""
    if signs not in SIGNS:
        raise InputError(f"signs must be one of {SIGNS}; got {plain(signs)}")
    return (5.0 / 7.0) * g * (1.0 if signs == "project" else -1.0)


def _angle_input_matrix(signs: str, g: float) -> np.ndarray:
    """B (4, 2) for input ``[beta, alpha]``: ``x_b'' = b beta``, ``y_b'' = -b alpha``."""
    b = _gain(signs, g)
    return np.array([[0.0, 0.0], [b, 0.0], [0.0, 0.0], [0.0, -b]])


def eq16(signs: str = "project", g: float = G) -> StateSpace:
    """Eq. 16 as the thesis means it (eq. 15 in state-space form), typos corrected.

    State ``[x_b, x_b', y_b, y_b']``, input ``u = [beta, alpha]`` [rad], output
    ``[x_b, y_b]``. Shapes: A (4, 4), B (4, 2), C (2, 4), D (2, 2).

    Corrections to the printed eq. 16a (see :func:`eq16_as_printed`): A's third row has
    its 1 on the diagonal (``y_b' = y_b``); it belongs in column 4 (``y_b' = y_b'``).
    The printed B has its columns swapped: it makes ``x_b''`` depend on ``alpha`` and
    ``y_b''`` on ``beta``, contradicting eq. 15, ``u = [beta, alpha]`` and section IV-C's
    B_d. ``signs="thesis"`` keeps eq. 15's signs (``x_b'' = -5/7 g beta``,
    ``y_b'' = +5/7 g alpha``); ``"project"`` the physical ones for eq. 3
    (``x_b'' = +5/7 g beta``, ``y_b'' = -5/7 g alpha``).
    """
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 3] = 1.0
    c = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return StateSpace(a, _angle_input_matrix(signs, g), c, np.zeros((2, 2)))


def eq16_as_printed(g: float = G) -> StateSpace:
    """Eq. 16 exactly as printed, typos included (for the record; do not simulate it).

    ``A[2, 2] = 1`` instead of ``A[2, 3] = 1`` and ``B = [[0, 0], [0, -5/7 g], [0, 0],
    [5/7 g, 0]]`` (columns swapped with respect to ``u = [beta, alpha]``).
    """
    a = np.zeros((4, 4))
    a[0, 1] = a[2, 2] = 1.0          # printed typo: row 3's 1 on the diagonal
    b = (5.0 / 7.0) * g
    b_printed = np.array([[0.0, 0.0], [0.0, -b], [0.0, 0.0], [b, 0.0]])
    c = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 1.0, 0.0]])
    return StateSpace(a, b_printed, c, np.zeros((2, 2)))


def eq21(signs: str = "project", g: float = G) -> StateSpace:
    """Eq. 21: eq. 16 with the plate angles as states and their rates as inputs.

    State ``[x_b, x_b', y_b, y_b', beta, alpha]``, input ``[beta', alpha']`` [rad/s],
    output ``[x_b, y_b]`` (eq. 21b). Shapes: A (6, 6), B (6, 2), C (2, 6), D (2, 2).
    Eq. 21a is not printed in the text; it is ``A = [[A16, B16], [0, 0]]``,
    ``B = [[0], [I2]]`` with eq. 16's (corrected) A16 and B16.
    """
    base = eq16(signs, g)
    a = np.zeros((6, 6))
    a[:4, :4] = base.A
    a[:4, 4:] = base.B
    b = np.zeros((6, 2))
    b[4:, :] = np.eye(2)
    c = np.zeros((2, 6))
    c[:, :4] = base.C
    return StateSpace(a, b, c, np.zeros((2, 2)))


def disturbance_matrices(signs: str = "project", model: str = "eq21", g: float = G
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Section IV-C's disturbance matrices ``(B_d, C_d)`` for ``d = [d_beta, d_alpha]``.

    The disturbance is an offset of the plate angles, so it enters like eq. 16's input.
    ``model="eq21"``: B_d (6, 2) (zero rows for the angle states), C_d (2, 2) = 0;
    ``model="eq16"``: B_d (4, 2), C_d (2, 2) = 0. The printed ones (4 x 2 and 2 x 4, see
    :func:`disturbance_matrices_as_printed`) do not fit model (21), which the text says
    they augment, and C_d must be ``p x n_d = 2 x 2``.
    """
    b4 = _angle_input_matrix(signs, g)
    if model == "eq16":
        return b4, np.zeros((2, 2))
    if model == "eq21":
        return np.vstack([b4, np.zeros((2, 2))]), np.zeros((2, 2))
    raise InputError(f"model must be 'eq16' or 'eq21'; got {plain(model)}")


def disturbance_matrices_as_printed(g: float = G) -> tuple[np.ndarray, np.ndarray]:
    """``(B_di (4, 2), C_di (2, 4))`` exactly as printed in section IV-C."""
    return _angle_input_matrix("thesis", g), np.zeros((2, 4))


# ---------------------------------------------------------------------------------------
# Plate motion and ball parameters


@dataclass(frozen=True)
class BallParams:
    """The ball and where it rolls.

    Attributes:
        radius: ball radius r [m].
        height: h, ball centre above the plate frame origin along the plate normal [m]
            (``plate_surface_height + radius`` in the project; ``radius`` in the thesis,
            whose plate frame origin is on the surface, ``z_b = r_b``).
        mass: ball mass [kg] (the accelerations do not depend on it; the forces do).
        inertia_factor: k in ``I = k m r^2`` (2/5 for a solid ball).
        gravity: g [m/s^2].
    """

    radius: float
    height: float
    mass: float
    inertia_factor: float = SOLID_BALL
    gravity: float = G

    def __post_init__(self) -> None:
        for name in ("radius", "mass", "inertia_factor", "gravity"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"BallParams.{name} = {plain(value)}: must be finite and > 0")
        if not (math.isfinite(self.height) and self.height >= 0):
            raise InputError(f"BallParams.height = {plain(self.height)}: must be finite, >= 0")

    @classmethod
    def from_platform(cls, p: PlatformParams) -> BallParams:
        """The project's ball: ``h = plate_surface_height + ball_radius``."""
        return cls(radius=p.ball_radius, height=p.plate_surface_height + p.ball_radius,
                   mass=p.ball_mass)


def _ball(params: BallParams | PlatformParams) -> BallParams:
    return params if isinstance(params, BallParams) else BallParams.from_platform(params)


@dataclass(frozen=True)
class PlateMotion:
    """The plate's pose ``[x, y, z, alpha, beta, gamma]`` and its time derivatives.

    Attributes:
        pose: [m, rad], shape (6,).
        pose_dot: [m/s, rad/s], shape (6,).
        pose_ddot: [m/s^2, rad/s^2], shape (6,).
    """

    pose: np.ndarray
    pose_dot: np.ndarray
    pose_ddot: np.ndarray

    def __post_init__(self) -> None:
        for name in ("pose", "pose_dot", "pose_ddot"):
            arr = np.asarray(getattr(self, name), dtype=float)
            if arr.shape != (6,):
                raise InputError(f"PlateMotion.{name} must have shape (6,); got {arr.shape}")
            object.__setattr__(self, name, arr)

    @classmethod
    def still(cls, pose: np.ndarray | list) -> PlateMotion:
        """A plate held still at ``pose``."""
        return cls(np.asarray(pose, float), np.zeros(6), np.zeros(6))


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


# ---------------------------------------------------------------------------------------
# The exact reduced model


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
    xd, yd, out = _exact(state, plate_motion, _ball(params))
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
    ball = _ball(params)
    _, _, out = _exact(state, plate_motion, ball)
    return ContactForces(normal=ball.mass * out[5],
                         friction=np.array([ball.mass * out[3], ball.mass * out[4]]))


# ---------------------------------------------------------------------------------------
# Eq. 14, printed and corrected


def eq14_printed(state: np.ndarray, alpha: float, beta: float, alpha_dot: float,
                 beta_dot: float, alpha_ddot: float, beta_ddot: float, radius: float,
                 g: float = G) -> np.ndarray:
    """Eq. 14 exactly as printed (14a, 14b); ``radius`` is the thesis's r (ball radius).

    ``x_b'' = 5/7 (2/5 beta'' r + beta'^2 x_b - alpha' beta' y_b - g sin beta)``,
    ``y_b'' = 5/7 (2/5 alpha'' r + alpha'^2 y_b - alpha' beta' x_b + g cos beta sin alpha)``.

    Args:
        state: ``[x_b, x_b', y_b, y_b', ...]``, shape (4,) or (5,).

    Returns:
        ``[x_b'', y_b'']``, shape (2,).
    """
    x, y = float(state[0]), float(state[2])
    xdd = 5 / 7 * (2 / 5 * beta_ddot * radius + beta_dot**2 * x - alpha_dot * beta_dot * y
                   - g * math.sin(beta))
    ydd = 5 / 7 * (2 / 5 * alpha_ddot * radius + alpha_dot**2 * y - alpha_dot * beta_dot * x
                   + g * math.cos(beta) * math.sin(alpha))
    return np.array([xdd, ydd])


def eq14_corrected(state: np.ndarray, alpha: float, beta: float, alpha_dot: float,
                   beta_dot: float, alpha_ddot: float, beta_ddot: float, radius: float,
                   height: float, g: float = G, inertia_factor: float = SOLID_BALL
                   ) -> np.ndarray:
    """Eq. 14 with every term right, under the thesis's assumptions 3 and 4.

    The plate rotates about its frame origin, which stays fixed (assumption 3), with
    ``gamma = 0`` (assumption 4); ``height`` is h, the ball centre above that origin (the
    project: surface height + r; the thesis's own ``z_b = r_b`` is ``h = r``). Exact in
    the angles and rates (no small-angle step), with ``K = h + k r`` and ``c = 1/(1+k)``
    (``= 5/7``):

    ``x_b'' = c [ g sin b - K b'' cos a + 2 K a' b' sin a - b'' sin a y_b
    - 2 a' b' cos a y_b + b'^2 x_b - (2+k) b' sin a y_b' + k r a' omega_n ]``

    ``y_b'' = c [ -g cos b sin a + K a'' + b'' sin a x_b + (a'^2 + b'^2 sin^2 a) y_b
    + K b'^2 sin a cos a + (2+k) b' sin a x_b' + k r b' cos a omega_n ]``

    ``omega_n' = -(a' x_b' + b' cos a y_b') / r``  (a = alpha, b = beta)

    Against the printed eq. 14 (:func:`eq14_printed`): both gravity terms have the
    opposite sign (eq. 13's potential ``V = m g^T p`` with ``g = [0, 0, -g]`` is
    ``-m g z``); 14a's ``+2/5 r beta''`` has the wrong sign and misses the transport term
    ``-h beta''`` (coefficient ``-(h + 2/5 r)``; printed right only with the pivot at the
    ball centre and beta left-handed); 14b's ``2/5 r alpha''`` misses ``+h alpha''``;
    14a's ``-alpha' beta' y_b`` is ``-2 alpha' beta' y_b`` (the plate's angular
    acceleration about its normal, ``omega_z' = -alpha' beta'`` at ``alpha = 0``, that an
    ``omega = [alpha', beta', 0]`` approximation drops); 14b's ``-alpha' beta' x_b`` is
    not there (it cancels exactly); the spin ``omega_n`` and its equation, the Coriolis
    terms and the higher-order angle factors are missing. ``beta'^2 x_b``, ``alpha'^2
    y_b`` and 5/7 are right.

    Args:
        state: ``[x_b, x_b', y_b, y_b']`` (``omega_n`` taken as 0) or with ``omega_n``
            appended, shape (4,) or (5,).

    Returns:
        ``[x_b'', y_b'', omega_n']``, shape (3,).
    """
    x, xd, y, yd = (float(v) for v in state[:4])
    wn = float(state[4]) if len(state) > 4 else 0.0
    a, b, ad, bd, add, bdd = alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot
    k, r = inertia_factor, radius
    big_k, c = height + k * r, 1.0 / (1.0 + k)
    sa, ca = math.sin(a), math.cos(a)
    xdd = c * (g * math.sin(b) - big_k * bdd * ca + 2 * big_k * ad * bd * sa - bdd * sa * y
               - 2 * ad * bd * ca * y + bd**2 * x - (2 + k) * bd * sa * yd + k * r * ad * wn)
    ydd = c * (-g * math.cos(b) * sa + big_k * add + bdd * sa * x + (ad**2 + (bd * sa)**2) * y
               + big_k * bd**2 * sa * ca + (2 + k) * bd * sa * xd + k * r * bd * ca * wn)
    return np.array([xdd, ydd, -(ad * xd + bd * ca * yd) / r])


# ---------------------------------------------------------------------------------------
# A common interface and a simulator


class BallModel(ABC):
    """A ball model driven by a prescribed plate motion.

    State layout :data:`STATE_LAYOUT` (shape (5,)) for every model; a model without the
    spin keeps ``omega_n`` constant.
    """

    name: str = "ball model"
    state_layout = STATE_LAYOUT

    @abstractmethod
    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        """State derivative (5,) at time ``t`` [s] for the plate's motion at ``t``."""


class LinearBallModel(BallModel):
    """Eq. 16 (= eq. 21 driven by the true angles): input ``[beta, alpha]`` from the pose.

    ``printed=True`` uses the printed A and B (typos included), for the record.
    """

    def __init__(self, signs: str = "project", printed: bool = False, g: float = G) -> None:
        ss = eq16_as_printed(g) if printed else eq16(signs, g)
        self.A, self.B = ss.A, ss.B
        self.name = f"eq16 ({'printed' if printed else signs} signs)"

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        u = np.array([plate_motion.pose[4], plate_motion.pose[3]])
        return np.append(self.A @ np.asarray(state[:4], float) + self.B @ u, 0.0)


def _angles(motion: PlateMotion) -> tuple[float, ...]:
    p, pd, pdd = motion.pose, motion.pose_dot, motion.pose_ddot
    return float(p[3]), float(p[4]), float(pd[3]), float(pd[4]), float(pdd[3]), float(pdd[4])


class Eq14PrintedModel(BallModel):
    """Eq. 14 as printed; ignores gamma and the plate translation (assumptions 3-4)."""

    name = "eq14 (printed)"

    def __init__(self, radius: float, g: float = G) -> None:
        self.radius, self.g = radius, g

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        acc = eq14_printed(state, *_angles(plate_motion), self.radius, self.g)
        return np.array([state[1], acc[0], state[3], acc[1], 0.0])


class Eq14CorrectedModel(BallModel):
    """Eq. 14 corrected (:func:`eq14_corrected`), with the spin; ignores gamma, translation."""

    name = "eq14 (corrected)"

    def __init__(self, params: BallParams | PlatformParams) -> None:
        self.ball = _ball(params)

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        b = self.ball
        acc = eq14_corrected(state, *_angles(plate_motion), b.radius, b.height, b.gravity,
                             b.inertia_factor)
        return np.array([state[1], acc[0], state[3], acc[1], acc[2]])


class ExactBallModel(BallModel):
    """The exact reduced model (:func:`exact_rhs`), with contact forces."""

    name = "exact"

    def __init__(self, params: BallParams | PlatformParams) -> None:
        self.ball = _ball(params)

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        return exact_rhs(state, plate_motion, self.ball)

    def forces(self, t: float, state: np.ndarray, plate_motion: PlateMotion
               ) -> ContactForces:
        return contact_forces(state, plate_motion, self.ball)


def standard_models(params: BallParams | PlatformParams) -> dict[str, BallModel]:
    """The models the mismatch study compares, keyed by a short name."""
    ball = _ball(params)
    return {
        "eq16": LinearBallModel("project", g=ball.gravity),
        "eq14_printed": Eq14PrintedModel(ball.radius, ball.gravity),
        "eq14_corrected": Eq14CorrectedModel(ball),
        "exact": ExactBallModel(ball),
    }


@dataclass(frozen=True)
class SimulationResult:
    """Trajectory of a :func:`simulate` run.

    Attributes:
        t: times [s], shape (N,).
        states: states in :data:`STATE_LAYOUT`, shape (N, 5) (indexed by time, state).
        success: the integrator reached the last time.
        message: the integrator's message.
    """

    t: np.ndarray
    states: np.ndarray
    success: bool
    message: str


def simulate(model: BallModel, plate_motion_fn: Callable[[float], PlateMotion],
             state0: np.ndarray, t_grid: np.ndarray, method: str = "DOP853",
             rtol: float = 1e-10, atol: float = 1e-12, rk4_substeps: int = 1
             ) -> SimulationResult:
    """Integrate a ball model along a prescribed plate motion.

    Args:
        model: any :class:`BallModel`.
        plate_motion_fn: ``t -> PlateMotion``.
        state0: initial state (5,).
        t_grid: increasing output times [s], shape (N,); the run starts at ``t_grid[0]``.
        method: a :func:`scipy.integrate.solve_ivp` method, or ``"rk4"`` for fixed-step
            RK4 with ``rk4_substeps`` steps per grid interval.
    """
    t_grid = np.asarray(t_grid, float)
    x0 = np.asarray(state0, float)
    if x0.shape != (5,):
        raise InputError(f"state0 must have shape (5,) {STATE_LAYOUT}; got {x0.shape}")
    if t_grid.ndim != 1 or t_grid.size < 2 or np.any(np.diff(t_grid) <= 0):
        raise InputError("t_grid must be an increasing 1-D array of at least 2 times")

    def f(t: float, x: np.ndarray) -> np.ndarray:
        return model.rhs(t, x, plate_motion_fn(t))

    if method != "rk4":
        sol = solve_ivp(f, (t_grid[0], t_grid[-1]), x0, method=method, t_eval=t_grid,
                        rtol=rtol, atol=atol)
        states = sol.y.T if sol.success else np.full((t_grid.size, 5), np.nan)
        if sol.success:
            return SimulationResult(t_grid, states, True, sol.message)
        states[: sol.y.shape[1]] = sol.y.T
        return SimulationResult(t_grid, states, False, sol.message)
    states = np.empty((t_grid.size, 5))
    states[0] = x = x0
    for i in range(t_grid.size - 1):
        t, dt = t_grid[i], (t_grid[i + 1] - t_grid[i]) / rk4_substeps
        for _ in range(rk4_substeps):
            k1 = f(t, x)
            k2 = f(t + dt / 2, x + dt / 2 * k1)
            k3 = f(t + dt / 2, x + dt / 2 * k2)
            k4 = f(t + dt, x + dt * k3)
            x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
            t += dt
        states[i + 1] = x
    return SimulationResult(t_grid, states, True, "fixed-step RK4")
