"""The plate's compliance as the controllers see it: identified from the full model.

Under the ball's weight the servos' position loops (a PD loop with a deadband on cranks that
carry the linkage, :mod:`stewart.dynamics.servo`) give way, and the plate tilts towards the
ball: the platform model (:mod:`stewart.control.models.platform`) takes it as
``beta += kappa x_b``, ``alpha -= kappa y_b`` on top of the servo lag, kappa [rad/m] the
compliance. This module measures kappa on the full Pinocchio model.

Closed-loop regression (:func:`identify_compliance`, the value the controllers use): the
eq. 21 MPC on its Kalman filter tracks the thesis's square (Fig. 11) on the full model for
``duration`` seconds, the ball's true position and the plate's actual angles recorded at
every tick. The identified servo lag
(:data:`stewart.control.models.servo_lag.IDENTIFIED_LAG`, a linear time-invariant map with
gain 1) turns the commanded plate angles into the angles a rigid servo would give: the
commands' increments convolved with the lag's unit-step response on the tick grid
(:func:`lag_prediction`). What the lag does not explain, the residual ``actual - predicted``,
is regressed on the ball's position (with an intercept), per axis
(:func:`compliance_regression`): the slope of beta's residual on ``x_b`` is
``kappa_beta``, minus the slope of alpha's on ``y_b`` is ``kappa_alpha`` (the model's
signs), and kappa their mean. The fit reports how much of the residual's variance the ball
explains (R^2).

Static sag (:func:`static_sag`): the plate commanded level, the ball released at rest at a
distance on one axis, the plate's tilt after ``settle`` seconds: the deadband makes it
non-linear (a small load barely moves a servo out of its deadband), which is why the
controllers take the closed-loop slope, measured where they run.

``stewart study servo-lag`` prints both identifications (the lag's and this one) and a
test checks the controllers' default (:data:`stewart.control.settings_file.PLATFORM_MODEL`)
against a fresh identification.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.control.controllers.mpc import MPC
from stewart.control.interfaces import Measurement, Plant
from stewart.control.loop import ControlLoop
from stewart.control.models.servo_lag import IDENTIFIED_LAG, ServoLag
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Square
from stewart.dynamics.simulator import Simulator
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import CorrectedIK
from stewart.model import StewartModel
from stewart.validation.sil.plants import FullModelPlant

#: How long the closed-loop square runs [s] (two laps of the 1 s sides).
DURATION = 8.0
#: The first seconds left out of the regression (the ball's start from the film's middle).
WARMUP = 1.0
#: The static sag's ball distances [m] and how long the plate is watched [s].
SAG_DISTANCES = (0.02, 0.05)
SAG_SETTLE = 0.3


@dataclass(frozen=True)
class ComplianceFit:
    """The compliance regressed from a closed-loop record.

    Attributes:
        kappa_beta: slope of beta's residual on ``x_b`` [rad/m].
        kappa_alpha: minus the slope of alpha's residual on ``y_b`` [rad/m].
        offset: the regressions' intercepts ``[beta, alpha]`` [rad], (2,).
        r_squared: the share of each residual's variance that the ball explains, (2,).
        rms_before: RMS of the residuals ``[beta, alpha]`` before the compliance [rad], (2,).
        rms_after: RMS after it (the regression's residuals) [rad], (2,).
        samples: ticks used.
    """

    kappa_beta: float
    kappa_alpha: float
    offset: np.ndarray
    r_squared: np.ndarray
    rms_before: np.ndarray
    rms_after: np.ndarray
    samples: int

    @property
    def kappa(self) -> float:
        """The model's one compliance [rad/m]: the two axes' mean."""
        return 0.5 * (self.kappa_beta + self.kappa_alpha)

    def lines(self) -> list[str]:
        """Lines for reports."""
        return [f"compliance kappa = {self.kappa:.4f} rad/m (beta on x_b "
                f"{self.kappa_beta:.4f}, alpha on y_b {self.kappa_alpha:.4f}; "
                f"{self.samples} ticks)",
                f"R^2 beta {self.r_squared[0]:.3f}, alpha {self.r_squared[1]:.3f}; residual "
                f"rms {1e3 * self.rms_before[0]:.3f} / {1e3 * self.rms_before[1]:.3f} mrad "
                f"-> {1e3 * self.rms_after[0]:.3f} / {1e3 * self.rms_after[1]:.3f} mrad"]


@dataclass(frozen=True)
class ComplianceRecord:
    """A closed-loop record on the full model, one row per tick.

    Attributes:
        dt: the tick [s].
        commanded: the plate angles ``[beta, alpha]`` sent at each tick [rad], (n, 2).
        actual: the plate's actual angles one tick later [rad], (n, 2).
        ball: the ball's true position ``[x_b, y_b]`` in the plate frame then [m], (n, 2).
    """

    dt: float
    commanded: np.ndarray
    actual: np.ndarray
    ball: np.ndarray


@dataclass(frozen=True)
class ComplianceIdentification:
    """The closed-loop fit, the static sag, and the record behind the fit.

    Attributes:
        fit: the :class:`ComplianceFit`.
        sag: ``(distance [m], tilt towards the ball [rad])`` per static run.
        record: the :class:`ComplianceRecord` the fit used.
    """

    fit: ComplianceFit
    sag: tuple[tuple[float, float], ...]
    record: ComplianceRecord

    def lines(self) -> list[str]:
        """Lines for reports."""
        out = self.fit.lines()
        out += [f"static sag, ball at {1e3 * d:.0f} mm on a level command: "
                f"{1e3 * tilt:.2f} mrad after {SAG_SETTLE:.1f} s ({tilt / d:.3f} rad/m)"
                for d, tilt in self.sag]
        return out


def _unit_step(lag: ServoLag, t: np.ndarray) -> np.ndarray:
    """The lag's response to a unit step at 0, at times ``t`` >= 0 [s] (n,)."""
    s = np.clip(np.asarray(t, float) - lag.delay, 0.0, None)
    if lag.order == 0:
        return (s > 0).astype(float) if lag.delay > 0 else np.ones_like(s)
    if lag.order == 1:
        return 1.0 - np.exp(-s / lag.time_constant)
    wn, zeta = lag.natural_frequency, lag.damping_ratio
    # y'' + 2 zeta wn y' + wn^2 y = wn^2, y(0) = y'(0) = 0, in closed form
    if zeta < 1.0:
        wd = wn * math.sqrt(1.0 - zeta * zeta)
        e = np.exp(-zeta * wn * s)
        return 1.0 - e * (np.cos(wd * s) + zeta * wn / wd * np.sin(wd * s))
    if zeta == 1.0:
        return 1.0 - np.exp(-wn * s) * (1.0 + wn * s)
    r = math.sqrt(zeta * zeta - 1.0)
    p1, p2 = -wn * (zeta - r), -wn * (zeta + r)
    return 1.0 + (p2 * np.exp(p1 * s) - p1 * np.exp(p2 * s)) / (p1 - p2)


def lag_prediction(commanded: np.ndarray, dt: float, lag: ServoLag = IDENTIFIED_LAG,
                   start: np.ndarray | None = None) -> np.ndarray:
    """The plate angles a rigid servo of ``lag`` gives one tick after each command.

    Args:
        commanded: plate angles sent at ticks ``0 .. n-1``, held for a tick each [rad],
            (n, 2).
        dt: the tick [s].
        lag: the servo lag (gain 1).
        start: the commanded (and actual) angles before tick 0, at rest (2,); default 0.

    Returns:
        The predicted angles at ticks ``1 .. n`` [rad], (n, 2).
    """
    u = np.asarray(commanded, float)
    if u.ndim != 2 or u.shape[1] != 2 or len(u) < 1:
        raise InputError(f"commanded has shape {u.shape}: allowed (n, 2), n >= 1")
    if not (math.isfinite(dt) and dt > 0):
        raise InputError(f"dt = {plain(dt)} s: allowed > 0")
    u0 = np.zeros(2) if start is None else np.asarray(start, float).reshape(2)
    steps = np.diff(np.vstack([u0, u]), axis=0)              # increment at tick k
    n = len(u)
    response = _unit_step(lag, dt * np.arange(1, n + 1))      # s(t_j - t_k), j - k >= 1
    out = np.empty((n, 2))
    for axis in range(2):
        out[:, axis] = u0[axis] + np.convolve(steps[:, axis], response)[:n]
    return out


def compliance_regression(record: ComplianceRecord, lag: ServoLag = IDENTIFIED_LAG,
                          warmup: float = WARMUP) -> ComplianceFit:
    """Regress the plate angles' unexplained part on the ball's position (module docstring)."""
    n = len(record.commanded)
    for name in ("commanded", "actual", "ball"):
        a = getattr(record, name)
        if a.shape != (n, 2) or not np.isfinite(a).all():
            raise InputError(f"ComplianceRecord.{name} has shape {a.shape} or a non-finite "
                             f"value: allowed finite ({n}, 2)")
    first = round(warmup / record.dt)
    if not 0 <= first <= n - 20:
        raise InputError(f"warmup = {plain(warmup)} s leaves {n - first} of {n} ticks: "
                         "allowed at least 20")
    predicted = lag_prediction(record.commanded, record.dt, lag)
    residual = (record.actual - predicted)[first:]
    ball = record.ball[first:]
    slopes, offsets, r2, after = [], [], [], []
    for axis in range(2):
        x = np.column_stack([ball[:, axis], np.ones(len(ball))])
        coef, *_ = np.linalg.lstsq(x, residual[:, axis], rcond=None)
        rest = residual[:, axis] - x @ coef
        var = np.var(residual[:, axis])
        slopes.append(float(coef[0]))
        offsets.append(float(coef[1]))
        r2.append(float(1.0 - np.var(rest) / var) if var > 0 else 0.0)
        after.append(float(np.sqrt(np.mean(rest ** 2))))
    return ComplianceFit(kappa_beta=slopes[0], kappa_alpha=-slopes[1],
                         offset=np.array(offsets), r_squared=np.array(r2),
                         rms_before=np.sqrt(np.mean(residual ** 2, axis=0)),
                         rms_after=np.array(after), samples=len(ball))


class _RecordingPlant(Plant):
    """The full model as a plant, keeping the actual plate angles and true ball per tick."""

    def __init__(self, stewart: StewartModel) -> None:
        self.plant = FullModelPlant(stewart)
        self.control_dt = self.plant.control_dt
        self.actual: list[np.ndarray] = []
        self.ball: list[np.ndarray] = []

    def reset(self, ball: tuple[float, float] = (0.0, 0.0),
              plate_pose: np.ndarray | None = None) -> Measurement:
        self.actual, self.ball = [], []
        return self.plant.reset(ball, plate_pose)

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        measurement = self.plant.apply(servo_angles)
        obs = self.plant.simulator.observe()
        self.actual.append(np.array([obs.plate_pose[4], obs.plate_pose[3]]))
        self.ball.append(np.asarray(obs.ball, float).copy())
        return measurement


def closed_loop_record(stewart: StewartModel, duration: float = DURATION) -> ComplianceRecord:
    """The eq. 21 MPC on its Kalman filter tracking the square on the full model."""
    if not (math.isfinite(duration) and 2.0 <= duration <= 60.0):
        raise InputError(f"duration = {plain(duration)} s: allowed [2, 60]")
    plant = _RecordingPlant(stewart)
    loop = ControlLoop(stewart.params, plant, KalmanFilter(), MPC(), Square())
    log = loop.run(duration).arrays()
    if not np.all(log["ik_ok"] > 0.5):
        raise InputError("the closed-loop square left the reachable poses: no record")
    n = len(plant.actual)
    return ComplianceRecord(dt=loop.settings.control_dt,
                            commanded=np.asarray(log["plate_angles"][:n], float),
                            actual=np.array(plant.actual), ball=np.array(plant.ball))


def static_sag(stewart: StewartModel, distances: tuple[float, ...] = SAG_DISTANCES,
               settle: float = SAG_SETTLE) -> tuple[tuple[float, float], ...]:
    """The plate's tilt towards a ball released at rest at each distance on ``x``.

    The plate is commanded level (the corrected eq. 6 at home) and held; returns
    ``(distance [m], beta after settle s minus beta at release [rad])`` per distance.
    """
    if not distances or any(not (math.isfinite(d) and 0 < d <= 0.08) for d in distances):
        raise InputError(f"distances = {distances!r}: allowed values in (0, 0.08] m")
    if not (math.isfinite(settle) and 0.01 <= settle <= 2.0):
        raise InputError(f"settle = {plain(settle)} s: allowed [0.01, 2]")
    params = stewart.params
    home = geo.home_pose(params)
    servo = CorrectedIK(params).servo_angles(home)
    out = []
    for d in distances:
        sim = Simulator(stewart)
        start = sim.reset(home, ball=(d, 0.0)).plate_pose[4]
        obs = None
        for _ in range(round(settle / sim.settings.control_dt)):
            obs = sim.step(servo)
        out.append((float(d), float(obs.plate_pose[4] - start)))
    return tuple(out)


def identify_compliance(stewart: StewartModel, duration: float = DURATION,
                        lag: ServoLag = IDENTIFIED_LAG, sag: bool = True
                        ) -> ComplianceIdentification:
    """The closed-loop regression (and, with ``sag``, the static sag) on the full model."""
    record = closed_loop_record(stewart, duration)
    return ComplianceIdentification(compliance_regression(record, lag),
                                    static_sag(stewart) if sag else (), record)
