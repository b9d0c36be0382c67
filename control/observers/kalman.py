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
of 2.5 mm, squared, is the variance ``6.25e-6 m^2``. :data:`SIGMA_V_THESIS` is therefore
2.5e-3 m (the value to give a simulated touch film).

Outliers (VI-A): a measurement whose innovation lies outside ``factor`` standard deviations
of a window of the last ``window`` (15) accepted innovations is skipped (prediction only)
and flagged in :attr:`Estimate.outlier` (see :class:`OutlierGate`; the thesis's factor is 2,
the default here 3, see :class:`OutlierSettings`).
Invalid measurements (``valid=False``) are prediction only as well, not flagged.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import solve_discrete_are
from scipy.linalg.lapack import dposv as _dposv

from stewart.ball.base import SIGNS, G
from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.models.thesis import (
    TS_DEFAULT,
    DiscreteModel,
    angle_input_model,
    augmented,
    check_detectable,
)
from stewart.exceptions import InputError, plain
from stewart.fastpath import FAST

_NONE = np.zeros(0)       # (an absent optional buffer of the C tick)

#: The thesis's touch-film noise level sigma_v [m] per axis (section V, see module docstring).
SIGMA_V_THESIS = 2.5e-3
#: The thesis's outlier threshold (VI-A) [standard deviations]; the default is 3 (see
#: :class:`OutlierSettings`).
THESIS_OUTLIER_FACTOR = 2.0


def _positive_tuple(owner: str, name: str, value: object, length: int) -> tuple[float, ...]:
    arr = np.asarray(value, dtype=float).ravel()
    if arr.shape != (length,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise InputError(f"{owner}.{name} = {plain(value)}: allowed {length} finite values > 0")
    return tuple(float(v) for v in arr)


@dataclass(frozen=True)
class OutlierSettings:
    """Outlier rejection (VI-A).

    Attributes:
        enabled: reject outliers at all.
        window: number of accepted innovations the spread is taken over (>= 2; the
            thesis: 15).
        factor: a measurement more than ``factor`` standard deviations off is an outlier
            (> 0). The default is 3, not the thesis's 2 (:data:`THESIS_OUTLIER_FACTOR`): at
            2 the gate skips 8-13 % of clean measurements and worsens the position error
            by 15-50 %; at 3 it skips under 1 %, costs about 3 %, and still catches
            faults from about 1.2 cm (the innovation's spread is about 3 mm).
        min_samples: the window's spread is used once it holds this many innovations
            (2 <= min_samples <= window); before, only the filter's predicted spread.
        max_consecutive: after this many rejections in a row the next measurement is
            accepted whatever its innovation (>= 1; not in the thesis). Without it the gate
            can lock out: a few noisy readings tilt the velocity estimate, the prediction
            runs off, and every reading is rejected while the error grows as fast as the
            predicted spread. With process noise as large as the thesis's Q this happened
            for 30 ticks at 3 sigma (78 mm error) and for good at 2 sigma (position RMS
            20-150 mm instead of 1.4 mm); 5 (25 ms) removes it.
    """

    enabled: bool = True
    window: int = 15
    factor: float = 3.0
    min_samples: int = 5
    max_consecutive: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.window, int) and self.window >= 2):
            raise InputError(f"OutlierSettings.window = {plain(self.window)}: allowed an "
                             "integer >= 2")
        if not (math.isfinite(self.factor) and self.factor > 0):
            raise InputError(f"OutlierSettings.factor = {plain(self.factor)}: allowed a finite "
                             "value > 0 [standard deviations]")
        if not (isinstance(self.min_samples, int) and 2 <= self.min_samples <= self.window):
            raise InputError(f"OutlierSettings.min_samples = {plain(self.min_samples)}: allowed an "
                             f"integer in [2, window = {self.window}]")
        if not (isinstance(self.max_consecutive, int) and self.max_consecutive >= 1):
            raise InputError(f"OutlierSettings.max_consecutive = {plain(self.max_consecutive)}: "
                             "allowed an integer >= 1")


