"""The platform MPC and the platform Kalman filter on their own model, and against the MPC.

Truth: :class:`stewart.control.controllers.mpc.MPC` (the C tick) for the platform MPC without
options (the numpy path must give the same commands), the platform model itself as the plant (the
MPC must then track the square to a fraction of a millimetre and find nothing to correct), and
a known offset that the filter must find.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.control.controllers.mpc import MPC, MPCSettings
from stewart.control.controllers.mpc_platform import (
    PlatformMPC,
    PlatformOffsetFreeMPC,
    PlatformSettings,
)
from stewart.control.fastpath import FAST
from stewart.control.interfaces import Estimate, Measurement
from stewart.control.models.platform import (
    DEFAULT_TRANSPORT_HEIGHT,
    PlatformModelSettings,
    platform_model,
)
from stewart.control.models.servo_lag import IDENTIFIED_LAG
from stewart.control.observers.kalman_platform import (
    VI_C1_SCHEDULE,
    PlatformKalmanFilter,
    PlatformKalmanSettings,
    ScheduledKalmanFilter,
)
from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.control.observers.outliers import OutlierSettings
from stewart.control.references import Setpoint, Square
from stewart.exceptions import InputError

FULL = PlatformModelSettings(lag=IDENTIFIED_LAG, transport_height=DEFAULT_TRANSPORT_HEIGHT,
                             compliance=0.07)
PREVIEW = MPCSettings(preview=True, reference_velocity="feedforward")


def _closed_loop(controller, model, ticks, reference, d=None, x0=None,
                 estimate_d=False):
    """The controller on the discrete model as the plant; returns states and outputs."""
    d = np.zeros(2) if d is None else d
    x = np.zeros(model.n) if x0 is None else np.array(x0, float)
    angles = np.zeros(2)
    xs, outs = [], []
    controller.reset()
    for k in range(ticks):
        est = Estimate(x=x[:4].copy(), d=d.copy() if estimate_d else np.zeros(2))
        out = controller.compute(est, reference.preview(k * 0.005, 20, 0.005), angles)
        rate = (out.plate_angles - angles) / 0.005
        x = model.step(x, rate, d)
        # the plant's commanded-angle states are the commands themselves
        np.testing.assert_allclose(x[4:6], out.plate_angles, atol=1e-12)
        angles = out.plate_angles
        xs.append(x.copy())
        outs.append(out)
    return np.array(xs), outs


@pytest.mark.parametrize("c_tick", [True, False])
def test_without_options_it_is_the_mpc(c_tick):
    """Six states: the C tick serves it too; forced off, numpy gives the same commands."""
    base = MPC(PREVIEW)
    same = PlatformMPC(PREVIEW, PlatformSettings(reference="feedforward"))
    assert same._c_tick == base._c_tick == (FAST is not None)
    same._c_tick = same._c_tick and c_tick
    # (twelve states: the C tick takes them too, tests/test_fastpath.py)
    assert PlatformMPC(PREVIEW, PlatformSettings(model=FULL))._c_tick == (FAST is not None)
    model = platform_model()
    sq = Square(side=0.1, side_time=1.0)
    xs_a, outs_a = _closed_loop(base, model, 300, sq, x0=[0.05, 0, -0.05, 0, 0, 0])
    xs_b, outs_b = _closed_loop(same, model, 300, sq, x0=[0.05, 0, -0.05, 0, 0, 0])
    np.testing.assert_allclose(xs_a, xs_b, atol=1e-10)
    for a, b in zip(outs_a, outs_b, strict=True):
        assert a.status == b.status
        np.testing.assert_allclose(a.plan, b.plan, atol=1e-9)


@pytest.mark.parametrize("model, history, tolerance", [
    # with a long history the fit's start is pinned: tracking to the fit's accuracy
    (PlatformModelSettings(lag=IDENTIFIED_LAG, compliance=0.07), 20, 0.05e-3),
    (PlatformModelSettings(lag=IDENTIFIED_LAG, compliance=0.07), 3, 1e-3),
    # The pivot makes the plant non-minimum phase (x'' = k (theta - h/g theta''): a zero
    # at +sqrt(g/h) = 15 rad/s): exact tracking would need more than the 0.1 s preview.
    (FULL, 3, 2e-3)])
def test_tracks_the_square_on_its_own_model(model, history, tolerance):
    mpc = PlatformMPC(PREVIEW.replace(q=(500.0, 5.0, 500.0, 5.0, 0.0, 0.0)),
                      PlatformSettings(model=model, history=history))
    plant = mpc.platform_model
    # 10 states and the command of the tick before (the identified delay exceeds a tick)
    assert plant.n == 12 and mpc.Sx.shape == (240, 12)
    sq = Square(side=0.1, side_time=1.0)
    x0 = np.zeros(12)
    x0[[0, 2]] = (0.05, -0.05)
    xs, outs = _closed_loop(mpc, plant, 1400, sq, x0=x0)
    t = 0.005 * np.arange(1, 1401)
    ref = np.array([sq.preview(tk, 0, 0.005)[0] for tk in t])
    err = np.linalg.norm(xs[:, [0, 2]] - ref, axis=1)
    assert err[800:].max() < tolerance
    assert all(o.status == "ok" for o in outs[800:])
    # the controller's own copy of the servo states is the plant's
    np.testing.assert_allclose(mpc.servo_state, xs[-2, 6:10], atol=1e-12)


def test_offset_free_variant_removes_a_known_offset():
    mpc = PlatformOffsetFreeMPC(MPCSettings(preview=False), PlatformSettings(model=FULL))
    model = mpc.platform_model
    d = np.array([0.05, -0.04])
    xs, _ = _closed_loop(mpc, model, 800, Setpoint((0.0, 0.0)), d=d,
                         x0=np.r_[0.02, 0, 0.01, 0, np.zeros(8)], estimate_d=True)
    np.testing.assert_allclose(xs[-1, [0, 2]], 0.0, atol=2e-4)
    np.testing.assert_allclose(xs[-1, 4:6], -d, atol=2e-4)   # commands cancel the offset
    plain = PlatformMPC(MPCSettings(preview=False), PlatformSettings(model=FULL))
    xp, _ = _closed_loop(plain, model, 800, Setpoint((0.0, 0.0)), d=d,
                         x0=np.r_[0.02, 0, 0.01, 0, np.zeros(8)])
    assert np.abs(xp[-1, [0, 2]]).max() > 5e-3            # the plain MPC keeps an offset


def test_a_bound_sends_the_tick_to_the_qp_and_it_keeps_the_bounds():
    mpc = PlatformMPC(MPCSettings(preview=False), PlatformSettings(model=FULL))
    x0 = np.zeros(12)
    x0[[0, 1]] = (0.06, 0.6)               # towards the x bound at 0.09 m, fast
    out = mpc.compute(Estimate(x=x0[:4]), np.zeros((21, 2)), np.zeros(2))
    assert mpc.last_result is not None and mpc.last_result.backend != "unconstrained"
    assert out.status.startswith("ok")
    assert np.all(np.abs(out.plate_rates) <= 5.0 + 1e-9)
    assert out.plan.shape == (21, 12)


def test_delay_compensation_with_the_larger_state():
    mpc = PlatformMPC(MPCSettings(preview=False, delay_compensation=True),
                      PlatformSettings(model=FULL))
    out = mpc.compute(Estimate(x=np.array([0.02, 0.0, 0.0, 0.0])), np.zeros((22, 2)),
                      np.zeros(2))
    assert out.status == "ok" and np.isfinite(out.plate_angles).all()
    assert out.plate_angles[0] < 0          # beta down: back towards the centre


def test_inversion_of_a_set_point_is_the_steady_state():
    mpc = PlatformOffsetFreeMPC(MPCSettings(), PlatformSettings(model=FULL))
    d = np.array([0.03, -0.02])
    xr, ur = mpc.targets(np.tile([0.01, -0.02], (21, 1)), d)
    # the plate cancels the offset and the compliance's tilt towards the ball
    angles = -d - 0.07 * np.array([0.01, 0.02])
    expected = np.r_[0.01, 0, -0.02, 0, angles, angles, 0, 0, angles]
    np.testing.assert_allclose(xr, np.tile(expected, (21, 1)), atol=1e-7)
    np.testing.assert_allclose(ur, 0.0, atol=1e-6)


def test_bad_platform_settings():
    with pytest.raises(InputError):
        PlatformSettings(reference="magic")
    with pytest.raises(InputError):
        PlatformSettings(sigma_p=0.0)
    with pytest.raises(InputError):
        PlatformMPC(MPCSettings(), "lag")  # type: ignore[arg-type]


# -- the Kalman filter on the same model -------------------------------------------------


def _quiet() -> KalmanSettings:
    return KalmanSettings(outliers=OutlierSettings(enabled=False))


def test_filter_finds_the_offset_and_agrees_with_the_mpc():
    kf = PlatformKalmanFilter(PlatformKalmanSettings(_quiet(), FULL))
    mpc = PlatformOffsetFreeMPC(MPCSettings(preview=False), PlatformSettings(model=FULL))
    model = mpc.platform_model
    rng = np.random.default_rng(5)
    d = np.array([0.1, -0.1])
    x = np.zeros(model.n)
    angles = np.zeros(2)
    est = kf.reset(Measurement(0.0, x[[0, 2]]))
    mpc.reset()
    errs = []
    for k in range(1, 1200):
        out = mpc.compute(est, np.zeros((21, 2)), angles)
        x = model.step(x, (out.plate_angles - angles) / 0.005, d)
        angles = out.plate_angles
        y = x[[0, 2]] + rng.normal(0, 2.5e-3, 2)
        est = kf.update(Measurement(k * 0.005, y), angles)
        errs.append(est.d - d)
        # the filter's servo states are the MPC's copy (same model, same commands)
    np.testing.assert_allclose(kf.xi[4:8], _servo_after(mpc, angles), atol=1e-8)
    assert np.abs(np.mean(errs[-600:], axis=0)).max() < 0.005    # unbiased
    assert np.std(errs[-600:], axis=0).max() < 0.03              # the film noise's share
    assert np.abs(x[[0, 2]]).max() < 3e-3


def _servo_after(mpc: PlatformMPC, angles: np.ndarray) -> np.ndarray:
    """The MPC's servo copy advanced by the last command (the filter's is one tick on)."""
    history = np.vstack([angles[None], mpc.command_history[:-1]])
    return mpc._servo_A @ mpc._servo + np.einsum("jnc,jc->n", mpc._servo_B, history)


def test_schedule_lowers_the_disturbance_variance_at_its_times():
    kf = PlatformKalmanFilter(PlatformKalmanSettings(_quiet(), FULL,
                                                     disturbance_schedule=VI_C1_SCHEDULE))
    kf.reset(Measurement(0.0, np.zeros(2)))
    factors = []
    for k in range(1, 800):
        kf.update(Measurement(k * 0.005, np.zeros(2)), np.zeros(2))
        factors.append(kf.disturbance_factor)
    t = 0.005 * np.arange(1, 800)
    assert set(np.array(factors)[t < 1.5]) == {1.0}
    assert set(np.array(factors)[(t >= 1.5) & (t < 3.0)]) == {0.1}
    assert set(np.array(factors)[t >= 3.0]) == {0.01}
    s = ScheduledKalmanFilter(_quiet())
    s.reset(Measurement(0.0, np.zeros(2)))
    q0 = s._Q[4, 4]
    s.update(Measurement(3.2, np.zeros(2)), np.zeros(2))
    assert s._Q[4, 4] == pytest.approx(0.01 * q0) and s._Q[0, 0] == _quiet().Q[0, 0]


@pytest.mark.parametrize("bad", [((1.0, 0.5), (0.5, 0.1)), ((1.0, 0.0),), "x"])
def test_bad_schedules(bad):
    with pytest.raises(InputError):
        PlatformKalmanSettings(disturbance_schedule=bad)
