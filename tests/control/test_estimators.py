"""Kalman filters and the moving horizon estimator against statistics and each other.

Truth: data simulated from the discrete augmented model with known Gaussian noise. The
Kalman filter is judged by chi-square consistency (NEES over independent runs drawn from
its own prior, NIS and whiteness of its innovations on a long run); the MHE by the
theorem that, unconstrained, linear and Gaussian, MHE with the filter's arrival cost is the
Kalman filter, and by its bounds.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import lsq_linear

from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.observers import (
    SIGMA_V_THESIS,
    THESIS_OUTLIER_FACTOR,
    KalmanFilter,
    KalmanSettings,
    MHESettings,
    MovingHorizonEstimator,
    OutlierSettings,
    SteadyStateKalmanFilter,
    steady_state_covariance,
)
from stewart.exceptions import InputError

TS = 0.005
NO_OUTLIERS = KalmanSettings(outliers=OutlierSettings(enabled=False))
MODEL = KalmanSettings().model()


def pd_control(xi: np.ndarray) -> np.ndarray:
    """A PD law on the true ball state (project signs), keeping the ball near the centre."""
    return np.array([-(2.0 * xi[0] + 0.8 * xi[1]), 2.0 * xi[2] + 0.8 * xi[3]])


def simulate(n: int, seed: int, d=(0.0, 0.0), sigma_v: float = SIGMA_V_THESIS,
             q: np.ndarray | None = None, cancel_d: bool = False, xi0=None):
    """Truth ``xi`` (n, 6), measurements (n, 2) and the inputs (n, 2) (u[k] acts k -> k+1)."""
    rng = np.random.default_rng(seed)
    xi = np.zeros(6) if xi0 is None else np.array(xi0, float)
    xi[4:] += d
    q = np.zeros(6) if q is None else np.asarray(q)
    xs, ys, us = np.zeros((n, 6)), np.zeros((n, 2)), np.zeros((n, 2))
    for k in range(n):
        xs[k] = xi
        ys[k] = MODEL.C @ xi + sigma_v * rng.standard_normal(2)
        us[k] = pd_control(xi) - (xi[4:] if cancel_d else 0.0)
        xi = MODEL.A @ xi + MODEL.B @ us[k] + np.sqrt(q) * rng.standard_normal(6)
    return xs, ys, us


def run(observer: Observer, ys, us, valid=None) -> list[Estimate]:
    valid = np.ones(len(ys), bool) if valid is None else valid
    out = [observer.reset(Measurement(0.0, ys[0], bool(valid[0])))]
    for k in range(1, len(ys)):
        out.append(observer.update(Measurement(k * TS, ys[k], bool(valid[k])), us[k - 1],
                                   np.zeros(2)))
    return out


def stacked(estimates: list[Estimate]) -> np.ndarray:
    return np.array([np.concatenate([e.x, e.d]) for e in estimates])


# ---------------------------------------------------------------------------------------
# Settings


def test_settings_validation_names_the_value():
    with pytest.raises(InputError, match=r"measurement_var = .*allowed 2 finite values > 0"):
        KalmanSettings(measurement_var=(5e-6, -1.0))
    with pytest.raises(InputError, match="process_var"):
        KalmanSettings(process_var=(1e-7, 1e-3))
    with pytest.raises(InputError, match="Ts"):
        KalmanSettings(Ts=0.0)
    with pytest.raises(InputError, match="signs"):
        KalmanSettings(signs="other")
    with pytest.raises(InputError, match="window"):
        OutlierSettings(window=1)
    with pytest.raises(InputError, match="factor"):
        OutlierSettings(factor=float("nan"))
    with pytest.raises(InputError, match="min_samples"):
        OutlierSettings(window=5, min_samples=6)
    with pytest.raises(InputError, match="max_consecutive"):
        OutlierSettings(max_consecutive=0)
    with pytest.raises(InputError, match=r"horizon = 0.*\[1, 100\]"):
        MHESettings(horizon=0)
    with pytest.raises(InputError, match="state_bounds"):
        MHESettings(state_bounds=(0.09, 5.0, -0.11, 5.0))
    s = KalmanSettings()
    assert s.measurement_var == (5e-6, 5e-6) and s.disturbance_var == (3e-4, 3e-4)
    assert s.process_var == (1e-7, 1e-3, 1e-7, 1e-3)
    # the thesis's R is the variance of its sigma_v (2.5 mm) to within 25 %
    assert s.measurement_var[0] == pytest.approx(SIGMA_V_THESIS**2, rel=0.25)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.Ts = 0.01


def test_input_checks():
    kf = KalmanFilter()
    with pytest.raises(InputError, match="reset"):
        kf.update(Measurement(0.0, np.zeros(2)), np.zeros(2), np.zeros(2))
    kf.reset(Measurement(0.0, np.zeros(2)))
    with pytest.raises(InputError, match="plate_angles"):
        kf.update(Measurement(0.0, np.zeros(2)), np.zeros(3), np.zeros(2))
    with pytest.raises(InputError, match="not finite"):
        kf.update(Measurement(0.0, np.array([np.nan, 0.0])), np.zeros(2), np.zeros(2))
    # an invalid reading may carry anything
    kf.update(Measurement(0.0, np.array([np.nan, 0.0]), valid=False), np.zeros(2), None)
    with pytest.raises(InputError, match="reset"):
        MovingHorizonEstimator().update(Measurement(0.0, np.zeros(2)), np.zeros(2), None)


# ---------------------------------------------------------------------------------------
# Kalman filter: consistency


def test_kf_error_covariance_matches_P_over_independent_runs():
    """NEES: truth drawn from the filter's prior, noises from its Q and R."""
    s = NO_OUTLIERS
    rng = np.random.default_rng(7)
    runs, steps = 150, 120
    sq, sr = np.sqrt(np.diag(s.Q)), np.sqrt(np.diag(s.R))
    errors, P = np.zeros((runs, 6)), None
    for i in range(runs):
        kf = KalmanFilter(s)
        xi = np.array(s.initial_std) * rng.standard_normal(6)
        kf.reset(Measurement(0.0, MODEL.C @ xi + sr * rng.standard_normal(2)))
        for k in range(1, steps):
            u = pd_control(kf.xi) - kf.xi[4:]
            xi = MODEL.A @ xi + MODEL.B @ u + sq * rng.standard_normal(6)
            kf.update(Measurement(k * TS, MODEL.C @ xi + sr * rng.standard_normal(2)), u, u)
        errors[i] = xi - kf.xi
        P = kf.P if P is None else P
        np.testing.assert_allclose(kf.P, P, rtol=1e-12)   # P does not depend on the data
    nees = np.einsum("ri,ij,rj->r", errors, np.linalg.inv(P), errors)
    dof = 6 * runs                    # sum of NEES ~ chi2(900): mean 6, std 6 sqrt(2/900)
    assert abs(nees.mean() - 6.0) < 4 * 6.0 * np.sqrt(2.0 / dof)
    ratio = errors.var(axis=0) / np.diag(P)
    assert np.all((ratio > 0.6) & (ratio < 1.5)), ratio


