"""The base tilt that calibration finds and the offset that the offset-free MPC's observer
estimates in SIL, on the same platform, agree.

The platform: the default geometry on a base tilted by 0.02 rad about x, with servo zero
offsets. SIL: the full model, the servos reaching command + offset. Calibration data: an
inclinometer on the plate and ball-equilibrium rows, simulated from the dynamics' own
gravity (``base_gravity``, the SIL's convention; not the calibration's measurement model)
on the closed-loop Pinocchio kinematics. The observer estimates the plate's world tilt
when the nominal model commands level, which is what the calibrated model predicts; from
gravity-referenced data alone, the tilt itself is only weakly separable from the offsets
(both tilt the plate), and is reported with that uncertainty."""

import numpy as np
import pinocchio as pin
import pytest
from scipy.stats import chi2

from stewart import geometry as geo
from stewart.calibration.data import CalibrationData
from stewart.calibration.identify import CalibrationProblem, CalibrationSettings, calibrate
from stewart.calibration.model import TILT_INDEX, MeasurementModel
from stewart.calibration.synthetic import workspace_poses
from stewart.control.controllers.mpc import OffsetFreeMPC
from stewart.control.interfaces import Plant
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Setpoint
from stewart.dynamics.platform import DynamicsSettings, base_gravity
from stewart.dynamics.simulator import SimulationSettings
from stewart.kinematics.analytic import analytic_ik
from stewart.validation.sil.plants import FullModelPlant, SensorSettings

TILT = (0.02, 0.0)     # rad about the base x axis, as tests/validation/test_closed_loop.py
OFFSETS = np.radians([0.4, -0.3, 0.2, 0.5, -0.2, 0.1])


class ServoOffsetPlant(Plant):
    """A plant whose servos reach the commanded angle plus a zero offset."""

    def __init__(self, inner: Plant, offsets: np.ndarray) -> None:
        self.inner, self.offsets = inner, offsets
        self.control_dt = inner.control_dt

    def reset(self, ball=(0.0, 0.0)):
        return self.inner.reset(ball)

    def apply(self, servo_angles):
        return self.inner.apply(np.asarray(servo_angles) + self.offsets)


def _world_tilt(rotation_plate_in_base: np.ndarray, gravity_base: np.ndarray) -> np.ndarray:
    """Eq. 3 (alpha, beta) of the plate in the world, from gravity seen in the plate."""
    up = -(rotation_plate_in_base.T @ gravity_base)
    up /= np.linalg.norm(up)
    return np.array([np.arctan2(up[1], up[2]), -np.arcsin(up[0])])


def _experiments(params, kin, rng, gravity):
    poses = workspace_poses(params, 30, rng)
    commanded = analytic_ik(params, poses).servo_angles
    readings = np.full((30, 6), np.nan)
    for k, q in enumerate(commanded):
        fk = kin.forward(q + OFFSETS)
        assert fk.found
        readings[k, 3:5] = _world_tilt(geo.rotation_matrix(*fk.pose[3:]), gravity) + \
            rng.normal(0, 5e-4, 2)
    # Ball-equilibrium rows: servo angles that put the plate normal along -gravity
    # (closed-loop IK of the plate rotated from level onto the world's vertical).
    up = -gravity / np.linalg.norm(gravity)
    axis = np.cross([0.0, 0.0, 1.0], up)
    level_rot = pin.exp3(axis / np.linalg.norm(axis) * np.arcsin(np.linalg.norm(axis)))
    level = []
    for pose in workspace_poses(params, 10, rng, tilt=0.0):
        err = pin.exp3(np.array([*rng.normal(0, 8e-4, 2), 0.0]))
        target = pose.copy()
        target[3:] = geo.angles_from_rotation(
            level_rot @ err @ geo.rotation_matrix(0.0, 0.0, pose[5]))
        ik = kin.inverse(target)
        assert ik.found
        level.append(ik.servo_angles - OFFSETS)
    n = 40
    nan = np.full((n, 2), np.nan)
    return CalibrationData(np.array(["tilt"] * 30 + ["level"] * 10),
                           np.vstack([commanded, level]),
                           np.vstack([readings, np.full((10, 6), np.nan)]), nan, nan,
                           tuple(f"row {k}" for k in range(n)))


def test_calibrated_base_tilt_agrees_with_the_observers_offset(params, stewart, kin, home):
    # SIL: the offset-free MPC on the full model of the tilted base, offset servos.
    plant = ServoOffsetPlant(FullModelPlant(stewart, SimulationSettings(
        dynamics=DynamicsSettings(base_tilt=TILT)), SensorSettings(noise=2.5e-4, seed=1)),
        OFFSETS)
    loop = ControlLoop(params, plant, KalmanFilter(), OffsetFreeMPC(), Setpoint((0.0, 0.0)))
    data = loop.run(8.0, ball=(0.03, -0.02)).arrays()
    assert np.linalg.norm(np.mean(data["measurement"][-200:], axis=0)) < 1e-3
    observer_alpha = float(np.mean(data["disturbance"][-200:, 1]))

    # Calibration of the same platform.
    gravity = base_gravity(DynamicsSettings(base_tilt=TILT))
    experiments = _experiments(params, kin, np.random.default_rng(31), gravity)
    result = calibrate(CalibrationProblem(params, experiments, CalibrationSettings(
        free=("offsets", "base_tilt"))))
    assert result.found and 0.7 < result.noise_scale < 1.3
    tilt, std = result.x[TILT_INDEX], result.std[TILT_INDEX]
    # Offsets and tilt are strongly correlated here: judge them jointly (Mahalanobis
    # distance against the chi-square 99.9% quantile for 8 parameters).
    idx = np.r_[0:6, TILT_INDEX]
    err = result.x[idx] - np.r_[OFFSETS, TILT]
    assert err @ np.linalg.solve(result.covariance[np.ix_(idx, idx)], err) < chi2.ppf(0.999, 8)
    assert np.all(np.abs(tilt - TILT) < 3.5 * std)

    # What the observer sees: the plate's world tilt at the nominal level command.
    q_level = analytic_ik(params, home).servo_angles
    nan = np.full((1, 6), np.nan)
    one = CalibrationData(np.array(["level"]), q_level, nan, nan[:, :2], nan[:, :2], ("home",))
    model = MeasurementModel(params, one)
    predicted = model.predict(result.x)[0]
    jac = model.jacobian(result.x)[0] * model.sigmas()[0]
    predicted_std = float(np.sqrt(jac @ result.covariance @ jac))
    true_alpha = _world_tilt(geo.rotation_matrix(*kin.forward(q_level[0] + OFFSETS).pose[3:]),
                             gravity)[0]
    assert predicted_std < 2e-4
    assert predicted == pytest.approx(true_alpha, abs=3.5 * predicted_std)
    # The two views of the same offset agree (the observer's own accuracy: 3e-3 rad).
    assert predicted == pytest.approx(observer_alpha, abs=3e-3)
    assert tilt[0] == pytest.approx(observer_alpha, abs=3e-3 + 3 * std[0])
