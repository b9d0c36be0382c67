"""The QP interface against independent truth.

Truth: the KKT system of an equality-constrained QP solved with numpy, and a brute-force
enumeration of active sets for small inequality- and box-constrained QPs (a convex QP's
minimiser is the feasible KKT point with the lowest objective).
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from stewart.control import qp as cq
from stewart.control.qp import ProxSuiteDense, QPProblem, QPResult, make_solver
from stewart.control.qp.daqp_backend import ACTIVE_LOWER, ACTIVE_UPPER
from stewart.exceptions import InputError


def random_spd(rng: np.random.Generator, n: int) -> np.ndarray:
    m = rng.normal(size=(n, n))
    return m @ m.T + 0.5 * np.eye(n)


def brute_force(p: QPProblem) -> np.ndarray:
    """Enumerate active sets of ``l <= Cx <= u`` and ``lb <= x <= ub`` (small problems)."""
    rows, bounds = [], []
    if p.C is not None:
        for i in range(p.n_in):
            rows.append(p.C[i])
            bounds.append((p.l[i], p.u[i]))
    lb, ub = p.box()
    for i in range(p.n):
        e = np.zeros(p.n)
        e[i] = 1.0
        rows.append(e)
        bounds.append((lb[i], ub[i]))
    best, best_val = None, np.inf
    # each constraint: inactive, at its lower bound or at its upper bound
    for choice in itertools.product((0, 1, 2), repeat=len(rows)):
        act = [(rows[i], bounds[i][c - 1]) for i, c in enumerate(choice) if c]
        if any(not np.isfinite(v) for _, v in act) or len(act) > p.n:
            continue
        k = len(act)
        kkt = np.zeros((p.n + k, p.n + k))
        kkt[:p.n, :p.n] = p.H
        rhs = np.concatenate([-p.g, [v for _, v in act]])
        for j, (row, _) in enumerate(act):
            kkt[:p.n, p.n + j] = row
            kkt[p.n + j, :p.n] = row
        try:
            sol = np.linalg.solve(kkt, rhs)
        except np.linalg.LinAlgError:
            continue
        x = sol[:p.n]
        if p.violation(x) > 1e-9:
            continue
        val = p.objective(x)
        if val < best_val:
            best, best_val = x, val
    return best


def random_problem(rng: np.random.Generator, n: int = 3, m: int = 2) -> QPProblem:
    h = random_spd(rng, n)
    g = rng.normal(size=n) * 3
    c = rng.normal(size=(m, n))
    lo = -rng.uniform(0.2, 1.0, m)
    hi = rng.uniform(0.2, 1.0, m)
    lo[0] = -np.inf
    lb = -rng.uniform(0.1, 0.8, n)
    ub = rng.uniform(0.1, 0.8, n)
    ub[-1] = np.inf
    return QPProblem(h, g, C=c, l=lo, u=hi, lb=lb, ub=ub)


# ---------------------------------------------------------------------------------------
# QPProblem


def test_problem_validation():
    h = np.eye(2)
    with pytest.raises(InputError, match="square"):
        QPProblem(np.ones((2, 3)), np.zeros(2))
    with pytest.raises(InputError, match=r"g must have shape \(2,\)"):
        QPProblem(h, np.zeros(3))
    with pytest.raises(InputError, match="go together"):
        QPProblem(h, np.zeros(2), C=np.ones((1, 2)), l=np.zeros(1))
    with pytest.raises(InputError, match="C must have shape"):
        QPProblem(h, np.zeros(2), C=np.ones((1, 3)), l=np.zeros(1), u=np.zeros(1))
    with pytest.raises(InputError, match="lb"):
        QPProblem(h, np.zeros(2), lb=np.zeros(3))
    p = QPProblem(h, np.zeros(2), A=np.ones((1, 2)), b=np.ones(1), ub=np.ones(2))
    assert (p.n, p.n_eq, p.n_in, p.has_box) == (2, 1, 0, True)
    lb, ub = p.box()
    assert np.all(np.isneginf(lb)) and np.all(ub == 1.0)


def test_problem_data_errors():
    h = np.eye(2)
    assert QPProblem(h, np.zeros(2)).data_error() is None
    assert "g" in QPProblem(h, np.array([np.nan, 0.0])).data_error()
    assert "H" in QPProblem(np.array([[np.inf, 0], [0, 1]]), np.zeros(2)).data_error()
    p = QPProblem(h, np.zeros(2), C=np.eye(2), l=np.array([1.0, 0]), u=np.array([0.0, 1]))
    assert "l > u" in p.data_error()
    assert "lb > ub" in QPProblem(h, np.zeros(2), lb=np.ones(2), ub=np.zeros(2)).data_error()


# ---------------------------------------------------------------------------------------
# ProxSuite against the truth


def test_equality_constrained_matches_kkt():
    rng = np.random.default_rng(1)
    n, m = 6, 2
    h, g = random_spd(rng, n), rng.normal(size=n)
    a, b = rng.normal(size=(m, n)), rng.normal(size=m)
    kkt = np.block([[h, a.T], [a, np.zeros((m, m))]])
    want = np.linalg.solve(kkt, np.concatenate([-g, b]))[:n]
    res = ProxSuiteDense(eps_abs=1e-10).solve(QPProblem(h, g, A=a, b=b))
    assert res.ok and res.status == "solved" and res.backend == "proxsuite"
    np.testing.assert_allclose(res.x, want, atol=1e-8)
    assert res.objective == pytest.approx(0.5 * want @ h @ want + g @ want, abs=1e-8)


@pytest.mark.parametrize("seed", range(8))
def test_inequality_and_box_match_brute_force(seed):
    rng = np.random.default_rng(seed)
    p = random_problem(rng)
    want = brute_force(p)
    res = ProxSuiteDense(eps_abs=1e-9).solve(p)
    assert res.ok
    np.testing.assert_allclose(res.x, want, atol=1e-6)
    assert p.violation(res.x) < 1e-7


@pytest.mark.parametrize("guess", cq.INITIAL_GUESSES)
def test_updates_match_fresh_solves(guess):
    """A sequence of changing problems through one warm-started solver.

    Without the duality-gap test, ProxSuite's warm start stops at step 3 of this sequence
    3e-5 away from the optimum (eps_abs = 1e-9): see ``test_warm_start_needs_gap_check``.
    """
    rng = np.random.default_rng(7)
    solver = ProxSuiteDense(eps_abs=1e-9, initial_guess=guess)
    base = random_problem(rng)
    for k in range(6):
        g = base.g + rng.normal(size=base.n)
        c = base.C if k % 2 else base.C + 0.1 * rng.normal(size=base.C.shape)
        p = QPProblem(base.H, g, C=c, l=base.l, u=base.u, lb=base.lb, ub=base.ub)
        res = solver.solve(p)
        fresh = ProxSuiteDense(eps_abs=1e-9).solve(p)
        assert res.ok and fresh.ok
        np.testing.assert_allclose(res.x, brute_force(p), atol=1e-6)
        np.testing.assert_allclose(res.x, fresh.x, atol=1e-6)


def test_warm_start_needs_gap_check():
    """The ProxSuite pitfall that ``check_duality_gap=True`` (the default) removes."""
    rng = np.random.default_rng(7)
    base = random_problem(rng)
    problems = []
    for k in range(4):
        g = base.g + rng.normal(size=base.n)
        c = base.C if k % 2 else base.C + 0.1 * rng.normal(size=base.C.shape)
        problems.append(QPProblem(base.H, g, C=c, l=base.l, u=base.u, lb=base.lb, ub=base.ub))
    errors = {}
    for check in (False, True):
        solver = ProxSuiteDense(eps_abs=1e-9, check_duality_gap=check)
        for p in problems:
            res = solver.solve(p)
        assert res.ok and p.violation(res.x) < 1e-8
        errors[check] = np.max(np.abs(res.x - brute_force(p)))
    assert errors[True] < 1e-7
    assert errors[False] > 1e-6      # stopped early with stale multipliers


def test_dimension_change_reinitialises():
    rng = np.random.default_rng(3)
    solver = ProxSuiteDense(eps_abs=1e-9)
    for n, m in ((3, 2), (4, 1), (3, 2)):
        p = random_problem(rng, n, m)
        res = solver.solve(p)
        assert res.ok
        np.testing.assert_allclose(res.x, brute_force(p), atol=1e-6)


def test_failures_are_results_not_exceptions():
    solver = ProxSuiteDense()
    h = np.eye(2)
    res = solver.solve(QPProblem(h, np.array([np.nan, 1.0])))
    assert not res.ok and res.status.startswith("invalid") and np.all(np.isnan(res.x))
    # x1 >= 1 and x1 + 0 x2 <= 0: empty, but not visibly so from the bounds alone
    c = np.array([[1.0, 0.0], [1.0, 0.0]])
    p = QPProblem(h, np.zeros(2), C=c, l=np.array([1.0, -np.inf]), u=np.array([np.inf, 0.0]))
    res = solver.solve(p)
    assert not res.ok and res.status != "solved"
    # the solver recovers on the next, feasible problem
    ok = solver.solve(QPProblem(h, np.array([-1.0, 2.0])))
    assert ok.ok
    np.testing.assert_allclose(ok.x, [1.0, -2.0], atol=1e-4)


def test_result_ok_needs_finite_x():
    assert not QPResult(np.array([np.nan]), "solved").ok
    assert not QPResult(np.array([1.0]), "max_iter").ok
    assert QPResult(np.array([1.0]), "solved").ok


def test_solver_settings_validated():
    with pytest.raises(InputError, match="eps_abs"):
        ProxSuiteDense(eps_abs=0.0)
    with pytest.raises(InputError, match="max_iter"):
        ProxSuiteDense(max_iter=0)
    with pytest.raises(InputError, match="initial_guess"):
        ProxSuiteDense(initial_guess="hot")
    with pytest.raises(InputError, match="solver must be"):
        make_solver("gurobi")


# ---------------------------------------------------------------------------------------
# OSQP, if installed


def mpc_reference_problem(soft: bool = False) -> QPProblem:
    """A condensed MPC problem with active input and state bounds (hard, or softened)."""
    from stewart.control.controllers.mpc import MPC, MPCSettings

    mpc = MPC(MPCSettings(input_bound=(1.0, 1.0), soft_state_bounds=soft))
    x0 = np.array([0.0, 0.3, 0.0, -0.3, -0.1, 0.1])
    xr, ur = mpc.targets(np.zeros((mpc.N + 1, 2)), np.zeros(2))
    return mpc.build_problem(x0, np.zeros(2), xr, ur)


def test_reference_mpc_problem_has_active_bounds():
    p = mpc_reference_problem()
    res = ProxSuiteDense(eps_abs=1e-9).solve(p)
    assert res.ok
    assert np.sum(np.isclose(np.abs(res.x), 1.0, atol=1e-7)) >= 2   # rate bounds active


def test_soft_mpc_problem_solves_to_the_hard_one_when_it_is_feasible():
    # The softened problem's slack has a weight of 1e3 (quadratic) next to Hessian
    # entries of order 1: ProxSuite reaches 1e-7 in about 14 iterations (1e-9 is beyond
    # what double precision gives it on this scaling).
    hard, soft = mpc_reference_problem(), mpc_reference_problem(soft=True)
    a = ProxSuiteDense(eps_abs=1e-9).solve(hard)
    b = ProxSuiteDense(eps_abs=1e-7).solve(soft)
    assert a.ok and b.ok and b.iterations < 50
    np.testing.assert_allclose(b.x[:hard.n], a.x, atol=1e-5)
    np.testing.assert_allclose(b.x[hard.n:], 0.0, atol=1e-6)     # no slack needed


@pytest.mark.skipif(not cq.HAVE_OSQP, reason="osqp is not installed")
def test_osqp_matches_proxsuite():  # pragma: no cover - needs osqp
    for p in (mpc_reference_problem(), random_problem(np.random.default_rng(5))):
        a = ProxSuiteDense(eps_abs=1e-9).solve(p)
        b = make_solver("osqp").solve(p)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.x, b.x, atol=1e-4)


@pytest.mark.skipif(not cq.HAVE_OSQP, reason="osqp is not installed")
def test_mpc_with_osqp_backend_matches():  # pragma: no cover - needs osqp
    from stewart.control.controllers.mpc import MPC, MPCSettings
    from stewart.control.interfaces import Estimate

    x = np.array([0.0, 0.3, 0.0, -0.3])
    outs = [MPC(MPCSettings(input_bound=(1.0, 1.0), solver=name)).compute(
        Estimate(x), np.zeros(2), np.array([-0.1, 0.1])) for name in ("proxsuite", "osqp")]
    assert all(o.status == "ok" for o in outs)
    np.testing.assert_allclose(outs[0].plate_rates, outs[1].plate_rates, atol=1e-4)


@pytest.mark.skipif(cq.HAVE_OSQP, reason="osqp is installed")
def test_osqp_absent_is_a_clear_error():
    with pytest.raises(InputError, match="OSQP is not installed"):
        make_solver("osqp")


@pytest.mark.skipif(not cq.HAVE_DAQP, reason="daqp is not installed")
def test_daqp_matches_proxsuite():  # pragma: no cover - needs daqp
    from stewart.control.qp import DAQPSolver

    problems = (mpc_reference_problem(), mpc_reference_problem(soft=True),
                random_problem(np.random.default_rng(5)))
    solver = DAQPSolver()
    for p in problems:
        a = ProxSuiteDense(eps_abs=1e-9 if p.n < 44 else 1e-7).solve(p)
        b = solver.solve(p)
        assert a.ok and b.ok and b.backend == "daqp"
        np.testing.assert_allclose(b.x, a.x, atol=1e-5)
    # warm start from the previous active set: the same problem again takes no more work
    again = solver.solve(problems[-1])
    assert again.ok and again.iterations <= b.iterations


@pytest.mark.skipif(not cq.HAVE_DAQP, reason="daqp is not installed")
def test_daqp_rejects_bad_data_after_a_sound_problem():  # pragma: no cover - needs daqp
    """The sound problem's matrices are not scanned again; anything new is."""
    from stewart.control.qp import DAQPSolver

    solver = DAQPSolver()
    h, c = np.eye(2), np.array([[1.0, 1.0]])
    good = QPProblem(h, np.array([-1.0, 2.0]), C=c, l=np.array([-1.0]), u=np.array([1.0]))
    assert solver.solve(good).ok
    for bad in (QPProblem(h, np.array([np.nan, 2.0]), C=c, l=good.l, u=good.u),
                QPProblem(np.array([[1.0, 0.0], [0.0, np.inf]]), good.g, C=c, l=good.l,
                          u=good.u),
                QPProblem(h, good.g, C=np.array([[np.nan, 1.0]]), l=good.l, u=good.u),
                QPProblem(h, good.g, C=c, l=np.array([2.0]), u=np.array([1.0]))):
        res = solver.solve(bad)
        assert res.status.startswith("invalid") and not res.ok
        assert solver.solve(good).ok