def test_kf_innovations_are_white_and_chi_square_consistent():
    s = NO_OUTLIERS
    rng = np.random.default_rng(3)
    n = 12000
    sq, sr = np.sqrt(np.diag(s.Q)), np.sqrt(np.diag(s.R))
    kf = SteadyStateKalmanFilter(s)
    P, _ = steady_state_covariance(kf.model, s.Q, s.R)
    S_inv_chol = np.linalg.cholesky(np.linalg.inv(kf.model.C @ P @ kf.model.C.T + s.R))
    # stationary truth: start from the steady covariance around the filter's estimate
    xi = np.linalg.cholesky(P) @ rng.standard_normal(6)
    kf.reset(Measurement(0.0, np.zeros(2), valid=False))
    kf._xi = np.zeros(6)
    kf._P = P
    nu = np.zeros((n, 2))
    for k in range(n):
        u = pd_control(kf.xi) - kf.xi[4:]
        kf.predict(u)
        xi = MODEL.A @ xi + MODEL.B @ u + sq * rng.standard_normal(6)
        e, S = kf.innovation(MODEL.C @ xi + sr * rng.standard_normal(2))
        nu[k] = S_inv_chol.T @ e                     # whitened innovation ~ N(0, I)
        kf.correct(e, S)
    nis = np.sum(nu**2, axis=1)
    assert abs(nis.mean() - 2.0) < 4 * np.sqrt(4.0 / n)
    for lag in (1, 2, 3, 5, 10):
        for axis in (0, 1):
            rho = np.corrcoef(nu[lag:, axis], nu[:-lag, axis])[0, 1]
            assert abs(rho) < 4 / np.sqrt(n), (lag, axis, rho)


