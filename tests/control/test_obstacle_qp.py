"""The obstacle MPC's QP solves: DAQP from a guessed working set, the padded rows.

Truth: a cold DAQP solve (a fresh model, no working set) of the same QP at the same
tolerance, and the unpadded QP.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.control.controllers.mpc_settings import MPCSettings
from stewart.control.controllers.obstacle import (
    OBSTACLE_PRIMAL_TOL,
    PAD_ROWS,
    ObstacleMPC,
    ObstacleSettings,
)
from stewart.control.fastpath import FAST
from stewart.control.qp import HAVE_DAQP, DAQPSolver, QPProblem
from stewart.control.qp.daqp_backend import ACTIVE_LOWER, ACTIVE_UPPER
from stewart.control.qp.problem import failed_result
from stewart.exceptions import InputError
from tests.control.test_mpc import constant, simulate

pytestmark = pytest.mark.skipif(not HAVE_DAQP, reason="needs daqp")


class _Recording(ObstacleMPC):
    """Keeps each QP the tick solved, the start it was solved from and its solution."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.recorded = []
        self.starts = []
        solve_from = self.solver.solve_from

        def spy(problem, start):
            self.starts.append(start.copy())
            return solve_from(problem, start)

        self.solver.solve_from = spy

    def _solve_qp(self, problem, rates):
        result = super()._solve_qp(problem, rates)
        self.recorded.append((problem, result, self._last_qp is not None))
        return result


def _cold(problem: QPProblem):
    return DAQPSolver(primal_tol=OBSTACLE_PRIMAL_TOL).solve(problem)


def _step(k: int, n: int = 21) -> np.ndarray:
    """The preview of a set point that jumps across the circle at tick 20."""
    rows = np.empty((n, 2))
    rows[:] = (0.07, 0.01)
    rows[max(0, 20 - k):] = (-0.07, -0.01)
    return rows


def _closed_loop(obstacle: ObstacleSettings, ticks: int) -> _Recording:
    """Fig. 10's move, then the jump of the benchmark's hopping set points."""
    mpc = _Recording(MPCSettings(solver="daqp"), obstacle)
    simulate(mpc, [-0.07, 0, 0.015, 0, 0, 0], constant((0.07, -0.01)), ticks)
    simulate(mpc, [0.07, 0, 0.01, 0, 0, 0], _step, ticks)
    return mpc


@pytest.mark.parametrize("planner, least", [("direct", 100), ("detour", 1)])
def test_warm_started_solutions_are_the_cold_solves(planner, least):
    """Every QP of a closed loop (Fig. 10's move), solved from the guessed working set
    (the last tick's, the slacks at zero, the rate bounds the unconstrained plan leaves)
    on the kept, padded model: the cold solve's solution (to DAQP's tolerance) and
    objective."""
    mpc = _closed_loop(ObstacleSettings(planner=planner), 300)
    assert len(mpc.recorded) >= least           # (the detour rarely needs the rows)
    if planner == "direct":
        assert sum(warm for _, _, warm in mpc.recorded) > 50    # the last tick's set used
        assert sum(np.any(s[:mpc._n_u] != 0) for s in mpc.starts) > 5   # rates guessed
    for problem, result, _ in mpc.recorded:
        cold = _cold(problem)
        assert result.status == "solved" and cold.status == "solved"
        np.testing.assert_allclose(result.x, cold.x, atol=1e-7)
        assert abs(result.objective - cold.objective) <= 1e-9 * (1 + abs(cold.objective))


def test_the_guess_cuts_the_iterations():
    """The point of the start: fewer DAQP iterations than from an empty working set."""
    mpc = _closed_loop(ObstacleSettings(), 300)
    warm = sum(result.iterations for _, result, _ in mpc.recorded)
    cold = sum(_cold(problem).iterations for problem, _, _ in mpc.recorded)
    assert warm < 0.5 * cold


