"""A/B on the serial link: the NMPC's one-call tick against its two phases, in turns.

Run: ``python scripts/ab_nmpc_hil.py [--turns 2] [--duration 4]``. ``stewart hil``'s
loop (:func:`stewart.hil.runner.run_hil`, the NMPC, its default Kalman filter) against
the platform emulator in a thread over a pseudo-terminal (``tests/hil/test_hil_e2e.py``'s
rig), the ball from (40, -30) mm to the centre; per run the link's latency (a
measurement's arrival to its command's write) and the loop's tick, median / p99 / max in
us, and where the ball ended. The one-call variant is the first implementation
(``tests/control/nmpc_reference.py``: the preparation inside ``compute``, before the
write); the two phases prepare between ``HilPlant.send`` and ``HilPlant.receive``.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

import stewart.hil.runner as runner
from stewart.control.ticklog import load_log
from stewart.hil.emulator.settings import EmulatorSettings
from stewart.params import load_params


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--turns", type=int, default=2)
    parser.add_argument("--duration", type=float, default=4.0)
    args = parser.parse_args(argv)
    tests = Path(__file__).resolve().parents[1] / "tests"
    sys.path[:0] = [str(tests / "hil"), str(tests / "control")]
    from nmpc_reference import ReferenceNMPC
    from test_hil_e2e import run

    params = load_params()
    make = runner.make_controller

    def one_call(name: str, *a: object, **k: object) -> object:
        return ReferenceNMPC() if name == "nmpc" else make(name, *a, **k)

    with tempfile.TemporaryDirectory() as tmp:
        for _ in range(args.turns):
            for variant, factory in (("one call", one_call), ("two phases", make)):
                runner.make_controller = factory
                result, report = run(params, Path(tmp), EmulatorSettings(ball=(0.04, -0.03)),
                                     controller="nmpc", duration=args.duration)
                log = load_log(Path(tmp) / "run.tlog")
                latency = log["link_latency"]
                us = 1e6 * latency[np.isfinite(latency)]
                tick = 1e6 * log["tick_time"]
                print(f"{variant:10s} {result.reason}: latency {np.median(us):.0f} / "
                      f"{np.percentile(us, 99):.0f} / {us.max():.0f}, tick "
                      f"{np.median(tick):.0f} / {np.percentile(tick, 99):.0f} / "
                      f"{tick.max():.0f} us; ball at "
                      f"({1e3 * report['ball'][0]:.2f}, {1e3 * report['ball'][1]:.2f}) mm")
    runner.make_controller = make
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
