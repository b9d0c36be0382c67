"""A/B in one process: the NMPC's one-call tick against its two phases, in turns.

Run: ``python scripts/ab_nmpc_tick.py [--turns 4] [--ticks 1500] [--reference jumps]
[--paced]``. Each turn runs the same closed loop (Kalman filter, the reduced-model plant
with the thesis's noise, the square or the jumps of ``stewart bench control``) first
with the first implementation (``tests/control/nmpc_reference.py``: the preparation
inside ``compute``, before the command) and then with :class:`NMPC` (its preparation
after the command, the loop's ``prepare()`` hook), and pools the turns' ticks; it prints
per variant the tick (measurement to command: wall and thread CPU), the preparation after
the command, and the period's CPU (their sum), median / p99 / max in us, and the largest
difference of the two variants' commands.
"""

from __future__ import annotations

import argparse
import gc
import sys
from pathlib import Path

import numpy as np

from stewart.control.controllers.nmpc import NMPC
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Square
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import PacedPlant, _Hopping
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turns", type=int, default=4)
    parser.add_argument("--ticks", type=int, default=1500)
    parser.add_argument("--reference", choices=("square", "jumps"), default="jumps")
    parser.add_argument("--paced", action="store_true", help="ticks on the 5 ms grid")
    args = parser.parse_args(argv)
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "control"))
    from nmpc_reference import ReferenceNMPC

    params = load_params()
    stewart = build_model(params)
    variants = {"one call": ReferenceNMPC, "two phases": NMPC}
    pooled: dict[str, dict[str, list]] = {name: {} for name in variants}
    worst = 0.0
    for _ in range(args.turns):
        rates = []
        for name, cls in variants.items():
            plant = ReducedModelPlant(stewart, SensorSettings(noise=THESIS_MEASUREMENT_NOISE,
                                                              seed=0))
            if args.paced:
                plant = PacedPlant(plant, plant.control_dt)
            reference = (_Hopping() if args.reference == "jumps"
                         else Square(side=0.1, side_time=1.0))
            loop = ControlLoop(params, plant, KalmanFilter(), cls(), reference)
            gc.freeze()
            gc.disable()
            log = loop.run(args.ticks * 0.005, ball=(0.05, -0.05)).arrays()
            gc.enable()
            parts = {"tick": log["tick_time"], "tick CPU": log["tick_cpu_time"],
                     "preparation CPU": log["prepare_cpu_time"],
                     "period CPU": log["tick_cpu_time"] + log["prepare_cpu_time"]}
            for part, values in parts.items():
                pooled[name].setdefault(part, []).append(values[1:])   # (not the first)
            rates.append(log["plate_rates"])
        worst = max(worst, float(np.abs(rates[0] - rates[1]).max()))
    print(f"{args.turns} turns x {args.ticks} ticks, {args.reference}, "
          f"{'paced' if args.paced else 'back to back'} (the first tick of each run left "
          "out: it prepares inside compute); us, median / p99 / max")
    for name, parts in pooled.items():
        cells = []
        for part, chunks in parts.items():
            us = 1e6 * np.concatenate(chunks)
            cells.append(f"{part} {np.median(us):.0f} / {np.percentile(us, 99):.0f} / "
                         f"{us.max():.0f}")
        print(f"{name:11s} " + "; ".join(cells))
    print(f"largest difference of the commanded rates: {worst:.2e} rad/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
