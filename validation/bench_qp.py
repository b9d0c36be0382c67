"""``stewart bench qp``: the MPC's QPs recorded in a closed loop, replayed per backend.

The ``kf_mpc_qp_every_tick`` case of :mod:`stewart.validation.bench_control` (Kalman filter +
MPC on the square of Fig. 11, the QP solved every tick: 44 variables, 40 rates and 4
slacks, 200 general rows and the box) runs unpaced for ``ticks`` ticks while a recorder
keeps every QP the MPC hands its backend. The recorded QPs are then solved back to back in
one process by each backend of :mod:`stewart.control.qp` (a fresh instance, the QPs in
their closed-loop order, so that warm starts and updates work as in the loop), and by the
solvers' own Python interfaces called directly (``*_raw``: the workspace kept, only the
linear term and the bounds updated; the floor a backend's wrapper can reach), and the
ways of calling them that the backends do not use, for the A/B in one run:
``proxsuite_mu_raw`` (the proximal parameters passed in every update),
``daqp_solve_raw`` (one-shot ``daqp.solve`` per QP, warm started from the previous
multipliers), ``osqp_setup_raw`` (a fresh OSQP setup per QP at 1e-7, polished).

Per backend: median, p99 and max of the wall time and the thread's CPU time of a solve
[us], the ratio of each median to the best, iterations, failures, and the largest
difference of its solutions from DAQP's (an active-set solver: exact to its tolerance).
Timings on a shared machine are noisy; nothing asserts them.
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from stewart.bench import machine_info, machine_line, timing_stats
from stewart.control.qp import QPProblem, QPResult, QPSolver, make_solver
from stewart.exceptions import InputError
from stewart.params import PlatformParams

#: The closed-loop case whose QPs are recorded.
CASE = "kf_mpc_qp_every_tick"


class RecordingSolver(QPSolver):
    """A backend that keeps every problem it is given and lets ``inner`` solve it."""

    def __init__(self, inner: QPSolver) -> None:
        self.inner = inner
        self.name = inner.name
        self.problems: list[QPProblem] = []

    def solve(self, problem: QPProblem) -> QPResult:
        self.problems.append(problem)
        return self.inner.solve(problem)

    def reset(self) -> None:
        self.inner.reset()


def record_qps(params: PlatformParams, ticks: int = 500, case: str = CASE,
               ticks_data: list | None = None) -> list[QPProblem]:
    """The QPs that ``case``'s controller solves in ``ticks`` unpaced closed-loop ticks.

    The problems keep the MPC's own arrays: the fixed Hessian, rows and box are the same
    objects in every problem, as in the loop (backends skip unchanged arrays by identity).
    ``ticks_data``: a list that receives each QP's ``(x0, d, reference, past)`` (the
    arguments of the MPC's ``tick_problem``), for :func:`assembly_ab`.
    """
    from stewart.control.loop import ControlLoop
    from stewart.model import build_model
    from stewart.validation.bench_control import _cases
    from stewart.validation.sil.plants import (
        THESIS_MEASUREMENT_NOISE,
        ReducedModelPlant,
        SensorSettings,
    )

    table = _cases()
    if case not in table:
        raise InputError(f"bench qp: no case {case!r}; allowed {list(table)}")
    observer_cls, make_controller, reference = table[case]
    controller = make_controller()
    recorder = RecordingSolver(controller.solver)
    controller.solver = recorder
    if ticks_data is not None:
        controller._c_qp = False      # (the tick through tick_problem, whose calls we keep)
        assemble = controller.tick_problem

        def tick_problem(*args: object) -> QPProblem:
            ticks_data.append(args)
            return assemble(*args)

        controller.tick_problem = tick_problem
    plant = ReducedModelPlant(build_model(params),
                              SensorSettings(noise=THESIS_MEASUREMENT_NOISE, seed=0))
    loop = ControlLoop(params, plant, observer_cls(), controller, reference)
    loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05))
    return recorder.problems


def _daqp_raw() -> Callable[[QPProblem], tuple[np.ndarray, int, bool]]:
    """DAQP's ``Model`` called directly: set up once, then ``update(f, bounds)``, ``solve``."""
    import daqp

    state: dict = {}

    def solve(p: QPProblem) -> tuple[np.ndarray, int, bool]:
        lb, ub = p.box()
        upper, lower = np.concatenate([ub, p.u]), np.concatenate([lb, p.l])
        model = state.get("model")
        if model is None:
            model = state["model"] = daqp.Model()
            model.setup(p.H, p.g, np.ascontiguousarray(p.C), upper, lower,
                        np.zeros(len(upper), dtype=np.int32))
        else:
            model.update(f=p.g, bupper=upper, blower=lower)
        x, _, exitflag, info = model.solve()
        return np.asarray(x), int(info["iterations"]), exitflag >= 1

    return solve


