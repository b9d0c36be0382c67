"""The C fast paths (stewart_model/_fastpath.c, control/_fastpath.c) against their numpy code.

Each C function is checked against the numpy lines it stands for (the module-level FAST
switched off with monkeypatch), on random data, at the edges (a bound just kept or just
broken, NaN, an unreachable pose), for its argument checks, and in a closed loop. Where
an extension was not built these tests skip, unless STEWART_REQUIRE_FASTPATH=1 (CI), which
requires both.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from hypothesis import assume, example, given, settings
from hypothesis import strategies as st

import stewart.control.controllers.mpc as mpc_module
import stewart.control.controllers.mpc_affine as mpc_affine_module
import stewart.control.observers.kalman as kalman_module
import stewart.control.observers.mhe_unconstrained as mhe_module
import stewart.control.observers.outliers as outliers_module
import stewart.kinematics.analytic as ik_module
from stewart import fastpath
from stewart.control import fastpath as control_fastpath
from stewart.control.controllers.mpc import OffsetFreeMPC
from stewart.control.controllers.mpc_settings import MPC_SOLVER
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.interfaces import Estimate, Measurement
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.observers.kalman_settings import KalmanSettings
from stewart.control.observers.mhe import MovingHorizonEstimator
from stewart.control.observers.mhe_settings import MHESettings
from stewart.control.observers.outliers import OutlierSettings
from stewart.control.qp import HAVE_DAQP
from stewart.exceptions import InputError
from stewart.kinematics.analytic import CorrectedIK

FAST = control_fastpath.FAST                 # the control kernels (control/_fastpath.c)
_OFF = [f"{name}: {mod.status()}" for name, mod in (("physics", fastpath),
                                                    ("control", control_fastpath))
        if mod.FAST is None]
if _OFF and os.environ.get("STEWART_REQUIRE_FASTPATH") == "1":
    raise RuntimeError(f"STEWART_REQUIRE_FASTPATH=1 but a C fast path is off: {_OFF}")
pytestmark = pytest.mark.skipif(bool(_OFF), reason=f"C fast path off: {_OFF}")


def _filled_mhe(seed: int, zeros: int) -> MovingHorizonEstimator:
    """An MHE after 30 ticks of random readings, the last ``zeros`` slots weighted 0."""
    rng = np.random.default_rng(seed)
    no_gate = KalmanSettings(outliers=OutlierSettings(enabled=False))
    mhe = MovingHorizonEstimator(MHESettings(kalman=no_gate))
    mhe.reset(Measurement(0.0, rng.normal(0, 0.01, 2)))
    for k in range(1, 30):
        valid = k < 30 - zeros
        mhe.update(Measurement(k * 0.005, rng.normal(0, 0.01, 2), valid),
                   rng.normal(0, 0.01, 2))
    return mhe


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), zeros=st.integers(0, 2), bound=st.floats(0.2, 3.0))
def test_mhe_fused_is_the_numpy_step(seed, zeros, bound):
    """Same states and data to rounding; the same verdict when bounds are scaled around
    the solution (kept, broken; not a tie, which rounding may decide either way)."""
    assume(abs(bound - 1.0) > 1e-6)
    mhe = _filled_mhe(seed, zeros)
    maps = mhe._fused[mhe._zero_mask]
    mhe._bounds_window = np.full(60, np.inf)          # (random readings: no bounds first)
    xi_bar, P = mhe._prior[0]
    fast = mhe._fused_tick(maps, xi_bar, P)
    mhe_module.FAST, saved = None, mhe_module.FAST
    try:
        traj_ref, data_ref = mhe._fused_tick(maps, xi_bar, P)
        # To rounding: the C sums run in another order, so an element much smaller than
        # the vector's largest carries that element's rounding (a seed found 1.7e-10).
        for got, ref in ((fast[0], traj_ref), (fast[1], data_ref)):
            np.testing.assert_allclose(got, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
        # bounds through the solution: scaled by `bound` of its largest value
        mhe._bounds_window = np.full(traj_ref.size, bound * np.abs(traj_ref).max())
        mhe_module.FAST = saved
        c_kept = mhe._fused_tick(maps, xi_bar, P) is not None
        mhe_module.FAST = None
        assert c_kept == (mhe._fused_tick(maps, xi_bar, P) is not None) == (bound >= 1)
    finally:
        mhe_module.FAST = saved


def test_mhe_fused_rejects_nan_and_indefinite():
    mhe = _filled_mhe(1, 0)
    maps = mhe._fused[0]
    xi_bar, P = mhe._prior[0]
    assert mhe._fused_tick(maps, xi_bar * np.nan, P) is None       # NaN states: no bound
    traj, data = np.empty(60), np.empty(46)
    args = [maps[k] for k in ("W6t", "Tvt", "Tst", "B00")] + [
        mhe._neg_d0, mhe._inv_d0d0, mhe._bounds_window]
    ring = mhe._ring[:10]
    assert FAST.mhe_fused(-P, xi_bar, ring, *args, traj, data) == -1
    with pytest.raises(ValueError, match="Tst"):
        FAST.mhe_fused(P, xi_bar, ring, args[0], args[1], args[2][:-1], *args[3:], traj,
                       data)
    with pytest.raises(TypeError, match="float64"):
        FAST.mhe_fused(P.astype(np.float32), xi_bar, ring, *args, traj, data)
    with pytest.raises(TypeError, match="writable"):
        ro = traj.copy()
        ro.flags.writeable = False
        FAST.mhe_fused(P, xi_bar, ring, *args, ro, data)


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), rows=st.integers(1, 200), parts=st.integers(1, 9),
       scale=st.floats(0.5, 2.0))
def test_affine_check_is_the_numpy_product(seed, rows, parts, scale):
    """The product to rounding; the bound verdict the numpy one's off a tie (scale 1 puts
    the largest value on its limit, which rounding may decide either way) and always its
    own output's."""
    assume(abs(scale - 1.0) > 1e-6)
    rng = np.random.default_rng(seed)
    pieces = [rng.normal(size=int(rng.integers(1, 30))) for _ in range(parts)]
    v = np.concatenate(pieces)
    m = rng.normal(size=(rows, v.size))
    want = m @ v
    limit = scale * np.abs(want).max() * np.ones(rows)
    out = np.empty(rows)
    keep = FAST.affine_check(np.ascontiguousarray(m.T), limit, out, *pieces)
    np.testing.assert_allclose(out, want, rtol=1e-11, atol=1e-12 * np.abs(want).max())
    assert keep == bool((np.abs(want) <= limit).all()) == bool((np.abs(out) <= limit).all())
    pieces[0][0] = np.nan
    assert FAST.affine_check(np.ascontiguousarray(m.T), limit, out, *pieces) is False
    with pytest.raises(ValueError, match="Mt"):
        FAST.affine_check(m.T[:, :-1].copy() if rows > 1 else np.zeros(0), limit, out,
                          *pieces)