@pytest.mark.skipif(not cq.HAVE_DAQP, reason="daqp is not installed")
def test_mpc_with_daqp_backend_matches():  # pragma: no cover - needs daqp
    from stewart.control.controllers.mpc import MPC, MPCSettings
    from stewart.control.interfaces import Estimate

    x = np.array([0.0, 0.3, 0.0, -0.3])
    outs = [MPC(MPCSettings(input_bound=(1.0, 1.0), solver=name)).compute(
        Estimate(x), np.zeros(2), np.array([-0.1, 0.1])) for name in ("proxsuite", "daqp")]
    assert all(o.status == "ok" for o in outs)
    np.testing.assert_allclose(outs[0].plate_rates, outs[1].plate_rates, atol=1e-4)


def test_data_error_skips_only_the_matrices_already_checked():
    p = mpc_reference_problem()
    assert p.data_error() is None
    g = p.g.copy()
    g[0] = np.nan
    bad = QPProblem(p.H, g, C=p.C, l=p.l, u=p.u, lb=p.lb, ub=p.ub)
    assert bad.data_error(checked=p) == "non-finite data in g"    # a new g is scanned
    h = p.H.copy()
    h[0, 0] = np.inf
    bad_h = QPProblem(h, p.g, C=p.C, l=p.l, u=p.u, lb=p.lb, ub=p.ub)
    assert bad_h.data_error(checked=p) == "non-finite data in H"  # a new H object too


