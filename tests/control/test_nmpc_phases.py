"""The NMPC's two phases against its one-call implementation and the linear MPC's targets.

Truth used here: :class:`nmpc_reference.ReferenceNMPC` (the first implementation: the
feedback from the free response, the targets and a Cholesky solve, the QP passed whole to
the generic backend, then the preparation, in one call), run in the same closed loop, its
first tick linearised at the model at rest as the NMPC's reset prepares it
(:class:`_RestStart`); and the linear MPC's own feed-forward targets.
"""

from __future__ import annotations

import numpy as np
import pytest
from nmpc_reference import ReferenceNMPC

from stewart.control.controllers.nmpc import NMPC, NMPCSettings
from stewart.control.interfaces import Estimate
from stewart.control.loop import ControlLoop
from stewart.control.models.exact_ball import NX_EXACT
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.qp import HAVE_DAQP
from stewart.control.references import Setpoint
from stewart.validation.nmpc_comparison import STIFF
from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings


class _RestStart(ReferenceNMPC):
    """The reference with its first linearisation at the model at rest, made in reset."""

    def reset(self) -> None:
        super().reset()
        zero = np.zeros((self.N, 2))
        self._old_prepare(self.predict(np.zeros(NX_EXACT), zero)[:-1], zero)


#: Stiff weights and tight rate bounds from the film's corner: the QP in most ticks.
TIGHT = STIFF.replace(input_bound=(1.0, 1.0))


def _loop(controller, stewart, params, ticks: int = 120) -> dict:
    plant = ReducedModelPlant(stewart, SensorSettings(noise=1e-3, seed=1))
    loop = ControlLoop(params, plant, KalmanFilter(), controller, Setpoint((0.0, 0.0)))
    return loop.run(ticks * 0.005, ball=(0.08, -0.10)).arrays()


@pytest.mark.parametrize(("solver", "step_bound"), [("daqp", np.inf), ("proxsuite", np.inf),
                                                   ("daqp", 0.5)])
def test_closed_loop_commands_equal_the_one_call_implementation(solver, step_bound, stewart,
                                                                params):
    """The loop calls prepare() after the command (the plant cannot split: before apply);
    the reference runs both phases inside compute, in the old order, on the generic QP
    backend: the same commands to the solvers' tolerance, QP ticks included (and with the
    trust region's asymmetric box)."""
    if solver == "daqp" and not HAVE_DAQP:
        pytest.skip("DAQP is not installed")
    settings = NMPCSettings(TIGHT.replace(solver=solver), step_bound=step_bound)
    two_phase = NMPC(settings)
    new = _loop(two_phase, stewart, params)
    old = _loop(_RestStart(settings), stewart, params)
    qp = new["iterations"] > 0
    assert qp.sum() > 30 and np.array_equal(qp, old["iterations"] > 0)
    assert np.all(new["controller_ok"] > 0.5) and np.all(old["controller_ok"] > 0.5)
    tol = 1e-7 if solver == "daqp" else 100 * TIGHT.eps_abs
    np.testing.assert_allclose(new["plate_rates"], old["plate_rates"], rtol=0, atol=tol)
    np.testing.assert_allclose(new["servo_angles"], old["servo_angles"], rtol=0,
                               atol=tol * 0.005)
    # the preparation ran apart from the tick: its own columns, none in the reference's
    assert np.all(new["prepare_cpu_time"][1:] > 0) and np.all(old["prepare_time"] == 0)
    assert two_phase.last_result.backend in (solver, "unconstrained")


def test_prepare_called_or_not_gives_the_same_commands():
    """Without the hook compute() runs the pending preparation first: the same numbers;
    a second prepare() does nothing."""
    hooked, lazy = NMPC(NMPCSettings(TIGHT)), NMPC(NMPCSettings(TIGHT))
    rng = np.random.default_rng(4)
    ref = np.tile([0.02, -0.01], (21, 1))
    theta_a = theta_b = np.zeros(2)
    for k in range(40):
        x = np.array([0.08, 0.0, -0.1, 0.0]) * (1 - k / 40) + rng.normal(0, 1e-3, 4)
        a = hooked.compute(Estimate(x), ref, theta_a)
        hooked.prepare()
        hooked.prepare()
        b = lazy.compute(Estimate(x), ref, theta_b)
        theta_a, theta_b = a.plate_angles, b.plate_angles
        assert a.status == b.status
        np.testing.assert_array_equal(a.plate_rates, b.plate_rates)
        np.testing.assert_array_equal(a.plan, b.plan)
        assert a.plan.shape == (21, 6) and not a.plan.flags.writeable
    assert hooked.last_result.objective == pytest.approx(lazy.last_result.objective)


