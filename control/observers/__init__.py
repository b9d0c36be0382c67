"""The observers: the Kalman filters, the moving horizon estimator and their outlier gate.

They are :class:`stewart.control.interfaces.Observer` objects, one concept per module
(:mod:`~stewart.control.observers.kalman`, :mod:`~stewart.control.observers.mhe`, their
settings, :mod:`~stewart.control.observers.outliers`); this package re-exports them lazily.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "SIGMA_V_THESIS": "kalman_settings",
    "THESIS_OUTLIER_FACTOR": "outliers",
    "THESIS_STATE_BOUNDS": "mhe_settings",
    "KalmanFilter": "kalman",
    "KalmanSettings": "kalman_settings",
    "MHESettings": "mhe_settings",
    "MovingHorizonEstimator": "mhe",
    "OutlierGate": "outliers",
    "OutlierSettings": "outliers",
    "SolverInfo": "mhe_settings",
    "SteadyStateKalmanFilter": "kalman",
    "steady_state_covariance": "kalman",
})