def test_general_rows_stack_equalities_then_inequalities():
    r = random_problem(np.random.default_rng(5))
    p = QPProblem(r.H, r.g, A=np.ones((1, r.n)), b=np.array([0.5]), C=r.C, l=r.l, u=r.u)
    m, lo, hi, eq = p.general_rows()
    assert m.shape == (p.n_eq + p.n_in, p.n)
    np.testing.assert_array_equal(m[:p.n_eq], p.A)
    np.testing.assert_array_equal(lo[:p.n_eq], p.b)
    np.testing.assert_array_equal(hi[:p.n_eq], p.b)
    np.testing.assert_array_equal(m[p.n_eq:], p.C)
    np.testing.assert_array_equal(lo[p.n_eq:], p.l)
    np.testing.assert_array_equal(hi[p.n_eq:], p.u)
    assert eq.tolist() == [True] * p.n_eq + [False] * p.n_in
    m, lo, hi, eq = QPProblem(np.eye(2), np.zeros(2)).general_rows()
    assert m.shape == (0, 2) and lo.size == hi.size == eq.size == 0


# ---------------------------------------------------------------------------------------
# The MPC's own QPs, recorded in a closed loop: kept workspaces against cold solves


@pytest.fixture(scope="module")
def recorded_qps():
    from stewart.params import load_params
    from stewart.validation.bench_qp import record_qps

    return record_qps(load_params(), ticks=60)


