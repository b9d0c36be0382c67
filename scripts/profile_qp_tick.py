"""Where a constrained MPC tick's time goes: perf counters per stage, and cProfile.

The ``kf_mpc_qp_every_tick`` case of ``stewart bench control`` (Kalman filter + MPC, the
QP solved every tick on DAQP) runs its closed loop unpaced, the garbage collector frozen,
once per way of ticking:

- ``numpy``: the general path, timed stage by stage in a copy of its steps (the inputs
  and the initial state; the QP's assembly, ``tick_problem`` in numpy; DAQP's wrapper:
  the data check, the bounds into its buffers, ``Model.update``, ``Model.solve``, the
  result; the solution's check; the bounded command; the plan and the output);
- ``c_tick``: the C tick (``MPC._c_qp_compute``), its kernels and DAQP's calls timed
  by wrappers (``mpc_qp_data``, ``solve_kept`` with ``Model.update`` and ``Model.solve``
  inside, ``mpc_qp_finish``).

Prints each stage's median and p99 [us] and the loop's own per-part times, then the
cProfile of the C tick on the same loop (``--profile``). ``docs/qp.md`` has the numbers.

Run: ``nice .venv/bin/python scripts/profile_qp_tick.py --ticks 4000``.
"""

from __future__ import annotations

import argparse
import cProfile
import math
import os
import pstats
import time

import numpy as np

import stewart.control.controllers.mpc as mpc_module
from stewart.control.controllers.mpc import NU, ControlOutput, _vector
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

CASE = "kf_mpc_qp_every_tick"
_pc = time.perf_counter


def _loop(controller, ticks: int, profile: cProfile.Profile | None = None) -> dict:
    params = load_params()
    observer_cls, _, reference = _cases()[CASE]
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    loop = ControlLoop(params, plant, observer_cls(), controller, reference)
    with frozen_gc():
        if profile is not None:
            profile.enable()
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
        if profile is not None:
            profile.disable()
    return log


def numpy_stages(ticks: int) -> tuple[dict, dict]:
    """The general path's stages (a copy of ``MPC.compute`` with DAQP's ``solve``)."""
    mpc = _cases()[CASE][1]()
    mpc._c_qp = mpc._c_assembly = False
    times: dict[str, list[float]] = {k: [] for k in (
        "inputs, initial state", "assembly (tick_problem)", "DAQP: data check",
        "DAQP: bounds into buffers", "DAQP: Model.update", "DAQP: Model.solve",
        "DAQP: result", "solution check", "bounded command", "plan, output", "whole")}
    solver = mpc.solver

    def daqp(problem):
        t = [_pc()]
        last = solver._last
        problem.data_error(last)
        t.append(_pc())
        solver._bounds(problem, last)
        t.append(_pc())
        solver._model.update(f=problem.g, bupper=solver._upper, blower=solver._lower)
        t.append(_pc())
        solver._last = problem
        x, fval, _, info = solver._model.solve()
        t.append(_pc())
        x = np.array(x, dtype=float)
        result = solver.result(x, fval, int(info["iterations"]), _pc() - t[0])
        t.append(_pc())
        for k, a, b in zip(list(times)[2:7], t[:-1], t[1:], strict=True):
            times[k].append(b - a)
        return result

    def compute(estimate, reference, plate_angles):
        t0 = _pc()
        ref = mpc._reference_rows(reference)
        theta = _vector("plate_angles", plate_angles, NU)
        xb = _vector("estimate.x", estimate.x, 4)
        d = mpc._disturbance(estimate)
        x0 = np.concatenate([xb, theta, mpc._x0_tail])
        math.isfinite(x0.sum() + d.sum() + ref.sum())
        t1 = _pc()
        problem = mpc.tick_problem(x0, d, ref, mpc._ref_past)
        t2 = _pc()
        result = solver.solve(problem) if solver._model is None else daqp(problem)
        t3 = _pc()
        u, _ = mpc._check(result)
        mpc._remember_reference(ref)
        mpc.last_result, mpc._plan_u = result, u
        t4 = _pc()
        rate, new_theta, _ = mpc._safe_command(u[0], theta)
        t5 = _pc()
        plan = mpc.predict(x0, u, d)
        mpc._u_sent, mpc._theta_last = rate, new_theta
        out = ControlOutput(plate_angles=new_theta, plate_rates=rate, status="ok",
                            iterations=result.iterations, solve_time=_pc() - t0, plan=plan)
        t6 = _pc()
        for k, v in zip(("inputs, initial state", "assembly (tick_problem)", "solution check",
                         "bounded command", "plan, output", "whole"),
                        (t1 - t0, t2 - t1, t4 - t3, t5 - t4, t6 - t5, t6 - t0), strict=True):
            times[k].append(v)
        return out

    mpc.compute = compute
    return times, _loop(mpc, ticks)


