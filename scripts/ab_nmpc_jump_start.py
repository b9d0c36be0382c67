"""DAQP's start on the NMPC's set-point jumps: the guessed working set against the hot start.

The ``kf_nmpc_jumps`` case of ``stewart bench control`` in a closed loop with the guess
(``NMPC._guess_start``, the default), every QP recorded (the preparation's Hessian, rows
and box, the feedback's linear term, bounds and start); then the QPs replayed in their
order through two :class:`PreparedDAQP`, each loaded with the QP's data and solved, one
from the last working set (the hot start, before), one from the recorded guess, in turns
per QP; thread CPU of the solve (the load apart: the same for both), iterations, the
largest difference of the solutions.

Run: ``nice .venv/bin/python scripts/ab_nmpc_jump_start.py --ticks 4000``.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stewart.control.controllers.nmpc_qp import PreparedDAQP
from stewart.control.loop import ControlLoop
from stewart.control.realtime import frozen_gc
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import _cases
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)


def _stats(v: np.ndarray) -> str:
    return f"{np.median(v):.0f} / {np.percentile(v, 99):.0f} / {v.max():.0f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    args = parser.parse_args()
    load = [os.getloadavg()[0]]
    observer_cls, make_controller, reference = _cases()["kf_nmpc_jumps"]
    params = load_params()
    nmpc = make_controller()
    qp = nmpc._daqp
    loads, qps = {}, []
    load_fn, solve_fn = qp.load, qp.solve

    def record_load(H, C, lb, ub):
        loads["last"] = (H.copy(), C.copy(), lb.copy(), ub.copy())
        return load_fn(H, C, lb, ub)

    def record_solve(start=None):
        guess = None if start is None else start.copy()
        out = solve_fn(start)
        qps.append((*loads["last"], qp.g.copy(), qp.upper_rows.copy(),
                    qp.lower_rows.copy(), guess))
        return out

    qp.load, qp.solve = record_load, record_solve
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    loop = ControlLoop(params, plant, observer_cls(), nmpc, reference)
    with frozen_gc():
        loop.run(args.ticks * loop.settings.control_dt, ball=(0.05, -0.05))
    n, rows = qp.n, qp.n_rows
    ways = {"hot": PreparedDAQP(n, rows), "guess": PreparedDAQP(n, rows)}
    cpu = {k: [] for k in ways}
    its = {k: [] for k in ways}
    xs = {k: [] for k in ways}
    with frozen_gc():
        for H, C, lb, ub, g, upper, lower, guess in qps:
            for name, solver in ways.items():
                solver.load(H, C, lb, ub)
                solver.g[:] = g
                solver.upper_rows[:], solver.lower_rows[:] = upper, lower
                start = None if name == "hot" or guess is None else guess.copy()
                c0 = time.thread_time()
                result = solver.solve(start)
                cpu[name].append(1e6 * (time.thread_time() - c0))
                assert result.ok, result.status
                its[name].append(result.iterations)
                xs[name].append(result.x)
    load.append(os.getloadavg()[0])
    print(f"{len(qps)} NMPC QPs of a {args.ticks}-tick kf_nmpc_jumps loop, replayed; DAQP's "
          "solve after the load, thread CPU [us] and iterations, median / p99 / max")
    for name in ways:
        print(f"  {name:6s} CPU {_stats(np.array(cpu[name]))}; iterations "
              f"{_stats(np.array(its[name]))}")
    diff = np.abs(np.array(xs["hot"]) - np.array(xs["guess"])).max()
    print(f"largest |x_hot - x_guess|: {diff:.1e}; load average (1 min) {min(load):.1f} to "
          f"{max(load):.1f}; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
