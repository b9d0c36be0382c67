"""Every value of a calibrated parameter file acts in the closed loop.

One SIL plant per error (a touch-film map, a base tilt, servo zero offsets, per-leg
geometry), run with the plain MPC and the Kalman filter: with the nominal file the ball
settles off the centre, with the file that holds the error (what ``stewart calibrate``
writes) it settles on it."""

from dataclasses import replace

import numpy as np
import pytest

from stewart import geometry as geo
from stewart.control.calibrated import FilmCorrection, level_plate_angles
from stewart.control.controllers.mpc import MPC
from stewart.control.interfaces import Measurement, Plant
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Setpoint
from stewart.model import build_model
from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings

FILM = ((1.02, 0.01, 0.004), (-0.015, 0.98, -0.003))
TILT = (np.radians(0.4), np.radians(-0.3))
OFFSETS = np.radians([1.5, -1.0, 0.8, 2.0, -1.8, 0.6])


class OffsetServos(Plant):
    """Servos that reach command + a zero offset, behind the hardware edge of ``params``
    (it sends ``commanded_servo_angles``, as the serial link does)."""

    def __init__(self, inner: Plant, params, offsets: np.ndarray) -> None:
        self.inner, self.params, self.offsets = inner, params, offsets
        self.control_dt = inner.control_dt

    def reset(self, ball=(0.0, 0.0)):
        return self.inner.reset(ball)

    def apply(self, servo_angles):
        sent = geo.commanded_servo_angles(self.params, servo_angles)
        return self.inner.apply(sent + self.offsets)

    def true_state(self):
        return self.inner.true_state()


def _settle(params, plant, duration=6.0):
    loop = ControlLoop(params, plant, KalmanFilter(), MPC(), Setpoint((0.0, 0.0)))
    loop.run(duration, ball=(0.02, -0.015))
    return plant.true_state()[[0, 2]]


def test_film_correction_inverts_the_map(params):
    film = FilmCorrection(replace(params, touch_film_map=FILM))
    assert film.active
    p = np.array([0.05, -0.03])
    assert film.position(film.reading(p)) == pytest.approx(p, abs=1e-15)
    nominal = FilmCorrection(params)
    m = Measurement(0.0, p)
    assert not nominal.active and nominal.measurement(m) is m


def test_level_plate_angles_level_the_plate_in_the_world(params):
    assert np.array_equal(level_plate_angles(params), np.zeros(2))
    beta, alpha = level_plate_angles(replace(params, base_tilt=TILT))
    world = geo.rotation_matrix(*TILT, 0.0) @ geo.rotation_matrix(alpha, beta, 0.0)
    assert world[:, 2] == pytest.approx([0.0, 0.0, 1.0], abs=1e-15)


def test_film_map_of_the_file_removes_the_film_error(params, stewart):
    def plant():
        return ReducedModelPlant(stewart, SensorSettings(film_map=FILM))
    nominal = _settle(params, plant())
    calibrated = _settle(replace(params, touch_film_map=FILM), plant())
    print(f"film: {np.linalg.norm(nominal) * 1e3:.2f} mm -> "
          f"{np.linalg.norm(calibrated) * 1e3:.3f} mm")
    assert np.linalg.norm(nominal) > 4e-3
    assert np.linalg.norm(calibrated) < 2e-4


def test_base_tilt_of_the_file_removes_the_offset(params, stewart):
    def plant():
        return ReducedModelPlant(stewart, base_tilt=TILT)
    nominal = _settle(params, plant())
    calibrated = _settle(replace(params, base_tilt=TILT), plant())
    print(f"base tilt: {np.linalg.norm(nominal) * 1e3:.2f} mm -> "
          f"{np.linalg.norm(calibrated) * 1e3:.3f} mm")
    assert np.linalg.norm(nominal) > 5e-3
    # (the reduced plant adds the tilt to the plate angles, a first-order base rotation)
    assert np.linalg.norm(calibrated) < 5e-4


def test_servo_offsets_of_the_file_remove_the_offset(params, stewart):
    calibrated_params = replace(params, servo_zero_offsets=tuple(OFFSETS))
    nominal = _settle(params, OffsetServos(ReducedModelPlant(stewart), params, OFFSETS))
    calibrated = _settle(calibrated_params, OffsetServos(ReducedModelPlant(stewart),
                                                         calibrated_params, OFFSETS))
    print(f"servo offsets: {np.linalg.norm(nominal) * 1e3:.2f} mm -> "
          f"{np.linalg.norm(calibrated) * 1e3:.3f} mm")
    assert np.linalg.norm(nominal) > 5e-3
    assert np.linalg.norm(calibrated) < 2e-4


def test_per_leg_geometry_of_the_file_removes_the_offset(params):
    # The true platform: rods and arms off by up to a millimetre, leg by leg.
    rods = np.array([1e-3, -0.8e-3, 0.6e-3, -1e-3, 0.9e-3, -0.5e-3])
    arms = np.array([-0.5e-3, 0.7e-3, 0.0, 0.4e-3, -0.6e-3, 0.8e-3])
    true = replace(params, rod_lengths=tuple(params.rod_lengths_array + rods),
                   arm_lengths=tuple(params.arm_lengths_array + arms))
    model = build_model(true)
    nominal = _settle(params, ReducedModelPlant(model))
    calibrated = _settle(true, ReducedModelPlant(model))
    print(f"per-leg geometry: {np.linalg.norm(nominal) * 1e3:.2f} mm -> "
          f"{np.linalg.norm(calibrated) * 1e3:.3f} mm")
    assert np.linalg.norm(nominal) > 5e-3
    assert np.linalg.norm(calibrated) < 2e-4