def test_steady_state_gain_equals_time_varying_gain_after_convergence():
    s = NO_OUTLIERS
    kf = KalmanFilter(s)
    kf.reset(Measurement(0.0, np.array([0.01, -0.02])))
    for k in range(1, 3000):
        kf.update(Measurement(k * TS, np.zeros(2)), np.zeros(2), None)
    ss = SteadyStateKalmanFilter(s)
    P, L = steady_state_covariance(kf.model, s.Q, s.R)
    np.testing.assert_allclose(kf.gain, L, rtol=1e-8, atol=1e-10)   # DARE cross terms ~1e-12
    np.testing.assert_allclose(ss.gain, L, rtol=1e-12)
    kf.predict(np.zeros(2))
    np.testing.assert_allclose(kf.P, P, rtol=1e-8, atol=1e-13)
    # on the same data both filters end at the same estimate
    _xs, ys, us = simulate(1500, seed=5, d=(0.04, 0.02))
    a, b = stacked(run(KalmanFilter(s), ys, us)), stacked(run(SteadyStateKalmanFilter(s), ys, us))
    assert np.abs(a[-100:] - b[-100:]).max() < 1e-9


# ---------------------------------------------------------------------------------------
# Kalman filter: the constant disturbance (thesis: about 1.7 s)


def convergence_time(d_hat: np.ndarray, d: np.ndarray, fraction: float) -> float:
    off = np.nonzero(np.abs(d_hat - d).max(axis=1) > fraction * np.abs(d).max())[0]
    return (off[-1] + 1) * TS if off.size else 0.0


def test_kf_estimates_a_constant_disturbance_within_two_seconds():
    d = np.array([0.1, -0.1])                         # thesis Fig. 13
    _xs, ys, us = simulate(1200, seed=0, d=d, sigma_v=0.0)
    d_hat = stacked(run(KalmanFilter(), ys, us))[:, 4:]
    t5, t2 = convergence_time(d_hat, d, 0.05), convergence_time(d_hat, d, 0.02)
    assert 0.5 < t5 < 1.2 and t2 < 1.5, (t5, t2)
    # with the thesis's measurement noise: unbiased after 2 s, noisy (a high Q_d)
    for seed in range(3):
        _xs, ys, us = simulate(1200, seed=seed, d=d)
        d_hat = stacked(run(KalmanFilter(), ys, us))[:, 4:]
        late = d_hat[400:]
        assert np.all(np.abs(late.mean(axis=0) - d) < 0.01)
        assert np.all(late.std(axis=0) < 0.04)
        smooth = np.array([late[i:i + 20].mean(axis=0) for i in range(0, len(late) - 20, 20)])
        assert np.abs(smooth - d).max() < 0.05


# ---------------------------------------------------------------------------------------
# Outliers (VI-A)


def test_outlier_is_flagged_and_does_not_move_the_estimate():
    _xs, ys, us = simulate(600, seed=11, d=(0.02, 0.0))
    bad = ys.copy()
    bad[400] += [0.03, 0.0]                           # 3 cm off
    est = run(KalmanFilter(), bad, us)
    assert est[400].outlier and not est[399].outlier and not est[401].outlier
    # exactly a prediction-only step: the same as marking that reading invalid
    valid = np.ones(600, bool)
    valid[400] = False
    ref = run(KalmanFilter(), ys, us, valid)
    assert not ref[400].outlier                       # invalid readings are not outliers
    np.testing.assert_allclose(stacked(est), stacked(ref), atol=1e-14)
    # and a 1.5 cm fault is still caught (about 5 innovation sigmas)
    small = ys.copy()
    small[400] += [0.0, -0.015]
    assert run(KalmanFilter(), small, us)[400].outlier