@settings(max_examples=60, deadline=None)
@given(dx=st.floats(-0.03, 0.03), dy=st.floats(-0.03, 0.03), dz=st.floats(-0.04, 0.04),
       a=st.floats(-0.4, 0.4), b=st.floats(-0.4, 0.4), g=st.floats(-0.4, 0.4))
def test_servo_ik_is_the_numpy_ik(params, home, dx, dy, dz, a, b, g):
    """Reachable or not, the same verdict and the same angles (to 1e-12 rad)."""
    pose = home + np.array([dx, dy, dz, a, b, g])
    ik = CorrectedIK(params)
    fast = ik.servo_angles(pose)
    ik_module.FAST, saved = None, ik_module.FAST
    try:
        ref = ik.servo_angles(pose)
    finally:
        ik_module.FAST = saved
    assert (fast is None) == (ref is None)
    if ref is not None:
        np.testing.assert_allclose(fast, ref, rtol=0, atol=1e-12)


def test_servo_ik_reaches_the_far_cases(params, home):
    """An unreachable pose (no leg solution) and a list pose (numpy path) both work."""
    ik = CorrectedIK(params)
    assert ik.servo_angles(home + np.array([0, 0, 0.5, 0, 0, 0])) is None
    np.testing.assert_allclose(ik.servo_angles(list(home)), ik.servo_angles(home),
                               atol=1e-12)


def _closed_loop(ticks: int) -> np.ndarray:
    """MHE + offset-free MPC + IK on the exact reduced model, (ticks, 12)."""
    from stewart.control.loop import ControlLoop
    from stewart.control.references import Square
    from stewart.model import build_model
    from stewart.params import load_params
    from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings

    params = load_params()
    plant = ReducedModelPlant(build_model(params), SensorSettings(seed=3))
    loop = ControlLoop(params, plant, MovingHorizonEstimator(), OffsetFreeMPC(),
                       Square(side=0.1, side_time=0.5))
    log = loop.run(ticks * 0.005, ball=(0.04, -0.03)).arrays()
    return np.column_stack([log["estimate"], log["disturbance"], log["servo_angles"]])


def test_closed_loop_is_the_same_with_and_without_the_c_paths(monkeypatch):
    fast = _closed_loop(300)
    for module in (kalman_module, outliers_module, mhe_module, mpc_module, mpc_affine_module,
                   ik_module):
        monkeypatch.setattr(module, "FAST", None)
    slow = _closed_loop(300)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)



@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), spread=st.floats(1e-8, 1e2))
def test_kalman_steps_are_the_numpy_steps(seed, spread):
    """predict and correct (Joseph form) in C against numpy, for random states, inputs,
    covariances over ten decades and innovations."""
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(6, 6))
    P = spread * (a @ a.T + 0.1 * np.eye(6))
    xi, u, y = rng.normal(size=6), rng.normal(size=2), rng.normal(size=2)
    results = {}
    for fast in (True, False):
        kalman_module.FAST, saved = (FAST if fast else None), kalman_module.FAST
        try:
            kf = KalmanFilter()
            kf._xi, kf._P = xi.copy(), P.copy()
            kf.predict(u)
            predicted = kf.xi, kf.P
            kf.correct(kf.output_error(y), kf.innovation_covariance())
            results[fast] = (*predicted, kf.xi, kf.P, kf.gain)
        finally:
            kalman_module.FAST = saved
    for got, want in zip(results[True], results[False], strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-9, atol=1e-12 * np.abs(want).max())


def test_kalman_correct_refuses_an_indefinite_S():
    kf = KalmanFilter()
    kf.predict(np.zeros(2))
    with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
        kf.correct(np.zeros(2), -np.eye(2))
    with pytest.raises(ValueError, match="gain_out"):
        FAST.kf_correct(kf._C, kf._R, kf._xi, kf._P, np.zeros(2), np.eye(2), np.empty(6),
                        np.empty(6), np.empty((6, 6)))


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 2**16), count=st.sampled_from([0, 2, 5, 15]),
       scale=st.floats(1e-5, 1e-1), factor=st.floats(0.5, 4.0))