def _daqp_oneshot_raw() -> Callable[[QPProblem], tuple[np.ndarray, int, bool]]:
    """``daqp.solve`` per QP (a workspace built and factorised every call), dual start."""
    import daqp

    state: dict = {}

    def solve(p: QPProblem) -> tuple[np.ndarray, int, bool]:
        lb, ub = p.box()
        upper, lower = np.concatenate([ub, p.u]), np.concatenate([lb, p.l])
        warm = {"dual_start": state["lam"]} if "lam" in state else {}
        x, _, exitflag, info = daqp.solve(p.H, p.g, np.ascontiguousarray(p.C), upper, lower,
                                          np.zeros(len(upper), dtype=np.int32), **warm)
        state["lam"] = np.asarray(info["lam"])
        return np.asarray(x), int(info["iterations"]), exitflag >= 1

    return solve


def _osqp_setup_raw() -> Callable[[QPProblem], tuple[np.ndarray, int, bool]]:
    """OSQP set up afresh per QP at 1e-7, polished (no warm start)."""
    import osqp
    from scipy import sparse

    def solve(p: QPProblem) -> tuple[np.ndarray, int, bool]:
        lb, ub = p.box()
        solver = osqp.OSQP()
        solver.setup(P=sparse.csc_matrix(np.triu(p.H)), q=p.g,
                     A=sparse.csc_matrix(np.vstack([p.C, np.eye(p.n)])),
                     l=np.concatenate([p.l, lb]), u=np.concatenate([p.u, ub]), eps_abs=1e-7,
                     eps_rel=1e-7, verbose=False, polishing=True, max_iter=100000)
        res = solver.solve(raise_error=False)
        return np.asarray(res.x), int(res.info.iter), res.info.status == "solved"

    return solve


def _proxsuite_raw(reset_mu: bool = False
                   ) -> Callable[[QPProblem], tuple[np.ndarray, int, bool]]:
    """ProxSuite's dense QP called directly: ``init`` once, then ``update(g, l, u)``.

    ``reset_mu``: pass the default ``mu_in``/``mu_eq`` in every update (a refactorisation).
    """
    import proxsuite

    state: dict = {}

    def solve(p: QPProblem) -> tuple[np.ndarray, int, bool]:
        qp = state.get("qp")
        lb, ub = p.box()
        if qp is None:
            qp = state["qp"] = proxsuite.proxqp.dense.QP(p.n, 0, p.n_in, True)
            s = qp.settings
            s.eps_abs, s.eps_rel, s.max_iter, s.max_iter_in = 1e-5, 0.0, 30, 30
            s.initial_guess = proxsuite.proxqp.WARM_START_WITH_PREVIOUS_RESULT
            s.check_duality_gap, s.eps_duality_gap_abs, s.eps_duality_gap_rel = True, 1e-5, 0.0
            s.verbose = False
            qp.init(p.H, p.g, None, None, p.C, p.l, p.u, lb, ub)
        else:
            mu = ({"mu_in": qp.settings.default_mu_in, "mu_eq": qp.settings.default_mu_eq}
                  if reset_mu else {})
            qp.update(g=p.g, l=p.l, u=p.u, update_preconditioner=False, **mu)
        qp.solve()
        res = qp.results
        return (np.array(res.x), int(res.info.iter),
                res.info.status == proxsuite.proxqp.PROXQP_SOLVED)

    return solve


