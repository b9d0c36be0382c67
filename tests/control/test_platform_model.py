"""The platform model (servo lag, delay, pivot height, compliance) against independent truth.

Truth: eq. 21's own discretisation (the model without the options), a fine RK4 integration
of the continuous equations written out per axis in physical coordinates with the servo
input held as the loop holds it (the old command for ``tau_d``, then the new one), the
exact reduced ball model on the reduced plant's quintic plate moves, and the angle-input
form against the rate-input model on the same commands.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from stewart.ball.models import BallParams, G, exact_step_quintic
from stewart.control.models import thesis as cm
from stewart.control.models.platform import (
    DEFAULT_TRANSPORT_HEIGHT,
    PlatformModelSettings,
    angle_input_form,
    platform_model,
    transport_height,
)
from stewart.control.models.servo_lag import IDENTIFIED_LAG, NO_LAG, ServoLag
from stewart.exceptions import InputError
from stewart.params import load_params

K = 5.0 / 7.0 * G
TS = 0.005


def test_default_is_eq21():
    m = platform_model()
    ref = cm.rate_input_model()
    for name in ("A", "B", "Bd", "C"):
        np.testing.assert_allclose(getattr(m, name), getattr(ref, name), atol=1e-14)
    assert m.state_names[:4] == ref.state_names[:4]
    assert m.state_names[4:] == ("beta_c", "alpha_c")


def test_transport_height_of_the_default_platform():
    assert transport_height(load_params()) == pytest.approx(DEFAULT_TRANSPORT_HEIGHT,
                                                            abs=1e-12)


def _rk4_truth(lag: ServoLag, h_eff: float, kappa: float, rates: np.ndarray, d: np.ndarray,
               substeps: int = 200) -> np.ndarray:
    """Per-axis physical equations integrated finely; returns the states after each tick.

    Axis x (beta): ``x'' = K (theta_p + d) - K h/g theta_a''`` with ``theta_p = theta_a +
    kappa x``; axis y (alpha): gains -K and ``theta_p = theta_a - kappa y``. Servo: order
    2, ``theta_a'' = wn^2 (v - theta_a) - 2 zeta wn theta_a'``; ``v`` the held command.
    """
    wn, zeta, tau = lag.natural_frequency, lag.damping_ratio, lag.delay
    gains, signs = (K, -K), (1.0, -1.0)
    # per axis: [pos, vel, theta_a, theta_a_dot]
    s = np.zeros((2, 4))
    theta_c = np.zeros(2)
    out = []
    h = TS / substeps

    def rhs(state, v, ax):
        pos, vel, th, thd = state
        thdd = wn * wn * (v - th) - 2 * zeta * wn * thd
        acc = gains[ax] * (th + signs[ax] * kappa * pos + d[ax]) - gains[ax] * h_eff / G * thdd
        return np.array([vel, acc, thd, thdd])

    sent = []                      # commands sent at the ticks 0, 1, ... (before: zero)
    for k, u in enumerate(rates):
        new = theta_c + TS * u
        sent.append(new)
        for i in range(substeps):
            t = k * TS + (i + 0.5) * h
            j = math.floor((t - tau) / TS + 1e-12)   # the newest command the servos see
            v = sent[j] if j >= 0 else np.zeros(2)
            for ax in range(2):
                y = s[ax]
                k1 = rhs(y, v[ax], ax)
                k2 = rhs(y + 0.5 * h * k1, v[ax], ax)
                k3 = rhs(y + 0.5 * h * k2, v[ax], ax)
                k4 = rhs(y + h * k3, v[ax], ax)
                s[ax] = y + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        theta_c = new
        out.append(np.array([s[0, 0], s[0, 1], s[1, 0], s[1, 1], *theta_c, s[0, 2], s[1, 2],
                             s[0, 3], s[1, 3]]))
    return np.array(out)


@pytest.mark.parametrize("h_eff, kappa", [(0.0, 0.0), (DEFAULT_TRANSPORT_HEIGHT, 0.0),
                                          (DEFAULT_TRANSPORT_HEIGHT, 0.07)])
def test_second_order_lag_model_matches_the_continuous_equations(h_eff, kappa):
    lag = ServoLag(order=2, delay=0.004, natural_frequency=140.0, damping_ratio=0.8)
    m = platform_model(PlatformModelSettings(lag=lag, transport_height=h_eff,
                                             compliance=kappa))
    assert m.n == 10 and m.state_names[6:] == ("beta_a", "alpha_a", "beta_a_dot",
                                                "alpha_a_dot")
    rng = np.random.default_rng(3)
    rates = rng.normal(0.0, 1.0, (30, 2))
    d = np.array([0.02, -0.01])
    truth = _rk4_truth(lag, h_eff, kappa, rates, d)
    x = np.zeros(10)
    for k, u in enumerate(rates):
        x = m.step(x, u, d)
        # the delay splits the ticks exactly: RK4 substeps land on 4 ms (200 per tick)
        np.testing.assert_allclose(x, truth[k], atol=1e-9, rtol=1e-7)


@pytest.mark.parametrize("delay", [0.005, 0.006, 0.0112])
def test_delay_of_a_tick_or_more_keeps_past_commands(delay):
    """tau_d = m Ts + d': the m commands before theta_c are states; still exact."""
    lag = ServoLag(order=2, delay=delay, natural_frequency=130.0, damping_ratio=0.9)
    s = PlatformModelSettings(lag=lag, transport_height=DEFAULT_TRANSPORT_HEIGHT)
    m = platform_model(s)
    hist = math.floor(delay / TS + 1e-9)
    assert s.history == hist and m.n == 10 + 2 * hist
    assert m.state_names[10:] == tuple(f"{a}_c_{j}" for j in range(1, hist + 1)
                                       for a in ("beta", "alpha"))
    rng = np.random.default_rng(5)
    rates = rng.normal(0.0, 1.0, (30, 2))
    d = np.array([0.01, 0.02])
    truth = _rk4_truth(lag, DEFAULT_TRANSPORT_HEIGHT, 0.0, rates, d, substeps=500)
    x = np.zeros(m.n)
    for k, u in enumerate(rates):
        x = m.step(x, u, d)
        np.testing.assert_allclose(x[:10], truth[k], atol=1e-9, rtol=1e-7)
    # the angle-input form gives the same numbers from the commands themselves
    f = angle_input_form(m)
    assert f.history == hist + 1
    commands = np.vstack([np.zeros((hist + 2, 2)), np.cumsum(TS * rates, axis=0)])
    y = np.zeros(f.A.shape[0])
    for k in range(len(rates)):
        window = commands[k + hist + 2:k:-1][:hist + 2]          # theta_k, theta_{k-1}, ...
        y = f.step(y, window, d)
        np.testing.assert_allclose(y, truth[k][[0, 1, 2, 3, 6, 7, 8, 9]], atol=1e-9,
                                   rtol=1e-7)


