"""The PID of eqs. 17-18 in closed form: the integral's units and sign, anti-windup, the
derivative and its filter."""

import numpy as np
import pytest

from stewart.control.controllers.pid import AXIS_SIGNS, PID, PIDSettings
from stewart.control.interfaces import Estimate
from stewart.exceptions import InputError


def _state(x=0.0, vx=0.0, y=0.0, vy=0.0) -> Estimate:
    return Estimate(x=np.array([x, vx, y, vy]))


def test_a_constant_error_integrates_at_ki_per_sample():
    """kp = kd = 0: after n ticks of a constant error e the output is -s n ki e
    (eq. 17 sums the current error too), i.e. ki / Ts per second."""
    pid = PID(PIDSettings(kp=0.0, ki=0.02, kd=0.0, use_estimated_velocity=True))
    e = np.array([0.01, -0.004])
    for n in range(1, 51):
        out = pid.compute(_state(x=e[0], y=e[1]), np.zeros(2), np.zeros(2))
        assert np.allclose(out.plate_angles, -AXIS_SIGNS * n * 0.02 * e)
    per_second = 0.02 / 0.005
    assert np.allclose(out.plate_angles, -AXIS_SIGNS * per_second * (50 * 0.005) * e)


def test_the_integral_pushes_against_the_error_on_both_axes():
    """x'' = +5/7 g beta, y'' = -5/7 g alpha: a ball at +x gets beta < 0, at +y alpha > 0."""
    pid = PID(PIDSettings(kp=0.0, ki=0.01, kd=0.0, use_estimated_velocity=True))
    out = pid.compute(_state(x=0.01, y=0.01), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] < 0 < out.plate_angles[1]


def test_the_integral_is_clamped_to_its_limit_and_unwinds_at_once():
    """The integral term never exceeds integrator_limit; with the error reversed it comes
    back at ki per sample from the limit (no stored windup beyond it)."""
    s = PIDSettings(kp=0.0, ki=0.01, kd=0.0, integrator_limit=0.05, output_limit=0.2,
                    use_estimated_velocity=True)
    pid = PID(s)
    for _ in range(1000):
        out = pid.compute(_state(x=0.02), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-0.05)
    out = pid.compute(_state(x=-0.02), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-0.05 + 0.01 * 0.02)


def test_no_integration_while_saturated_in_the_errors_direction():
    """Conditional integration: a large error saturates kp e; the sum stays at zero, and a
    small error afterwards sees no wound-up integral."""
    pid = PID(PIDSettings(kp=10.0, ki=0.01, kd=0.0, use_estimated_velocity=True))
    for _ in range(200):
        out = pid.compute(_state(x=0.5), np.zeros(2), np.zeros(2))
        assert out.plate_angles[0] == pytest.approx(-0.2)
    out = pid.compute(_state(x=0.001), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-(10.0 * 0.001 + 0.01 * 0.001))


def test_the_derivative_uses_the_observers_velocity_minus_the_references():
    pid = PID(PIDSettings(kp=0.0, ki=0.0, kd=0.5, use_estimated_velocity=True))
    ref = np.array([[0.0, 0.0], [0.001, 0.0]])            # the reference moves 0.2 m/s in x
    out = pid.compute(_state(vx=0.3, vy=-0.1), ref, np.zeros(2))
    assert np.allclose(out.plate_angles, -AXIS_SIGNS * 0.5 * np.array([0.1, -0.1]))


def test_eq_18_difference_quotient():
    pid = PID(PIDSettings(kp=0.0, ki=0.0, kd=1.0))
    assert np.allclose(pid.compute(_state(x=0.0), np.zeros(2), np.zeros(2)).plate_angles, 0)
    out = pid.compute(_state(x=0.001), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-0.001 / 0.005)


def test_the_derivative_filter_is_a_first_order_lag():
    """A velocity step through T_f: after n ticks 1 - (T_f / (T_f + Ts))^n of it, in
    particular about 63 % after T_f."""
    tf, ts = 0.05, 0.005
    pid = PID(PIDSettings(kp=0.0, ki=0.0, kd=1.0, use_estimated_velocity=True,
                          derivative_filter=tf))
    pid.compute(_state(), np.zeros(2), np.zeros(2))
    a = tf / (tf + ts)
    for n in range(1, 11):
        out = pid.compute(_state(vx=0.1), np.zeros(2), np.zeros(2))
        assert out.plate_angles[0] == pytest.approx(-0.1 * (1 - a ** n))
    assert 0.6 < 1 - a ** 10 < 0.65


def test_unfiltered_by_default_and_reset_clears_the_state():
    pid = PID(PIDSettings(kp=0.0, ki=0.01, kd=1.0, use_estimated_velocity=True))
    out = pid.compute(_state(x=0.01, vx=0.1), np.zeros(2), np.zeros(2))
    assert out.plate_angles[0] == pytest.approx(-(0.1 + 0.01 * 0.01))
    pid.reset()
    out = pid.compute(_state(), np.zeros(2), np.zeros(2))
    assert np.allclose(out.plate_angles, 0.0)


@pytest.mark.parametrize("bad", [{"derivative_filter": -0.01}, {"derivative_filter": 2.0},
                                 {"ki": -1.0}, {"kd": float("nan")}])
def test_bad_settings_are_refused(bad):
    with pytest.raises(InputError):
        PIDSettings(**bad)
