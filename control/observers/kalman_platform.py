"""Kalman filters on the platform model, and the time-varying disturbance weights of VI-C1.

:class:`PlatformKalmanFilter` estimates the ball and the offset ``d`` on the same model as
:class:`stewart.control.controllers.mpc_platform.PlatformMPC`
(:func:`stewart.control.models.platform.platform_model` in its angle-input form): ``xi = [x_b, x_b',
y_b, y_b', servo states, d_beta, d_alpha]``, the commanded angles as known inputs (the one sent at
the start of the tick and the one before it, which the servos still see for the transport delay),
the ball position measured. The servo states are driven by the known commands; they get a tiny
process noise only (``servo_var``) and so follow the model's copy that the MPC keeps (the
estimate and the prediction agree). The ball's process noise, R, Q_d, the prior and the
outlier gate are :class:`stewart.control.observers.kalman.KalmanSettings`'s (the thesis's V-B1
weights).

Detectability (checked at construction, :func:`stewart.control.models.thesis.check_detectable`): the
servo modes are stable (|lambda| < 1) whether or not the ball shows them, and ``d`` is seen
through the ball's acceleration, as in eq. 23 on eq. 16.

Time-varying disturbance weights (section VI-C1: "the weight on the estimate is increased
at t = 1.5 and t = 3 s", to let the estimate converge fast first and then hold it steady):
``disturbance_schedule`` lists ``(t_from [s], factor)`` pairs; from ``t_from`` on (the
measurement's time stamp) the random-walk variance of ``d`` is ``factor *
disturbance_var``. The thesis gives no factors; :data:`VI_C1_SCHEDULE` is this project's
choice (a tenth at 1.5 s, a hundredth at 3 s), measured in ``stewart study thesis``.
:class:`ScheduledKalmanFilter` gives the same schedule to the eq. 16 filter
(:class:`stewart.control.observers.kalman.KalmanFilter`).

Tick time: with the C fast paths :meth:`PlatformKalmanFilter.update` is one call of
``kf_step`` (the eq. 16 filter's whole tick with its outlier gate), the command history
folded into one input: ``B_stack = [B_0, B_1, ..., B_m]`` (n, 2 (m + 1)) times ``u =
[theta_k, theta_{k-1}, ..., theta_{k-m}]`` is :meth:`PlatformKalmanFilter.predict`'s sum
(the same products, equal to rounding). Q_d's schedule is applied before the call. An
input the C code does not take, or a model beyond its 16 states or inputs, runs the numpy
path (so does ``STEWART_PURE_PYTHON=1``); tests/test_fastpath.py checks one against the
other.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from stewart.control.fastpath import FAST
from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.platform import PlatformModelSettings, angle_input_form, platform_model
from stewart.control.models.thesis import check_detectable
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.control.observers.outliers import OutlierGate
from stewart.control.observers.support import check_angles, check_measurement, spd_solve
from stewart.exceptions import InputError

#: VI-C1's schedule as this project reads it: ``(t_from [s], factor on Q_d)``.
VI_C1_SCHEDULE = ((1.5, 0.1), (3.0, 0.01))

_C_MAX_N = 16              # (the largest state and input of the C tick kf_step: MAX_N)
_NONE = np.zeros(0)        # (an absent optional buffer of the C tick)


def _schedule(owner: str, value: object) -> tuple[tuple[float, float], ...]:
    try:
        pairs = tuple((float(t), float(f)) for t, f in value)  # type: ignore[union-attr]
    except (TypeError, ValueError):
        raise InputError(f"{owner}.disturbance_schedule = {value!r}: allowed pairs "
                         "(t_from [s], factor)") from None
    times = [t for t, _ in pairs]
    if any(not (math.isfinite(t) and t >= 0) for t in times) or times != sorted(times):
        raise InputError(f"{owner}.disturbance_schedule = {value!r}: the times must be "
                         "finite, >= 0 and increasing")
    if any(not (math.isfinite(f) and 0 < f <= 1e3) for _, f in pairs):
        raise InputError(f"{owner}.disturbance_schedule = {value!r}: factors allowed in "
                         "(0, 1000]")
    return pairs


def _factor(schedule: tuple[tuple[float, float], ...], t: float) -> float:
    factor = 1.0
    for t_from, f in schedule:
        if t >= t_from:
            factor = f
    return factor


@dataclass(frozen=True)
class PlatformKalmanSettings:
    """Settings of :class:`PlatformKalmanFilter`.

    Attributes:
        kalman: R, the ball's Q, Q_d, the prior and the outlier gate (its ``Ts``,
            ``signs`` and ``gravity`` also set the model's).
        model: the platform model's options (its dt, signs and gravity are replaced by
            ``kalman``'s).
        servo_var: per-step process variance of each servo state [rad^2, (rad/s)^2].
        servo_initial_std: prior standard deviation of the servo states (the plate starts
            at rest where it was commanded) [rad, rad/s].
        disturbance_schedule: ``(t_from, factor)`` pairs (module docstring; () : none).
    """

    kalman: KalmanSettings = field(default_factory=KalmanSettings)
    model: PlatformModelSettings = field(default_factory=PlatformModelSettings)
    servo_var: float = 1e-12
    servo_initial_std: float = 1e-6
    disturbance_schedule: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.kalman, KalmanSettings):
            raise InputError("PlatformKalmanSettings.kalman: allowed a KalmanSettings")
        if not isinstance(self.model, PlatformModelSettings):
            raise InputError("PlatformKalmanSettings.model: allowed a PlatformModelSettings")
        for name in ("servo_var", "servo_initial_std"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise InputError(f"PlatformKalmanSettings.{name} = {v!r}: allowed > 0")
        object.__setattr__(self, "disturbance_schedule",
                           _schedule("PlatformKalmanSettings", self.disturbance_schedule))

    def discrete_model(self) -> DiscreteModel:
        """The platform model with the filter's sampling time, signs and gravity."""
        k, m = self.kalman, self.model
        return platform_model(replace(m, dt=k.Ts, signs=k.signs, gravity=k.gravity))