def test_padded_rows_change_no_solution():
    """The state rows padded with idle ones (infinite bounds) to a multiple of PAD_ROWS:
    the same QP, the same solution as the unpadded one."""
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    rng = np.random.default_rng(7)
    ref = np.tile([0.07, -0.01], (mpc.N + 1, 1))
    for _ in range(5):
        x0 = np.array([-0.06, 0.1, 0.01, 0.0, 0.0, 0.0]) + rng.normal(size=6) * [
            0.01, 0.05, 0.01, 0.05, 0.02, 0.02]
        d = np.zeros(2)
        base = mpc.tick_problem(x0, d, ref, None)
        rows = mpc.obstacle_rows(x0, d, rng.normal(size=(mpc.N, 2)) * 0.3)
        plain = mpc._with_rows(base, rows)
        padded = mpc._with_rows(base, rows, pad=True)
        n_k = plain.n_in - mpc.N
        assert padded.n_in - mpc.N == -(-n_k // PAD_ROWS) * PAD_ROWS
        a, b = _cold(plain), _cold(padded)
        assert a.status == b.status == "solved"
        np.testing.assert_allclose(b.x, a.x, atol=1e-9)


def test_a_failed_warm_solve_is_repeated_from_the_slacks():
    """If the solve from the last tick's working set fails, the QP is solved again from
    the slacks at zero (and the tick goes on with that solution)."""
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    x0, d = np.array([-0.06, 0.1, 0.01, 0.0, 0.0, 0.0]), np.zeros(2)
    base = mpc.tick_problem(x0, d, np.tile([0.07, -0.01], (mpc.N + 1, 1)), None)
    problem = mpc._with_rows(base, mpc.obstacle_rows(x0, d, mpc._guess()), pad=True)
    # the last tick's QP: these very rows, every constraint flagged active upper
    mpc._last_qp = (np.full(problem.n + problem.n_in, ACTIVE_UPPER, np.int32),
                    *mpc._layout)
    solve_from, calls = mpc.solver.solve_from, []

    def failing_once(problem, start):
        calls.append(start.copy())
        if len(calls) == 1:
            return failed_result(problem.n, "cycling", "daqp", 0.0)
        return solve_from(problem, start)

    mpc.solver.solve_from = failing_once
    result = mpc._solve_qp(problem, None)
    assert len(calls) == 2 and result.status == "solved"
    assert np.all(calls[0][mpc._n_u:mpc.n_qp] == ACTIVE_UPPER)        # the last set
    assert np.all(calls[1][mpc._n_u:mpc.n_qp] == ACTIVE_LOWER) and not calls[1][:mpc._n_u].any()
    assert not calls[1][mpc.n_qp:].any()
    np.testing.assert_allclose(result.x, _cold(problem).x, atol=1e-7)


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
@pytest.mark.parametrize("planner, least, delay, d", [
    ("direct", 20, False, None), ("detour", 1, False, None),
    ("direct", 20, True, None),                       # the delay handling
    ("direct", 20, False, (0.01, -0.01)),             # planning with the offset estimate
])
def test_the_c_qp_tick_is_the_general_path(planner, least, delay, d):
    """The QP tick in C around the backend (mpc_qp_data, mpc_qp_finish) against the
    general path (_solve, _check, _conclude) on the same closed loop: the same commands,
    plans, statuses and slacks, tick by tick."""
    runs = []
    offset = {} if d is None else {"d": d}
    for c_tick in (True, False):
        mpc = ObstacleMPC(MPCSettings(solver="daqp", delay_compensation=delay),
                          ObstacleSettings(planner=planner), use_disturbance=d is not None)
        assert mpc._c_obstacle
        mpc._c_obstacle = c_tick
        xs, outs = simulate(mpc, [-0.07, 0, 0.015, 0, 0, 0], constant((0.07, -0.01)), 300,
                            delay=delay, **offset)
        xs2, outs2 = simulate(mpc, [0.07, 0, 0.01, 0, 0, 0], _step, 300, delay=delay,
                              **offset)
        runs.append((np.vstack([xs, xs2]), outs + outs2))
    (xa, a), (xb, b) = runs
    assert sum(o.iterations > 0 for o in a) >= least      # (the detour rarely needs them)
    np.testing.assert_allclose(xa, xb, atol=1e-12)
    for oa, ob in zip(a, b, strict=True):
        assert oa.status == ob.status and oa.iterations == ob.iterations
        np.testing.assert_allclose(oa.plate_rates, ob.plate_rates, atol=1e-12)
        np.testing.assert_allclose(oa.plate_angles, ob.plate_angles, atol=1e-12)
        np.testing.assert_allclose(oa.plan, ob.plan, atol=1e-12)


def _random_qp(rng: np.random.Generator, n: int = 8, m: int = 10) -> QPProblem:
    a = rng.normal(size=(n, n))
    c = rng.normal(size=(m, n))
    return QPProblem(a @ a.T + n * np.eye(n), rng.normal(size=n) * 5, C=c,
                     l=-rng.uniform(0.1, 1.0, m), u=rng.uniform(0.1, 1.0, m),
                     lb=-np.ones(n) * 0.5, ub=np.ones(n) * 0.5)


def test_solve_from_any_start_is_the_cold_solution():
    """DAQPSolver.solve_from: from any working set (random flags on the box and rows),
    the cold solution; the working set it reports holds at the solution; the kept
    model (the same dimensions) and a new one alike."""
    rng = np.random.default_rng(11)
    solver = DAQPSolver(primal_tol=1e-9)
    for _ in range(20):
        p = _random_qp(rng)
        cold = DAQPSolver(primal_tol=1e-9).solve(p)
        start = rng.choice([0, ACTIVE_UPPER, ACTIVE_LOWER], p.n + p.n_in).astype(np.int32)
        start[p.n:] = 0            # (rows: none, a random set of rows may be dependent)
        got = solver.solve_from(p, start)
        assert got.status == "solved" == cold.status
        np.testing.assert_allclose(got.x, cold.x, atol=1e-8)
        ws = solver.working_set()
        lb, ub = p.box()
        low = np.concatenate([lb, p.l])
        up = np.concatenate([ub, p.u])
        value = np.concatenate([got.x, p.C @ got.x])
        np.testing.assert_allclose(value[ws == ACTIVE_UPPER], up[ws == ACTIVE_UPPER],
                                   atol=1e-8)
        np.testing.assert_allclose(value[ws == ACTIVE_LOWER], low[ws == ACTIVE_LOWER],
                                   atol=1e-8)


def test_solve_from_refuses_a_wrong_start_and_reports_no_working_set_after_a_failure():
    p = _random_qp(np.random.default_rng(2))
    solver = DAQPSolver()
    with pytest.raises(InputError, match="start"):
        solver.solve_from(p, np.zeros(p.n + p.n_in))                 # float64
    with pytest.raises(InputError, match="start"):
        solver.solve_from(p, np.zeros(p.n, np.int32))                # too short
    bad = QPProblem(np.eye(2), np.zeros(2), C=np.array([[1.0, 0.0], [1.0, 0.0]]),
                    l=np.array([1.0, -3.0]), u=np.array([2.0, -2.0]))   # x0 >= 1, x0 <= -2
    result = solver.solve_from(bad, np.zeros(4, np.int32))
    assert result.status != "solved" and solver.working_set() is None
    assert solver.solve(p).status == "solved" and solver.working_set() is None


def test_solve_from_keeps_a_model_per_size():
    """QPs of two sizes in turns: each size set up once, then updated, every solution the
    cold one."""
    rng = np.random.default_rng(5)
    small = [_random_qp(rng, m=6) for _ in range(3)]
    large = [_random_qp(rng, m=12) for _ in range(3)]
    solver = DAQPSolver(primal_tol=1e-9)
    setups = []
    setup = solver._setup
    solver._setup = lambda p, sense=None: (setups.append(p.n_in), setup(p, sense))[1]
    for a, b in zip(small, large, strict=True):
        for p in (a, b):
            got = solver.solve_from(p, np.zeros(p.n + p.n_in, np.int32))
            np.testing.assert_allclose(got.x, DAQPSolver(primal_tol=1e-9).solve(p).x,
                                       atol=1e-8)
    assert setups == [6, 12]