def test_clean_noise_is_rarely_flagged():
    _xs, ys, us = simulate(4000, seed=12, d=(0.03, -0.02), sigma_v=np.sqrt(5e-6))
    rate = np.mean([e.outlier for e in run(KalmanFilter(), ys, us)])
    assert rate < 0.015
    # the thesis's 2 sigma skips one clean reading in ten or so (either axis: 8.9 % for a
    # Gaussian; the window's sample spread adds to it)
    s2 = KalmanSettings(outliers=OutlierSettings(factor=THESIS_OUTLIER_FACTOR))
    rate2 = np.mean([e.outlier for e in run(KalmanFilter(s2), ys, us)])
    assert 0.05 < rate2 < 0.13


@pytest.mark.parametrize("seed", [3, 6])
def test_gate_keeps_track_with_large_process_noise(seed):
    """Truth process noise = the filter's Q: the default gate costs little; without the
    limit on rejections in a row it locks out (seed 6 at 3 sigma), at 2 sigma badly."""
    q = np.array([1e-7, 1e-3, 1e-7, 1e-3, 0.0, 0.0])
    xs, ys, us = simulate(4000, seed=seed, d=(0.05, -0.03), q=q)

    def rms(outliers):
        x = stacked(run(KalmanFilter(KalmanSettings(outliers=outliers)), ys, us))[:, [0, 2]]
        return np.sqrt(np.mean((x - xs[:, [0, 2]])[200:] ** 2))

    none = rms(OutlierSettings(enabled=False))
    assert none < 0.0016
    assert rms(OutlierSettings()) < 1.1 * none
    assert rms(OutlierSettings(factor=THESIS_OUTLIER_FACTOR)) < 1.7 * none
    assert rms(OutlierSettings(factor=THESIS_OUTLIER_FACTOR, max_consecutive=10**6)) > 5 * none
    if seed == 6:
        assert rms(OutlierSettings(max_consecutive=10**6)) > 2 * none


def test_a_real_jump_is_accepted_after_max_consecutive_rejections():
    xs, ys, us = simulate(800, seed=4)
    ys = ys.copy()
    ys[400:, 0] += 0.02                               # the ball really moved 2 cm
    for limit in (5, 2):
        est = run(KalmanFilter(KalmanSettings(outliers=OutlierSettings(max_consecutive=limit))),
                  ys, us)
        flags = np.array([e.outlier for e in est])
        np.testing.assert_array_equal(flags[400:400 + limit + 1], [True] * limit + [False])
        assert flags[400 + limit:].mean() < 0.02     # then as rarely as before
        assert abs(est[-1].x[0] - (xs[-1, 0] + 0.02)) < 0.005
    # without the limit the growing predicted spread lets it in too, later
    est = run(KalmanFilter(KalmanSettings(outliers=OutlierSettings(max_consecutive=10**6))),
              ys, us)
    run_length = np.argmin([e.outlier for e in est[400:]])
    assert 5 < run_length < 25


# ---------------------------------------------------------------------------------------
# Moving horizon estimator


@pytest.mark.parametrize("unconstrained_first", [False, True])
def test_mhe_equals_kf_when_no_bound_is_active(unconstrained_first):
    """Both ways: ProxSuite on every window, and the unconstrained solve that skips it."""
    _xs, ys, us = simulate(500, seed=21, d=(0.05, -0.04))
    for kalman in (NO_OUTLIERS, KalmanSettings()):
        kf_est = run(KalmanFilter(kalman), ys, us)
        mhe = MovingHorizonEstimator(MHESettings(kalman=kalman,
                                                 unconstrained_first=unconstrained_first))
        mhe_est, active = [], []
        for k in range(len(ys)):
            m = Measurement(k * TS, ys[k])
            mhe_est.append(mhe.reset(m) if k == 0 else mhe.update(m, us[k - 1], None))
            active.append(mhe.last_info.active_bounds)
        assert not any(active)
        a, b = stacked(kf_est), stacked(mhe_est)
        np.testing.assert_allclose(b, a, atol=1e-9)                # from the first tick on
        assert [e.outlier for e in kf_est] == [e.outlier for e in mhe_est]
        assert all(e.iterations >= 0 and e.solve_time > 0 for e in mhe_est)
        assert mhe.last_info.window == 10
        if unconstrained_first:
            assert all(e.iterations == 0 for e in mhe_est)
            assert mhe.last_info.status == "unconstrained"
        else:
            assert np.median([e.iterations for e in mhe_est]) >= 1
            assert mhe.last_info.status == "PROXQP_SOLVED"


