from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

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
        bank.advance_to(t)
        refs.append(bank.reference[0])
    refs = np.array(refs)
    moving = np.flatnonzero(refs > 0)
    assert moving[0] * dt == pytest.approx(p.servo_model.transport_delay, abs=2 * dt)
    slope = np.max(np.diff(refs)) / dt
    assert slope == pytest.approx(p.servo.max_speed, rel=1e-9)


def test_quantisation_and_limits(params):
    bank, p = _bank(params, transport_delay=0.0)
    bank.command(0.0, np.array([0.0101, -0.0101, 0.0, 0.3, 0.0, 0.0]))
    bank.advance_to(1.0)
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


def _fine_reference(bank, t_end, n=4000):
    """The references on a fine grid by stepping a copy with advance_to."""
    import copy

    probe = copy.deepcopy(bank)
    times = np.linspace(bank.time, t_end, n + 1)
    refs = []
    for t in times:
        probe.advance_to(t)
        refs.append(probe.reference.copy())
    return times, np.array(refs)


commands = st.lists(st.floats(-0.5, 0.5), min_size=6, max_size=6).map(np.array)


@given(commands, commands, st.floats(0.0, 0.004), st.floats(0.0005, 0.005))
def test_the_reference_path_is_the_exact_rate_limited_motion(params, first, second, start, h):
    """path() and stage_references() against advance_to on a fine grid: the breakpoints
    carry the references, and the stage references integrate the reference exactly with
    RK4's weights (velocity (1, 4, 1)/6, position (1, 2, 0)/6 of h^2)."""
    bank, p = _bank(params, quantisation=0.0)
    bank.command(0.0, first)
    bank.command(0.003, second)                # takes over 4 ms later
    bank.advance_to(start)
    times, refs = bank.path(start + h)
    assert times[0] == start and times[-1] == pytest.approx(start + h)
    fine_t, fine = _fine_reference(bank, start + h)
    for t, r in zip(times, refs, strict=True):
        assert np.allclose(r, fine[np.argmin(np.abs(fine_t - t))],
                           atol=p.servo.max_speed * h / 4000)
    s = fine_t - start
    m0 = np.trapezoid(fine, s, axis=0) / h
    m1 = np.trapezoid((h - s)[:, None] * fine, s, axis=0) / h**2
    first_ref, middle, last = bank.stage_references(h)
    assert np.allclose(first_ref, bank.reference)
    assert np.allclose((first_ref + 4 * middle + last) / 6, m0, atol=1e-7)
    assert np.allclose((first_ref + 2 * middle) / 6, m1, atol=1e-7)


def test_stage_references_are_the_references_where_the_motion_is_linear(params):
    bank, _ = _bank(params, quantisation=0.0)
    bank.command(0.0, np.full(6, 0.2))
    bank.advance_to(0.005)                    # moving at max_speed, far from the target
    h = 0.002
    expected = [bank.reference_at(bank.time + c * h) for c in (0.0, 0.5, 1.0)]
    assert np.allclose(bank.stage_references(h), expected, atol=1e-15)
    assert bank.arrivals(bank.time + h).size == 0
    assert bank.arrivals(1.0).size == 1       # the six arrive together


def test_advance_to_walks_through_a_takeover(params):
    bank, p = _bank(params, quantisation=0.0)
    bank.command(0.0, np.full(6, 0.01))
    assert bank.next_switch() == pytest.approx(p.servo_model.transport_delay)
    bank.advance_to(p.servo_model.transport_delay + 0.0005)
    assert np.allclose(bank.reference, p.servo.max_speed * 0.0005)
    assert bank.next_switch() == np.inf
    with pytest.raises(InputError, match="backwards"):
        bank.advance_to(0.0)
