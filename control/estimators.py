"""The observers in one place: the Kalman filters and the moving horizon estimator.

They are :class:`control.interfaces.Observer` objects, in :mod:`control.kalman` and
:mod:`control.mhe` (one concept per module); this module re-exports them.
"""

from __future__ import annotations

from .kalman import (
    SIGMA_V_THESIS,
    THESIS_OUTLIER_FACTOR,
    KalmanFilter,
    KalmanSettings,
    OutlierGate,
    OutlierSettings,
    SteadyStateKalmanFilter,
    steady_state_covariance,
)
from .mhe import THESIS_STATE_BOUNDS, MHESettings, MovingHorizonEstimator, SolverInfo

__all__ = [
    "SIGMA_V_THESIS",
    "THESIS_OUTLIER_FACTOR",
    "THESIS_STATE_BOUNDS",
    "KalmanFilter",
    "KalmanSettings",
    "MHESettings",
    "MovingHorizonEstimator",
    "OutlierGate",
    "OutlierSettings",
    "SolverInfo",
    "SteadyStateKalmanFilter",
    "steady_state_covariance",
]