def test_recorded_mpc_qps_share_their_fixed_arrays(recorded_qps):
    first = recorded_qps[0]
    assert first.n == 44 and first.n_in == 200
    assert all(p.H is first.H and p.C is first.C and p.lb is first.lb for p in recorded_qps)


def test_kept_workspaces_solve_the_recorded_qps_as_cold_solves_do(recorded_qps):
    """Every backend, its workspace kept over the closed loop's QPs in order, against a
    fresh instance per QP (no workspace, no warm start) and against DAQP cold."""
    names = ["proxsuite"] + (["daqp"] if cq.HAVE_DAQP else []) + (
        ["osqp"] if cq.HAVE_OSQP else [])
    kept = {name: make_solver(name, eps_abs=1e-5, max_iter=30, max_iter_in=30)
            for name in names}
    tol = {"proxsuite": 2e-5, "daqp": 1e-9, "osqp": 1e-6}
    for p in recorded_qps:
        truth = (make_solver("daqp") if cq.HAVE_DAQP else ProxSuiteDense(eps_abs=1e-9)).solve(p)
        assert truth.ok
        for name in names:
            warm = kept[name].solve(p)
            cold = make_solver(name, eps_abs=1e-5, max_iter=30, max_iter_in=30).solve(p)
            assert warm.ok and cold.ok, (name, warm.status, cold.status)
            np.testing.assert_allclose(warm.x, truth.x, atol=tol[name])
            np.testing.assert_allclose(cold.x, truth.x, atol=tol[name])
            assert p.violation(warm.x) < 1e-5
            assert warm.objective == pytest.approx(p.objective(warm.x), rel=1e-9)


