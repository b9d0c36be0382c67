"""The calibration a parameter file holds, as the control loop uses it.

A calibrated parameter file (``stewart calibrate``) holds per-leg geometry and servo zero
offsets, which the IK and the hardware edge already use, and two values that act on the loop
itself:

- the touch film's affine map ``reading = A [x, y] + b``: :class:`FilmCorrection` inverts it,
  so that every measurement is a ball position in the plate frame before the observer sees it;
- the base's tilt in the world: :func:`level_plate_angles` gives the plate angles at which
  the plate is level in the world. The controllers' models take a plate angle of zero as
  level (no gravity along the plate); the loop adds these angles to every commanded plate
  angle, so the controllers' equilibrium is the world's.

An uncalibrated file (identity map, no tilt) changes nothing: the correction is skipped and
the offset is zero.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np

from stewart import geometry as geo
from stewart.control.interfaces import Measurement
from stewart.params import PlatformParams
from stewart.params.platform import IDENTITY_FILM_MAP


class FilmCorrection:
    """Turns touch-film readings into ball positions with the file's film map.

    Args:
        params: the platform (its ``touch_film_map``).

    Attributes:
        active: the map is not the identity (otherwise readings pass unchanged).
    """

    def __init__(self, params: PlatformParams) -> None:
        film = params.touch_film_map_array
        self.active = params.touch_film_map != IDENTITY_FILM_MAP
        self._inverse = np.linalg.inv(film[:, :2])
        self._offset = film[:, 2].copy()

    def position(self, reading: np.ndarray) -> np.ndarray:
        """The ball position [m] (2,) for a film reading [m] (2,): ``A^-1 (reading - b)``."""
        if not self.active:
            return np.asarray(reading, float)
        return self._inverse @ (np.asarray(reading, float) - self._offset)

    def reading(self, position: np.ndarray) -> np.ndarray:
        """What the film reads [m] (2,) with the ball at ``position`` [m] (2,)."""
        return np.linalg.solve(self._inverse, np.asarray(position, float)) + self._offset

    def measurement(self, m: Measurement) -> Measurement:
        """``m`` with its reading turned into a position (the same object if inactive)."""
        if not self.active:
            return m
        return replace(m, ball=self.position(m.ball))


def level_plate_angles(params: PlatformParams) -> np.ndarray:
    """Plate angles ``[beta, alpha]`` [rad] (the controllers' order) that level the plate.

    The base stands rotated by ``Ry(tilt_y) Rx(tilt_x)`` in the world (``params.base_tilt``);
    the plate, at yaw 0, is level in the world when its normal ``Ry(beta) Rx(alpha) e_z``
    points along the world's vertical seen in the base. Zeros for an untilted base.
    """
    tx, ty = params.base_tilt
    if tx == 0.0 and ty == 0.0:
        return np.zeros(2)
    up = geo.rotation_matrix(tx, ty, 0.0).T @ np.array([0.0, 0.0, 1.0])
    alpha = -math.asin(float(np.clip(up[1], -1.0, 1.0)))
    beta = math.atan2(float(up[0]), float(up[2]))
    return np.array([beta, alpha])
