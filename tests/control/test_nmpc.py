"""The NMPC and its exact tick model against independent truth.

Truth used here: central finite differences of the tick map, the reduced-model plant's own
integrator (:func:`stewart.ball.exact.exact_step_quintic`) at ten times the substeps, the
linear MPC on eq. 21 (which the NMPC on eq. 21's plate motion is near the origin), and a
closed loop on the reduced-model plant.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.ball.base import BallParams
from stewart.ball.exact import exact_step_quintic
from stewart.control.controllers.mpc import MPC
from stewart.control.controllers.mpc_settings import MPCSettings
from stewart.control.controllers.nmpc import NMPC, NMPCSettings
from stewart.control.factory import make_controller
from stewart.control.interfaces import Estimate
from stewart.control.models.exact_ball import ExactTickModel
from stewart.control.qp import HAVE_DAQP
from stewart.exceptions import InputError
from stewart.params import load_params

TS = 0.005


@pytest.fixture(scope="module")
def ball() -> BallParams:
    return BallParams.from_platform(load_params())


@pytest.fixture(scope="module")
def nmpc() -> NMPC:
    return NMPC()


def _states(rng: np.random.Generator, n: int) -> np.ndarray:
    scale = np.array([0.08, 0.5, 0.08, 0.5, 0.15, 0.15, 2.0])
    return rng.uniform(-1, 1, size=(n, 7)) * scale


@pytest.mark.parametrize("motion", ["quintic", "constant_rate"])
def test_jacobians_match_finite_differences(ball: BallParams, motion: str) -> None:
    model = ExactTickModel(ball, TS, 5, motion, horizon=4, compile=False)
    rng = np.random.default_rng(1)
    xs, us = _states(rng, 4), rng.uniform(-5, 5, size=(4, 2))
    f_all, a_all, b_all = model.linearise(xs, us)
    eps = 1e-6
    for k in range(4):
        f, a, b = model.jacobians(xs[k], us[k])
        np.testing.assert_allclose(f, model.step(xs[k], us[k]), atol=0)
        np.testing.assert_allclose(f_all[k], f, atol=1e-15)
        np.testing.assert_allclose(a_all[k], a, atol=1e-13)
        np.testing.assert_allclose(b_all[k], b, atol=1e-13)
        for j in range(7):
            dx = np.zeros(7)
            dx[j] = eps
            fd = (model.step(xs[k] + dx, us[k]) - model.step(xs[k] - dx, us[k])) / (2 * eps)
            np.testing.assert_allclose(a[:, j], fd, rtol=1e-6, atol=1e-8)
        for j in range(2):
            du = np.zeros(2)
            du[j] = eps
            fd = (model.step(xs[k], us[k] + du) - model.step(xs[k], us[k] - du)) / (2 * eps)
            np.testing.assert_allclose(b[:, j], fd, rtol=1e-6, atol=1e-8)


def test_compiled_and_vm_agree(ball: BallParams) -> None:
    compiled = ExactTickModel(ball, TS, 5, "quintic", horizon=20)    # (the NMPC's: cached)
    vm = ExactTickModel(ball, TS, 5, "quintic", horizon=20, compile=False)
    assert vm.backend == "CasADi VM"
    rng = np.random.default_rng(2)
    xs, us = _states(rng, 20), rng.uniform(-5, 5, size=(20, 2))
    for got, want in zip(compiled.linearise(xs, us), vm.linearise(xs, us), strict=True):
        np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-14)
    np.testing.assert_allclose(compiled.simulate(xs[0], us), vm.simulate(xs[0], us),
                               rtol=1e-12, atol=1e-15)


def _plant_steps(ball: BallParams, x0: np.ndarray, u: np.ndarray, substeps: int
                 ) -> np.ndarray:
    """The reduced-model plant's integration of the plan (N+1, 7), ``substeps`` a tick."""
    out = [x0.copy()]
    ballstate, theta = x0[[0, 1, 2, 3, 6]], x0[4:6].copy()        # theta: [beta, alpha]
    for k in range(len(u)):
        nxt = theta + TS * u[k]
        start = np.array([0, 0, 0, theta[1], theta[0], 0.0])
        end = np.array([0, 0, 0, nxt[1], nxt[0], 0.0])
        ballstate = exact_step_quintic(ballstate, start, end, TS, ball, substeps=substeps)
        theta = nxt
        out.append(np.concatenate([ballstate[:4], theta, ballstate[4:]]))
    return np.array(out)