def test_mhe_startup_from_the_first_measurement():
    _xs, ys, us = simulate(30, seed=2, xi0=[0.04, 0.0, -0.06, 0.0, 0.0, 0.0])
    mhe = MovingHorizonEstimator()
    first = mhe.reset(Measurement(0.0, ys[0]))
    assert mhe.last_info.window == 1
    np.testing.assert_allclose(first.x[[0, 2]], ys[0], rtol=1e-3)   # the prior barely pulls
    windows = [1]
    for k in range(1, 30):
        mhe.update(Measurement(k * TS, ys[k]), us[k - 1], None)
        windows.append(mhe.last_info.window)
        assert mhe.trajectory.shape == (min(k + 1, 10), 6)
    assert windows == [min(k + 1, 10) for k in range(30)]
    # a window of one (L = 1), and short and long windows, are the Kalman filter too
    kf = stacked(run(KalmanFilter(), ys, us))
    for horizon in (1, 3, 30):
        mhe = MovingHorizonEstimator(MHESettings(horizon=horizon))
        np.testing.assert_allclose(stacked(run(mhe, ys, us)), kf, atol=1e-9)
    assert len(mhe._fused) == 31                 # L = 30: one slot weighted 0 at most


def test_mhe_respects_the_state_bounds():
    # the film reports the ball 1 cm beyond the thesis's x bound (0.09 m) and then some
    n = 200
    ys = np.tile([0.10, -0.12], (n, 1)) + 1e-3 * np.random.default_rng(0).standard_normal((n, 2))
    us = np.zeros((n, 2))
    mhe = MovingHorizonEstimator()
    est = stacked(run(mhe, ys, us))
    assert est[:, 0].max() <= 0.09 + 1e-9 and est[:, 2].min() >= -0.11 - 1e-9
    assert np.abs(est[:, 4:]).max() <= 0.2 + 1e-9
    assert np.abs(mhe.trajectory[:, 0]).max() <= 0.09 + 1e-9
    assert mhe.last_info.active_bounds > 0
    # the unconstrained-first path hands these windows to ProxSuite: the same estimates
    slow = stacked(run(MovingHorizonEstimator(MHESettings(unconstrained_first=False)), ys,
                       us))
    np.testing.assert_allclose(est, slow, atol=1e-7)
    kf = stacked(run(KalmanFilter(), ys, us))
    assert kf[-1, 0] > 0.095                          # the filter follows the film
    # a ball accelerating like a 0.35 rad offset on a level plate: d is bounded at 0.2 rad
    t = np.arange(n) * TS
    acc = 5 / 7 * 9.81 * 0.35
    ys = np.column_stack([-0.08 + 0.5 * acc * t**2, np.zeros(n)])[:60]
    est = stacked(run(MovingHorizonEstimator(), ys, np.zeros((60, 2))))
    assert est[:, 4].max() <= 0.2 + 1e-9 and est[-1, 4] > 0.19


def test_mhe_gives_a_rejected_outlier_zero_weight():
    _xs, ys, us = simulate(300, seed=8, d=(0.02, 0.01))
    estimates = {}
    for offset in (0.03, 0.06):
        bad = ys.copy()
        bad[200] += [offset, 0.0]
        mhe = MovingHorizonEstimator()
        est = run(mhe, bad[:205], us[:205])
        assert est[200].outlier
        np.testing.assert_array_equal(mhe.weights, [1, 1, 1, 1, 1, 0, 1, 1, 1, 1])
        estimates[offset] = stacked(est)
    # the outlier's size does not matter: it has no weight at all
    np.testing.assert_allclose(estimates[0.03], estimates[0.06], atol=1e-12)
    # and the MHE equals the filter that skipped that update, invalid readings alike
    bad = ys.copy()
    bad[200] += [0.03, 0.0]
    valid = np.ones(300, bool)
    valid[[100, 101]] = False
    a = stacked(run(MovingHorizonEstimator(), bad, us, valid))
    b = stacked(run(KalmanFilter(), bad, us, valid))
    np.testing.assert_allclose(a, b, atol=1e-9)