def test_unconstrained_result_is_the_one_call_implementations():
    """The unconstrained tick's result, built when read: the reference's minimiser with
    the slacks at zero and its objective, tick by tick."""
    nmpc, reference = NMPC(), _RestStart()
    theta = np.zeros(2)
    for x in ([1e-3, 0, 0, 0.0], [2e-3, -1e-2, 1e-3, 0.0], [1e-3, 0, -2e-3, 3e-3]):
        out = nmpc.compute(Estimate(np.array(x)), np.zeros((21, 2)), theta)
        ref = reference.compute(Estimate(np.array(x)), np.zeros((21, 2)), theta)
        theta = out.plate_angles
        got, want = nmpc.last_result, reference.reference_result
        assert out.status == "ok" and got.backend == want.backend == "unconstrained"
        np.testing.assert_allclose(got.x, want.x, rtol=0, atol=1e-12)
        assert got.objective == pytest.approx(want.objective, rel=1e-9, abs=1e-15)
        np.testing.assert_allclose(out.plan, ref.plan, rtol=0, atol=1e-15)


@pytest.mark.parametrize("k", [0, 1, 2, 3])
def test_target_maps_equal_the_linear_mpcs_targets(k):
    """The feed-forward targets as linear maps of the reference: the linear MPC's own
    targets for a random preview with ``k`` rows of the ticks before."""
    nmpc = NMPC()
    rng = np.random.default_rng(k)
    full = rng.uniform(-0.08, 0.08, size=(k + 21, 2))
    tx, tu = nmpc._target_maps(k)
    column = np.zeros(2 * (3 + 21))
    column[2 * (3 - k):] = full.ravel()
    xr, ur = nmpc.linear.targets(full[k:], np.zeros(2), full[:k] if k else None)
    want = np.zeros((20, 7))
    want[:, :6] = xr[1:]
    np.testing.assert_allclose(tx @ column, want.ravel(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(tu @ column, ur[:-1].ravel(), rtol=0, atol=1e-9)


def test_prepared_daqp_equals_daqps_one_call_update():
    """A load (Hessian, rows, box) then a solve (linear term, bounds) gives the backend's
    solution of the whole problem, hot starts included, over a sequence of problems."""
    if not HAVE_DAQP:
        pytest.skip("DAQP is not installed")
    from stewart.control.controllers.nmpc_qp import PreparedDAQP
    from stewart.control.qp import QPProblem
    from stewart.control.qp.daqp_backend import DAQPSolver

    rng = np.random.default_rng(7)
    n, m = 6, 9
    split, whole = PreparedDAQP(n, m), DAQPSolver()
    for _ in range(12):
        a = rng.normal(size=(n, n))
        h = a @ a.T + n * np.eye(n)
        c = rng.normal(size=(m, n))
        g = rng.normal(size=n)
        lo, hi = -rng.uniform(0.1, 1, m), rng.uniform(0.1, 1, m)
        lb, ub = -np.full(n, 0.5), np.full(n, 0.5)
        split.load(h, c, lb, ub)
        split.g[:] = g
        split.upper_rows[:], split.lower_rows[:] = hi, lo
        got = split.solve()
        want = whole.solve(QPProblem(h, g, C=c, l=lo, u=hi, lb=lb, ub=ub))
        assert got.status == want.status == "solved"
        np.testing.assert_allclose(got.x, want.x, rtol=0, atol=1e-10)
        assert got.objective == pytest.approx(want.objective, rel=1e-9)
    split.lower_rows[0], split.upper_rows[0] = 100.0, 101.0   # beyond the box's reach
    assert split.solve().status != "solved" and not split.loaded     # (set up afresh)
    split.load(h, c, lb, ub)
    split.upper_rows[:], split.lower_rows[:] = hi, lo
    assert split.solve().status == "solved"


def test_non_finite_linearisation_falls_back():
    nmpc = NMPC()
    nmpc.compute(Estimate(np.array([0.01, 0, 0, 0.0])), np.zeros((21, 2)), np.zeros(2))
    nmpc.prepare()
    nmpc._prep.why = "non-finite linearisation"
    out = nmpc.compute(Estimate(np.array([0.01, 0, 0, 0.0])), np.zeros((21, 2)),
                       np.zeros(2))
    assert out.status.startswith("fallback: non-finite linearisation")
    assert np.all(np.isfinite(out.plate_angles))


def test_reset_prepares_the_first_tick(monkeypatch):
    """After reset() the first compute() is a feedback: no linearisation inside it, and
    its command is the one from the model at rest's linearisation (the reference's)."""
    nmpc, reference = NMPC(NMPCSettings(TIGHT)), _RestStart(NMPCSettings(TIGHT))
    nmpc.compute(Estimate(np.array([0.03, 0.0, -0.02, 0.0])), np.zeros((21, 2)), np.zeros(2))
    nmpc.reset()
    calls = []
    monkeypatch.setattr(nmpc, "prepare_at", lambda *a: calls.append(a))
    x = Estimate(np.array([0.08, 0.0, -0.10, 0.0]))
    out = nmpc.compute(x, np.zeros((21, 2)), np.zeros(2))
    want = reference.compute(x, np.zeros((21, 2)), np.zeros(2))
    assert calls == [] and out.status == want.status
    np.testing.assert_allclose(out.plate_rates, want.plate_rates, rtol=0, atol=1e-7)


def test_the_loop_resets_the_controller_before_the_plant(stewart, params):
    """The controller's reset (the NMPC's first preparation) runs before the plant's reset,
    which on the hardware returns the first measurement."""
    order = []

    class Plant(ReducedModelPlant):
        def reset(self, *args, **kwargs):
            order.append("plant")
            return super().reset(*args, **kwargs)

    class Controller(NMPC):
        def reset(self):
            order.append("controller")
            super().reset()

    controller = Controller(NMPCSettings(TIGHT))
    order.clear()
    loop = ControlLoop(params, Plant(stewart, SensorSettings(noise=1e-3, seed=1)),
                       KalmanFilter(), controller, Setpoint((0.0, 0.0)))
    log = loop.run(3 * 0.005, ball=(0.02, 0.0)).arrays()
    assert order == ["controller", "plant"] and np.all(log["controller_ok"] > 0.5)


def test_guessed_starts_give_the_cold_solutions_on_a_jump(stewart, params):
    """The benchmark's set-point jump in a closed loop: every QP solved from a guessed
    working set is the cold solve's (a fresh DAQP model loaded with the same data, no
    working set) to DAQP's tolerance."""
    if not HAVE_DAQP:
        pytest.skip("DAQP is not installed")
    from stewart.control.controllers.nmpc_qp import PreparedDAQP
    from stewart.validation.bench_control import _Hopping

    nmpc = NMPC()
    qp = nmpc._daqp
    loaded, qps = {}, []
    load, solve = qp.load, qp.solve

    def record_load(H, C, lb, ub):
        loaded["data"] = (H.copy(), C.copy(), lb.copy(), ub.copy())
        return load(H, C, lb, ub)

    def record_solve(start=None):
        guessed = start is not None
        result = solve(start)
        qps.append((*loaded["data"], qp.g.copy(), qp.upper_rows.copy(),
                    qp.lower_rows.copy(), guessed, result))
        return result

    qp.load, qp.solve = record_load, record_solve
    plant = ReducedModelPlant(stewart, SensorSettings(noise=1e-3, seed=2))
    log = ControlLoop(params, plant, KalmanFilter(), nmpc, _Hopping()).run(
        2.3, ball=(0.05, -0.05)).arrays()
    assert np.all(log["controller_ok"] > 0.5)
    assert sum(q[7] for q in qps) > 15            # (the jump's QP ticks, guessed)
    for H, C, lb, ub, g, upper, lower, _, result in qps:
        cold = PreparedDAQP(qp.n, qp.n_rows)
        cold.load(H, C, lb, ub)
        cold.g[:], cold.upper_rows[:], cold.lower_rows[:] = g, upper, lower
        want = cold.solve()
        assert result.ok and want.ok
        np.testing.assert_allclose(result.x, want.x, rtol=0, atol=1e-7)
        assert result.objective == pytest.approx(want.objective, rel=1e-9, abs=1e-12)