def test_without_a_compiler_it_runs_on_the_vm(ball: BallParams, monkeypatch) -> None:
    import shutil

    monkeypatch.setattr(shutil, "which", lambda name: None)
    model = ExactTickModel(ball, TS, 5, "quintic", horizon=2)
    assert model.backend == "CasADi VM"
    assert np.all(np.isfinite(model.step(np.zeros(7), np.ones(2))))


def test_prediction_equals_the_plant(nmpc: NMPC, ball: BallParams) -> None:
    """The plan's model is the reduced plant's: the same integration to rounding, and a
    fine one (50 RK4 steps a tick) to the integrator's error."""
    rng = np.random.default_rng(3)
    x0 = np.array([0.04, -0.2, -0.03, 0.3, 0.05, -0.04, 0.0])
    u = rng.uniform(-4, 4, size=(nmpc.N, 2))
    np.testing.assert_allclose(nmpc.predict(x0, u), _plant_steps(ball, x0, u, 5),
                               rtol=1e-12, atol=1e-14)
    fine = _plant_steps(ball, x0, u, 50)
    finer = ExactTickModel(ball, TS, 20, "quintic", horizon=nmpc.N, compile=False)
    np.testing.assert_allclose(finer.simulate(x0, u)[:, :6], fine[:, :6], atol=1e-8)
    np.testing.assert_allclose(finer.simulate(x0, u)[:, 6], fine[:, 6], atol=1e-5)
    # (5 steps a tick, the plant's: within 0.01 mm and 0.01 mm/s of the fine simulation)
    np.testing.assert_allclose(nmpc.predict(x0, u)[:, :6], fine[:, :6], atol=1e-5)


def test_equals_the_linear_mpc_near_the_origin() -> None:
    """On eq. 21's plate motion the NMPC's linearisation at rest is eq. 21 (RK4 exact).

    (Without the proximal term, which pulls the first plan towards the initial guess 0.)
    """
    nmpc = NMPC(NMPCSettings(plate_motion="constant_rate", step_weight=0.0))
    mpc = MPC()
    ref = np.zeros((21, 2))
    for x in ([1e-3, 0, -5e-4, 0], [0, 2e-3, 1e-3, -1e-3]):
        nmpc.reset()
        mpc.reset()
        estimate = Estimate(np.array(x, float))
        a = nmpc.compute(estimate, ref, np.zeros(2))
        b = mpc.compute(estimate, ref, np.zeros(2))
        assert a.status == b.status == "ok"
        scale = np.abs(mpc.plan_inputs).max()
        np.testing.assert_allclose(nmpc.plan_inputs, mpc.plan_inputs, atol=1e-6 * scale)
        np.testing.assert_allclose(a.plan, b.plan, atol=1e-6 * np.abs(b.plan).max())


def test_quintic_model_differs_by_its_transport_term_only_slightly() -> None:
    """On the plant's plate motion the first command stays within 10 % of eq. 21's."""
    nmpc, mpc = NMPC(NMPCSettings(step_weight=0.0)), MPC()
    estimate = Estimate(np.array([2e-3, 0, 0, 0.0]))
    a = nmpc.compute(estimate, np.zeros((21, 2)), np.zeros(2))
    b = mpc.compute(estimate, np.zeros((21, 2)), np.zeros(2))
    assert np.sign(a.plate_rates[0]) == np.sign(b.plate_rates[0])
    assert abs(a.plate_rates[0] - b.plate_rates[0]) < 0.1 * abs(b.plate_rates[0])


