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
    SLACKS,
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


def _copy(problem: QPProblem) -> QPProblem:
    """The problem with its own arrays (the tick's buffers are DAQP's afterwards)."""
    return QPProblem.unchecked(problem.H, problem.g.copy(), problem.C.copy(),
                               problem.l.copy(), problem.u.copy(), problem.lb, problem.ub)


class _Recording(ObstacleMPC):
    """Keeps each QP the tick solved, the start it was solved from and its solution
    (the C kernel's QPs and the numpy path's alike: both end in _solve_started)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.recorded = []
        self.starts = []
        self.layouts, self.ticks, self.plan_flags, self.lams = [], [], [], []
        self.tick = 0
        self._plan_rates = None

    def compute(self, *args, **kwargs):
        self.tick += 1
        return super().compute(*args, **kwargs)

    def _solve_started(self, problem, start, warm, bounds=None):
        self.starts.append(start.copy())
        kept = _copy(problem)
        layout = self._layout
        self.layouts.append(None if layout is None else (
            np.flatnonzero(layout[0]) if layout[0].dtype == bool else layout[0].copy(),
            *layout[1:]))
        self.ticks.append(self.tick)
        rates = self._plan_rates
        umax = self._umax_all
        flags = np.zeros(self._n_u, np.int32)
        if rates is not None:
            flags[rates >= umax], flags[rates <= -umax] = ACTIVE_UPPER, ACTIVE_LOWER
        self.plan_flags.append(flags)
        result = super()._solve_started(problem, start, warm, bounds)
        lam = self.solver.multipliers()
        self.lams.append(None if lam is None else lam.copy())
        self.recorded.append((kept, result, warm))
        return result

    def _solve_qp(self, problem, rates):
        self._plan_rates = rates
        return super()._solve_qp(problem, rates)

    def _c_keepout_qp(self, x0, d, g, lo, hi, rates):
        self._plan_rates = rates
        return super()._c_keepout_qp(x0, d, g, lo, hi, rates)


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
@pytest.mark.parametrize("slack", SLACKS)
def test_warm_started_solutions_are_the_cold_solves(planner, least, slack):
    """Every QP of a closed loop (Fig. 10's move), solved from the guessed working set
    (the last tick's shifted by one tick, or the slacks at zero and the rate bounds the
    unconstrained plan leaves) on the kept, padded model: the cold solve's solution (to
    DAQP's tolerance) and objective."""
    mpc = _closed_loop(ObstacleSettings(planner=planner, slack=slack), 300)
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


def test_the_shift_by_one_tick_cuts_the_iterations():
    """The last tick's working set shifted by one tick (a receding horizon's active set
    moves a node per tick) against the same set unshifted (each row, slack and rate bound
    where it was, the rates' bounds from the unconstrained plan): on the closed loop's QPs
    that follow a QP tick, the same solutions in fewer DAQP iterations."""
    mpc = _closed_loop(ObstacleSettings(), 300)
    shifted = unshifted = followed = 0
    for k in range(1, len(mpc.recorded)):
        (problem, result, warm), start = mpc.recorded[k], mpc.starts[k]
        if (not warm or mpc.layouts[k - 1] is None or mpc.lams[k - 1] is None
                or mpc.ticks[k] != mpc.ticks[k - 1] + 1):
            continue
        followed += 1
        n_qp = mpc.n_qp
        (keep, n_k, n_p), (keep_l, n_k_l, n_p_l) = mpc.layouts[k], mpc.layouts[k - 1]
        flags = _flags(mpc.lams[k - 1])
        old = np.zeros_like(start)
        old[:mpc._n_u] = mpc.plan_flags[k]
        old[mpc._n_u:n_qp] = flags[mpc._n_u:n_qp]
        rows = np.zeros(len(mpc._C), np.int32)
        rows[keep_l] = flags[n_qp:n_qp + n_k_l]
        old[n_qp:n_qp + n_k] = rows[keep]
        old[n_qp + n_p:] = flags[n_qp + n_p_l:]
        other = DAQPSolver(primal_tol=OBSTACLE_PRIMAL_TOL).solve_from(_copy(problem), old)
        assert other.status == "solved"
        np.testing.assert_allclose(other.x, result.x, atol=1e-7)
        shifted += result.iterations
        unshifted += other.iterations
    assert followed > 50
    assert shifted < unshifted             # (714 against 818 when written)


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
@pytest.mark.parametrize("planner, least, delay, d, kernel, slack", [
    ("direct", 20, False, None, True, "per_node"), ("detour", 1, False, None, True, "per_node"),
    ("direct", 20, True, None, True, "per_node"),           # the delay handling
    ("direct", 20, False, (0.01, -0.01), True, "per_node"),  # planning with the offset
    ("direct", 20, False, None, False, "per_node"),  # the C tick, the numpy rows and start
    ("direct", 20, False, None, True, "shared"), ("direct", 20, False, None, False, "shared"),
])
def test_the_c_qp_tick_is_the_general_path(planner, least, delay, d, kernel, slack):
    """The QP tick in C around the backend (mpc_qp_data, obstacle_qp, mpc_qp_finish;
    obstacle_keeps on the other ticks) against the general path (_solve, _check,
    _conclude) on the same closed loop: the same commands, plans, statuses, slacks and
    DAQP iterations (the same start), tick by tick."""
    runs = []
    offset = {} if d is None else {"d": d}
    for c_tick in (True, False):
        mpc = ObstacleMPC(MPCSettings(solver="daqp", delay_compensation=delay),
                          ObstacleSettings(planner=planner, slack=slack),
                          use_disturbance=d is not None)
        assert mpc._c_obstacle and mpc._c_keepout
        mpc._c_obstacle = c_tick
        mpc._c_keepout = c_tick and kernel
        xs, outs = simulate(mpc, [-0.07, 0, 0.015, 0, 0, 0], constant((0.07, -0.01)), 300,
                            delay=delay, **offset)
        xs2, outs2 = simulate(mpc, [0.07, 0, 0.01, 0, 0, 0], _step, 300, delay=delay,
                              **offset)
        runs.append((np.vstack([xs, xs2]), outs + outs2))
    (xa, a), (xb, b) = runs
    assert sum(o.iterations > 0 for o in a) >= least      # (the detour rarely needs them)
    np.testing.assert_allclose(xa, xb, atol=1e-12)
    # (the two paths' QPs agree to rounding, 1e-16 in the rows: DAQP's solutions to its
    # tolerance on a Hessian of condition number 5e6, 1e-9 rad/s, a 1e-12 rad angle a tick)
    for oa, ob in zip(a, b, strict=True):
        assert oa.status == ob.status and oa.iterations == ob.iterations
        np.testing.assert_allclose(oa.plate_rates, ob.plate_rates, rtol=0, atol=1e-9)
        np.testing.assert_allclose(oa.plate_angles, ob.plate_angles, rtol=0, atol=1e-11)
        np.testing.assert_allclose(oa.plan, ob.plan, rtol=0, atol=1e-9)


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


def _random_tick(mpc: ObstacleMPC, rng: np.random.Generator):
    """A random estimate, its base QP (the C tick's bounds) and the unconstrained rates."""
    x0 = np.array([-0.06, 0.1, 0.01, 0.0, 0.0, 0.0]) + rng.normal(size=6) * [
        0.03, 0.1, 0.03, 0.1, 0.05, 0.05]
    d = rng.normal(size=2) * 0.01
    ref = np.tile(rng.uniform(-0.08, 0.08, 2), (mpc.N + 1, 1))
    base = mpc.tick_problem(x0, d, ref, None)
    rates = rng.normal(size=mpc._n_u) * 0.7 * mpc._umax_all     # (some beyond the bounds)
    return x0, d, base, rates


def _flags(lam: np.ndarray) -> np.ndarray:
    ws = np.zeros(len(lam), np.int32)
    ws[lam > 0], ws[lam < 0] = ACTIVE_UPPER, ACTIVE_LOWER
    return ws


def _numpy_start(mpc: ObstacleMPC, problem: QPProblem, rates: np.ndarray) -> np.ndarray:
    """The start that the numpy path (_solve_qp) solves this QP from."""
    starts = []
    solve_from = mpc.solver.solve_from
    mpc.solver.solve_from = lambda p, start: (starts.append(start.copy()),
                                              solve_from(p, start))[1]
    try:
        mpc._solve_qp(problem, rates)
    finally:
        mpc.solver.solve_from = solve_from
    return starts[0]


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("form", ["multipliers", "flags", "none"])
@pytest.mark.parametrize("slack", SLACKS)
def test_the_c_kernel_is_the_numpy_rows_and_start(seed, form, slack):
    """obstacle_qp (_c_keepout_qp) against the numpy path on random estimates, plans and
    last working sets: the keep-out rows around the shifted plan (obstacle_rows), the
    screened and padded state rows (_with_rows), their bounds (clipped as DAQP's) and the
    start (_obstacle_start: the last set shifted by one tick, or the plan's where it
    turned), to 1e-12. The last set as the multipliers (the C tick's), as flags with a
    mask (the numpy path's) or none; one slack shared or one per node."""
    rng = np.random.default_rng(seed)
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings(
        centre=tuple(rng.uniform(-0.03, 0.03, 2)), slack=slack))
    assert mpc._c_keepout
    # the last tick's QP (its layout) and a random set of multipliers on it
    x_last, d_last, base_last, _ = _random_tick(mpc, rng)
    mpc._with_rows(base_last, mpc.obstacle_rows(x_last, d_last, mpc._guess()), pad=True)
    keep_last, n_k_last, n_p_last = mpc._layout
    lam = rng.choice([-1.0, 0.0, 0.0, 2.0], mpc.n_qp + n_p_last + mpc.N) * rng.uniform(
        0.5, 2.0)
    if seed % 2:
        mpc._plan_u = rng.normal(size=(mpc.N, 2)) * 0.5
    x0, d, base, rates = _random_tick(mpc, rng)
    lasts = {"multipliers": (lam, np.flatnonzero(keep_last).astype(np.int32), n_k_last,
                             n_p_last),
             "flags": (_flags(lam), keep_last, n_k_last, n_p_last), "none": None}
    mpc._this_qp, mpc._last_qp = None, lasts[form]
    g = np.empty(mpc.n_qp)
    g[:mpc.n_z] = base.g
    g[mpc.n_z:] = mpc._g_obstacle
    want = mpc._with_rows(base, mpc.obstacle_rows(x0, d, mpc._guess()), pad=True)
    layout = mpc._layout                 # (the numpy path's: a mask)
    got, start, warm, (upper, lower) = mpc._c_keepout_qp(x0, d, g, base.l, base.u, rates)
    assert got.C.shape == want.C.shape and warm == (form != "none")
    np.testing.assert_allclose(got.C, want.C, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(mpc._layout[0], np.flatnonzero(layout[0]))
    assert mpc._layout[1:] == layout[1:]
    big = 1e30
    np.testing.assert_allclose(got.l, np.clip(want.l, -big, big), rtol=1e-12, atol=1e-12)
    np.testing.assert_array_equal(got.u, np.clip(want.u, -big, big))
    np.testing.assert_array_equal(upper[:mpc.n_qp], np.clip(mpc._ub_ext, -big, big))
    np.testing.assert_array_equal(lower[:mpc.n_qp], np.clip(mpc._lb_ext, -big, big))
    np.testing.assert_array_equal(got.g, want.g)
    mpc._layout = layout
    mpc._last_qp = lasts[form]
    np.testing.assert_array_equal(start, _numpy_start(mpc, want, rates))


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
def test_the_c_kernel_at_the_centre_pushes_away_from_the_ball():
    """A predicted position on the centre: the row's normal from the centre to the ball
    and its bound the radius at the guess, as in obstacle_rows."""
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    x0 = np.array([-0.06, 0.0, 0.02, 0.0, 0.0, 0.0])
    d = np.zeros(2)
    # a plan that puts the first node's position on the centre: solve Su u = -free there
    free = mpc._sx_pos @ x0
    u = np.linalg.lstsq(mpc._su_pos[:2], -free[:2], rcond=None)[0]
    mpc._plan_u = np.vstack([np.zeros(2), u.reshape(mpc.N, 2)[:-1]])   # (shifted by one)
    base = mpc.tick_problem(x0, d, np.zeros((mpc.N + 1, 2)), None)
    rows = mpc.obstacle_rows(x0, d, mpc._guess())
    g = np.concatenate([base.g, mpc._g_obstacle])
    got = mpc._c_keepout_qp(x0, d, g, base.l, base.u, np.zeros(mpc._n_u))[0]
    np.testing.assert_allclose(got.C[-mpc.N:], rows[0], rtol=0, atol=1e-12)
    np.testing.assert_allclose(got.l[-mpc.N:], rows[1], rtol=0, atol=1e-12)
    # (the node at the centre: n . (pbar - c) = 0, so the row's bound at the guess is r)
    guess = mpc._guess().ravel()
    assert abs(rows[1][0] - rows[0][0, :mpc._n_u] @ guess - mpc.obstacle.radius) < 1e-9


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
def test_the_c_kernel_refuses_bad_arguments():
    """obstacle_qp: the argument count, a wrong size or type, a row index out of range
    (errors); a non-finite estimate (-1: the numpy path acts)."""
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    x0, d, base, rates = _random_tick(mpc, np.random.default_rng(3))
    m_s, n, n_qp = len(mpc._C), mpc.N, mpc.n_qp
    total = n_qp + m_s + n

    def args(**change):
        a = dict(Pt=mpc._pos_maps_t, Su=mpc._su_pos_c, consts=mpc._circle, x0=x0, d=d,
                 plan=np.zeros(0), Cs=mpc._C_state_c, reach=mpc._row_reach, lo_s=base.l,
                 hi_s=base.u, box_lo=mpc._lb_ext, box_hi=mpc._ub_ext, pad=PAD_ROWS,
                 n_s=mpc.n_s, lam=np.zeros(0), keep_last=np.zeros(0, np.int32),
                 row_src=mpc._row_src, n_p_last=0, rates=rates, umax=mpc._umax_all,
                 c=np.empty((m_s + n) * n_qp), lower=np.empty(total),
                 upper=np.empty(total), keep=np.empty(m_s, np.int32),
                 start=np.empty(total, np.int32))
        a.update(change)
        return list(a.values())

    assert FAST.obstacle_qp(*args()) >= 0
    with pytest.raises(TypeError, match="25 arguments"):
        FAST.obstacle_qp(*args()[:-1])
    with pytest.raises(ValueError, match="plan"):
        FAST.obstacle_qp(*args(plan=np.zeros(3)))
    with pytest.raises(ValueError, match="n_s"):
        FAST.obstacle_qp(*args(n_s=2))
    with pytest.raises(ValueError, match="Su"):
        FAST.obstacle_qp(*args(Su=np.zeros(4)))
    with pytest.raises(ValueError, match="lam"):
        FAST.obstacle_qp(*args(lam=np.zeros(5), n_p_last=8))
    with pytest.raises(ValueError, match="keep_last"):
        FAST.obstacle_qp(*args(lam=np.zeros(n_qp + 8 + n), n_p_last=8,
                               keep_last=np.array([0, m_s], np.int32)))
    with pytest.raises(ValueError, match="row_src"):
        FAST.obstacle_qp(*args(row_src=np.full(m_s, m_s, np.int32)))
    with pytest.raises(ValueError, match="at least"):
        FAST.obstacle_qp(*args(c=np.empty(10)))
    with pytest.raises(TypeError, match="int32"):
        FAST.obstacle_qp(*args(start=np.empty(total)))
    with pytest.raises(TypeError, match="float64"):
        FAST.obstacle_qp(*args(x0=x0.astype(np.float32)))
    bad = x0.copy()
    bad[1] = np.nan
    assert FAST.obstacle_qp(*args(x0=bad)) == -1
    assert mpc._c_keepout_qp(bad, d, np.zeros(n_qp), base.l, base.u, rates) is None


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
def test_solve_from_bounds_is_solve_from():
    """DAQPSolver.solve_from_bounds (the kernel's bounds, no data scan) on the kept model:
    the solution, iterations and multipliers of solve_from on the same QP and start; on
    a model not yet set up it is solve_from."""
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    rng = np.random.default_rng(4)
    a, b = DAQPSolver(primal_tol=OBSTACLE_PRIMAL_TOL), DAQPSolver(primal_tol=OBSTACLE_PRIMAL_TOL)
    for _ in range(6):
        x0, d, base, rates = _random_tick(mpc, rng)
        g = np.concatenate([base.g, mpc._g_obstacle])
        problem, start, _, bounds = mpc._c_keepout_qp(x0, d, g, base.l, base.u, rates)
        want = a.solve_from(_copy(problem), start.copy())
        got = b.solve_from_bounds(problem, start, *bounds)
        assert got.status == want.status == "solved"
        assert got.iterations == want.iterations
        np.testing.assert_allclose(got.x, want.x, rtol=0, atol=1e-12)
        np.testing.assert_array_equal(b.multipliers() != 0, a.multipliers() != 0)


@pytest.mark.skipif(FAST is None, reason="needs the control fast path (C)")
def test_the_c_keep_out_test_is_the_numpy_one():
    """obstacle_keeps (_fast_plan_keeps on the C tick) against _keeps_out of
    obstacle_rows on random estimates, plans and rates, both outcomes; its refusals."""
    rng = np.random.default_rng(9)
    mpc = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    outcomes = set()
    for k in range(200):
        x0, d, _, u = _random_tick(mpc, rng)
        u *= 0.05
        mpc._plan_u = None if k % 3 == 0 else rng.normal(size=(mpc.N, 2)) * 0.1
        plan = np.zeros(0) if mpc._plan_u is None else mpc._plan_u.ravel()
        want = mpc._keeps_out(mpc.obstacle_rows(x0, d, mpc._guess()), u)
        got = FAST.obstacle_keeps(mpc._pos_maps_t, mpc._su_pos_c, mpc._circle, x0, d, plan,
                                  u)
        assert got == int(want)
        outcomes.add(want)
    assert outcomes == {True, False}
    args = [mpc._pos_maps_t, mpc._su_pos_c, mpc._circle, x0, d, np.zeros(0), u]
    with pytest.raises(TypeError, match="7 arguments"):
        FAST.obstacle_keeps(*args[:-1])
    with pytest.raises(ValueError, match="plan"):
        FAST.obstacle_keeps(*args[:5], np.zeros(3), u)
    with pytest.raises(ValueError, match="Pt"):
        FAST.obstacle_keeps(np.zeros(5), *args[1:])
    bad = u.copy()
    bad[0] = np.inf
    assert FAST.obstacle_keeps(*args[:6], bad) == -1


def test_the_shared_slack_is_the_largest_violation_and_exact_when_the_plan_keeps_out():
    """One slack for the N keep-out rows (slack = "shared") against one per row, on the
    same ticks (estimates, references and linearisations): where the per-row QP keeps out
    (every slack zero) the shared QP has the same rates and a zero slack (both are exact
    penalties of the same hard QP); where it cannot, the shared slack is the rates' largest
    violation of the rows (the slack's own optimality: the least s >= 0 with every row
    held) and the per-row slacks each row's own violation."""
    rng = np.random.default_rng(7)
    shared = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings(slack="shared"))
    per_node = ObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings(slack="per_node"))
    assert shared.n_qp == shared.n_z + 1 and per_node.n_qp == per_node.n_z + per_node.N
    kept = violated = 0
    for _ in range(40):
        x0, d, _, _ = _random_tick(shared, rng)
        ref = np.tile(rng.uniform(-0.08, 0.08, 2), (shared.N + 1, 1))
        guess = rng.normal(size=(shared.N, 2)) * 0.3
        solved = []
        for mpc in (shared, per_node):
            rows, lower = mpc.obstacle_rows(x0, d, guess)
            result = _cold(mpc._with_rows(mpc.tick_problem(x0, d, ref, None), (rows, lower)))
            assert result.status == "solved"
            u, s = result.x[:mpc.n_z], result.x[mpc.n_z:]
            short = lower - rows[:, :mpc.n_z] @ u        # each row's violation by the rates
            solved.append((u, s, short))
        (u_a, s_a, short_a), (u_b, s_b, short_b) = solved
        assert s_a.shape == (1,)
        assert abs(s_a[0] - max(0.0, short_a.max())) < 1e-8
        np.testing.assert_allclose(s_b, np.maximum(short_b, 0.0), atol=1e-8)
        if s_b.max() < 1e-9:
            kept += 1
            assert s_a[0] < 1e-9
            np.testing.assert_allclose(u_a, u_b, atol=1e-7)
        else:
            violated += 1
    assert kept >= 5 and violated >= 5        # (both cases met)