def test_first_order_lag_and_its_velocity_map():
    """Order 1: the ball velocity at a tick is z' - c theta_a' with theta_a' = (v - theta_a)/tau."""
    lag = ServoLag(order=1, delay=0.002, time_constant=0.012)
    m = platform_model(PlatformModelSettings(lag=lag, transport_height=0.04))
    # step the command once and hold: the plate follows 1 - exp(-(t - tau_d)/tau)
    x = m.step(np.zeros(8), np.array([2.0, 0.0]))          # theta_c = 0.01 after one tick
    hold = [x]
    for _ in range(10):
        hold.append(m.step(hold[-1], np.zeros(2)))
    t = TS * np.arange(1, 12)
    expected = 0.01 * (1 - np.exp(-(t - 0.002) / 0.012))
    np.testing.assert_allclose([s[6] for s in hold], expected, rtol=1e-9, atol=1e-14)
    # x_b' = z' - c theta_a': the ball's velocity at a tick, with the plate still moving
    c = K * 0.04 / G
    theta_dot = (0.01 - hold[3][6]) / 0.012
    z_dot = hold[3][1] + c * theta_dot
    # z'' = K theta_a: z' is the integral of K theta_a from the start
    tt = np.linspace(0.002, t[3], 20001)
    integral = np.trapezoid(K * 0.01 * (1 - np.exp(-(tt - 0.002) / 0.012)), tt)
    assert z_dot == pytest.approx(integral, rel=1e-6)