class PlatformKalmanFilter(Observer):
    """The Kalman filter on the platform model (module docstring).

    Attributes (read only): :attr:`xi` (n,), :attr:`P` (n, n), :attr:`model` (the
    rate-input platform model), :attr:`n` (4 + servo states + 2).
    """

    def __init__(self, settings: PlatformKalmanSettings | None = None) -> None:
        self.settings = s = settings or PlatformKalmanSettings()
        self.model = s.discrete_model()
        form = angle_input_form(self.model)
        nb = form.A.shape[0]                      # ball and servo states
        n = nb + 2
        self.n = n
        a = np.zeros((n, n))
        a[:nb, :nb], a[:nb, nb:] = form.A, form.E
        a[nb:, nb:] = np.eye(2)
        self._A = a
        # (m + 2, n, 2): the command sent now, the one before, ... (module docstring)
        self._B_history = np.concatenate([form.B_history,
                                          np.zeros((len(form.B_history), 2, 2))], axis=1)
        self._C = np.hstack([form.C, np.zeros((2, 2))])
        inputs = tuple(f"{axis}_{j}" for j in range(len(form.B_history))
                       for axis in ("beta", "alpha"))
        augmented = DiscreteModel(a, np.hstack(list(self._B_history)), self._C,
                           np.zeros((n, 0)), np.zeros((2, 0)), self.model.Ts,
                           (*form.state_names, "d_beta", "d_alpha"), inputs,
                           ("x_b", "y_b"), (), f"eq23({self.model.source})")
        check_detectable(augmented)
        k = s.kalman
        ns = nb - 4
        self._q_ball = np.array(k.process_var + (s.servo_var,) * ns)
        self._q_d = np.array(k.disturbance_var)
        self._R = k.R
        p0 = np.concatenate([k.initial_std[:4], [s.servo_initial_std] * ns,
                             k.initial_std[4:]])
        self._P0 = np.diag(p0 ** 2)
        self._I = np.eye(n)
        self.gate = OutlierGate(k.outliers)
        self._started = False
        self._factor = 1.0
        self._set_q(1.0)
        self._reset_state()
        # The whole tick in C (kf_step, as KalmanFilter.gated_step): the commands as one
        # input, u = [theta_k, theta_{k-1}, ...] (2 (m + 1),), and B_stack = [B_0, B_1,
        # ...] (n, 2 (m + 1)), so that B_stack u is predict's sum of B_j theta_{k-j}
        # (the same products, summed in another order: equal to rounding). Only for this
        # class's own predict and _correct, and up to the C code's 16 states and inputs.
        self._B_stack = np.ascontiguousarray(np.hstack(list(self._B_history)))
        self._C = np.ascontiguousarray(self._C)
        self._R = np.ascontiguousarray(self._R, dtype=float)
        cls = type(self)
        self._c_step = (FAST is not None and max(self._B_stack.shape) <= _C_MAX_N
                        and cls.predict is PlatformKalmanFilter.predict
                        and cls._correct is PlatformKalmanFilter._correct)
        self._gain_c = np.empty((n, 2))         # (kf_step's gain: not kept)

    def _q_matrix(self, factor: float) -> np.ndarray:
        """The process covariance (n, n) with the factor ``factor`` on Q_d."""
        return np.diag(np.concatenate([self._q_ball, factor * self._q_d]))

    def _set_q(self, factor: float) -> None:
        self._factor = factor
        self._Q = self._q_matrix(factor)

    def _reset_state(self) -> None:
        self._xi = np.zeros(self.n)
        self._P = self._P0.copy()
        # the commands sent before, newest first (the loop starts with the plate level)
        self._theta_old = np.zeros((len(self._B_history) - 1, 2))

    @property
    def xi(self) -> np.ndarray:
        return self._xi.copy()

    @property
    def P(self) -> np.ndarray:
        return self._P.copy()

    @property
    def disturbance_factor(self) -> float:
        """The schedule's factor on Q_d in force (1 without a schedule)."""
        return self._factor

    def predict(self, plate_angles: np.ndarray) -> None:
        """One tick with the command sent at its start (2,) [rad] (and the one before)."""
        new = np.asarray(plate_angles, dtype=float)
        self._xi = (self._A @ self._xi + self._B_history[0] @ new
                    + np.einsum("jnc,jc->n", self._B_history[1:], self._theta_old))
        self._P = self._A @ self._P @ self._A.T + self._Q
        self._theta_old = np.vstack([new[None], self._theta_old[:-1]])

    def _correct(self, y: np.ndarray, valid: bool) -> bool:
        if not valid:
            return False
        e = y - self._C @ self._xi
        S = self._C @ self._P @ self._C.T + self._R
        if self.gate.is_outlier(e, S):
            return True
        gain = spd_solve(S, self._C @ self._P).T
        ikc = self._I - gain @ self._C
        self._xi = self._xi + gain @ e
        self._P = ikc @ self._P @ ikc.T + gain @ self._R @ gain.T
        self.gate.accept(e)
        return False

    def _c_update(self, measurement: Measurement, plate_angles: np.ndarray, t0: float
                  ) -> Estimate | None:
        """:meth:`update` in one C call (``kf_step``), or None (nothing changed).

        The same arithmetic as :meth:`predict` and :meth:`_correct` with the outlier gate
        (tests/test_fastpath.py). None for an input the C code does not take (a reading
        that is not a float64 array, a command of another shape, a number that is not
        finite): the numpy path then acts and says why.
        """
        factor = _factor(self.settings.disturbance_schedule, measurement.t)
        q = self._Q if factor == self._factor else self._q_matrix(factor)
        n = self.n
        xi, P = np.empty(n), np.empty((n, n))
        try:
            u = np.concatenate((plate_angles, self._theta_old.ravel()))
            status = FAST.kf_step(self._A, self._B_stack, self._C, q, self._R, self._xi,
                                  self._P, u, measurement.ball, measurement.valid, _NONE,
                                  self.gate._buffer, self.gate._counters,
                                  self.gate._c_settings, xi, P, self._gain_c, _NONE, _NONE)
        except (TypeError, ValueError):       # (a list, a float32 array, a wrong shape)
            return None
        if status == -2:                      # (not finite: the numpy path says why)
            return None
        self._factor, self._Q = factor, q
        self._xi, self._P = xi, P
        self._theta_old = u[:-2].reshape(self._theta_old.shape)
        if status == -1:
            raise np.linalg.LinAlgError("innovation covariance S not positive definite")
        return self._estimate(status == 1, t0)

    def _estimate(self, outlier: bool, t0: float) -> Estimate:
        return Estimate(x=self._xi[:4].copy(), d=self._xi[-2:].copy(), outlier=outlier,
                        solve_time=time.perf_counter() - t0)

    def reset(self, measurement: Measurement) -> Estimate:
        t0 = time.perf_counter()
        self._reset_state()
        self.gate.reset()
        self._set_q(_factor(self.settings.disturbance_schedule, measurement.t))
        self._started = True
        y = check_measurement(measurement)
        return self._estimate(self._correct(y, measurement.valid), t0)

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray | None = None) -> Estimate:
        """Predict with the command sent at the last tick, then correct with the reading."""
        t0 = time.perf_counter()
        if not self._started:
            raise InputError("PlatformKalmanFilter.update before reset: call "
                             "reset(measurement) first")
        if self._c_step:
            estimate = self._c_update(measurement, plate_angles, t0)
            if estimate is not None:
                return estimate
        u = check_angles(plate_angles)
        y = check_measurement(measurement)
        factor = _factor(self.settings.disturbance_schedule, measurement.t)
        if factor != self._factor:
            self._set_q(factor)
        self.predict(u)
        return self._estimate(self._correct(y, measurement.valid), t0)


