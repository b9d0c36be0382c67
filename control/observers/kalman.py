"""Kalman filters on the disturbance-augmented ball model (thesis IV-B1, IV-C, V-B, VI-A).

Model: eq. 23 built on eq. 16 sampled at ``Ts``
(:func:`stewart.control.models.thesis.angle_input_model`), ``xi = [x_b, x_b', y_b, y_b', d_beta,
d_alpha]`` [m, m/s, m, m/s, rad, rad], with the plate angles ``u = [beta, alpha]`` [rad] as a known
input and the ball position ``[x_b, y_b]`` measured. The plate angles are taken as inputs rather
than states (eq. 21's layout) because (i) the plant really holds each commanded angle over a tick
(the servos take angle set points), so eq. 16 with ZOH is the plant's model; (ii) eq. 21 augmented
with ``d`` and only the ball measured is not detectable (``beta`` and ``d_beta`` act identically,
:mod:`stewart.control.models.thesis`); measuring the commanded angles would make them exact states
anyway. The plate rates of :meth:`Observer.update` are not used.

Timing: ``update(y_k, u_{k-1})`` predicts with the angles held since the last measurement
(``xi_{k|k-1} = A xi_{k-1|k-1} + B u_{k-1}``), then corrects with ``y_k``.

Weights (V-B1, taken as the covariances of the noise per 5 ms step): ``R = 5e-6 m^2`` per
axis, ``Q = [1e-7, 1e-3, 1e-7, 1e-3]`` [m^2, (m/s)^2, ...], ``Q_d = 3e-4 rad^2``.

The measurement noise level: section V sets ``sigma_v = [2.5, 2.5] * 10e-4`` "based on the
squared resolution of the touch screen". Read literally, ``10e-4 = 1e-3``, so
``sigma_v = 2.5e-3 m`` (2.5 mm) and ``sigma_v^2 = 6.25e-6 m^2``, which matches the filter's
``R = 5e-6 m^2`` (``sqrt(R) = 2.24 mm``, 11 % below): the thesis tuned R and Q on the
whiteness of the innovations in this SIL, so R should be close to the noise it met. The
other reading (``10e-4`` meant as ``10^-4``, ``sigma_v = 0.25 mm``) would make R 80 times
the simulated noise variance. "Squared resolution" fits the literal reading: a resolution
of 2.5 mm, squared, is the variance ``6.25e-6 m^2``.
:data:`stewart.control.observers.kalman_settings.SIGMA_V_THESIS` is therefore 2.5e-3 m (the
value to give a simulated touch film).

Outliers (VI-A): a measurement whose innovation lies outside ``factor`` standard deviations
of a window of the last ``window`` (15) accepted innovations is skipped (prediction only)
and flagged in :attr:`Estimate.outlier` (see
:class:`stewart.control.observers.outliers.OutlierGate`; the thesis's factor is 2, the
default here 3, see :class:`stewart.control.observers.outliers.OutlierSettings`).
Invalid measurements (``valid=False``) are prediction only as well, not flagged.
"""

from __future__ import annotations

import time

import numpy as np
from scipy.linalg import solve_discrete_are

from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.thesis import (
    check_detectable,
)
from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.control.observers.outliers import OutlierGate
from stewart.control.observers.support import check_angles, check_measurement, spd_solve
from stewart.exceptions import InputError
from stewart.fastpath import FAST

_NONE = np.zeros(0)       # (an absent optional buffer of the C tick)