def eq22_least_squares(mhe: MovingHorizonEstimator, ys, us, k: int,
                       bounded: bool = True) -> np.ndarray:
    """Eq. 22 for the window ending at tick k, uncondensed (every state a variable, the
    noises ``w_j = xi_{j+1} - A xi_j - B u_j``), solved by scipy's BVLS with the state
    bounds (or numpy's least squares without them): (n_w, 6)."""
    s = mhe.settings
    xi_bar, P = mhe.arrival
    r = mhe.weights
    n_w, start = len(r), k - len(r) + 1
    q_half = np.diag(1 / np.sqrt(np.diag(s.kalman.Q)))
    r_half = np.diag(1 / np.sqrt(s.kalman.measurement_var))
    p_half = np.linalg.cholesky(np.linalg.inv(P)).T

    def block(j, m):
        row = np.zeros((m.shape[0], 6 * n_w))
        row[:, 6 * j:6 * j + 6] = m
        return row

    rows, rhs = [block(0, p_half)], [p_half @ xi_bar]
    for j in range(n_w):
        if r[j]:
            rows.append(block(j, r_half @ MODEL.C))
            rhs.append(r_half @ ys[start + j])
    for j in range(n_w - 1):
        rows.append(block(j + 1, q_half) - block(j, q_half @ MODEL.A))
        rhs.append(q_half @ MODEL.B @ us[start + j])
    a, b = np.vstack(rows), np.concatenate(rhs)
    if not bounded:
        return np.linalg.lstsq(a, b, rcond=None)[0].reshape(n_w, 6)
    bound = np.tile(np.array(s.state_bounds + s.disturbance_bounds), n_w)
    res = lsq_linear(a, b, bounds=(-bound, bound), method="bvls", tol=1e-14)
    return res.x.reshape(n_w, 6)


def test_mhe_solves_eq22_exactly_with_active_bounds():
    q = np.array([1e-7, 1e-3, 1e-7, 1e-3, 0.0, 0.0])
    _, ys, us = simulate(600, seed=1, d=(0.05, -0.03), q=q)
    ys = ys + np.array([0.06, 0.0])                   # the film often reads past 0.09 m
    s = KalmanSettings()
    spread = np.sqrt(np.diag(steady_state_covariance(MODEL, s.Q, s.R)[0]))
    mhe = MovingHorizonEstimator()
    mhe.reset(Measurement(0.0, ys[0]))
    checked = 0
    for k in range(1, 600):
        mhe.update(Measurement(k * TS, ys[k]), us[k - 1], None)
        if k % 3 == 0 or k < 12:
            ref = eq22_least_squares(mhe, ys, us, k)
            assert np.all(np.abs(mhe.trajectory - ref) < 1e-4 * spread)
            checked += mhe.last_info.active_bounds > 0
    assert checked >= 40


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), zeros=st.lists(st.integers(0, 9), max_size=9, unique=True),
       spread=st.floats(1e-3, 1e3))
def test_mhe_woodbury_solve_is_the_direct_solve(seed, zeros, spread):
    """The MHE's unconstrained step without forming H (Woodbury on a precomputed inverse,
    any slots weighted 0) against numpy's solve of the assembled Hessian."""
    mhe = MovingHorizonEstimator()
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(6, 6))
    P = spread * mhe.kalman.settings.P0 * 1e-3 + a @ a.T * 1e-6 * spread
    r = np.ones(10)
    r[zeros] = 0.0
    g = rng.normal(size=60)
    direct = np.linalg.solve(mhe._hessian(P, np.repeat(r, 2)), -g)
    fast = mhe._unconstrained_woodbury(P, g, r)
    np.testing.assert_allclose(fast, direct, rtol=1e-8, atol=1e-10 * np.abs(direct).max())


@settings(max_examples=30, deadline=None)
@given(seed=st.integers(0, 2**16),
       invalid=st.lists(st.integers(12, 59), max_size=12, unique=True),
       outlier=st.sampled_from([None, 20, 35]))