def test_window_gate_is_the_python_gate(seed, count, scale, factor):
    """The C window test against the Python one, off a tie; NaN is an outlier."""
    from stewart.control.observers.outliers import OutlierGate

    rng = np.random.default_rng(seed)
    window = scale * rng.standard_normal((count, 2))
    S = np.diag(scale**2 * rng.uniform(0.2, 2.0, 2))
    e = scale * rng.normal(0, 3, 2)
    got = FAST.window_gate(window, e, S, factor)
    gate = OutlierGate(OutlierSettings(factor=factor, min_samples=2))
    gate._buffer[:count] = window
    gate._counters[0] = count
    outliers_module.FAST, saved = None, outliers_module.FAST
    try:
        want = gate.is_outlier(e, S)
    finally:
        outliers_module.FAST = saved
    centre = window.mean(axis=0) if count else np.zeros(2)
    sigma = np.sqrt(np.diag(S))
    if count:
        sigma = np.maximum(sigma, window.std(axis=0, ddof=1))
    if np.min(np.abs(np.abs(e - centre) - factor * sigma)) > 1e-9 * scale:
        assert got == want
    assert FAST.window_gate(window, np.array([np.nan, 0.0]), S, factor) is True
    with pytest.raises(ValueError, match="window"):
        FAST.window_gate(np.zeros((1, 2)), e, S, factor)   # one row: no spread


def test_affine_check_refuses_long_data_and_the_mpc_falls_back(monkeypatch):
    """More than 512 data values (an MPC horizon above about 250): the C function refuses,
    and the MPC's tick takes its numpy product instead, with the same plan."""
    with pytest.raises(ValueError, match="512"):
        FAST.affine_check(np.zeros((600, 1)), np.ones(1), np.empty(1), np.zeros(600))
    mpc = OffsetFreeMPC()
    est = Estimate(x=np.array([0.02, 0.0, -0.01, 0.0]), d=np.zeros(2))
    ref = np.tile([0.01, 0.0], (21, 1))
    fast = mpc.compute(est, ref, np.zeros(2)).plate_rates

    def refuse(*args):
        raise ValueError("parts: more than 512 values")

    monkeypatch.setattr(mpc_module.FAST, "affine_check", refuse)
    mpc.reset()
    mpc._c_tick = False                  # (the whole tick in C would not ask for it)
    slow = mpc.compute(est, ref, np.zeros(2))
    assert mpc.last_result.backend == "unconstrained"
    np.testing.assert_allclose(slow.plate_rates, fast, atol=1e-9)


def _gated_sequence(seed: int, gate_on: bool, prediction: bool, limit: int, c_step: bool):
    """120 ticks of KalmanFilter.gated_step on random readings: 5 % outliers (3 cm off),
    5 % invalid; per tick the flag, the filter's state, the gate's window and counters."""
    rng = np.random.default_rng(seed)
    settings = KalmanSettings(outliers=OutlierSettings(enabled=gate_on,
                                                       max_consecutive=limit))
    kf = KalmanFilter(settings)
    kf._c_step = c_step
    gate = kf.gate
    kf.reset(Measurement(0.0, np.zeros(2)))
    other = np.zeros(6)                      # (another estimator's state, for prediction)
    out = []
    for k in range(1, 120):
        y = rng.normal(0.0, 2e-3, 2) + (0.03 if rng.random() < 0.05 else 0.0)
        valid = rng.random() > 0.05
        u = rng.normal(0.0, 0.02, 2)
        other = other + rng.normal(0.0, 1e-3, 6)
        outlier, u_out, y_out, xi_bar, P_pred = kf.gated_step(
            u, Measurement(k * 0.005, y, valid), gate, other if prediction else None)
        assert (xi_bar is None) == (not prediction)
        np.testing.assert_array_equal(u_out, u)
        np.testing.assert_array_equal(y_out, y)
        out.append((float(outlier), kf.xi, kf.P, kf.gain, P_pred, gate.window,
                    gate._counters.copy(), np.zeros(6) if xi_bar is None else xi_bar))
    return out


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**16), gate_on=st.booleans(), prediction=st.booleans(),
       limit=st.sampled_from([1, 3, 5]))
def test_kalman_gated_step_in_c_is_the_numpy_tick(seed, gate_on, prediction, limit):
    """The whole Kalman tick in C (predict, the gate on the filter's or another
    prediction, the correction, the window and its counters) against the numpy path,
    tick by tick over readings with outliers and gaps."""
    fast = _gated_sequence(seed, gate_on, prediction, limit, c_step=True)
    slow = _gated_sequence(seed, gate_on, prediction, limit, c_step=False)
    for k, (a, b) in enumerate(zip(fast, slow, strict=True)):
        assert a[0] == b[0], f"tick {k + 1}: outlier flag"
        for got, want in zip(a[1:], b[1:], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-9,
                                       atol=1e-12 * max(np.abs(want).max(), 1e-300))