def _wrapped(solver: QPSolver) -> Callable[[QPProblem], tuple[np.ndarray, int, bool]]:
    def solve(p: QPProblem) -> tuple[np.ndarray, int, bool]:
        r = solver.solve(p)
        return r.x, r.iterations, r.ok
    return solve


def backends(mpc_settings: object | None = None) -> dict[str, Callable[[], Callable]]:
    """Name -> a factory of a fresh solve function, for every installed backend.

    The backends are built as the MPC builds them (its accuracy and iteration limits).
    """
    from stewart.control.controllers.mpc import MPCSettings
    from stewart.control.qp import HAVE_DAQP, HAVE_OSQP

    s = mpc_settings if mpc_settings is not None else MPCSettings()

    def make(name: str) -> Callable[[], Callable]:
        return lambda: _wrapped(make_solver(name, eps_abs=s.eps_abs, max_iter=s.max_iter,
                                            max_iter_in=s.max_iter_in,
                                            initial_guess=s.initial_guess))

    table = {"proxsuite": make("proxsuite")}
    if HAVE_DAQP:
        table["daqp"] = make("daqp")
    if HAVE_OSQP:
        table["osqp"] = make("osqp")
    table["proxsuite_raw"] = _proxsuite_raw
    table["proxsuite_mu_raw"] = lambda: _proxsuite_raw(reset_mu=True)
    if HAVE_DAQP:
        table["daqp_raw"] = _daqp_raw
        table["daqp_solve_raw"] = _daqp_oneshot_raw
    if HAVE_OSQP:
        table["osqp_setup_raw"] = _osqp_setup_raw
    return table


def replay(problems: list[QPProblem], solve: Callable[[QPProblem], tuple]) -> dict:
    """Solve ``problems`` back to back; per-solve wall and CPU times [s], solutions."""
    wall, cpu = np.empty(len(problems)), np.empty(len(problems))
    xs = np.full((len(problems), problems[0].n), np.nan)
    iterations, failures = np.zeros(len(problems), dtype=int), 0
    for k, p in enumerate(problems):
        t0, c0 = time.perf_counter(), time.thread_time()
        x, its, ok = solve(p)
        wall[k], cpu[k] = time.perf_counter() - t0, time.thread_time() - c0
        iterations[k] = its
        if ok:
            xs[k] = x
        else:
            failures += 1
    return {"wall": wall, "cpu": cpu, "x": xs, "iterations": iterations,
            "failures": failures}


def run_qp_benchmark(params: PlatformParams, ticks: int = 500, repeats: int = 3,
                     names: list[str] | None = None) -> dict:
    """Record ``ticks`` QPs, replay them ``repeats`` times per backend (interleaved).

    Each repeat replays every backend once, in turn, from a fresh instance (the machine's
    load then spreads over all of them alike); the statistics pool the repeats.
    """
    from stewart.control.qp import HAVE_DAQP

    problems = record_qps(params, ticks)
    table = backends()
    names = list(table) if names is None else names
    unknown = [n for n in names if n not in table]
    if unknown:
        raise InputError(f"bench qp backends {unknown}: allowed {list(table)}")
    runs: dict[str, list[dict]] = {n: [] for n in names}
    for _ in range(repeats):
        for name in names:
            runs[name].append(replay(problems, table[name]()))
    reference = (replay(problems, _daqp_raw())["x"] if HAVE_DAQP
                 else runs[names[0]][0]["x"])
    figures: dict = {"qps": len(problems), "repeats": repeats,
                     "n": problems[0].n, "rows": problems[0].n_in}
    for name in names:
        wall = np.concatenate([r["wall"] for r in runs[name]])
        cpu = np.concatenate([r["cpu"] for r in runs[name]])
        its = np.concatenate([r["iterations"] for r in runs[name]])
        diff = np.abs(runs[name][0]["x"] - reference)
        figures[name] = {"wall": timing_stats(wall, its), "cpu": timing_stats(cpu),
                         "failures": int(sum(r["failures"] for r in runs[name])),
                         "max_abs_diff": float(np.nanmax(diff)) if np.isfinite(diff).any()
                         else float("nan")}
    best = min(figures[n]["wall"]["median_us"] for n in names)
    best_cpu = min(figures[n]["cpu"]["median_us"] for n in names)
    for name in names:
        figures[name]["ratio"] = figures[name]["wall"]["median_us"] / best
        figures[name]["cpu_ratio"] = figures[name]["cpu"]["median_us"] / best_cpu
    figures["backends"] = names
    figures["assembly_us"] = assembly_ab(params, min(ticks, 500))
    figures["machine"] = machine_info()
    return figures


