"""The observers in one place: the Kalman filters and the moving horizon estimator.

They are :class:`stewart.control.interfaces.Observer` objects, in
:mod:`stewart.control.observers.kalman` and :mod:`stewart.control.observers.mhe` (one concept per
module); this module re-exports them.
"""

from __future__ import annotations

from stewart.control.observers.kalman import (
    SIGMA_V_THESIS,
    THESIS_OUTLIER_FACTOR,
    KalmanFilter,
    KalmanSettings,
    OutlierGate,
    OutlierSettings,
    SteadyStateKalmanFilter,
    steady_state_covariance,
)
from stewart.control.observers.mhe import (
    THESIS_STATE_BOUNDS,
    MHESettings,
    MovingHorizonEstimator,
    SolverInfo,
)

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