def test_kalman_gated_step_refuses_bad_input_and_changes_nothing():
    """A NaN angle or a NaN valid reading: InputError (from the checks the C tick defers
    to), and neither the filter nor its gate changed; a list reading takes numpy."""
    kf = KalmanFilter()
    kf.reset(Measurement(0.0, np.zeros(2)))
    kf.update(Measurement(0.005, np.array([1e-3, 0.0])), np.zeros(2))
    before = (kf.xi, kf.P, kf.gate.window, kf.gate._counters.copy())
    for angles, ball in ((np.array([np.nan, 0.0]), np.zeros(2)),
                         (np.zeros(2), np.array([0.0, np.inf]))):
        with pytest.raises(InputError):
            kf.update(Measurement(0.01, ball), angles)
        for got, want in zip((kf.xi, kf.P, kf.gate.window, kf.gate._counters), before,
                             strict=True):
            np.testing.assert_array_equal(got, want)
    twin = KalmanFilter()
    twin._c_step = False
    twin.reset(Measurement(0.0, np.zeros(2)))
    twin.update(Measurement(0.005, np.array([1e-3, 0.0])), np.zeros(2))
    a = kf.update(Measurement(0.01, [2e-3, 1e-3]), [0.01, 0.0])     # (lists: numpy path)
    b = twin.update(Measurement(0.01, np.array([2e-3, 1e-3])), np.array([0.01, 0.0]))
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
    with pytest.raises(TypeError, match="19 arguments"):
        FAST.kf_step()


def _mpc_outputs(mpc_cls, settings, seed: int, c_tick: bool):
    """40 ticks of compute on an estimate that walks about a random set-point, one tick
    in five 10 cm off (beyond what the plan can keep: a QP tick)."""
    mpc = mpc_cls(settings)
    mpc._c_tick = c_tick and mpc._c_tick
    return _walk(mpc, seed, 40)


def _walk(mpc, seed: int, ticks: int):
    """The outputs of ``ticks`` ticks of compute on the walk of :func:`_mpc_outputs`."""
    rng = np.random.default_rng(seed)
    theta, out = np.zeros(2), []
    ref = np.tile(rng.uniform(-0.02, 0.02, 2), (21, 1))
    x, d = np.zeros(4), rng.normal(0.0, 0.02, 2)
    for k in range(ticks):
        x = x + rng.normal(0.0, 3e-3, 4)
        far = np.full(4, 0.1 if k % 5 == 2 else 0.0)
        o = mpc.compute(Estimate(x=x + far, d=d), ref, theta)
        r = mpc.last_result
        out.append((o.plate_angles, o.plate_rates, o.plan, mpc.plan_inputs, r.x,
                    np.array([r.objective, r.iterations, getattr(mpc, "last_slack", 0.0)]),
                    o.status, r.backend, r.status))
        theta = o.plate_angles
    return out


@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 2**16), offset_free=st.booleans(), delay=st.booleans())
def test_mpc_tick_in_c_is_the_general_path(seed, offset_free, delay):
    """The MPC's whole unconstrained tick in C (initial state with or without the delay
    handling, the affine plan and its bound test, the bounded command, the plan, the
    lazily built QP result) against the general path, on ticks that keep the bounds and
    ticks that need the QP."""
    cls = OffsetFreeMPC if offset_free else mpc_module.MPC
    settings_ = mpc_module.MPCSettings(delay_compensation=delay)
    fast = _mpc_outputs(cls, settings_, seed, True)
    slow = _mpc_outputs(cls, settings_, seed, False)
    backends = set()
    for a, b in zip(fast, slow, strict=True):
        assert a[6:] == b[6:]
        backends.add(a[7])
        for got, want in zip(a[:6], b[:6], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)
    assert backends == {"unconstrained", MPC_SOLVER}


#: The verdicts of _NearObstacle's rows on the C tick's plans, in order.
_VERDICTS: list[bool] = []


class _NearObstacle(ObstacleMPC):
    """A keep-out circle that the random walk of _mpc_outputs enters; it records the
    verdicts of its rows on the C tick's plans (in _VERDICTS)."""

    def __init__(self, settings):
        super().__init__(settings, ObstacleSettings(centre=(0.03, 0.0), radius=0.03))

    def _fast_plan_keeps(self, x0, d, u):
        verdict = super()._fast_plan_keeps(x0, d, u)
        _VERDICTS.append(verdict)
        return verdict


def _same_with_and_without_the_c_tick(cls, settings_, seed):
    """The outputs of both paths compared tick by tick; the C run's backends."""
    fast = _mpc_outputs(cls, settings_, seed, True)
    slow = _mpc_outputs(cls, settings_, seed, False)
    for a, b in zip(fast, slow, strict=True):
        assert a[6:] == b[6:]
        for got, want in zip(a[:6], b[:6], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)
    return [a[7] for a in fast]


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**16), delay=st.booleans())
def test_obstacle_mpc_tick_in_c_is_the_general_path(seed, delay):
    """The obstacle MPC's unconstrained ticks in C, its keep-out rows tested on the C
    tick's plan, against its general path: the same commands, plans, results and slacks
    (on ticks that keep out, ticks the rows send to the QP and ticks off a bound)."""
    settings_ = mpc_module.MPCSettings(delay_compensation=delay, solver="daqp")
    assert _NearObstacle(settings_)._c_tick
    _same_with_and_without_the_c_tick(_NearObstacle, settings_, seed)


def test_obstacle_rows_send_a_c_tick_plan_to_the_qp():
    """A seed whose walk enters the circle: the rows reject plans that keep every bound
    (the C tick's verdict), those ticks go to the QP, and both paths still agree."""
    _VERDICTS.clear()
    settings_ = mpc_module.MPCSettings(solver="daqp")
    backends = _same_with_and_without_the_c_tick(_NearObstacle, settings_, 2)
    assert True in _VERDICTS and False in _VERDICTS
    assert backends.count("daqp") > 8          # more than the ticks sent off a bound


