"""The servo lag as the controllers see it: identified from the full model's step responses.

The controllers command plate angles ``[beta, alpha]``; the full model (the servo model of
:mod:`stewart.dynamics.servo`: transport delay, quantisation, rate limit, a PD position loop
with a deadband, on cranks that carry the linkage, the plate and the ball) turns each
command into a plate motion that lags it. :func:`step_responses` records that motion for
plate-angle steps commanded the way the control loop commands them (the corrected eq. 6 to
six crank angles, held), sampled every millisecond; :func:`fit_lag` fits a lag from the
commanded to the actual plate angle, per unit step:

* ``order=1``: a transport delay and a first-order lag,
  ``y(t) = k (1 - exp(-(t - tau_d) / tau))`` for ``t > tau_d``;
* ``order=2``: a transport delay and a second-order lag of natural frequency ``wn`` and
  damping ratio ``zeta``, ``y'' = wn^2 (k u(t - tau_d) - y) - 2 zeta wn y'``.

The fit is a joint least-squares fit over every step (each response divided by its
commanded amplitude); its quality is the RMS and largest residual in per cent of the step.
:func:`identify_servo_lag` does both orders and returns a :class:`LagIdentification`;
``stewart study servo-lag`` prints it. The controllers read the identified values from
:data:`stewart.control.models.servo_lag.IDENTIFIED_LAG`, and a test checks that default against a
fresh identification.

Small steps (default 0.01-0.03 rad) keep the servo's rate limit out of the response (a
0.03 rad plate step moves a crank by about 0.1 rad, which the 10.5 rad/s limit lets through
in 10 ms while the lag itself takes 20 ms); the largest plate rate the servos allow is
measured separately on a large step (:func:`rate_limit`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy.linalg import expm
from scipy.optimize import least_squares

from stewart import geometry as geo
from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.dynamics.simulator import Simulator
from stewart.exceptions import InputError
from stewart.kinematics.analytic import CorrectedIK
from stewart.model import StewartModel

#: Plate-angle step amplitudes of the identification [rad] (each up and down, per axis).
STEP_AMPLITUDES = (0.01, 0.02, 0.03)
#: How long each step response is recorded [s].
STEP_DURATION = 0.06
#: Sampling of the recorded responses [s] (the simulator's control period in the runs).
SAMPLE_DT = 0.001
AXES = ("beta", "alpha")


@dataclass(frozen=True)
class StepResponse:
    """One plate-angle step of the full model.

    Attributes:
        axis: "beta" or "alpha" (the commanded axis).
        amplitude: the commanded step [rad] (signed).
        t: sample times after the command [s], (n,).
        angle: the actual plate angle of that axis minus its start value [rad], (n,).
        cross: the other axis's angle minus its start value [rad], (n,) (coupling).
    """

    axis: str
    amplitude: float
    t: np.ndarray
    angle: np.ndarray
    cross: np.ndarray


@dataclass(frozen=True)
class LagFit:
    """A fitted lag from the commanded to the actual plate angle.

    Attributes:
        order: 1 or 2.
        delay: transport delay tau_d [s].
        gain: static gain k (1: the plate reaches the command).
        time_constant: tau [s] (order 1; NaN for order 2).
        natural_frequency: wn [rad/s] (order 2; NaN for order 1).
        damping_ratio: zeta (order 2; NaN for order 1).
        rms_percent: RMS residual over every sample in per cent of the step.
        max_percent: largest residual in per cent of the step.
        steps: how many responses were fitted.
    """

    order: int
    delay: float
    gain: float
    time_constant: float
    natural_frequency: float
    damping_ratio: float
    rms_percent: float
    max_percent: float
    steps: int

    def response(self, t: np.ndarray) -> np.ndarray:
        """The fitted unit-step response at times ``t`` [s] (n,)."""
        return _unit_response(self.order, self._params(), np.asarray(t, float))

    def _params(self) -> np.ndarray:
        if self.order == 1:
            return np.array([self.delay, self.gain, self.time_constant])
        return np.array([self.delay, self.gain, self.natural_frequency, self.damping_ratio])

    def describe(self) -> str:
        """One line for reports."""
        if self.order == 1:
            lag = f"tau = {1e3 * self.time_constant:.2f} ms"
        else:
            lag = (f"wn = {self.natural_frequency:.1f} rad/s, "
                   f"zeta = {self.damping_ratio:.3f}")
        return (f"order {self.order}: delay {1e3 * self.delay:.2f} ms, {lag}, gain "
                f"{self.gain:.4f}; residual rms {self.rms_percent:.2f} %, max "
                f"{self.max_percent:.2f} % of the step ({self.steps} steps)")


@dataclass(frozen=True)
class LagIdentification:
    """Both fits and what the large step showed.

    Attributes:
        first, second: the :class:`LagFit` of order 1 and 2.
        plate_rate_limit: the largest plate rate on a large step [rad/s] (the servos'
            speed limit seen at the plate).
        responses: the step responses the fits used.
    """

    first: LagFit
    second: LagFit
    plate_rate_limit: float
    responses: tuple[StepResponse, ...]

    @property
    def best(self) -> LagFit:
        """The fit with the smaller RMS residual."""
        return self.first if self.first.rms_percent <= self.second.rms_percent else self.second

    def lines(self) -> list[str]:
        return [self.first.describe(), self.second.describe(),
                f"plate rate limit on a 0.15 rad step: {self.plate_rate_limit:.2f} rad/s",
                f"better fit: order {self.best.order}"]


def _plate_angles(pose: np.ndarray) -> np.ndarray:
    """``[beta, alpha]`` of a plate pose (6,) (pose[4], pose[3])."""
    return np.array([pose[4], pose[3]])


def step_responses(stewart: StewartModel, amplitudes: tuple[float, ...] = STEP_AMPLITUDES,
                   axes: tuple[str, ...] = AXES, duration: float = STEP_DURATION,
                   ball: tuple[float, float] | None = (0.0, 0.0),
                   settings: SimulationSettings | None = None) -> list[StepResponse]:
    """Plate-angle steps on the full model, up and down, per axis and amplitude.

    Each run starts at rest at home (the ball at ``ball`` on the plate), commands the
    plate angles of the step through the corrected eq. 6 at ``t = 0`` (as the control loop
    does) and holds that command for ``duration`` seconds, recording the actual plate
    angles every :data:`SAMPLE_DT`. ``settings`` may set the integrator; its
    ``control_dt`` and ``physics_dt`` are replaced by :data:`SAMPLE_DT`.
    """
    if not amplitudes or any(not (math.isfinite(a) and 0 < a <= 0.2) for a in amplitudes):
        raise InputError(f"amplitudes = {amplitudes!r}: allowed values in (0, 0.2] rad")
    bad = [a for a in axes if a not in AXES]
    if bad or not axes:
        raise InputError(f"axes = {axes!r}: allowed a non-empty subset of {AXES}")
    if not (math.isfinite(duration) and 0.01 <= duration <= 2.0):
        raise InputError(f"duration = {duration!r} s: allowed [0.01, 2]")
    params = stewart.params
    base = settings or SimulationSettings()
    sim_settings = SimulationSettings(
        control_dt=SAMPLE_DT, physics_dt=SAMPLE_DT, integrator=base.integrator,
        servo_model="servo", dynamics=base.dynamics, contact_refresh=base.contact_refresh,
        project_every=base.project_every)
    ik = CorrectedIK(params)
    home = geo.home_pose(params)
    out = []
    n = round(duration / SAMPLE_DT)
    for axis in axes:
        for amp in amplitudes:
            for sign in (1.0, -1.0):
                sim = Simulator(stewart, sim_settings)
                obs = sim.reset(home, ball=ball if ball is not None else (0.0, 0.0))
                start = _plate_angles(obs.plate_pose)
                pose = home.copy()
                pose[4 if axis == "beta" else 3] = sign * amp
                servo = ik.servo_angles(pose)
                if servo is None:
                    raise InputError(f"step {sign * amp:+.3f} rad about {axis} is not "
                                     "reachable")
                t, ang, cross = [0.0], [0.0], [0.0]
                for k in range(n):
                    obs = sim.step(servo)
                    d = _plate_angles(obs.plate_pose) - start
                    t.append((k + 1) * SAMPLE_DT)
                    ang.append(d[0] if axis == "beta" else d[1])
                    cross.append(d[1] if axis == "beta" else d[0])
                out.append(StepResponse(axis, sign * amp, np.array(t), np.array(ang),
                                        np.array(cross)))
    return out


def rate_limit(stewart: StewartModel, amplitude: float = 0.15,
               settings: SimulationSettings | None = None) -> float:
    """The largest plate rate [rad/s] on a large beta step (the servos' speed limit)."""
    resp = step_responses(stewart, (amplitude,), ("beta",), 0.08, settings=settings)[0]
    return float(np.max(np.abs(np.diff(resp.angle))) / SAMPLE_DT)


def _unit_response(order: int, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The delayed lag's response to a unit step at 0, at times ``t`` (n,)."""
    delay, gain = p[0], p[1]
    s = np.clip(t - delay, 0.0, None)
    if order == 1:
        tau = max(p[2], 1e-6)
        return gain * (1.0 - np.exp(-s / tau))
    wn, zeta = max(p[2], 1e-3), max(p[3], 1e-4)
    # [y, y', u] with u = 1 held: the last column of expm(M s) is the step response.
    m = np.array([[0.0, 1.0, 0.0], [-wn * wn, -2.0 * zeta * wn, wn * wn], [0.0, 0.0, 0.0]])
    return gain * expm(s[:, None, None] * m[None])[:, 0, 2]


def fit_lag(responses: list[StepResponse], order: int) -> LagFit:
    """Least-squares fit of a delayed lag of ``order`` (1 or 2) to unit-scaled responses."""
    if order not in (1, 2):
        raise InputError(f"order = {order!r}: allowed 1 or 2")
    if not responses:
        raise InputError("fit_lag needs at least one step response")
    ts = [r.t for r in responses]
    ys = [r.angle / r.amplitude for r in responses]

    def residual(p: np.ndarray) -> np.ndarray:
        return np.concatenate([_unit_response(order, p, t) - y
                               for t, y in zip(ts, ys, strict=True)])

    if order == 1:
        x0, lo, hi = [0.004, 1.0, 0.01], [0.0, 0.5, 1e-4], [0.03, 1.5, 0.2]
    else:
        x0, lo, hi = [0.004, 1.0, 120.0, 0.7], [0.0, 0.5, 10.0, 0.05], [0.03, 1.5, 1000.0,
                                                                        5.0]
    sol = least_squares(residual, x0, bounds=(lo, hi), x_scale="jac")
    res = residual(sol.x)
    p = sol.x
    nan = float("nan")
    return LagFit(order=order, delay=float(p[0]), gain=float(p[1]),
                  time_constant=float(p[2]) if order == 1 else nan,
                  natural_frequency=float(p[2]) if order == 2 else nan,
                  damping_ratio=float(p[3]) if order == 2 else nan,
                  rms_percent=100.0 * float(np.sqrt(np.mean(res**2))),
                  max_percent=100.0 * float(np.max(np.abs(res))), steps=len(responses))


def identify_servo_lag(stewart: StewartModel,
                       amplitudes: tuple[float, ...] = STEP_AMPLITUDES,
                       settings: SimulationSettings | None = None) -> LagIdentification:
    """Step responses on both axes, both fits, and the plate's rate limit."""
    responses = step_responses(stewart, amplitudes, settings=settings)
    return LagIdentification(fit_lag(responses, 1), fit_lag(responses, 2),
                             rate_limit(stewart, settings=settings), tuple(responses))