class KalmanFilter(Observer):
    """The time-varying Kalman filter of IV-B1 on the augmented model (module docstring).

    :attr:`Estimate.solve_time` is the wall time of the call; iterations are 0.

    Attributes (read only): :attr:`xi` (6,), :attr:`P` (6, 6), :attr:`gain` (6, 2) of the
    last correction, :attr:`model`.
    """

    def __init__(self, settings: KalmanSettings | None = None) -> None:
        self.settings = settings or KalmanSettings()
        self.model = self.settings.model()
        check_detectable(self.model)
        # (C-contiguous copies: the C fast path reads them as row-major buffers)
        self._A, self._B, self._C = (np.ascontiguousarray(m, dtype=float) for m in
                                     (self.model.A, self.model.B, self.model.C))
        self._Q, self._R = (np.ascontiguousarray(m, dtype=float) for m in
                            (self.settings.Q, self.settings.R))
        self._I = np.eye(6)
        self.gate = OutlierGate(self.settings.outliers)
        self._xi = np.zeros(6)
        self._P = self.settings.P0
        self._gain = np.zeros((6, 2))
        self._started = False
        # (the whole tick in C: only for this class's own predict and correct)
        self._c_step = (FAST is not None and type(self).predict is KalmanFilter.predict
                        and type(self).correct is KalmanFilter.correct)

    @property
    def xi(self) -> np.ndarray:
        return self._xi.copy()

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    @property
    def gain(self) -> np.ndarray:
        return self._gain.copy()

    def innovation_covariance(self) -> np.ndarray:
        """``S = C P C^T + R`` (2, 2) [m^2] for the current ``P``."""
        return self._C @ self._P @ self._C.T + self._R

    # -- the two steps of IV-B1 -----------------------------------------------------------

    def predict(self, plate_angles: np.ndarray) -> None:
        """Step 1: ``xi = A xi + B u``, ``P = A P A^T + Q`` (u = angles held, (2,) [rad])."""
        if FAST is not None:              # the same arithmetic in C (fastpath.py)
            xi, P = np.empty(6), np.empty((6, 6))
            try:
                FAST.kf_predict(self._A, self._B, self._Q, self._xi, self._P, plate_angles,
                                xi, P)
            except (TypeError, ValueError):    # (a non-contiguous input: numpy below)
                pass
            else:
                self._xi, self._P = xi, P
                return
        self._xi = self._A @ self._xi + self._B @ plate_angles
        self._P = self._A @ self._P @ self._A.T + self._Q

    def output_error(self, y: np.ndarray) -> np.ndarray:
        """``e = y - C xi`` (2,) [m] (the innovation after :meth:`predict`)."""
        return y - self._C @ self._xi

    def innovation(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(e, S)``: ``e = y - C xi`` (2,) [m] and ``S = C P C^T + R`` (2, 2) [m^2]."""
        return y - self._C @ self._xi, self._C @ self._P @ self._C.T + self._R

    def correct(self, e: np.ndarray, S: np.ndarray) -> None:
        """Step 2 with the innovation ``e`` and its covariance ``S`` (Joseph form)."""
        if FAST is not None:              # the same arithmetic in C (fastpath.py)
            gain, xi, P = np.empty((6, 2)), np.empty(6), np.empty((6, 6))
            try:
                status = FAST.kf_correct(self._C, self._R, self._xi, self._P, e, S, gain,
                                         xi, P)
            except (TypeError, ValueError):    # (a non-contiguous input: numpy below)
                status = None
            if status == -1:
                raise np.linalg.LinAlgError("innovation covariance S not positive definite")
            if status == 0:
                self._xi, self._P, self._gain = xi, P, gain
                return
        gain = spd_solve(S, self._C @ self._P).T
        ikc = self._I - gain @ self._C
        self._xi = self._xi + gain @ e
        self._P = ikc @ self._P @ ikc.T + gain @ self._R @ gain.T
        self._gain = gain

    def gated_step(self, plate_angles: np.ndarray, measurement: Measurement,
                   gate: OutlierGate, prediction: np.ndarray | None = None
                   ) -> tuple[bool, np.ndarray, np.ndarray, np.ndarray | None,
                              np.ndarray]:
        """One tick: :meth:`predict` with the angles, then gate the reading and correct.

        ``gate`` tests the innovation on this filter's prediction or, with ``prediction``
        (6,) (another estimator's state: the MHE's), on ``xi_bar = A prediction + B u``;
        an accepted valid reading corrects this filter (with its own innovation) and
        joins the gate's window. Returns ``(outlier, u, y, xi_bar, P_pred)``: the checked
        angles (2,) [rad] and reading (2,) [m], ``xi_bar`` (6,) (None without
        ``prediction``) and the predicted covariance (6, 6) (before the correction).
        Raises InputError for malformed angles or a malformed reading, before anything
        changes. (In C when the fast paths are built: the same arithmetic as the numpy
        lines below, one call instead of about twenty.)
        """
        if self._c_step:
            xi, P, gain = np.empty(6), np.empty((6, 6)), np.empty((6, 2))
            pred = _NONE if prediction is None else prediction
            xi_bar = _NONE if prediction is None else np.empty(6)
            P_pred = np.empty((6, 6))
            try:
                status = FAST.kf_step(self._A, self._B, self._C, self._Q, self._R, self._xi,
                                      self._P, plate_angles, measurement.ball,
                                      measurement.valid, pred, gate._buffer,
                                      gate._counters, gate._c_settings, xi, P, gain, xi_bar,
                                      P_pred)
            except (TypeError, ValueError):  # (a list, a float32 array: numpy below)
                status = -2
            if status != -2:                 # (-2: not finite; numpy below says why)
                self._xi, self._P = xi, P
                if status == -1:
                    raise np.linalg.LinAlgError("innovation covariance S not positive "
                                                "definite")
                if status == 0:
                    self._gain = gain
                return (status == 1, plate_angles, measurement.ball,
                        None if prediction is None else xi_bar, P_pred)
        u = check_angles(plate_angles)
        y = check_measurement(measurement)
        self.predict(u)
        P_pred = self._P                   # (correct assigns a new array)
        xi_bar = None if prediction is None else self._A @ prediction + self._B @ u
        outlier = self._gate_and_correct(y, measurement.valid, gate,
                                         self._xi if xi_bar is None else xi_bar)
        return outlier, u, y, xi_bar, P_pred

    def _gate_and_correct(self, y: np.ndarray, valid: bool, gate: OutlierGate,
                          at: np.ndarray) -> bool:
        """Gate the reading ``y`` on the prediction ``at`` (6,); correct if accepted.

        Returns whether it was rejected as an outlier (False for an invalid reading).
        """
        if not valid:
            return False
        e = y - self._C @ at
        S = self.innovation_covariance()
        if gate.is_outlier(e, S):
            return True
        self.correct(e if at is self._xi else self.output_error(y), S)
        gate.accept(e)
        return False

    # -- Observer ------------------------------------------------------------------------

    def _measure(self, measurement: Measurement) -> bool:
        """Gate and correct; returns whether the measurement was rejected as an outlier."""
        y = check_measurement(measurement)
        return self._gate_and_correct(y, measurement.valid, self.gate, self._xi)

    def _estimate(self, outlier: bool, t0: float) -> Estimate:
        return Estimate(x=self._xi[:4].copy(), d=self._xi[4:].copy(), outlier=outlier,
                        solve_time=time.perf_counter() - t0, iterations=0)

    def reset(self, measurement: Measurement) -> Estimate:
        """Start from the prior (:attr:`KalmanSettings.initial_std`) and the first reading."""
        t0 = time.perf_counter()
        self._xi, self._P = np.zeros(6), self.settings.P0
        self._gain = np.zeros((6, 2))
        self.gate.reset()
        self._started = True
        return self._estimate(self._measure(measurement), t0)

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray | None = None) -> Estimate:
        """Predict with the angles held since the last tick, then correct.

        ``plate_angles``: ``[beta, alpha]`` (2,) [rad]; the correction is skipped for an
        invalid measurement or an outlier.
        """
        t0 = time.perf_counter()
        if not self._started:
            raise InputError("KalmanFilter.update before reset: call reset(measurement) first")
        outlier = self.gated_step(plate_angles, measurement, self.gate)[0]
        return self._estimate(outlier, t0)


def steady_state_covariance(model: DiscreteModel, Q: np.ndarray, R: np.ndarray
                            ) -> tuple[np.ndarray, np.ndarray]:
    """``(P, L)``: the predicted covariance solving the DARE and the gain ``P C^T S^-1``.

    Shapes: P (n, n), L (n, p).
    """
    P = solve_discrete_are(model.A.T, model.C.T, Q, R)
    S = model.C @ P @ model.C.T + R
    return P, np.linalg.solve(S, model.C @ P).T


class SteadyStateKalmanFilter(KalmanFilter):
    """The Kalman filter with its constant steady-state gain (``scipy`` DARE).

    :attr:`P` is the steady-state predicted covariance after :meth:`predict` and the
    filtered one after a correction; the outlier gate uses the steady ``S``.
    """

    def __init__(self, settings: KalmanSettings | None = None) -> None:
        super().__init__(settings)
        self._P_prior, self._gain = steady_state_covariance(self.model, self._Q, self._R)
        ikc = np.eye(6) - self._gain @ self._C
        self._P_post = ikc @ self._P_prior @ ikc.T + self._gain @ self._R @ self._gain.T
        self._P = self._P_prior

    def predict(self, plate_angles: np.ndarray) -> None:
        self._xi = self._A @ self._xi + self._B @ plate_angles
        self._P = self._P_prior

    def correct(self, e: np.ndarray, S: np.ndarray) -> None:
        self._xi = self._xi + self._gain @ e
        self._P = self._P_post

    def reset(self, measurement: Measurement) -> Estimate:
        """Start at rest with no offset, at the measured position if the reading is valid.

        (The constant gain would take several ticks to pull a zero prior there.)
        """
        t0 = time.perf_counter()
        y = check_measurement(measurement)
        self._xi = np.zeros(6)
        if measurement.valid:
            self._xi[[0, 2]] = y
        self._P = self._P_post
        self.gate.reset()
        self._started = True
        return self._estimate(False, t0)
