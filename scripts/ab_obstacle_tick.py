"""A/B of the obstacle MPC's tick against an earlier version of its module, in one process.

``--before FILE``: an earlier ``control/controllers/obstacle.py`` (for example ``git show
014cd44:control/controllers/obstacle.py > /tmp/obstacle_before.py``), loaded beside the
installed one. The cases ``kf_obstacle_mpc`` and ``kf_obstacle_mpc_detour`` of ``stewart
bench control`` (Kalman filter, the hopping set points, the reduced plant with the thesis's
noise) run with the earlier class (``before``) and the installed one (``now``), in turns
(the order swapped every round), with the machine floor in every round; back to back, or
on the 5 ms grid with ``--paced``. Prints per case and variant the controller's and the
whole tick's wall time, the tick's ratio to the floor's and the tick's CPU time (median /
p99 / max [us]), the QP ticks and the fallbacks. ``docs/qp.md`` has the numbers.

``--paired``: one closed loop per case in which every tick computes both controllers on
the same estimate, reference and plate angles (the order swapped every tick), each timed
on the thread's clock; the installed one drives the plant. Both then meet the same load
tick by tick (their own plans evolve apart only where their solutions differ). Prints
per case each variant's controller CPU time over all ticks and over the ticks on which
it solved a QP, and the largest difference of their commands.

Run: ``nice .venv/bin/python scripts/ab_obstacle_tick.py --before /tmp/obstacle_before.py
--ticks 4000 --repeats 3 [--paced] [--paired]``.
"""

from __future__ import annotations

import argparse
import dataclasses
import importlib.util
import os
import sys
import time
from pathlib import Path

import numpy as np

from stewart.bench import timing_stats
from stewart.control.loop import ControlLoop
from stewart.control.realtime import frozen_gc
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import PacedPlant, _cases, machine_floor
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)

VARIANTS = ("before", "now")
STATS = ("median_us", "p99_us", "max_us")


def load_before(path: Path):
    """The earlier module, imported under a name of its own."""
    name = "stewart.control.controllers._obstacle_before"
    spec = importlib.util.spec_from_file_location(name, path)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


def controller(case: str, variant: str, before):
    now = _cases()[case][1]()
    if variant == "now":
        return now
    obstacle = before.ObstacleSettings(**dataclasses.asdict(now.obstacle))
    return before.ObstacleMPC(obstacle=obstacle, use_disturbance=now.uses_disturbance)


def run(case: str, variant: str, before, ticks: int, paced: bool) -> dict:
    observer_cls, _, reference = _cases()[case]
    params = load_params()
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    if paced:
        plant = PacedPlant(plant, plant.control_dt)
    loop = ControlLoop(params, plant, observer_cls(), controller(case, variant, before),
                       reference)
    with frozen_gc():
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
    return {"controller": log["controller_time"], "tick": log["tick_time"],
            "cpu": log["tick_cpu_time"], "qp": int(np.sum(log["iterations"] > 0)),
            "fallbacks": int(np.sum(~np.asarray(log["controller_ok"], bool)))}


class Paired:
    """Both controllers on every tick, in turns first; the second one's output is used."""

    def __init__(self, first, second) -> None:
        self.pair, self.k = (first, second), 0
        self.cpu: tuple[list, list] = ([], [])
        self.qp: tuple[list, list] = ([], [])
        self.diff: list[float] = []

    def reset(self) -> None:
        for c in self.pair:
            c.reset()

    def compute(self, estimate, reference, plate_angles):
        outs = [None, None]
        order = (0, 1) if self.k % 2 == 0 else (1, 0)
        self.k += 1
        for i in order:
            c0 = time.thread_time()
            outs[i] = self.pair[i].compute(estimate, reference, plate_angles)
            self.cpu[i].append(time.thread_time() - c0)
            self.qp[i].append(outs[i].iterations > 0)
        self.diff.append(float(np.max(np.abs(outs[0].plate_rates - outs[1].plate_rates))))
        return outs[1]


def paired(case: str, before, ticks: int, paced: bool) -> None:
    observer_cls, _, reference = _cases()[case]
    params = load_params()
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    if paced:
        plant = PacedPlant(plant, plant.control_dt)
    pair = Paired(controller(case, "before", before), controller(case, "now", before))
    loop = ControlLoop(params, plant, observer_cls(), pair, reference)
    with frozen_gc():
        loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05))
    for i, variant in enumerate(VARIANTS):
        cpu, qp = np.array(pair.cpu[i]) * 1e6, np.array(pair.qp[i])
        print(f"{case:24s} {variant:7s} controller CPU {_fmt(timing_stats(cpu / 1e6)):>20s}"
              f"  on its {qp.sum():5d} QP ticks {_fmt(timing_stats(cpu[qp] / 1e6)):>20s}")
    print(f"{case:24s} largest command difference {max(pair.diff):.1e} rad/s")


def _fmt(stats: dict) -> str:
    return " / ".join(f"{stats[s]:.0f}" for s in STATS)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--before", type=Path, required=True)
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--paced", action="store_true")
    parser.add_argument("--cases", nargs="+",
                        default=["kf_obstacle_mpc", "kf_obstacle_mpc_detour"])
    parser.add_argument("--paired", action="store_true")
    args = parser.parse_args()
    before = load_before(args.before)
    if args.paired:
        load = [os.getloadavg()[0]]
        how = "paced on the 5 ms grid" if args.paced else "back to back"
        print(f"{args.ticks} ticks per case, paired, {how}; microseconds")
        for case in args.cases:
            paired(case, before, args.ticks, args.paced)
        load.append(os.getloadavg()[0])
        print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; "
              f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
        return
    runs = {(c, v): [] for c in args.cases for v in VARIANTS}
    floors, load = [], [os.getloadavg()[0]]
    for k in range(args.repeats):
        floors.append(machine_floor(args.ticks, args.paced))
        for case in args.cases:
            for variant in (VARIANTS if k % 2 == 0 else VARIANTS[::-1]):
                runs[(case, variant)].append(run(case, variant, before, args.ticks,
                                                 args.paced))
        load.append(os.getloadavg()[0])
    floor = {s: float(np.median([f["tick"][s] for f in floors])) for s in STATS}
    how = "paced on the 5 ms grid" if args.paced else "back to back"
    print(f"{args.ticks} ticks x {args.repeats} rounds, {how}; floor {_fmt(floor)} us")
    print(f"{'case':24s} {'variant':7s} {'controller':>20s} {'tick':>20s} {'tick / floor':>18s}"
          f" {'tick CPU':>20s} {'QP ticks':>8s} {'fallbacks':>9s}")
    for case in args.cases:
        for variant in VARIANTS:
            rr = runs[(case, variant)]
            ctl, tick, cpu = (timing_stats(np.concatenate([r[part] for r in rr]))
                              for part in ("controller", "tick", "cpu"))
            ratio = " / ".join(f"{tick[s] / floor[s]:.2f}" for s in STATS)
            print(f"{case:24s} {variant:7s} {_fmt(ctl):>20s} {_fmt(tick):>20s} {ratio:>18s}"
                  f" {_fmt(cpu):>20s} {sum(r['qp'] for r in rr):8d}"
                  f" {sum(r['fallbacks'] for r in rr):9d}")
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; {os.cpu_count()} CPUs; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