def test_transport_model_on_the_reduced_plants_quintic_moves():
    """Order 0 with the pivot: errors against the exact model shrink quadratically."""
    p = load_params()
    ball = BallParams.from_platform(p)
    m = platform_model(PlatformModelSettings(transport_height=transport_height(p)))
    eq21 = cm.rate_input_model()
    ratios = []
    for scale in (0.1, 0.01):
        rng = np.random.default_rng(0)
        x, xe = np.array([0.01, 0, -0.01, 0, 0, 0.0]), np.array([0.01, 0, -0.01, 0, 0, 0.0])
        state = np.array([0.01, 0, -0.01, 0, 0.0])
        pose = np.zeros(6)
        err, err21 = 0.0, 0.0
        for _ in range(100):
            u = rng.normal(0, scale, 2)
            x, xe = m.A @ x + m.B @ u, eq21.A @ xe + eq21.B @ u
            nxt = pose.copy()
            nxt[4] += TS * u[0]
            nxt[3] += TS * u[1]
            state = exact_step_quintic(state, pose, nxt, TS, ball, 5)
            pose = nxt
            err = max(err, np.abs(x[[0, 2]] - state[[0, 2]]).max())
            err21 = max(err21, np.abs(xe[[0, 2]] - state[[0, 2]]).max())
        ratios.append(err / err21)
        assert err < 0.1 * err21
    assert ratios[1] < 0.2 * ratios[0]          # second order: 10x smaller inputs, 100x


def test_compliance_destabilises_with_the_right_sign():
    m = platform_model(PlatformModelSettings(compliance=0.1))
    x = m.step(np.array([0.05, 0, 0.05, 0, 0, 0]), np.zeros(2))
    # the plate tilts towards the ball: both coordinates accelerate outwards
    a_expected = K * 0.1 * 0.05
    np.testing.assert_allclose(x[[1, 3]], a_expected * TS, rtol=1e-3)


@settings(max_examples=20, deadline=None)
@given(st.lists(st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)), min_size=2,
                max_size=15))
def test_angle_input_form_is_the_rate_model(commands):
    m = platform_model(PlatformModelSettings(lag=IDENTIFIED_LAG, transport_height=0.043,
                                             compliance=0.07))
    f = angle_input_form(m)
    d = np.array([0.01, -0.02])
    x = np.zeros(m.n)
    y = np.zeros(f.A.shape[0])
    sent = np.zeros((f.history + 1, 2))           # theta_k, theta_{k-1}, ... (newest first)
    known = [4, 5, *range(10, m.n)]                # the commands and their history
    for c in commands:
        new = np.array(c)
        x = m.step(x, (new - x[4:6]) / TS, d)
        sent = np.vstack([new[None], sent[:-1]])
        y = f.step(y, sent, d)
        np.testing.assert_allclose(y, np.delete(x, known), atol=1e-12)
        np.testing.assert_allclose(x[known], sent[:-1].ravel(), atol=1e-15)


@pytest.mark.parametrize("kwargs", [
    {"lag": ServoLag(order=0, delay=0.001)},                       # delay without a lag
    {"transport_height": -0.01}, {"compliance": math.nan},
    {"operating_point": (0.7, 0.0)}, {"signs": "thesis", "operating_point": (0.1, 0.0)},
])
def test_bad_settings_are_refused(kwargs):
    with pytest.raises(InputError):
        PlatformModelSettings(**kwargs)


def test_operating_point_scales_gravity():
    m0 = platform_model()
    m1 = platform_model(PlatformModelSettings(operating_point=(0.1, -0.1)))
    ratio = m1.B[1, 0] / m0.B[1, 0]
    assert ratio == pytest.approx(math.cos(0.1), rel=1e-9)
    assert m1.B[3, 1] / m0.B[3, 1] == pytest.approx(math.cos(0.1) ** 2, rel=1e-9)


def test_no_lag_constant_is_order_zero():
    assert NO_LAG.order == 0 and NO_LAG.effective_lag == 0.0
    assert IDENTIFIED_LAG.effective_lag == pytest.approx(
        IDENTIFIED_LAG.delay + 2 * IDENTIFIED_LAG.damping_ratio /
        IDENTIFIED_LAG.natural_frequency)
