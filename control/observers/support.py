"""What the observers share: the checks of a tick's inputs and the small SPD solve.

Every observer takes a :class:`stewart.control.interfaces.Measurement` and the plate angles
each tick; :func:`check_measurement` and :func:`check_angles` refuse malformed ones with an
:class:`stewart.exceptions.InputError`. :func:`spd_solve` is the Cholesky solve of the
filters' 2 x 2 and 6 x 6 systems.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.linalg.lapack import dposv as _dposv

from stewart.control.interfaces import Measurement
from stewart.exceptions import InputError, plain


def spd_solve(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``a^-1 b`` for a small symmetric positive definite ``a`` (n, n), ``b`` (n,) or (n, k).

    LAPACK's Cholesky solver called directly: for the 2 x 2 and 6 x 6 systems of a tick,
    ``np.linalg.solve`` spends 4 us of its 5 in Python around the same LAPACK call. Raises
    :class:`numpy.linalg.LinAlgError` if ``a`` is not positive definite.
    """
    _, x, info = _dposv(a, b)
    if info != 0:
        raise np.linalg.LinAlgError(f"matrix not positive definite (dposv info {info})")
    return x


def check_measurement(measurement: Measurement) -> np.ndarray:
    """The measurement's ball position as a (2,) array; raises InputError when malformed."""
    y = np.asarray(measurement.ball, dtype=float)
    if y.shape != (2,):
        raise InputError(f"Measurement.ball has shape {y.shape}; allowed (2,) [m]")
    if measurement.valid and not (math.isfinite(y[0]) and math.isfinite(y[1])):
        raise InputError(f"Measurement.ball = {y.tolist()} is not finite but valid=True")
    return y


def check_angles(plate_angles: np.ndarray) -> np.ndarray:
    """``[beta, alpha]`` as a (2,) finite array [rad]; raises InputError otherwise."""
    u = np.asarray(plate_angles, dtype=float)
    if u.shape != (2,) or not (math.isfinite(u[0]) and math.isfinite(u[1])):
        raise InputError(f"plate_angles = {plain(plate_angles)}: allowed 2 finite values "
                         "[beta, alpha] [rad]")
    return u
