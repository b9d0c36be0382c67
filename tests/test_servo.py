from dataclasses import replace

import numpy as np
import pytest

from stewart.dynamics.servo import ServoBank
from stewart.exceptions import InputError


def _bank(params, **changes):
    p = params.with_changes(servo_model=replace(params.servo_model, **changes))
    return ServoBank(p, np.zeros(6)), p


def test_transport_delay_then_rate_limit(params):
    bank, p = _bank(params, quantisation=0.0)
    dt = 1e-4
    bank.command(0.0, np.full(6, 0.2))
    t, refs = 0.0, []
    for _ in range(400):
        t += dt
        bank.advance(t, dt)
        refs.append(bank.reference[0])
    refs = np.array(refs)
    moving = np.flatnonzero(refs > 0)
    assert moving[0] * dt == pytest.approx(p.servo_model.transport_delay, abs=2 * dt)
    slope = np.max(np.diff(refs)) / dt
    assert slope == pytest.approx(p.servo.max_speed, rel=1e-9)


def test_quantisation_and_limits(params):
    bank, p = _bank(params, transport_delay=0.0)
    bank.command(0.0, np.array([0.0101, -0.0101, 0.0, 0.3, 0.0, 0.0]))
    bank.advance(0.0, 1.0)
    quantum = p.servo_model.quantisation
    assert np.allclose(bank.reference / quantum, np.round(bank.reference / quantum))
    with pytest.raises(InputError, match="servo 2"):
        bank.command(0.0, np.array([0, 5.0, 0, 0, 0, 0]))
    with pytest.raises(InputError, match="6 finite"):
        bank.command(0.0, np.array([0, np.nan, 0, 0, 0, 0]))


def test_deadband_pd_and_saturation(params):
    bank, p = _bank(params)
    db = p.servo_model.deadband
    rates = np.zeros(6)
    inside = bank.torques(np.full(6, -0.9 * db), rates)
    assert np.all(inside == 0)
    error = 0.01
    tau = bank.torques(np.full(6, -error), rates)
    assert np.allclose(tau, bank.kp * (error - db))
    assert np.allclose(bank.torques(np.zeros(6), np.ones(6)), -bank.kd)
    big = bank.torques(np.full(6, -1.0), rates)
    assert np.allclose(big, p.servo_model.torque_limit) and bank.saturated.all()


def test_nominal_gains_give_the_stated_lag(params):
    bank, p = _bank(params)
    inertia = p.servo_model.armature + p.crank.mass * p.arm_length**2 / 3
    wn = np.sqrt(bank.kp / inertia)
    zeta = bank.kd / (2 * wn * inertia)
    assert wn == pytest.approx(p.servo_model.natural_frequency)
    assert zeta == pytest.approx(p.servo_model.damping_ratio)
