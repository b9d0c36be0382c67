"""What every ball model shares: the conventions, the ball, the plate's motion, the interface.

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
plate normal turns, the spin and the rolling couple (see
:func:`stewart.ball.exact.exact_rhs`). Models without it keep ``omega_n`` constant.

The models: :mod:`stewart.ball.linear` (eqs. 16 and 21, the disturbance matrices),
:mod:`stewart.ball.eq14` (eq. 14 printed and corrected), :mod:`stewart.ball.exact` (the
exact reduced model); :mod:`stewart.ball.models` runs them.
"""

from __future__ import annotations

import math
from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams

#: Gravitational acceleration [m/s^2] (Pinocchio's default too).
G = 9.81
#: Inertia factor ``k`` of a solid ball, ``I = k m r^2``.
SOLID_BALL = 0.4
#: State layout of every :class:`BallModel` (shape (5,)).
STATE_LAYOUT = ("x_b", "x_b_dot", "y_b", "y_b_dot", "omega_n")
SIGNS = ("project", "thesis")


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


def ball_params(params: BallParams | PlatformParams) -> BallParams:
    """``params`` itself, or the project's ball of a platform (:meth:`BallParams.from_platform`)."""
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
