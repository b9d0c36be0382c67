"""A/B of the platform pair's tick: its numpy paths against its C paths, in one process.

The cases ``pkf_pmpc``, ``pkf_pmpc_qp_every_tick`` and ``platform_mpc_qp`` of ``stewart
bench control`` (closed loops on the reduced-model plant, unpaced, the garbage collector
frozen, as the bench runs them) in two variants, in turns (A B A B ...), so that both
meet the same machine load:

- ``numpy``: the platform Kalman filter's numpy predict and correct, the platform MPC's
  numpy servo update and its general (numpy) unconstrained tick: the paths these classes
  took before their C ticks (``_c_step``, ``_c_servo``, ``_c_tick`` switched off; the
  eq. 21 kernels, the QP tick's C assembly and the IK's C code stay on in both);
- ``c``: the C paths (``kf_step`` on the stacked command history, the servo update as one
  ``affine_check`` product, ``mpc_tick`` with the servo states as its tail).

Prints per case and variant the tick's wall time and its thread CPU time (median, p99,
max [us]) over all rounds, and the load average before and after.

Run: ``nice .venv/bin/python scripts/ab_platform_tick.py --ticks 3000 --rounds 3``.
``docs/fastpaths.md`` has the numbers.
"""

from __future__ import annotations

import argparse
import os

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

CASES = ("pkf_pmpc", "pkf_pmpc_qp_every_tick", "platform_mpc_qp")
VARIANTS = ("numpy", "c")


def run(case: str, variant: str, ticks: int, params, stewart) -> dict:
    """One closed loop of ``case`` in ``variant``; the log's arrays."""
    make_observer, make_controller, reference = _cases()[case]
    observer, controller = make_observer(), make_controller()
    if variant == "numpy":
        observer._c_step = False
        controller._c_servo = False
        controller._c_tick = controller._c_tick and controller._nx == 6
    plant = ReducedModelPlant(stewart, SensorSettings(noise=THESIS_MEASUREMENT_NOISE,
                                                      seed=0))
    loop = ControlLoop(params, plant, observer, controller, reference)
    with frozen_gc():
        return loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--cases", nargs="+", default=list(CASES))
    args = parser.parse_args()
    params = load_params()
    stewart = build_model(params)
    load = os.getloadavg()[0]
    times: dict = {(c, v): {"tick_time": [], "tick_cpu_time": [], "observer_time": [],
                            "controller_time": []}
                   for c in args.cases for v in VARIANTS}
    for _ in range(args.rounds):
        for case in args.cases:
            for variant in VARIANTS:
                log = run(case, variant, args.ticks, params, stewart)
                for part, values in times[case, variant].items():
                    values.append(log[part][10:])
    print(f"{args.rounds} rounds x {args.ticks} ticks per case and variant, unpaced, in "
          "turns; microseconds")
    print(f"{'case':24s}{'variant':8s}{'part':12s}{'median':>8s}{'p99':>8s}{'max':>8s}")
    for (case, variant), parts in times.items():
        for part, values in parts.items():
            v = np.concatenate(values) * 1e6
            print(f"{case:24s}{variant:8s}{part.removesuffix('_time'):12s}"
                  f"{np.median(v):8.1f}{np.percentile(v, 99):8.1f}{v.max():8.0f}")
    print(f"load average {load:.2f} -> {os.getloadavg()[0]:.2f}")


if __name__ == "__main__":
    main()