class ScheduledKalmanFilter(KalmanFilter):
    """The eq. 16 :class:`~stewart.control.observers.kalman.KalmanFilter` with VI-C1's schedule.

    Args:
        settings: the filter's settings.
        schedule: ``(t_from [s], factor on Q_d)`` pairs (default :data:`VI_C1_SCHEDULE`).
    """

    def __init__(self, settings: KalmanSettings | None = None,
                 schedule: tuple[tuple[float, float], ...] = VI_C1_SCHEDULE) -> None:
        super().__init__(settings)
        self.schedule = _schedule("ScheduledKalmanFilter", schedule)
        self._q_base = self._Q.copy()
        self._factor = 1.0

    @property
    def disturbance_factor(self) -> float:
        return self._factor

    def _apply(self, t: float) -> None:
        factor = _factor(self.schedule, t)
        if factor != self._factor:
            q = self._q_base.copy()
            q[4:, 4:] *= factor
            self._Q = np.ascontiguousarray(q)
            self._factor = factor

    def reset(self, measurement: Measurement) -> Estimate:
        self._Q, self._factor = self._q_base.copy(), 1.0
        self._apply(measurement.t)
        return super().reset(measurement)

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray | None = None) -> Estimate:
        self._apply(measurement.t)
        return super().update(measurement, plate_angles, plate_rates)
