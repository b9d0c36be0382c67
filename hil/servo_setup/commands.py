"""``stewart servo``: the servo set-up over the serial link (docs/servo_setup.md).

Interactive (a terminal, no action flags)::

    stewart servo --port /dev/ttyACM0 --boot-wait 2 --write my_servos.toml

Scripted (actions from flags, then ``--write``; or a script file, see
:mod:`stewart.hil.servo_setup.script`)::

    stewart servo --port /dev/pts/N --servo 3 --angle-deg 5 --hold 2
    stewart servo --port /dev/pts/N --zero 3=4.5 --sign 3=-1 --write my_servos.toml
    stewart servo --port /dev/pts/N --script setup.txt --write my_servos.toml

Degrees only in flags whose names end in ``-deg`` and in the ``N=DEG`` of ``--zero``.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

from stewart.cli.app import Command, Registry

#: ``stewart servo``'s exit codes (as ``stewart hil``'s).
SERVO_EXIT_CODES = """exit codes:
  0  done as asked (the actions, q, or SIGINT / SIGTERM); the plate was levelled in the
     map found so far and the servos disabled
  2  bad input: a flag, a script line, a port that cannot be opened, a move the fail-safe
     held (a limit, a pose that does not assemble), no terminal for the interactive form
  3  the device or the link failed (start-up, FAULT, the link lost)"""

#: The interactive form's map file when ``--write`` is not given.
DEFAULT_WRITE = "servo_map.toml"


def _configure(parser: argparse.ArgumentParser) -> None:
    parser.epilog = SERVO_EXIT_CODES
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    from stewart.hil.transport import add_link_arguments

    add_link_arguments(parser)
    parser.add_argument("--servo-map", default=None, metavar="FILE",
                        help="the map to start from (scale, firmware limits, signs and "
                             "zeros so far); default hil/firmware_default.toml")
    parser.add_argument("--watchdog-ms", type=float, default=20.0,
                        help="no measurement for this long -> hold, then level [ms]")
    scripted = parser.add_argument_group(
        "scripted form (any of these: no keys; in this order: --script, the move, --sign, "
        "--zero, --write, then --hold)")
    scripted.add_argument("--script", default=None, metavar="FILE",
                          help="actions, one a line: servo N, angle DEG, up [N], down [N], "
                               "step DEG, finer, coarser, sign S, flip, zero [DEG], hold S, "
                               "write FILE")
    scripted.add_argument("--servo", type=int, default=None, metavar="N",
                          help="the servo (1-6) that --angle-deg moves")
    scripted.add_argument("--angle-deg", type=float, default=None, metavar="DEG",
                          help="move --servo to this firmware angle [deg] and hold it "
                               "(the others hold)")
    scripted.add_argument("--sign", action="append", default=None, metavar="N=S",
                          help="servo N's sign, +1 or -1 (repeatable)")
    scripted.add_argument("--zero", action="append", default=None, metavar="N[=DEG]",
                          help="servo N's zero: its present angle (N) or DEG, the firmware "
                               "angle with the arm horizontal (repeatable)")
    scripted.add_argument("--hold", type=float, default=None, metavar="SECONDS",
                          help="keep the last pose this long before levelling (default 0; "
                               "with --angle-deg: until Ctrl-C)")
    parser.add_argument("--write", default=None, metavar="FILE",
                        help="write the servo map found (scripted: at the end, and a script's "
                             f"bare 'write'; interactive: the w key, default {DEFAULT_WRITE})")
    parser.add_argument("--settle-ms", type=float, default=100.0,
                        help="hold after each scripted move before the next action [ms]")
    parser.add_argument("--json", action="store_true", help="print the result as JSON")


def _run(args: argparse.Namespace) -> int:
    from stewart.exceptions import InputError
    from stewart.hil.errors import HandshakeFailed
    from stewart.hil.failsafe import FailSafeSettings
    from stewart.hil.plant import HilSettings
    from stewart.hil.servo_map import load_servo_map
    from stewart.hil.servo_setup.runner import SetupSettings, run_actions, run_servo_setup
    from stewart.hil.servo_setup.script import flag_actions, read_script
    from stewart.hil.servo_setup.terminal import KeyReader, interactive
    from stewart.params import load_params

    params = load_params(args.params)
    scripted = any(v is not None for v in (args.script, args.servo, args.angle_deg,
                                            args.sign, args.zero, args.hold))
    if args.hold is not None and not (0.0 <= args.hold <= 3600.0 or args.hold == math.inf):
        raise InputError(f"--hold = {args.hold:g} s: allowed [0, 3600] s or inf")
    settings = SetupSettings(
        port=args.port, baud=args.baud, settle=args.settle_ms * 1e-3,
        hil=HilSettings(failsafe=FailSafeSettings(watchdog_timeout=args.watchdog_ms * 1e-3,
                                                  verify_all=True),
                        boot_wait=args.boot_wait))
    servo_map = load_servo_map(args.servo_map)
    keys = None
    if scripted:
        actions = read_script(args.script) if args.script else []
        actions += flag_actions(args.servo, args.angle_deg, args.sign, args.zero, args.write)
        hold = args.hold if args.hold is not None else (
            math.inf if args.angle_deg is not None else 0.0)
        drive = run_actions(actions, hold)
    else:
        try:
            stdin = sys.stdin.fileno()
        except (OSError, ValueError):  # no file behind standard input
            stdin = -1
        keys = KeyReader(stdin)
        drive = interactive(keys, sys.stdout)

    def prepared(run, stop):
        run.setup.write_path = Path(args.write or DEFAULT_WRITE)
        return drive(run, stop)

    try:
        if keys is not None:
            with keys:
                result = run_servo_setup(params, settings, prepared, servo_map)
        else:
            result = run_servo_setup(params, settings, prepared, servo_map)
    except HandshakeFailed as exc:
        print(f"stewart servo: start-up failed ({exc.stage}): {exc}; the servos were not "
              "enabled", file=sys.stderr)
        return 3
    if args.json:
        print(json.dumps({"reason": result.reason, "ok": result.ok, "servos": result.servos,
                          "written": [str(p) for p in result.written],
                          "summary": result.summary}))
    else:
        print(f"\n{result.reason}; plate levelled, servos off")
        for row in result.servos:
            print(f"servo {row['servo']}: sign {row['sign']:+d}, zero {row['zero_deg']:+.2f} deg"
                  f"{'' if row['zeroed'] else ' (not taken)'}")
        for p in result.written:
            print(f"servo map: {p}")
    if not result.ok:
        print(f"stewart servo: {result.reason}", file=sys.stderr)
    return 0 if result.ok else 3


def register(registry: Registry) -> None:
    """Register ``stewart servo``."""
    registry.add(Command(("servo",), "find each servo's sign and zero over the serial link "
                         "(keys or a script) and write the servo map", _configure, _run))