class OutlierGate:
    """The VI-A test on innovations ``e = y - C xi_{k|k-1}`` [m], per axis.

    Axis i is off when ``|e_i - mean_i| > factor * sigma_i``, with ``mean_i`` and the sample
    standard deviation taken over the window of accepted innovations, and ``sigma_i`` never
    below the filter's own predicted innovation spread ``sqrt(S_ii)``. The floor matters:
    rejected innovations stay out of the window, so without it the window's spread shrinks
    (a normal sample cut at 2 sigma has a 12 % smaller spread), the gate tightens, and it
    settles at rejecting about 15 % of clean measurements. A measurement is off if either
    axis is. After ``max_consecutive`` rejections in a row the next one is accepted (see
    :class:`OutlierSettings`). Innovations rather than raw measurements are windowed, since
    a moving ball's positions spread by their motion.
    """

    def __init__(self, settings: OutlierSettings, n_outputs: int = 2) -> None:
        self.settings = settings
        self.n_outputs = n_outputs
        self._buffer = np.zeros((settings.window, n_outputs))   # ring buffer [m]
        self._ones = np.ones(settings.window)
        # [count, next, run]: accepted innovations in the window, the next slot to write,
        # rejections in a row (an array, so that the C tick of the Kalman filter
        # (KalmanFilter.gated_step) updates them in place)
        self._counters = np.zeros(3, dtype=np.int64)
        # (the settings for that C tick: enabled, factor, min_samples, max_consecutive)
        self._c_settings = np.array([float(settings.enabled), settings.factor,
                                     settings.min_samples, settings.max_consecutive])

    def reset(self) -> None:
        self._counters[:] = 0

    @property
    def window(self) -> np.ndarray:
        """The accepted innovations in the window, (count, p) [m] (in no particular order)."""
        return self._buffer[:int(self._counters[0])].copy()

    def is_outlier(self, innovation: np.ndarray, S: np.ndarray) -> bool:
        """Whether ``innovation`` (p,) with predicted covariance ``S`` (p, p) is an outlier.

        Call it once per measurement: it counts the rejections in a row.
        """
        s = self.settings
        if not s.enabled:
            return False
        outlier = self._window_test(innovation, S)
        outlier = outlier and int(self._counters[2]) < s.max_consecutive
        self._counters[2] = self._counters[2] + 1 if outlier else 0
        return outlier

    def _window_test(self, innovation: np.ndarray, S: np.ndarray) -> bool:
        """The window test of :meth:`is_outlier` without its count of rejections."""
        s, count = self.settings, int(self._counters[0])
        if FAST is not None:              # the same test in C (fastpath.py)
            window = self._buffer[:count] if count >= s.min_samples else self._buffer[:0]
            try:
                return FAST.window_gate(window, innovation, S, s.factor)
            except (TypeError, ValueError):    # (a non-contiguous input: Python below)
                pass
        # (in Python floats, per axis: p = 2 numbers, where numpy's calls cost more than
        # the arithmetic; the window's sums as two products)
        sigma = [math.sqrt(v) for v in S.diagonal().tolist()]
        centre = [0.0] * self.n_outputs
        if count >= s.min_samples:
            window = self._buffer[:count]
            ones = self._ones[:count]
            sums = (ones @ window).tolist()
            squares = (ones @ (window * window)).tolist()
            for i in range(self.n_outputs):
                centre[i] = sums[i] / count
                variance = max(squares[i] - sums[i] * centre[i], 0.0) / (count - 1)
                sigma[i] = max(sigma[i], math.sqrt(variance))
        factor = s.factor
        return any(not abs(e - c) <= factor * sd     # (an outlier if NaN, as before)
                   for e, c, sd in zip(innovation.tolist(), centre, sigma, strict=True))

    def accept(self, innovation: np.ndarray) -> None:
        """Add an accepted innovation (p,) to the window."""
        count, at, _ = self._counters.tolist()
        self._buffer[at] = innovation
        self._counters[:2] = (min(count + 1, len(self._buffer)),
                              (at + 1) % len(self._buffer))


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