def test_mpc_tick_leaves_non_finite_input_to_the_general_path():
    """A NaN plate angle: the general path replaces it by the last command and says so;
    a NaN estimate: the fallback with its reason (neither is the C tick's to decide)."""
    mpc = OffsetFreeMPC()
    est = Estimate(x=np.array([0.01, 0.0, 0.0, 0.0]), d=np.zeros(2))
    ref = np.zeros((21, 2))
    ok = mpc.compute(est, ref, np.zeros(2))
    assert ok.status == "ok" and mpc.last_result.backend == "unconstrained"
    out = mpc.compute(est, ref, np.array([np.nan, 0.0]))
    assert "non-finite plate_angles" in out.status
    out = mpc.compute(Estimate(x=np.array([np.nan, 0.0, 0.0, 0.0]), d=np.zeros(2)), ref,
                      out.plate_angles)
    assert out.status.startswith("fallback: non-finite state estimate")
    with pytest.raises(ValueError, match="horizon"):
        FAST.mpc_tick(*([np.zeros(0)] * 13), np.zeros(1), np.zeros(5))


def _qp_mpcs(solver: str = MPC_SOLVER):
    """The MPCs whose QP tick runs in C: eq. 21's (plain, offset-free, with the delay
    handling) and the platform model's (a larger state, a longer reference history)."""
    from stewart.control.controllers.mpc_platform import PlatformMPC

    every = mpc_module.MPCSettings(unconstrained_first=False, solver=solver)
    return {"mpc": lambda: mpc_module.MPC(every),
            "offset_free_delay": lambda: OffsetFreeMPC(every.replace(delay_compensation=True)),
            "platform": lambda: PlatformMPC(every)}


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16), kind=st.sampled_from(["mpc", "offset_free_delay",
                                                          "platform"]),
       k=st.integers(0, 3))
def test_mpc_qp_data_is_the_numpy_assembly(seed, kind, k):
    """The QP's linear term and rows' bounds in C (mpc_qp_data, tick_problem) against the
    numpy products, on random states, disturbances, references and histories; and the
    initial state with the delay handling against the model's step in numpy."""
    rng = np.random.default_rng(seed)
    mpc = _qp_mpcs()[kind]()
    nx = mpc._nx
    x0, d = rng.normal(0.0, 0.05, nx), rng.normal(0.0, 0.02, 2)
    ref = rng.uniform(-0.05, 0.05, (mpc.N + 1, 2))
    past = rng.uniform(-0.05, 0.05, (k, 2)) if k else None
    assert mpc._c_assembly
    fast = mpc.tick_problem(x0, d, ref, past)
    mpc._c_assembly = False
    slow = mpc.tick_problem(x0, d, ref, past)
    assert fast.g is not slow.g and fast.H is slow.H and fast.C is slow.C
    for name in ("g", "l", "u"):
        got, want = getattr(fast, name), getattr(slow, name)
        np.testing.assert_array_equal(np.isinf(got), np.isinf(want))
        finite = np.isfinite(want)
        np.testing.assert_allclose(got[finite], want[finite], rtol=1e-12, atol=1e-13)
    # the delay handling's initial state, and the clip of the bounds (DAQP's 1e30)
    m, theta, u_sent = len(mpc._C), rng.normal(0.0, 0.05, 2), rng.normal(0.0, 1.0, 2)
    x0_c, g, lo, hi = np.empty(nx), np.empty(mpc.n_z), np.empty(m), np.empty(m)
    lo_c, hi_c, _ = mpc._row_bounds
    status = FAST.mpc_qp_data(mpc._gradient_map_t(k, ref.shape), mpc._g0, mpc._row_map_t,
                              lo_c, hi_c, *mpc._model_c, x0[:4], x0[6:], d, theta, u_sent,
                              np.zeros(0) if past is None else past, ref,
                              np.array([mpc.settings.dt, 1.0, 1e30]), x0_c, g, lo, hi)
    assert status == 1
    now = np.concatenate([x0[:4], theta - mpc.settings.dt * u_sent, x0[6:]])
    want = mpc.model.A @ now + mpc.model.B @ u_sent + mpc.model.Bd @ d
    np.testing.assert_allclose(x0_c, want, rtol=1e-12, atol=1e-15)
    assert np.all(np.abs(lo) <= 1e30) and np.all(np.abs(hi) <= 1e30)
    assert np.any(lo == -1e30) == (mpc.n_slack > 0)


@settings(max_examples=6, deadline=None)
@given(seed=st.integers(0, 2**16), kind=st.sampled_from(["mpc", "offset_free_delay",
                                                          "platform"]),
       solver=st.sampled_from(["daqp", "proxsuite"]))
@example(seed=269, kind="offset_free_delay", solver="proxsuite")   # (an iteration more)
def test_mpc_qp_tick_in_c_is_the_general_path(seed, kind, solver):
    """The QP tick with C around the backend (mpc_qp_data into DAQP's kept buffers, or a
    problem for ProxSuite; mpc_qp_finish after) against the numpy path: the same
    commands, plans, solutions (to the backend's tolerance), results and statuses."""
    if solver == "daqp" and not HAVE_DAQP:
        pytest.skip("daqp is not installed")
    make = _qp_mpcs(solver)[kind]
    fast = _walk(make(), seed, 30)
    numpy_only = make()
    assert numpy_only._c_qp and numpy_only._c_assembly
    numpy_only._c_qp = numpy_only._c_assembly = False
    slow = _walk(numpy_only, seed, 30)
    # (ProxSuite iterates to a tolerance: the last rounding of the data may cost it an
    # iteration more or less; DAQP's active set takes the same steps)
    tol, its = (1e-9, 0) if solver == "daqp" else (1e-6, 2)
    for a, b in zip(fast, slow, strict=True):
        assert a[6:] == b[6:]
        assert a[7] == solver
        assert abs(a[5][1] - b[5][1]) <= its
        a[5][1] = b[5][1]
        for got, want in zip(a[:6], b[:6], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=tol)