def test_unchecked_problem_is_the_checked_one_without_conversions():
    p = mpc_reference_problem(soft=True)
    q = QPProblem.unchecked(p.H, p.g, p.C, p.l, p.u, p.lb, p.ub)
    assert all(getattr(q, k) is getattr(p, k) for k in ("H", "g", "C", "l", "u", "lb", "ub"))
    assert q.A is None and q.b is None and q.n_in == p.n_in and q.data_error() is None
    for name in ("proxsuite", "daqp") if cq.HAVE_DAQP else ("proxsuite",):
        np.testing.assert_array_equal(make_solver(name).solve(q).x,
                                      make_solver(name).solve(p).x)


def test_daqp_kept_buffers_solve_the_recorded_qps_as_solve_does(recorded_qps):
    """DAQP's kept model fed by a caller that writes the rows' bounds and the linear term
    itself (kept_rows, solve_kept: the MPC's C tick) against solve() on the same QPs in
    the same order: the same solutions, iterations and objective values."""
    if not cq.HAVE_DAQP:
        pytest.skip("daqp is not installed")
    general, kept = make_solver("daqp"), make_solver("daqp")
    first = recorded_qps[0]
    assert kept.kept_rows(first.H, first.C, first.lb, first.ub) is None   # (not set up)
    kept.solve(first)
    general.solve(first)
    g = np.empty(first.n)
    for p in recorded_qps[1:]:
        upper, lower = kept.kept_rows(p.H, p.C, p.lb, p.ub)
        upper[:], lower[:] = np.clip(p.u, -1e30, 1e30), np.clip(p.l, -1e30, 1e30)
        g[:] = p.g
        x, fval, iterations, failed = kept.solve_kept(g, 0.0)
        want = general.solve(p)
        assert failed is None and want.ok
        np.testing.assert_allclose(x, want.x, rtol=0, atol=1e-12)
        assert iterations == want.iterations
        assert fval == pytest.approx(want.objective, rel=1e-12, abs=1e-15)
        assert cq.DAQPSolver.result(x, fval, iterations, 1e-6).objective == fval
    assert kept.kept_rows(first.H, first.C.copy(), first.lb, first.ub) is None


