"""Where the platform pair's tick goes: the platform Kalman filter and the platform MPC.

The ``pkf_pmpc`` case of ``stewart bench control`` (or another, ``--case``) runs its closed
loop unpaced with the garbage collector frozen; the observer's and the controller's
methods (and the C kernels they call) are wrapped by timers on the instances, so that
each stage's wall time is recorded per tick. Each wrapper costs about 0.2 us, the "rest"
rows (the whole call minus its timed stages) include those costs. Prints per stage the
median and p99 [us] and the share of the call's median, then the loop's own per-part
times and the thread's CPU time per tick.

Run: ``nice .venv/bin/python scripts/profile_platform_tick.py --ticks 4000`` (and with
``STEWART_PURE_PYTHON=1`` for the numpy path). ``docs/fastpaths.md`` has the numbers.
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

import stewart.control.controllers.mpc as mpc_module
import stewart.control.controllers.mpc_affine as mpc_affine_module
import stewart.control.controllers.mpc_platform as mpc_platform_module
import stewart.control.observers.kalman_platform as kalman_platform_module
from stewart.control import fastpath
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

_pc = time.perf_counter
OBSERVER_STAGES = ("predict", "_correct", "_estimate", "_c_update")
CONTROLLER_STAGES = ("_servo_update", "_reference_rows", "_solve", "_remember_reference",
                     "_conclude", "_c_compute", "_c_qp_compute")
KERNELS = ("kf_step", "affine_check", "mpc_tick", "mpc_qp_data", "mpc_qp_finish")
SOLVER_STAGES = ("solve_kept", "solve", "kept_rows")


class _Timed:
    """A module stand-in whose kernels are timed (every other name passes through)."""

    def __init__(self, module, times: dict) -> None:
        self._module = module
        for name in KERNELS:
            if hasattr(module, name):
                setattr(self, name, _timer(times, f"C {name}", getattr(module, name)))

    def __getattr__(self, name):
        return getattr(self._module, name)


def _timer(times: dict, name: str, f):
    times.setdefault(name, [])

    def call(*args, **kwargs):
        t0 = _pc()
        try:
            return f(*args, **kwargs)
        finally:
            times[name].append(_pc() - t0)
    return call


def run(case: str, ticks: int) -> tuple[dict, dict, dict, dict]:
    """The closed loop of ``case`` with its stages timed: observer, controller, kernels, log."""
    obs_times: dict = {}
    ctl_times: dict = {}
    kernel_times: dict = {}
    modules = (mpc_module, mpc_affine_module, mpc_platform_module, kalman_platform_module)
    saved = [getattr(m, "FAST", None) for m in modules]
    if fastpath.FAST is not None:
        timed = _Timed(fastpath.FAST, kernel_times)
        for m in modules:
            if getattr(m, "FAST", None) is not None:
                m.FAST = timed
    try:
        params = load_params()
        make_observer, make_controller, reference = _cases()[case]
        observer, controller = make_observer(), make_controller()
        for name in OBSERVER_STAGES:
            if hasattr(observer, name):
                setattr(observer, name, _timer(obs_times, name, getattr(observer, name)))
        observer.update = _timer(obs_times, "whole update", observer.update)
        for name in CONTROLLER_STAGES:
            if hasattr(controller, name):
                setattr(controller, name, _timer(ctl_times, name, getattr(controller, name)))
        controller.compute = _timer(ctl_times, "whole compute", controller.compute)
        for name in SOLVER_STAGES:
            if hasattr(controller.solver, name):
                setattr(controller.solver, name, _timer(ctl_times, f"solver.{name}",
                                                        getattr(controller.solver, name)))
        plant = ReducedModelPlant(build_model(params), SensorSettings(
            noise=THESIS_MEASUREMENT_NOISE, seed=0))
        loop = ControlLoop(params, plant, observer, controller, reference)
        with frozen_gc():
            log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
    finally:
        for m, fast in zip(modules, saved, strict=True):
            if hasattr(m, "FAST"):
                m.FAST = fast
    return obs_times, ctl_times, kernel_times, log


def report(title: str, times: dict, whole: str | None = None) -> None:
    print(title)
    for name, values in times.items():
        v = np.array(values[10:]) * 1e6
        if len(v):
            line = (f"  {name:28s} calls {len(values):6d}  median {np.median(v):7.1f}  "
                    f"p99 {np.percentile(v, 99):7.1f}")
            if whole is not None:
                share = np.sum(v) / np.sum(np.array(times[whole][10:]) * 1e6) * 100
                line += f"  ({share:4.0f} % of the sum)"
            print(line)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--case", default="pkf_pmpc")
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"{args.case}: {args.ticks} ticks, unpaced closed loop; C fast paths: "
          f"{fastpath.status()}")
    obs, ctl, kernels, log = run(args.case, args.ticks)
    report("observer:", obs, "whole update")
    report("controller:", ctl, "whole compute")
    report("C kernels (inside the stages above):", kernels)
    for part in ("observer_time", "controller_time", "ik_time", "tick_time",
                 "tick_cpu_time"):
        if part in log:
            v = log[part][10:] * 1e6
            print(f"  loop: {part.removesuffix('_time'):12s} median {np.median(v):7.1f}  "
                  f"p99 {np.percentile(v, 99):7.1f}")
    print(f"load average {load:.2f} -> {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