def test_mpc_qp_finish_checks_the_solution():
    """mpc_qp_finish: a rate beyond the accepted bound (0), a NaN (-1), its argument
    checks; the tick then falls back as the general path does."""
    mpc = _qp_mpcs()["mpc"]()
    n_u, nx = mpc._n_u, mpc._nx
    z, x0 = np.zeros(mpc.n_z), np.zeros(nx)
    plan, u, cmd = np.empty((mpc.N + 1, nx)), np.empty(n_u), np.empty(5)
    args = (mpc._u_accept, mpc._umax_all, mpc._S_all_t, x0, np.zeros(2), np.zeros(2),
            mpc._tick_consts, plan, u, cmd)
    assert FAST.mpc_qp_finish(z, *args) == 1
    np.testing.assert_array_equal(plan, 0.0)
    z[3] = 2 * mpc._u_accept[3]
    assert FAST.mpc_qp_finish(z, *args) == 0
    z[3] = np.nan
    assert FAST.mpc_qp_finish(z, *args) == -1
    with pytest.raises(ValueError, match="mpc_qp_finish"):
        FAST.mpc_qp_finish(z, *args[:-2], np.empty(3), cmd)
    with pytest.raises(TypeError, match="11 arguments"):
        FAST.mpc_qp_finish(z)
    with pytest.raises(TypeError, match="20 arguments"):
        FAST.mpc_qp_data(z)


@pytest.mark.parametrize("solver", ["daqp", "proxsuite"])
def test_mpc_qp_tick_falls_back_as_the_general_path(monkeypatch, solver):
    """A solution outside the input bounds through the C tick (on DAQP's kept buffers, and
    with a problem for ProxSuite): the fallback, with the general path's reason, result
    and plan."""
    if solver == "daqp" and not HAVE_DAQP:
        pytest.skip("daqp is not installed")
    mpc = _qp_mpcs(solver)["mpc"]()
    est, ref = Estimate(x=np.array([0.05, 0.0, 0.0, 0.0]), d=np.zeros(2)), np.zeros((21, 2))
    first = mpc.compute(est, ref, np.zeros(2))
    assert first.status == "ok"
    plan = mpc.plan_inputs
    monkeypatch.setattr(mpc, "_u_accept", np.zeros(mpc._n_u))    # (nothing is accepted)
    out = mpc.compute(est, ref, first.plate_angles)
    assert out.status == ("fallback: QP solution outside the input bounds; shifted previous "
                          "plan (1 tick(s))")
    assert mpc.last_result.status == "solved" and mpc.last_result.backend == solver
    assert out.iterations == mpc.last_result.iterations > 0
    np.testing.assert_array_equal(mpc.plan_inputs[:-1], plan[1:])
    np.testing.assert_allclose(out.plate_rates, plan[1], rtol=1e-12)


# -- the platform pair: the platform Kalman filter and the platform MPC in C -----------------

def _platform_modules():
    """The modules whose FAST switches the platform pair's C paths (and their IK's)."""
    import stewart.control.controllers.mpc_platform as mpc_platform_module
    import stewart.control.controllers.mpc_qp as mpc_qp_module
    import stewart.control.observers.kalman_platform as kalman_platform_module

    return (kalman_module, kalman_platform_module, outliers_module, mpc_module,
            mpc_affine_module, mpc_qp_module, mpc_platform_module, ik_module)


def _full_platform():
    """The platform model with the identified lag and delay, the pivot and the compliance
    (ten states in the filter, twelve in the MPC)."""
    from stewart.control.models.platform import DEFAULT_TRANSPORT_HEIGHT, PlatformModelSettings
    from stewart.control.models.servo_lag import IDENTIFIED_LAG

    return PlatformModelSettings(lag=IDENTIFIED_LAG, transport_height=DEFAULT_TRANSPORT_HEIGHT,
                                 compliance=0.07)


def _pkf(gate_on: bool = True, limit: int = 3, schedule: bool = False):
    from stewart.control.observers.kalman_platform import (
        VI_C1_SCHEDULE,
        PlatformKalmanFilter,
        PlatformKalmanSettings,
    )

    kalman = KalmanSettings(outliers=OutlierSettings(enabled=gate_on, max_consecutive=limit))
    return PlatformKalmanFilter(PlatformKalmanSettings(
        kalman, _full_platform(), disturbance_schedule=VI_C1_SCHEDULE if schedule else ()))


def _pkf_state(kf) -> tuple:
    return (kf.xi, kf.P, kf.gate.window, kf.gate._counters.copy(), kf._theta_old.copy(),
            np.array([kf.disturbance_factor]))