def c_stages(ticks: int) -> tuple[dict, dict]:
    """The C tick's kernels and DAQP's calls, each timed by a wrapper."""
    times: dict[str, list[float]] = {}

    def timed(name, f):
        times[name] = []

        def call(*args, **kwargs):
            t0 = _pc()
            out = f(*args, **kwargs)
            times[name].append(_pc() - t0)
            return out
        return call

    class Kernels:          # the fast path's module with two kernels timed
        def __init__(self, module):
            self._module = module
            self.mpc_qp_data = timed("mpc_qp_data (assembly)", module.mpc_qp_data)
            self.mpc_qp_finish = timed("mpc_qp_finish (check, command, plan)",
                                       module.mpc_qp_finish)

        def __getattr__(self, name):
            return getattr(self._module, name)

    class Model:            # DAQP's model with update and solve timed
        def __init__(self, model):
            self.update = timed("DAQP: Model.update", model.update)
            self.solve = timed("DAQP: Model.solve", model.solve)

    fast = mpc_module.FAST
    mpc_module.FAST = Kernels(fast)
    try:
        mpc = _cases()[CASE][1]()
        solver = mpc.solver
        kept = solver.solve_kept

        def solve_kept(g, t0):
            if not isinstance(solver._model, Model):
                solver._model = Model(solver._model)
            return kept(g, t0)

        solver.solve_kept = timed("solve_kept (update + solve)", solve_kept)
        mpc.compute = timed("whole", mpc.compute)
        log = _loop(mpc, ticks)
    finally:
        mpc_module.FAST = fast
    return times, log


def report(title: str, times: dict, log: dict) -> None:
    print(title)
    for name, values in times.items():
        v = np.array(values[10:]) * 1e6
        if len(v):
            print(f"  {name:38s} {np.median(v):7.1f} {np.percentile(v, 99):7.1f}")
    for part in ("observer_time", "controller_time", "ik_time", "tick_time"):
        v = log[part] * 1e6
        print(f"  loop: {part.removesuffix('_time'):32s} {np.median(v):7.1f} "
              f"{np.percentile(v, 99):7.1f}")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--profile", action="store_true", help="also cProfile the C tick")
    args = parser.parse_args()
    load = [os.getloadavg()[0]]
    print(f"{CASE}: {args.ticks} ticks per way, unpaced closed loop; per stage median / "
          "p99 [us]")
    report("numpy (the general path, stage by stage):", *numpy_stages(args.ticks))
    report("c_tick (MPC._c_qp_compute):", *c_stages(args.ticks))
    load.append(os.getloadavg()[0])
    if args.profile:
        profile = cProfile.Profile()
        _loop(_cases()[CASE][1](), args.ticks, profile)
        # (the controller's functions only: the plant's simulation runs in the same loop)
        pstats.Stats(profile).sort_stats("tottime").print_stats(r"control/|_fastpath|daqp",
                                                                 15)
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