def test_daqp_kept_solve_reports_an_infeasible_qp_and_resets():
    """An empty feasible set through the kept buffers: a failed result with DAQP's status,
    the model reset (kept_rows then None: the next call sets it up afresh)."""
    if not cq.HAVE_DAQP:
        pytest.skip("daqp is not installed")
    p = mpc_reference_problem(soft=False)
    solver = make_solver("daqp")
    assert solver.solve(p).ok
    upper, lower = solver.kept_rows(p.H, p.C, p.lb, p.ub)
    upper[:], lower[:] = 1e4, 1e3      # (unit rows, |x| <= 5: c x never reaches 1e3)
    x, _, _, failed = solver.solve_kept(np.array(p.g), 0.0)
    assert failed is not None and not failed.ok and failed.status == "primal_infeasible"
    assert failed.x is x
    assert solver.kept_rows(p.H, p.C, p.lb, p.ub) is None


def test_daqp_kept_solve_from_any_start_gives_the_cold_solution(recorded_qps):
    """solve_kept_from (the MPC's guessed working set) from random starts on the recorded
    QPs: the cold solve's solution each time, and the working set it ends with, given as
    the start of the same QP, solves it again at once."""
    if not cq.HAVE_DAQP:
        pytest.skip("daqp is not installed")
    rng = np.random.default_rng(3)
    kept = make_solver("daqp")
    first = recorded_qps[0]
    kept.solve(first)
    g = np.empty(first.n)
    m = first.n + first.n_in
    for p in recorded_qps[1:]:
        upper, lower = kept.kept_rows(p.H, p.C, p.lb, p.ub)
        upper[:], lower[:] = np.clip(p.u, -1e30, 1e30), np.clip(p.l, -1e30, 1e30)
        g[:] = p.g
        start = rng.choice(np.array([0, 0, 0, ACTIVE_UPPER, ACTIVE_LOWER], np.int32),
                           size=m).astype(np.int32)
        x, fval, _, failed = kept.solve_kept_from(g, start, 0.0)
        cold = make_solver("daqp").solve(p)
        assert failed is None and cold.ok
        np.testing.assert_allclose(x, cold.x, rtol=0, atol=1e-9)
        assert fval == pytest.approx(cold.objective, rel=1e-9, abs=1e-15)
        again = kept.working_set()
        assert again is not None and again.shape == (m,)
        x2, _, iterations, failed = kept.solve_kept_from(g, again, 0.0)
        assert failed is None and iterations <= 1
        np.testing.assert_allclose(x2, cold.x, rtol=0, atol=1e-9)


def test_daqp_kept_solve_from_reports_an_infeasible_qp_and_resets():
    """An empty feasible set from a guessed start: the retry from the empty working set
    fails too, a failed result with DAQP's status, the model reset."""
    if not cq.HAVE_DAQP:
        pytest.skip("daqp is not installed")
    p = mpc_reference_problem(soft=False)
    solver = make_solver("daqp")
    assert solver.solve(p).ok
    upper, lower = solver.kept_rows(p.H, p.C, p.lb, p.ub)
    upper[:], lower[:] = 1e4, 1e3
    start = np.full(p.n + p.n_in, ACTIVE_UPPER, dtype=np.int32)
    _, _, _, failed = solver.solve_kept_from(np.array(p.g), start, 0.0)
    assert failed is not None and failed.status == "primal_infeasible"
    assert solver.kept_rows(p.H, p.C, p.lb, p.ub) is None and solver.working_set() is None