def test_mhe_fused_window_step_is_eq22(seed, invalid, outlier):
    """The fused full-window step (any slots weighted 0: invalid readings given as NaN,
    outliers) against eq. 22 solved by least squares, tick by tick; and the general path
    (Woodbury on the assembled gradient) gives the same estimates."""
    _xs, ys, us = simulate(60, seed=seed, d=(0.03, -0.02))
    if outlier is not None:
        ys[outlier] += [0.04, 0.0]
    valid = np.ones(60, bool)
    valid[invalid] = False
    ys_in = ys.copy()
    ys_in[~valid] = np.nan                    # what a film without contact may report
    mhe = MovingHorizonEstimator()
    general = MovingHorizonEstimator()
    general._fused = {}                       # the Woodbury path on the assembled gradient
    spread = np.sqrt(np.diag(steady_state_covariance(MODEL, KalmanSettings().Q,
                                                     KalmanSettings().R)[0]))
    masked = 0
    for k in range(60):
        m = Measurement(k * TS, ys_in[k], bool(valid[k]))
        a = mhe.reset(m) if k == 0 else mhe.update(m, us[k - 1], None)
        masked += k >= 9 and not mhe.weights.all()
        b = general.reset(m) if k == 0 else general.update(m, us[k - 1], None)
        np.testing.assert_allclose(np.concatenate([a.x, a.d]), np.concatenate([b.x, b.d]),
                                   rtol=1e-9, atol=1e-9 * spread.max())
        if k >= 9:
            assert mhe.last_info.status == "unconstrained" and mhe.last_info.window == 10
            ref = eq22_least_squares(mhe, ys, us, k, bounded=False)
            assert np.all(np.abs(mhe.trajectory - ref) < 1e-6 * spread), k
    # the fused step took windows with slots weighted 0 (rejected outliers, invalid ones)
    assert masked >= (1 if invalid or outlier is not None else 0)


def test_mhe_fused_maps_cover_up_to_two_zero_weights():
    """The fused maps exist for the windows with at most two slots weighted 0 (built at
    construction, so that no tick pays for one); the other windows take the general
    path, with the same estimates."""
    from stewart.control.observers import mhe as mhe_module

    mhe = MovingHorizonEstimator()
    assert set(mhe._fused) == {m for m in range(1 << 10)
                               if m.bit_count() <= mhe_module._FUSED_ZEROS}
    assert all(maps is not None for maps in mhe._fused.values())
    # three outliers within one window: the general path, the same as the filter
    _xs, ys, us = simulate(120, seed=4)
    ys[[60, 63, 66]] += [0.05, 0.0]
    est = run(mhe, ys, us)
    assert {60, 63, 66} <= {k for k, e in enumerate(est) if e.outlier}
    np.testing.assert_allclose(stacked(est), stacked(run(KalmanFilter(), ys, us)),
                               atol=1e-9)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), scale=st.floats(1e-5, 1e-1), bias=st.floats(-3, 3))
def test_outlier_gate_is_the_two_pass_window_test(seed, scale, bias):
    """The gate's one-pass float sums against section VI-A's test written out with numpy
    (mean and sample spread of the accepted innovations, floor sqrt(S_ii)), over streams
    with outliers, a bias and spreads from 10 um to 10 cm."""
    from stewart.control.observers.outliers import OutlierGate

    s = OutlierSettings()
    gate = OutlierGate(s)
    rng = np.random.default_rng(seed)
    window: list[np.ndarray] = []
    run_length = 0
    S = np.diag([scale**2, (0.7 * scale) ** 2])
    for _ in range(200):
        e = scale * (bias + rng.standard_normal(2) * (5.0 if rng.random() < 0.1 else 1.0))
        sigma = np.sqrt(np.diag(S))
        centre = np.zeros(2)
        if len(window) >= s.min_samples:
            w = np.array(window)
            centre = w.mean(axis=0)
            sigma = np.maximum(sigma, w.std(axis=0, ddof=1))
        margin = np.abs(np.abs(e - centre) - s.factor * sigma) / (s.factor * sigma)
        expected = bool(np.any(np.abs(e - centre) > s.factor * sigma))
        expected = expected and run_length < s.max_consecutive
        got = gate.is_outlier(e, S)
        if margin.min() > 1e-9:                 # (not a tie up to rounding)
            assert got == expected
        run_length = run_length + 1 if got else 0
        if not got:
            gate.accept(e)
            window = [*window, e][-s.window:]
