"""The command line of ``stewart collect`` (:mod:`stewart.hil.calibrate_collect`).

Kept apart so that building the ``stewart`` parser imports nothing heavy.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

from stewart.exceptions import InputError

#: Exit codes (as ``stewart servo``'s): 0 collected, 2 bad input, 3 the link or device failed.
EXIT_DEVICE = 3


def _mark(text: str) -> tuple[float, float]:
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected X,Y in m") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise argparse.ArgumentTypeError(f"{text!r}: expected finite X,Y in m")
    return x, y


def configure(parser: argparse.ArgumentParser) -> None:
    """The command's arguments."""
    from stewart.hil.transport import add_link_arguments

    add_link_arguments(parser)
    parser.add_argument("--servo-map", default=None, metavar="FILE",
                        help="the servo map (default: the bundled one)")
    parser.add_argument("--design", default=None, metavar="FILE",
                        help="design.csv of stewart calibrate --design (tilt / pose rows)")
    parser.add_argument("--readings", default=None, metavar="FILE",
                        help="the instrument's readings by pose number (columns pose, "
                             "alpha_deg, beta_deg or x, y, z, alpha_deg, beta_deg, "
                             "gamma_deg); poses without one are asked for at a prompt")
    parser.add_argument("--out", required=True, metavar="FILE",
                        help="the data file to write (stewart calibrate reads it)")
    parser.add_argument("--level", type=int, default=0, metavar="N",
                        help="N level rows: the ball's own equilibrium search")
    parser.add_argument("--level-yaw-deg", type=float, default=5.0, metavar="DEG",
                        help="the level rows' yaws are random within +- this [deg]")
    parser.add_argument("--still-time", type=float, default=2.0, metavar="SECONDS",
                        help="how long the ball must stay put for a level row [s]")
    parser.add_argument("--film-mark", type=_mark, action="append", default=[],
                        metavar="X,Y", help="a film row at the mark X,Y [m] (repeatable)")
    parser.add_argument("--film-auto", action="store_true",
                        help="do not wait for Enter at the ball prompts (the ball is "
                             "placed by a script or an emulator)")
    parser.add_argument("--settle", type=float, default=0.5, metavar="SECONDS",
                        help="hold time at a designed pose before the reading [s]")


def run(args: argparse.Namespace) -> int:
    """Collect; print where the data went."""
    from dataclasses import replace

    from stewart.hil.calibrate_collect import (
        CollectSettings,
        Instrument,
        collect,
        read_design,
        read_readings,
    )
    from stewart.hil.errors import FirmwareFault, HandshakeFailed, LinkLost
    from stewart.hil.servo_map import load_servo_map
    from stewart.params import load_params

    params = load_params(args.params)
    design = read_design(args.design) if args.design else []
    if not (design or args.level or args.film_mark):
        raise InputError("nothing to collect: give --design, --level N or --film-mark X,Y")
    readings = read_readings(args.readings) if args.readings else {}
    settings = CollectSettings(port=args.port, baud=args.baud, settle=args.settle,
                               level=args.level, still_time=args.still_time,
                               level_yaw=math.radians(args.level_yaw_deg),
                               film_marks=tuple(args.film_mark))
    settings = replace(settings, hil=replace(settings.hil, boot_wait=args.boot_wait))

    def ask(text: str) -> str:
        if args.film_auto and not text.startswith("pose "):
            print(text, flush=True)
            return ""
        return input(text)

    try:
        result = collect(params, settings, design, Instrument(input, readings),
                         Path(args.out), ask=ask, servo_map=load_servo_map(args.servo_map))
    except HandshakeFailed as exc:
        print(f"stewart collect: {exc}", file=sys.stderr)
        return EXIT_DEVICE
    except (LinkLost, FirmwareFault) as exc:
        print(f"stewart collect: {exc}", file=sys.stderr)
        return EXIT_DEVICE
    print(f"{result.reason}: {len(result.data)} rows {result.data.counts()} -> "
          f"{result.written}")
    return 0 if result.ok else EXIT_DEVICE
