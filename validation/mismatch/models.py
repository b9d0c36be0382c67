"""The reduced ball models of the mismatch study, their ablations, and how they are driven.

Every prediction is a fixed-step RK4 integration with step ``h`` (the 5 ms control period)
of a reduced model along a plate motion given on the RK4 stages: for step ``j`` the times
``t_j``, ``t_j + h/2`` and ``t_j + h`` (:class:`StageMotion`). Three ways to get it:

* :meth:`StageMotion.analytic`: a reference with exact derivatives (the commanded sinusoids);
* :meth:`StageMotion.piecewise_linear`: commanded targets joined by straight lines (ramps,
  steps, the recorded commands of the closed-loop runs): constant rate on each step, zero
  angular acceleration (the impulses at the knots are dropped, as an MPC would);
* :meth:`StageMotion.from_samples`: the ACTUAL motion of the full model, sampled every 5 ms:
  the pose from :meth:`Simulator.observe`, the pose rates from the simulator's velocity
  ``v`` (plate twist converted to translation and Euler-angle rates), the mid-step pose by
  cubic Hermite interpolation and, per step, the mean acceleration ``(rate(t_j + h) -
  rate(t_j)) / h``. The servos make the plate's acceleration jump at every physics step,
  so a pointwise acceleration estimate would mis-integrate; the step mean hands the reduced
  model exactly the rate change the full model had.

Ablations of the exact model (:func:`ablation_predictors`) remove one thing each by feeding
:func:`stewart.ball.exact.exact_rhs` modified plate kinematics (or ball geometry);
``ball_models`` itself is not changed.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from stewart.ball.base import BallParams, PlateMotion
from stewart.ball.exact import PlateKinematics, exact_rhs, plate_kinematics
from stewart.ball.models import standard_models

#: The reduced models of the comparison (``ball_models.standard_models`` keys).
MODELS = ("eq16", "eq14_printed", "eq14_corrected", "exact")
#: Human-readable model names for reports.
MODEL_LABELS = {"eq16": "linear eq. 16 (project signs)", "eq14_printed": "eq. 14 as printed",
                "eq14_corrected": "eq. 14 corrected", "exact": "exact reduced model"}
DRIVES = ("commanded", "actual")
#: The simplified model of the verdict: eq. 16 driven by the commanded plate motion.
LINEAR_KEY = "eq16@commanded"
#: The exact model along the full model's plate motion recorded at every physics step
#: (:mod:`stewart.validation.exact_replay`): the judge's own integration error.
FLOOR_KEY = "exact@replay"
#: Ablations of the exact model (all driven by the actual plate motion) and what each drops.
ABLATIONS = {
    "small_angle": "assumption 5: sin -> angle, cos -> 1 in the plate kinematics (rotation "
                   "and Euler-rate map)",
    "no_rates": "assumption 6: plate angular velocity 0 (centripetal, Coriolis, gyroscopic "
                "and spin terms, rate products in the angular acceleration)",
    "no_angular_acceleration": "assumption 7: plate angular acceleration 0",
    "no_translation": "assumption 3: the plate origin's acceleration 0 (the translation the "
                      "servos and the Stewart kinematics impose)",
    "pivot_on_surface": "the plate rotates about its top surface (h = r, the thesis's "
                        "z_b = r_b) instead of the joint plane (h = s + r)",
}


# ---------------------------------------------------------------------------------------
# Plate motion on the RK4 stages


@dataclass(frozen=True)
class StageMotion:
    """A plate motion on the stages of fixed-step RK4.

    Attributes:
        h: step [s].
        pose: plate pose ``[x, y, z, alpha, beta, gamma]`` [m, rad], shape (N, 3, 6) for
            step ``j`` and stage ``t_j``, ``t_j + h/2``, ``t_j + h``.
        rate: its time derivative [m/s, rad/s], (N, 3, 6).
        accel: its second derivative [m/s^2, rad/s^2], (N, 3, 6).
    """

    h: float
    pose: np.ndarray
    rate: np.ndarray
    accel: np.ndarray

    @property
    def steps(self) -> int:
        return int(self.pose.shape[0])

    @classmethod
    def analytic(cls, fn: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]],
                 t0: float, steps: int, h: float) -> StageMotion:
        """From ``fn(t (M,)) -> (pose, rate, accel)``, each (M, 6), on ``steps`` steps."""
        t = t0 + h * (np.arange(steps)[:, None] + np.array([0.0, 0.5, 1.0])[None, :])
        pose, rate, accel = fn(t.ravel())
        return cls(h, *(a.reshape(steps, 3, 6) for a in (pose, rate, accel)))

    @classmethod
    def piecewise_linear(cls, targets: np.ndarray, h: float) -> StageMotion:
        """Targets (N + 1, 6) at ``t_0 + k h`` joined by straight lines."""
        p = np.asarray(targets, float)
        slope = np.diff(p, axis=0) / h
        pose = np.stack([p[:-1], 0.5 * (p[:-1] + p[1:]), p[1:]], axis=1)
        rate = np.repeat(slope[:, None, :], 3, axis=1)
        return cls(h, pose, rate, np.zeros_like(pose))

    @classmethod
    def from_samples(cls, pose: np.ndarray, rate: np.ndarray, h: float) -> StageMotion:
        """Sampled pose (N + 1, 6) and rate (N + 1, 6) every ``h``: see the module text."""
        p, r = np.asarray(pose, float), np.asarray(rate, float)
        mid = 0.5 * (p[:-1] + p[1:]) + h / 8.0 * (r[:-1] - r[1:])      # cubic Hermite
        mean_accel = np.diff(r, axis=0) / h
        poses = np.stack([p[:-1], mid, p[1:]], axis=1)
        rates = np.stack([r[:-1], 0.5 * (r[:-1] + r[1:]), r[1:]], axis=1)
        return cls(h, poses, rates, np.repeat(mean_accel[:, None, :], 3, axis=1))


def euler_rates(pose: np.ndarray, omega_body: np.ndarray) -> np.ndarray:
    """Euler-angle rates (N, 3) of eq. 3's angles from body angular velocities (N, 3).

    ``omega = E(alpha, beta) [alpha', beta', gamma']`` with
    ``E = [[1, 0, -sin b], [0, cos a, sin a cos b], [0, -sin a, cos a cos b]]``.
    """
    a, b = pose[:, 3], pose[:, 4]
    e = np.zeros((len(a), 3, 3))
    e[:, 0, 0] = 1.0
    e[:, 0, 2] = -np.sin(b)
    e[:, 1, 1] = np.cos(a)
    e[:, 1, 2] = np.sin(a) * np.cos(b)
    e[:, 2, 1] = -np.sin(a)
    e[:, 2, 2] = np.cos(a) * np.cos(b)
    return np.linalg.solve(e, omega_body[..., None])[..., 0]


# ---------------------------------------------------------------------------------------
# Ablated plate kinematics


def small_angle_kinematics(motion: PlateMotion) -> PlateKinematics:
    """Plate kinematics with ``sin x -> x`` and ``cos x -> 1`` (assumption 5).

    The same formulas as :func:`stewart.ball.exact.plate_kinematics` (rotation
    ``Rz Ry Rx``, body angular velocity and its derivative, origin acceleration in plate
    axes) with every sine replaced by its angle and every cosine by 1.
    """
    a, b, c = motion.pose[3:].tolist()
    ad, bd, cd = motion.pose_dot[3:].tolist()
    add, bdd, cdd = motion.pose_ddot[3:].tolist()
    rx = np.array([[1.0, 0.0, 0.0], [0.0, 1.0, -a], [0.0, a, 1.0]])
    ry = np.array([[1.0, 0.0, b], [0.0, 1.0, 0.0], [-b, 0.0, 1.0]])
    rz = np.array([[1.0, -c, 0.0], [c, 1.0, 0.0], [0.0, 0.0, 1.0]])
    rot = rz @ ry @ rx
    omega = np.array([ad - b * cd, bd + a * cd, -a * bd + cd])
    omega_dot = np.array([add - b * cdd - bd * cd,
                          bdd + a * cdd - a * ad * bd + (ad - a * b * bd) * cd,
                          -a * bdd + cdd - ad * bd - (a * ad + b * bd) * cd])
    return PlateKinematics(rot, omega, omega_dot, rot.T @ motion.pose_ddot[:3])


def _no_rates(motion: PlateMotion) -> PlateKinematics:
    return plate_kinematics(PlateMotion(motion.pose, np.zeros(6), motion.pose_ddot))


def _no_angular_acceleration(motion: PlateMotion) -> PlateKinematics:
    return replace(plate_kinematics(motion), omega_dot=np.zeros(3))


def _no_translation(motion: PlateMotion) -> PlateKinematics:
    return replace(plate_kinematics(motion), accel=np.zeros(3))


# ---------------------------------------------------------------------------------------
# Predictors


@dataclass(frozen=True)
class Predictor:
    """A reduced model and the plate motion that drives it.

    Attributes:
        name: model or ablation name (:data:`MODELS`, :data:`ABLATIONS`).
        drive: ``"commanded"`` or ``"actual"``.
        prepare: ``PlateMotion -> input`` that :attr:`rhs` takes (done once per stage).
        rhs: ``(state (5,), input) -> state derivative (5,)``.
    """

    name: str
    drive: str
    prepare: Callable[[PlateMotion], Any]
    rhs: Callable[[np.ndarray, Any], np.ndarray]

    @property
    def key(self) -> str:
        return f"{self.name}@{self.drive}"

    def inputs(self, motion: StageMotion) -> list[tuple[Any, Any, Any]]:
        """The model inputs on every stage, ``[(start, middle, end)] * N``."""
        out = []
        for j in range(motion.steps):
            out.append(tuple(self.prepare(PlateMotion(motion.pose[j, s], motion.rate[j, s],
                                                      motion.accel[j, s]))
                             for s in range(3)))
        return out


def _identity(motion: PlateMotion) -> PlateMotion:
    return motion


def model_predictors(ball: BallParams, drives: Sequence[str] = DRIVES) -> list[Predictor]:
    """The four reduced models of ``ball_models.standard_models`` under each drive."""
    models = standard_models(ball)
    out = []
    for drive in drives:
        for name in MODELS:
            model = models[name]
            out.append(Predictor(name, drive, _identity,
                                 lambda x, m, model=model: model.rhs(0.0, x, m)))
    return out


def ablation_predictors(ball: BallParams) -> list[Predictor]:
    """The exact model with one thing removed each (:data:`ABLATIONS`), actual drive."""
    surface = BallParams(radius=ball.radius, height=ball.radius, mass=ball.mass,
                         inertia_factor=ball.inertia_factor, gravity=ball.gravity)
    kin_of = {"small_angle": small_angle_kinematics, "no_rates": _no_rates,
              "no_angular_acceleration": _no_angular_acceleration,
              "no_translation": _no_translation, "pivot_on_surface": plate_kinematics}
    out = []
    for name, prepare in kin_of.items():
        geometry = surface if name == "pivot_on_surface" else ball
        out.append(Predictor(name, "actual", prepare,
                             lambda x, k, g=geometry: exact_rhs(x, k, g)))
    return out


def exact_predictor(ball: BallParams, drive: str = "actual") -> Predictor:
    """The exact reduced model alone (for the base-tilt runs)."""
    return Predictor("exact", drive, plate_kinematics, lambda x, k: exact_rhs(x, k, ball))


def predict(predictor: Predictor, inputs: Sequence[tuple[Any, Any, Any]], state0: np.ndarray,
            start: int, steps: int, h: float) -> np.ndarray:
    """RK4 prediction from step ``start`` for ``steps`` steps; states (steps + 1, 5)."""
    rhs = predictor.rhs
    x = np.array(state0, dtype=float)
    out = np.empty((steps + 1, 5))
    out[0] = x
    half, sixth = 0.5 * h, h / 6.0
    for i, j in enumerate(range(start, start + steps), start=1):
        m0, m1, m2 = inputs[j]
        k1 = rhs(x, m0)
        k2 = rhs(x + half * k1, m1)
        k3 = rhs(x + half * k2, m1)
        k4 = rhs(x + h * k3, m2)
        x = x + sixth * (k1 + 2.0 * (k2 + k3) + k4)
        out[i] = x
    return out


def position_error(predicted: np.ndarray, reference: np.ndarray) -> float:
    """Largest distance [m] between predicted and reference ball positions (rows x, ., y)."""
    return float(np.max(np.hypot(predicted[:, 0] - reference[:, 0],
                                 predicted[:, 2] - reference[:, 2])))


def peak_rate(amplitude: float, frequency: float) -> float:
    """Peak plate rate [rad/s] of a sinusoid of amplitude [rad] and frequency [Hz]."""
    return 2.0 * math.pi * frequency * amplitude
