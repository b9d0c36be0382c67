"""DAQP's start on the MPC's set-point jumps: the guessed working set against the hot start.

The ``kf_mpc_jumps`` case of ``stewart bench control`` (Kalman filter + MPC, set points
14 cm apart every 2 s) in one process:

1. the closed loop with the guess (the default: ``MPC._guess_start`` on every QP tick of
   the unconstrained-first tick), every QP recorded (its linear term and bounds, the start
   when guessed);
2. those QPs replayed through DAQP's kept model in their order, three ways in turns per
   QP: the hot start from the last QP's working set everywhere (the MPC before), the
   guess where the loop guessed, and cold (a fresh model, the empty working set) at the
   MPC's tolerance and at 1e-12; thread CPU per solve, iterations, the largest
   difference of the solutions from the cold 1e-12 ones;
3. ``--loop``: the closed loop with and without the guess, in turns (``--repeats``), tick
   and tick CPU median / p99 / max, QP ticks' iterations.

Run: ``nice .venv/bin/python scripts/ab_jump_start.py --ticks 10000 --loop --repeats 2``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stewart.control.loop import ControlLoop
from stewart.control.qp import DAQPSolver
from stewart.control.realtime import frozen_gc
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import PacedPlant, _cases
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)

CASE = "kf_mpc_jumps"


def _loop(ticks: int, guess: bool, paced: bool = False, record: list | None = None):
    observer_cls, make_controller, reference = _cases()[CASE]
    params = load_params()
    mpc = make_controller()
    if not guess:
        mpc._guess_start = lambda *args: False
    if record is not None:
        solver = mpc.solver
        kept, kept_from = solver.solve_kept, solver.solve_kept_from

        def solve_kept(g, t0):
            out = kept(g, t0)
            record.append((g.copy(), solver._upper.copy(), solver._lower.copy(), None,
                           out[2], solver.working_set()))
            return out

        def solve_kept_from(g, start, t0):
            guessed = start.copy()
            out = kept_from(g, start, t0)
            record.append((g.copy(), solver._upper.copy(), solver._lower.copy(), guessed,
                           out[2], solver.working_set()))
            return out

        solver.solve_kept, solver.solve_kept_from = solve_kept, solve_kept_from
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    if paced:
        plant = PacedPlant(plant, plant.control_dt)
    loop = ControlLoop(params, plant, observer_cls(), mpc, reference)
    with frozen_gc():
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
    return mpc, log


def _stats(us: np.ndarray) -> str:
    return f"{np.median(us):.0f} / {np.percentile(us, 99):.0f} / {us.max():.0f}"


def replay(mpc, qps: list) -> None:
    """The recorded QPs through DAQP, four ways in turns per QP (module docstring)."""
    H, C, lb, ub = mpc._H, mpc._C, mpc._lb, mpc._ub
    n = len(lb)

    def kept_model(tol: float) -> DAQPSolver:
        solver = DAQPSolver(primal_tol=tol)
        g, hi, lo, *_ = qps[0]
        from stewart.control.qp import QPProblem

        solver.solve(QPProblem.unchecked(H, g, C, lo[n:], hi[n:], lb, ub))
        return solver

    from stewart.control.qp import QPProblem

    hot, guessed = kept_model(1e-6), kept_model(1e-6)
    ways = {"hot": [], "guess": [], "cold 1e-6": [], "cold 1e-12": []}
    iters = {name: [] for name in ways}
    sols = {name: [] for name in ways}
    start = np.zeros(n + len(C), dtype=np.int32)
    for g, upper, lower, guess, *_ in qps[1:]:
        for name in ways:
            if name.startswith("cold"):
                solver = DAQPSolver(primal_tol=1e-6 if name == "cold 1e-6" else 1e-12)
                problem = QPProblem.unchecked(H, g, C, lower[n:], upper[n:], lb, ub)
                c0 = time.thread_time()
                result = solver.solve(problem)     # (the setup included: noted below)
                cpu = time.thread_time() - c0
                x, it = result.x, result.iterations
            else:
                solver = hot if name == "hot" else guessed
                solver._upper[:] = upper
                solver._lower[:] = lower
                gk = g.copy()
                c0 = time.thread_time()
                if name == "guess" and guess is not None:
                    start[:] = guess
                    x, _, it, failed = solver.solve_kept_from(gk, start, 0.0)
                else:
                    x, _, it, failed = solver.solve_kept(gk, 0.0)
                cpu = time.thread_time() - c0
                assert failed is None, failed
            ways[name].append(cpu * 1e6)
            iters[name].append(it)
            sols[name].append(np.array(x, dtype=float))
    truth = np.array(sols["cold 1e-12"])
    flagged = np.array([q[3] is not None for q in qps[1:]])
    print(f"{len(qps) - 1} QPs replayed ({flagged.sum()} started from a guess in the "
          "loop); CPU per solve [us] median / p99 / max; iterations median / p99 / max; "
          "largest |x - x_cold_1e-12|")
    for name in ways:
        cpu, it = np.array(ways[name]), np.array(iters[name])
        diff = np.abs(np.array(sols[name]) - truth).max()
        print(f"  {name:11s} all: CPU {_stats(cpu)}, iterations {_stats(it)}; "
              f"guessed ones: CPU {_stats(cpu[flagged])}, iterations {_stats(it[flagged])};"
              f" {diff:.1e}")
    print("  (cold: a fresh model per QP, its setup in the CPU)")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=2)
    parser.add_argument("--loop", action="store_true")
    parser.add_argument("--paced", action="store_true")
    args = parser.parse_args()
    load = [os.getloadavg()[0]]
    qps: list = []
    mpc, _ = _loop(args.ticks, True, record=qps)
    replay(mpc, qps)
    load.append(os.getloadavg()[0])
    if args.loop:
        runs: dict[str, list] = {"hot start": [], "guess": []}
        for _ in range(args.repeats):
            for name in runs:
                _, log = _loop(args.ticks, name == "guess", args.paced)
                runs[name].append(log)
            load.append(os.getloadavg()[0])
        how = "paced" if args.paced else "back to back"
        print(f"closed loop, {args.ticks} ticks x {args.repeats}, {how}: tick / tick CPU "
              "median / p99 / max [us]; QP ticks' iterations median / p99 / max")
        for name, logs in runs.items():
            tick = 1e6 * np.concatenate([lg["tick_time"][1:] for lg in logs])
            cpu = 1e6 * np.concatenate([lg["tick_cpu_time"][1:] for lg in logs])
            it = np.concatenate([lg["iterations"] for lg in logs])
            it = it[it > 0]
            print(f"  {name:9s} tick {_stats(tick)}; CPU {_stats(cpu)}; "
                  f"iterations {_stats(it)} ({len(it)} QP ticks)")
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
