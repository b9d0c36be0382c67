"""The moving horizon estimator's settings and its solver report (thesis eq. 22, IV-A).

:class:`MHESettings` holds the window length, the Kalman filter's weights it shares, the
state and disturbance bounds and ProxSuite's options; :class:`SolverInfo` is what a tick
reports about its QP.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.exceptions import InputError, plain

#: Section IV-A's ball state bounds [m, m/s, m, m/s].
THESIS_STATE_BOUNDS = (0.09, 5.0, 0.11, 5.0)
#: :attr:`SolverInfo.status` of a window solved without ProxSuite (no bound active).
UNCONSTRAINED = "unconstrained"


@dataclass(frozen=True)
class MHESettings:
    """Moving horizon estimator settings.

    Attributes:
        horizon: L, measurements in the window (1 <= L <= 100; the thesis: 10).
        kalman: model, weights (R, Q, Q_d), prior and outlier rejection, shared with the
            Kalman filter that propagates the arrival covariance.
        state_bounds: symmetric bounds on ``[x_b, x_b', y_b, y_b']`` [m, m/s, m, m/s] (> 0).
        disturbance_bounds: symmetric bounds on ``[d_beta, d_alpha]`` [rad] (> 0).
        eps_abs: ProxSuite's absolute tolerance, in the scaled variables (standard
            deviations) (> 0).
        max_iter: ProxSuite's iteration limit (>= 1).
        warm_start: start each solve from the previous primal solution shifted by one tick
            (duals from zero, see :meth:`MovingHorizonEstimator._warm_start`). It saves
            no iterations here: unconstrained, ProxSuite needs 2 either way.
        unconstrained_first: solve ``H z = -g`` first (one LAPACK call); when the window's
            states it gives keep every bound, it is the QP's solution (the KKT conditions
            hold with zero multipliers) and ProxSuite is not called (status
            ``"unconstrained"``). Exact, not an approximation: ProxSuite solves every
            window with an active bound. False: ProxSuite every tick.
    """

    horizon: int = 10
    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    state_bounds: tuple[float, ...] = THESIS_STATE_BOUNDS
    disturbance_bounds: tuple[float, ...] = (0.2, 0.2)
    eps_abs: float = 1e-9
    max_iter: int = 1000
    warm_start: bool = True
    unconstrained_first: bool = True

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and 1 <= self.horizon <= 100):
            raise InputError(f"MHESettings.horizon = {plain(self.horizon)}: allowed an integer "
                             "in [1, 100]")
        if not isinstance(self.kalman, KalmanSettings):
            raise InputError(f"MHESettings.kalman = {plain(self.kalman)}: allowed a KalmanSettings")
        for name, length in (("state_bounds", 4), ("disturbance_bounds", 2)):
            arr = np.asarray(getattr(self, name), dtype=float).ravel()
            if arr.shape != (length,) or np.any(np.isnan(arr)) or np.any(arr <= 0):
                raise InputError(f"MHESettings.{name} = {plain(getattr(self, name))}: allowed "
                                 f"{length} values > 0 (inf for none)")
            object.__setattr__(self, name, tuple(float(v) for v in arr))
        if not (math.isfinite(self.eps_abs) and self.eps_abs > 0):
            raise InputError(f"MHESettings.eps_abs = {plain(self.eps_abs)}: allowed a finite "
                             "value > 0")
        if not (isinstance(self.max_iter, int) and self.max_iter >= 1):
            raise InputError(f"MHESettings.max_iter = {plain(self.max_iter)}: allowed an "
                             "integer >= 1")
        for name in ("warm_start", "unconstrained_first"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"MHESettings.{name} = {plain(getattr(self, name))}: allowed "
                                 "True or False")


@dataclass(frozen=True)
class SolverInfo:
    """What ProxSuite reported for the last tick.

    Attributes:
        status: ProxSuite's status name ("PROXQP_SOLVED", ...), or ``"unconstrained"``
            when the unconstrained minimiser kept every bound (ProxSuite not called).
        iterations: solver iterations.
        setup_time, solve_time: ProxSuite's own timings [s].
        window: measurements in the window (n_w).
        active_bounds: number of state bounds active at the solution.
        fallback: the QP did not solve; the estimate is the Kalman filter's, clipped to the
            bounds.
    """

    status: str
    iterations: int
    setup_time: float
    solve_time: float
    window: int
    active_bounds: int
    fallback: bool
