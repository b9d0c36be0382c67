"""Where the obstacle MPC's slow ticks spend their CPU time: thread time per stage.

The ``kf_obstacle_mpc`` (or ``--case kf_obstacle_mpc_detour``) closed loop of ``stewart
bench control``, unpaced, the garbage collector frozen. The controller's stages are timed
by wrappers on the instance (``time.thread_time`` around each): the C unconstrained tick
(``_c_compute`` up to its refusal), the keep-out rows, the numpy unconstrained tick, the
base QP (``tick_problem``), the stacking (``_with_rows``), the C kernel's rows, bounds and
start (``_c_keepout_qp``), the backend's solve (DAQP's setup and its solve apart; a
solve from a start nested in another counted twice), the solution's check and the rest
of the tick. Prints the stages' medians over the QP ticks and, for the slowest 1 % of the
controller's ticks, the stages' means and the DAQP iterations.

Run: ``nice .venv/bin/python scripts/profile_obstacle_tick.py --ticks 10000``.
"""

from __future__ import annotations

import argparse
import os
import time
from collections import defaultdict

import numpy as np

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

_ct = time.thread_time


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=10000)
    parser.add_argument("--case", default="kf_obstacle_mpc")
    args = parser.parse_args()
    load = [os.getloadavg()[0]]
    params = load_params()
    observer_cls, make, reference = _cases()[args.case]
    mpc = make()
    stages: dict[str, float] = defaultdict(float)
    ticks: list[dict] = []

    def timed(name, fn):
        def wrapper(*a, **k):
            c = _ct()
            try:
                return fn(*a, **k)
            finally:
                stages[name] += _ct() - c
        return wrapper

    for name in ("_c_compute", "obstacle_rows", "_unconstrained_tick", "tick_problem",
                 "_with_rows", "_check", "_conclude", "_solve", "_affine_plan",
                 "_c_qp_tick", "_solve_qp", "_fast_plan_keeps", "_c_keepout_qp",
                 "_solve_started"):
        if hasattr(mpc, name):
            setattr(mpc, name, timed(name, getattr(mpc, name)))
    solver = mpc.solver
    for name in ("_setup", "solve", "solve_from", "solve_from_bounds"):   # (from a start)
        if hasattr(solver, name):
            setattr(solver, name, timed("daqp." + ("_setup" if name == "_setup" else "solve"),
                                        getattr(solver, name)))
    compute = mpc.compute
    iters = []

    def compute_timed(*a, **k):
        stages.clear()
        c = _ct()
        out = compute(*a, **k)
        stages["controller"] = _ct() - c
        ticks.append(dict(stages))
        iters.append(out.iterations)
        return out

    mpc.compute = compute_timed
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    loop = ControlLoop(params, plant, observer_cls(), mpc, reference)
    with frozen_gc():
        loop.run(args.ticks * loop.settings.control_dt, ball=(0.05, -0.05))
    load.append(os.getloadavg()[0])
    names = ["controller", "_c_compute", "_fast_plan_keeps", "_c_qp_tick", "_solve",
             "obstacle_rows", "_unconstrained_tick", "_affine_plan", "_c_keepout_qp",
             "_solve_qp", "_solve_started", "tick_problem", "_with_rows", "daqp.solve",
             "daqp._setup", "_check", "_conclude"]
    qp = [t for t in ticks if "daqp.solve" in t]
    ctl = np.array([t["controller"] for t in ticks]) * 1e6
    print(f"{args.case}: {len(ticks)} ticks, {len(qp)} QP ticks; controller CPU median / "
          f"p99 / max {np.median(ctl):.0f} / {np.percentile(ctl, 99):.0f} / {ctl.max():.0f} us")
    order = np.argsort(ctl)[::-1]
    slow = order[:max(1, len(ticks) // 100)]
    print(f"{'stage':22s} {'QP ticks median':>16s} {'slowest 1% mean':>16s} "
          f"{'slowest tick':>13s}")
    for name in names:
        med = np.median([t.get(name, 0.0) for t in qp]) * 1e6 if qp else 0.0
        mean = np.mean([ticks[i].get(name, 0.0) for i in slow]) * 1e6
        top = ticks[order[0]].get(name, 0.0) * 1e6
        print(f"{name:22s} {med:16.0f} {mean:16.0f} {top:13.0f}")
    it = np.array(iters)
    print(f"DAQP iterations: QP ticks median {np.median(it[it > 0]):.0f}, slowest 1% mean "
          f"{it[slow].mean():.0f}, max {it.max()}")
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
