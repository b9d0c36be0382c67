"""The Kalman filter's settings: noise covariances, prior, outlier test (thesis V-B1, VI-A).

The defaults are the thesis's weights; :data:`SIGMA_V_THESIS` is the touch-film noise level
the thesis's section V gives (how it is read: :mod:`stewart.control.observers.kalman`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stewart.ball.models import SIGNS, G
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.thesis import TS_DEFAULT, angle_input_model, augmented
from stewart.control.observers.outliers import OutlierSettings
from stewart.exceptions import InputError, plain

#: The thesis's touch-film noise level sigma_v [m] per axis (section V, see module docstring).
SIGMA_V_THESIS = 2.5e-3


def _positive_tuple(owner: str, name: str, value: object, length: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (length,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{owner}.{name} = {plain(value)}: allowed {length} finite values > 0")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class KalmanSettings:
    """Kalman filter settings (defaults: the thesis's, V-B1).

    Attributes:
        Ts: sampling time [s].
        measurement_var: R, touch-film noise variance per axis ``[x_b, y_b]`` [m^2].
        process_var: Q, per-step process noise variance of ``[x_b, x_b', y_b, y_b']``
            [m^2, (m/s)^2, m^2, (m/s)^2].
        disturbance_var: Q_d, per-step random-walk variance of ``[d_beta, d_alpha]``
            [rad^2].
        initial_std: prior standard deviation of ``xi`` before the first measurement
            [m, m/s, m, m/s, rad, rad]; the prior mean is zero (plate centre, at rest, no
            offset), so the first measurement sets the position.
        outliers: outlier rejection (VI-A).
        signs: sign convention of the model ("project" or "thesis").
        gravity: g [m/s^2].
    """

    Ts: float = TS_DEFAULT
    measurement_var: tuple[float, ...] = (5e-6, 5e-6)
    process_var: tuple[float, ...] = (1e-7, 1e-3, 1e-7, 1e-3)
    disturbance_var: tuple[float, ...] = (3e-4, 3e-4)
    initial_std: tuple[float, ...] = (0.1, 0.5, 0.1, 0.5, 0.1, 0.1)
    outliers: OutlierSettings = field(default_factory=OutlierSettings)
    signs: str = "project"
    gravity: float = G

    def __post_init__(self) -> None:
        if not (math.isfinite(self.Ts) and self.Ts > 0):
            raise InputError(f"KalmanSettings.Ts = {plain(self.Ts)}: allowed a finite value > 0 s")
        for name, length in (("measurement_var", 2), ("process_var", 4),
                             ("disturbance_var", 2), ("initial_std", 6)):
            object.__setattr__(self, name, _positive_tuple("KalmanSettings", name,
                                                           getattr(self, name), length))
        if self.signs not in SIGNS:
            raise InputError(f"KalmanSettings.signs = {plain(self.signs)}: allowed {SIGNS}")
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise InputError(f"KalmanSettings.gravity = {plain(self.gravity)}: allowed a finite "
                             "value > 0 m/s^2")
        if not isinstance(self.outliers, OutlierSettings):
            raise InputError(f"KalmanSettings.outliers = {plain(self.outliers)}: allowed an "
                             "OutlierSettings")

    def model(self) -> DiscreteModel:
        """The augmented model (6 states, input ``[beta, alpha]``, output ``[x_b, y_b]``)."""
        return augmented(angle_input_model(self.Ts, self.signs, self.gravity))

    @property
    def Q(self) -> np.ndarray:
        """Process noise covariance of ``xi`` per step, (6, 6)."""
        return np.diag(self.process_var + self.disturbance_var)

    @property
    def R(self) -> np.ndarray:
        """Measurement noise covariance, (2, 2) [m^2]."""
        return np.diag(self.measurement_var)

    @property
    def P0(self) -> np.ndarray:
        """Prior covariance of ``xi`` before the first measurement, (6, 6)."""
        return np.diag(np.square(self.initial_std))