def _pkf_sequence(seed: int, c_step: bool, gate_on: bool, limit: int, schedule: bool):
    """120 ticks of PlatformKalmanFilter.update on random commands and readings (5 %
    outliers 3 cm off, 5 % invalid), 30 ms apart (the schedule's times 1.5 s and 3 s fall
    inside); per tick the estimate and the filter's state."""
    rng = np.random.default_rng(seed)
    kf = _pkf(gate_on, limit, schedule)
    assert kf._c_step == (FAST is not None)
    kf._c_step = c_step
    kf.reset(Measurement(0.0, np.zeros(2)))
    out = []
    for k in range(1, 120):
        y = rng.normal(0.0, 2e-3, 2) + (0.03 if rng.random() < 0.05 else 0.0)
        valid = rng.random() > 0.05
        est = kf.update(Measurement(k * 0.03, y, valid), rng.normal(0.0, 0.02, 2))
        out.append((est.outlier, est.x, est.d, *_pkf_state(kf)))
    return out


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**16), gate_on=st.booleans(), limit=st.sampled_from([1, 3]),
       schedule=st.booleans())
def test_platform_kalman_tick_in_c_is_the_numpy_tick(seed, gate_on, limit, schedule):
    """The platform filter's whole tick in C (kf_step on the stacked command history; the
    outlier gate; Q_d's schedule) against its numpy predict and correct, tick by tick:
    the same flags, states, covariances, gate windows, counters and command history."""
    fast = _pkf_sequence(seed, True, gate_on, limit, schedule)
    slow = _pkf_sequence(seed, False, gate_on, limit, schedule)
    for k, (a, b) in enumerate(zip(fast, slow, strict=True)):
        assert a[0] == b[0], f"tick {k + 1}: outlier flag"
        for got, want in zip(a[1:], b[1:], strict=True):
            # (atol: d is a small difference of mm-sized terms, its last bits differ)
            np.testing.assert_allclose(got, want, rtol=1e-12,
                                       atol=1e-12 * max(np.abs(want).max(), 1e-3))