@pytest.mark.parametrize("solver", ["proxsuite", "daqp"])
def test_constrained_tick_keeps_the_bounds(solver: str) -> None:
    if solver == "daqp" and not HAVE_DAQP:
        pytest.skip("DAQP is not installed")
    nmpc = NMPC(NMPCSettings(MPCSettings(solver=solver)))
    out = nmpc.compute(Estimate(np.array([0.08, 0.6, -0.1, -0.5])), np.zeros((21, 2)),
                       np.zeros(2))
    assert out.status.startswith("ok")
    assert nmpc.last_result.backend == solver
    assert np.all(np.abs(nmpc.plan_inputs) <= 5.0 + 1e-9)
    assert np.all(np.abs(out.plan[:, 4:6]) <= 0.2 + 1e-6)


def test_closed_loop_reaches_the_centre_on_the_reduced_plant() -> None:
    from stewart.control.loop import ControlLoop
    from stewart.control.observers.kalman import KalmanFilter
    from stewart.control.references import Setpoint
    from stewart.model import build_model
    from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings

    params = load_params()
    plant = ReducedModelPlant(build_model(params), SensorSettings())
    loop = ControlLoop(params, plant, KalmanFilter(), NMPC(), Setpoint((0.0, 0.0)))
    log = loop.run(4.0, ball=(0.05, 0.0)).arrays()
    assert np.all(log["controller_ok"] > 0.5)
    assert np.abs(log["measurement"][-100:]).max() < 1e-3


def test_closed_loops_near_the_origin_agree_with_the_linear_mpc() -> None:
    """With the proximal term too: on eq. 21's own model from 2 mm, within 5 % of the start."""
    from stewart.control.models.thesis import rate_input_model

    model = rate_input_model(TS, "project")
    results = []
    for ctrl in (NMPC(NMPCSettings(plate_motion="constant_rate")), MPC()):
        x, theta, path = np.array([2e-3, 0, -1e-3, 0, 0, 0.0]), np.zeros(2), []
        for _ in range(200):
            out = ctrl.compute(Estimate(x[:4]), np.zeros((21, 2)), theta)
            x = model.A @ np.concatenate([x[:4], theta]) + model.B @ out.plate_rates
            theta = out.plate_angles
            path.append(x[:4].copy())
        results.append(np.array(path))
    np.testing.assert_allclose(results[0], results[1], atol=0.05 * 2e-3)


def test_settings_are_checked() -> None:
    with pytest.raises(InputError, match="plate_motion"):
        NMPCSettings(plate_motion="cubic")
    with pytest.raises(InputError, match="substeps"):
        NMPCSettings(substeps=0)
    with pytest.raises(InputError, match="delay_compensation"):
        NMPCSettings(MPCSettings(delay_compensation=True))
    with pytest.raises(InputError, match="signs"):
        NMPCSettings(MPCSettings(signs="thesis"))
    with pytest.raises(InputError, match="step_weight"):
        NMPCSettings(step_weight=-1.0)
    with pytest.raises(InputError, match="step_bound"):
        NMPCSettings(step_bound=0.0)
    with pytest.raises(InputError, match="MPCSettings"):
        NMPCSettings(mpc={"horizon": 20})


def test_factory_builds_it() -> None:
    nmpc = make_controller("nmpc", solver="proxsuite")
    assert isinstance(nmpc, NMPC)
    assert nmpc.settings.mpc.solver == "proxsuite"
    with pytest.raises(InputError, match="delay compensation"):
        make_controller("nmpc", delay_compensation=True)


def test_non_finite_estimate_falls_back(nmpc: NMPC) -> None:
    nmpc.reset()
    ok = nmpc.compute(Estimate(np.array([0.01, 0, 0, 0.0])), np.zeros((21, 2)), np.zeros(2))
    bad = nmpc.compute(Estimate(np.array([np.nan, 0, 0, 0.0])), np.zeros((21, 2)),
                       ok.plate_angles)
    assert bad.status.startswith("fallback")
    assert np.all(np.isfinite(bad.plate_angles))
    again = nmpc.compute(Estimate(np.array([0.01, 0, 0, 0.0])), np.zeros((21, 2)),
                         bad.plate_angles)
    assert again.status.startswith("ok")
