"""Eq. 14, the thesis's nonlinear ball model: as printed and with every term corrected.

Both hold under the thesis's assumptions 3 and 4 (the plate rotates about its fixed frame
origin, ``gamma = 0``); :func:`eq14_corrected` lists every printed term that is wrong.
"""

from __future__ import annotations

import math

import numpy as np

from stewart.ball.base import SOLID_BALL, BallModel, BallParams, G, PlateMotion, ball_params
from stewart.params import PlatformParams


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
        self.ball = ball_params(params)

    def rhs(self, t: float, state: np.ndarray, plate_motion: PlateMotion) -> np.ndarray:
        b = self.ball
        acc = eq14_corrected(state, *_angles(plate_motion), b.radius, b.height, b.gravity,
                             b.inertia_factor)
        return np.array([state[1], acc[0], state[3], acc[1], acc[2]])