def test_platform_kalman_tick_in_c_refuses_bad_input_and_changes_nothing():
    """A NaN or a misshapen command, a NaN valid reading: the numpy path's InputError and
    nothing changed; lists take the numpy path with the same numbers; an indefinite
    covariance: both paths raise LinAlgError after the same prediction."""
    kf = _pkf()
    twin = _pkf()
    twin._c_step = False
    for f in (kf, twin):
        f.reset(Measurement(0.0, np.zeros(2)))
        f.update(Measurement(0.005, np.array([1e-3, 0.0])), np.array([0.01, -0.02]))
    before = _pkf_state(kf)
    for angles, ball in ((np.array([np.nan, 0.0]), np.zeros(2)),
                         (np.zeros(3), np.zeros(2)),
                         (np.zeros(2), np.array([0.0, np.inf]))):
        with pytest.raises(InputError):
            kf.update(Measurement(0.01, ball), angles)
        for got, want in zip(_pkf_state(kf), before, strict=True):
            np.testing.assert_array_equal(got, want)
    a = kf.update(Measurement(0.01, [2e-3, 1e-3]), [0.01, 0.0])     # (lists)
    b = twin.update(Measurement(0.01, np.array([2e-3, 1e-3])), np.array([0.01, 0.0]))
    np.testing.assert_allclose(a.x, b.x, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(kf.P, twin.P, rtol=1e-12, atol=1e-18)
    kf, twin = _pkf(gate_on=False), _pkf(gate_on=False)     # (the gate: S's NaN spread)
    twin._c_step = False
    for f in (kf, twin):
        f.reset(Measurement(0.0, np.zeros(2)))
        f._P = -np.eye(f.n)
        with pytest.raises(np.linalg.LinAlgError, match="positive definite"):
            f.update(Measurement(0.005, np.array([1e-3, 0.0])), np.array([0.01, 0.0]))
    np.testing.assert_allclose(kf.xi, twin.xi, rtol=1e-12, atol=1e-15)
    np.testing.assert_array_equal(kf._theta_old, twin._theta_old)


def _platform_mpc(offset_free: bool, delay: bool):
    from stewart.control.controllers.mpc_platform import (
        PlatformMPC,
        PlatformOffsetFreeMPC,
        PlatformSettings,
    )

    cls = PlatformOffsetFreeMPC if offset_free else PlatformMPC
    return cls(mpc_module.MPCSettings(delay_compensation=delay),
               PlatformSettings(model=_full_platform()))


@settings(max_examples=8, deadline=None)
@given(seed=st.integers(0, 2**16), offset_free=st.booleans(), delay=st.booleans())
def test_platform_mpc_tick_in_c_is_the_general_path(seed, offset_free, delay):
    """The platform MPC's unconstrained tick in C (mpc_tick with the servo states and the
    past command as the tail; the servo update as one product) against the general path
    (numpy servo update, numpy initial state and bounded command): the same commands,
    plans, results, statuses and servo states, on ticks that keep the bounds and ticks
    that need the QP."""
    runs, servo = [], []
    for c_tick in (True, False):
        mpc = _platform_mpc(offset_free, delay)
        assert mpc._nx == 12 and mpc._c_tick and mpc._c_servo
        mpc._c_tick = mpc._c_servo = c_tick
        runs.append(_walk(mpc, seed, 40))
        servo.append((mpc.servo_state, mpc.command_history, mpc._x0_tail))
    backends = set()
    for a, b in zip(*runs, strict=True):
        assert a[6:] == b[6:]
        backends.add(a[7])
        for got, want in zip(a[:6], b[:6], strict=True):
            np.testing.assert_allclose(got, want, rtol=1e-7, atol=1e-9)
    assert backends == {"unconstrained", MPC_SOLVER}
    for got, want in zip(*servo, strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-15)


@settings(max_examples=20, deadline=None)
@given(seed=st.integers(0, 2**16), delay=st.booleans(), k=st.sampled_from([0, 3]))
def test_mpc_tick_with_a_tail_is_the_numpy_law(seed, delay, k):
    """mpc_tick on twelve states against the affine law in numpy on random states,
    servo tails, disturbances, histories and references: the same initial state
    (with the delay handling: the model's step), plan, rates and command, to 1e-12."""
    rng = np.random.default_rng(seed)
    mpc = _platform_mpc(True, delay)
    nx, dt = mpc._nx, mpc.settings.dt
    x, tail = rng.normal(0.0, 0.01, 4), rng.normal(0.0, 0.01, nx - 6)
    d, theta, u_sent = rng.normal(0.0, 0.01, 2), rng.normal(0.0, 0.01, 2), rng.normal(0, 0.1, 2)
    ref = rng.uniform(-0.01, 0.01, (mpc.N + 1, 2))
    past = rng.uniform(-0.01, 0.01, (k, 2)) if k else None
    consts = mpc._tick_consts.copy()
    consts[1] = float(delay)
    plan, u, cmd = np.empty((mpc.N + 1, nx)), np.empty(mpc._n_u), np.empty(5)
    limit = np.full(mpc._ux_limit.size, np.inf)          # (keep: every plan's numbers)
    status = FAST.mpc_tick(mpc._affine[k][3], limit, *mpc._model_c, x, d, theta, u_sent,
                           np.zeros(0) if past is None else past, ref, consts, plan, u, cmd,
                           tail)
    assert status == 1
    if delay:
        now = np.concatenate([x, theta - dt * u_sent, tail])
        x0 = mpc.model.A @ now + mpc.model.B @ u_sent + mpc.model.Bd @ d
    else:
        x0 = np.concatenate([x, theta, tail])
    ux = mpc._affine[k][2] @ np.concatenate(
        [x0, d, *(() if past is None else (past.ravel(),)), ref.ravel()])
    rate, angles, clamped = mpc._safe_command(ux[:2], theta)
    scale = np.abs(ux).max()
    np.testing.assert_allclose(plan[0], x0, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(u, ux[:mpc._n_u], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(plan[1:].ravel(), ux[mpc._n_u:], rtol=1e-12, atol=1e-12 * scale)
    np.testing.assert_allclose(cmd[:4], np.concatenate([rate, angles]), rtol=1e-12,
                               atol=1e-15)
    assert cmd[4] == float(clamped)
    # a bound just broken by the plan: 0 (the QP's tick then)
    tight = np.abs(np.concatenate([u, plan[1:].ravel()])).copy()
    tight[int(np.argmax(tight))] *= 1 - 1e-9
    assert FAST.mpc_tick(mpc._affine[k][3], tight, *mpc._model_c, x, d, theta, u_sent,
                         np.zeros(0) if past is None else past, ref, consts, plan, u, cmd,
                         tail) == 0


def test_mpc_tick_refuses_a_long_or_mismatched_tail():
    """A tail beyond 64 states, a tail the maps do not fit, NaN in the tail, 17 arguments."""
    mpc = _platform_mpc(False, False)
    nx = mpc._nx
    plan, u, cmd = np.empty((mpc.N + 1, nx)), np.empty(mpc._n_u), np.empty(5)
    args = [mpc._affine[0][3], mpc._ux_limit, *mpc._model_c, np.zeros(4), np.zeros(2),
            np.zeros(2), np.zeros(2), np.zeros(0), np.zeros((mpc.N + 1, 2)),
            mpc._tick_consts, plan, u, cmd]
    assert FAST.mpc_tick(*args, np.zeros(nx - 6)) == 1
    with pytest.raises(ValueError, match="tail"):
        FAST.mpc_tick(*args, np.zeros(59))
    with pytest.raises(ValueError, match="Mt"):
        FAST.mpc_tick(*args, np.zeros(nx - 5))
    with pytest.raises(ValueError):
        FAST.mpc_tick(*args)                           # (six states: the maps are nx's)
    assert FAST.mpc_tick(*args, np.r_[np.nan, np.zeros(nx - 7)]) == -1
    with pytest.raises(TypeError, match="15 or 16 arguments"):
        FAST.mpc_tick(*args, np.zeros(nx - 6), np.zeros(1))


def _platform_closed_loop(ticks: int) -> np.ndarray:
    """The platform filter (VI-C1's schedule) + the offset-free platform MPC + IK on the
    exact reduced model, (ticks, 14): estimates, offsets, servo angles, commands."""
    from stewart.control.factory import make_controller, make_observer
    from stewart.control.loop import ControlLoop
    from stewart.control.references import Square
    from stewart.model import build_model
    from stewart.params import load_params
    from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings

    params = load_params()
    plant = ReducedModelPlant(build_model(params), SensorSettings(seed=3))
    loop = ControlLoop(params, plant, make_observer("pkf-vi-c1"), make_controller("pmpc-of"),
                       Square(side=0.1, side_time=0.5))
    log = loop.run(ticks * 0.005, ball=(0.04, -0.03)).arrays()
    return np.column_stack([log["estimate"], log["disturbance"], log["servo_angles"],
                            log["plate_angles"]])


def test_platform_closed_loop_is_the_same_with_and_without_the_c_paths(monkeypatch):
    """The platform pair's closed loop with every C path and with none (numpy only)."""
    fast = _platform_closed_loop(300)
    for module in _platform_modules():
        monkeypatch.setattr(module, "FAST", None)
    slow = _platform_closed_loop(300)
    np.testing.assert_allclose(fast, slow, rtol=0, atol=1e-9)