def assembly_ab(params: PlatformParams, ticks: int = 500, repeats: int = 3) -> dict:
    """The MPC's QP assembly per tick, three ways on the same recorded ticks [us].

    ``targets``: the steady-state targets, then :meth:`build_problem` (the linear term and
    the rows' bounds from the prediction matrices); ``tick_problem``: the same QP from the
    tick's data in two products, and in one C call (``mpc_qp_data``, where the control
    fast path is built). Back to back, the best of ``repeats`` medians.
    """
    from stewart.control.controllers.mpc import MPC
    from stewart.control.controllers.mpc_settings import MPCSettings

    data: list = []
    record_qps(params, ticks, ticks_data=data)
    mpc = MPC(MPCSettings(unconstrained_first=False))
    products = MPC(MPCSettings(unconstrained_first=False))
    products._c_assembly = False
    ways = {"targets + build_problem": lambda x0, d, ref, past: mpc.build_problem(
                x0, d, *mpc.targets(ref, d, past)),
            "tick_problem (two products)": products.tick_problem}
    if mpc._c_assembly:
        ways["tick_problem (C, mpc_qp_data)"] = mpc.tick_problem
    out = {}
    for name, build in ways.items():
        medians = []
        for _ in range(repeats):
            times = np.empty(len(data))
            for k, args in enumerate(data):
                t0 = time.perf_counter()
                build(*args)
                times[k] = time.perf_counter() - t0
            medians.append(float(np.median(times)) * 1e6)
        out[name] = min(medians)
    return out


def format_table(figures: dict) -> str:
    lines = [f"{figures['qps']} QPs of {CASE} ({figures['n']} variables, {figures['rows']} "
             f"rows + the box), replayed back to back x {figures['repeats']}; microseconds",
             f"{'backend':16s} {'median':>8s} {'p99':>8s} {'max':>8s} {'cpu med':>8s} "
             f"{'cpu p99':>8s} {'ratio':>6s} {'iters':>5s} {'fail':>4s} {'|x - daqp|':>10s}"]
    for name in figures["backends"]:
        f = figures[name]
        w, c = f["wall"], f["cpu"]
        lines.append(f"{name:16s} {w['median_us']:8.1f} {w['p99_us']:8.1f} {w['max_us']:8.0f} "
                     f"{c['median_us']:8.1f} {c['p99_us']:8.1f} {f['ratio']:6.1f} "
                     f"{w['median_iterations']:5.0f} {f['failures']:4d} "
                     f"{f['max_abs_diff']:10.1e}")
    lines.append("ratio: median wall time / the best backend's; *_raw: the solver's own "
                 "Python interface called directly (the floor of a wrapper)")
    lines.append("the MPC's QP assembly per tick (median, best of 3): " + ", ".join(
        f"{name} {us:.1f} us" for name, us in figures["assembly_us"].items()))
    lines.append(machine_line(figures["machine"]))
    return "\n".join(lines)
