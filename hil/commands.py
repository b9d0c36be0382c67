"""Subcommands owned by :mod:`hil`: ``stewart hil``, ``emulate``, ``collect``, ``bench hil``.

Two terminals::

    stewart emulate --pty                 # prints "PTY /dev/pts/N"
    stewart hil --port /dev/pts/N --controller offset-free-mpc --reference square

Degrees only in flags whose names end in ``-deg``.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from pathlib import Path

from stewart.cli.app import Command, Registry
from stewart.cli.options import add_vector_option
from stewart.exceptions import InputError
from stewart.hil import collect_command

#: ``--faults all``: every fault at once, the mix the end-to-end test uses.
ALL_FAULTS = ("corrupt=0.02,drop=0.02,garbage=0.02,jitter=0.0005,outlier=0.01,"
              "blackout=2.0:0.1,lift=4.0:0.15")


def _params(args: argparse.Namespace):
    from stewart.params import load_params

    return load_params(args.params)


def parse_faults(specs: list[str] | None):
    """``NAME=VALUE`` items (comma-separated or repeated) -> :class:`FaultSettings`.

    Names: corrupt, drop, garbage, outlier (probabilities), outlier_size [m], jitter [s],
    blackout=START:DURATION and lift=START:DURATION [s] (repeatable); ``all`` is
    :data:`ALL_FAULTS`.
    """
    from stewart.hil.emulator.settings import FaultSettings

    values: dict = {"blackouts": [], "lifts": []}
    items = [i for spec in specs or [] for i in spec.split(",") if i.strip()]
    expanded = []
    for item in items:
        expanded.extend(ALL_FAULTS.split(",") if item.strip() == "all" else [item])
    for item in expanded:
        name, sep, value = item.strip().partition("=")
        if name not in ("corrupt", "drop", "garbage", "outlier", "outlier_size", "jitter",
                        "blackout", "lift"):
            raise InputError(f"fault {name!r}: allowed corrupt, drop, garbage, jitter, "
                             "outlier, outlier_size, blackout, lift (or 'all')")
        try:
            if not sep:
                raise ValueError
            if name in ("blackout", "lift"):
                start, length = (float(v) for v in value.split(":"))
                if not (math.isfinite(start) and math.isfinite(length)):
                    raise ValueError
                values[name + "s"].append((start, length))
            else:
                values[name] = float(value)
                if not math.isfinite(values[name]):
                    raise ValueError
        except ValueError:
            raise InputError(f"fault {item!r}: expected NAME=VALUE with a finite number "
                             "(blackout/lift: NAME=START:DURATION in s)") from None
    values["blackouts"] = tuple(values["blackouts"])
    values["lifts"] = tuple(values["lifts"])
    return FaultSettings(**values)


# -- stewart hil ----------------------------------------------------------------------------
#: ``stewart hil``'s exit codes (its --help epilog and the README list them).
HIL_EXIT_CODES = """exit codes:
  0  the run ended as asked: its --duration, or SIGINT / SIGTERM (plate levelled, servos
     disabled, log complete)
  1  an error in the PC's own code (a traceback; the plate was levelled and the servos
     disabled first)
  2  bad input: a flag, a port that cannot be opened, a baud rate below the line budget
  3  the device or the link failed: no or a refused acknowledgement, no sane
     measurements at start-up, the firmware reported FAULT or switched its servos off
     (e.g. its own watchdog), the link was lost; the message says which
  130 a second Ctrl-C (the exit path still levelled the plate and disabled the servos)"""

#: Exit code of ``stewart hil`` when the device or the link failed.
EXIT_DEVICE = 3


def _configure_hil(parser: argparse.ArgumentParser) -> None:
    from stewart.control.factory import CONTROLLERS, OBSERVERS, QP_SOLVERS, REFERENCES

    parser.epilog = HIL_EXIT_CODES
    parser.formatter_class = argparse.RawDescriptionHelpFormatter

    from stewart.hil.transport import add_link_arguments

    add_link_arguments(parser)
    from stewart.hil.experiments import EXPERIMENTS

    parser.add_argument("--experiment", choices=list(EXPERIMENTS), default=None,
                        help="one of the thesis's hardware experiments (docs/hil.md): sets "
                             "the controller, observer, reference and duration (flags given "
                             "here win), prints its metrics beside the thesis's and writes "
                             "them beside the log (.metrics.json)")
    parser.add_argument("--controller", choices=CONTROLLERS, default=None,
                        help="default: the experiment's, offset-free-mpc without one")
    parser.add_argument("--observer", choices=sorted(OBSERVERS), default=None,
                        help="default: the experiment's, kf without one")
    parser.add_argument("--reference", choices=REFERENCES, default=None,
                        help="the reference (default: the experiment's, else the settings "
                             "file's [reference].kind, center without a file)")
    add_vector_option(parser, "--point", count=2, default=None, metavar="X,Y",
                      help="setpoint / move target [m] (default: the settings file's, "
                           "0.03,0.03)")
    parser.add_argument("--side", type=float, default=None,
                        help="square side [m] (default: the settings file's, 0.1)")
    parser.add_argument("--side-time", type=float, default=None,
                        help="time per side [s] (default: the settings file's, 1)")
    parser.add_argument("--settings", default=None, metavar="FILE",
                        help="control settings file (TOML, docs/settings.md): gains, weights, "
                             "horizons, bounds, the keep-out circle, the reference; flags "
                             "given here win over it")
    parser.add_argument("--duration", type=float, default=None,
                        help="run length [s] (default: the experiment's, 30 without one)")
    parser.add_argument("--delay-compensation", action="store_true",
                        help="thesis VI-A: plan for the next state, send on the next "
                             "measurement's arrival")
    parser.add_argument("--servo-map", default=None, metavar="FILE",
                        help="firmware servo mapping (TOML); default hil/firmware_default.toml")
    parser.add_argument("--log", default=None, metavar="FILE.tlog",
                        help="log file (default hil_logs/run-<UTC time>.tlog); "
                             "an .npz is written next to it on a clean exit")
    parser.add_argument("--no-log", action="store_true", help="write no log")
    parser.add_argument("--watchdog-ms", type=float, default=20.0,
                        help="no valid measurement for this long -> hold, then level [ms]")
    parser.add_argument("--deadline-ms", type=float, default=4.0,
                        help="a tick later than this counts as a miss [ms]")
    parser.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                        help="SCHED_FIFO priority of the loop thread, 1-99 (needs root or "
                             "CAP_SYS_NICE; default 0: off)")
    parser.add_argument("--busy-wait", action="store_true",
                        help="poll the port instead of sleeping between measurements: the "
                             "loop keeps its core and its caches (not with --realtime)")
    parser.add_argument("--qp-solver", choices=QP_SOLVERS, default=None,
                        help="the MPCs' QP backend (default: proxsuite for mpc and "
                             "offset-free-mpc, daqp for obstacle-mpc)")
    parser.add_argument("--view", nargs="?", type=int, const=0, default=None, metavar="PORT",
                        help="serve a live view (scene and plots) in the browser, on PORT "
                             "(default: any free port); docs/live_view.md")
    parser.add_argument("--quiet", action="store_true", help="no live status line")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _run_hil(args: argparse.Namespace) -> int:
    import datetime as dt

    from stewart.control.settings_file import load_settings
    from stewart.hil.experiments import experiment, jsonable, run_experiment
    from stewart.hil.failsafe import FailSafeSettings
    from stewart.hil.plant import HilSettings
    from stewart.hil.runner import RunSettings, run_hil
    from stewart.hil.servo_map import load_servo_map

    params = _params(args)
    control = load_settings(args.settings)
    ref = control.reference
    exp = experiment(args.experiment) if args.experiment else None
    reference = args.reference or (exp.reference if exp else None) or ref.kind
    log = None
    if not args.no_log:
        stamp = dt.datetime.now(dt.UTC).strftime("%Y%m%dT%H%M%S")
        log = Path(args.log) if args.log else Path("hil_logs") / f"run-{stamp}.tlog"
    settings = RunSettings(
        port=args.port, baud=args.baud,
        controller=args.controller or (exp.controller if exp else "offset-free-mpc"),
        observer=args.observer or (exp.observer if exp else "kf"),
        reference=reference, point=tuple(args.point or ref.point),
        side=ref.side if args.side is None else args.side,
        side_time=ref.side_time if args.side_time is None else args.side_time,
        duration=(exp.duration if exp else 30.0) if args.duration is None else args.duration,
        control=control,
        delay_compensation=args.delay_compensation, log=log,
        deadline=args.deadline_ms * 1e-3, realtime=args.realtime, qp_solver=args.qp_solver,
        busy_wait=args.busy_wait, view=args.view,
        hil=HilSettings(failsafe=FailSafeSettings(watchdog_timeout=args.watchdog_ms * 1e-3),
                        boot_wait=args.boot_wait))
    from stewart.hil.errors import HandshakeFailed

    status = None if args.quiet else sys.stderr
    done = None
    try:
        if exp is None:
            result = run_hil(params, settings, load_servo_map(args.servo_map), status=status)
        else:
            done = run_experiment(params, settings, exp, load_servo_map(args.servo_map),
                                  own_observer=args.observer is None,
                                  own_reference=args.reference is None, status=status)
            result = done.run
    except HandshakeFailed as exc:  # the device's failure, not the user's input
        print(f"stewart hil: start-up failed ({exc.stage}): {exc}; the servos were not "
              "enabled", file=sys.stderr)
        return EXIT_DEVICE
    if args.json:
        extra = {} if done is None else {"experiment": exp.name, "metrics": jsonable(done.metrics)}
        print(json.dumps({**result.summary, "logs": [str(p) for p in result.log_paths],
                          **extra}))
    else:
        lat = result.summary["latency"]
        print(f"{result.reason}: {result.summary['loop_ticks']} ticks, latency median "
              f"{lat.get('median_us', math.nan):.0f} us, p99 {lat.get('p99_us', math.nan):.0f}"
              f" us, max {lat.get('max_us', math.nan):.0f} us, misses {lat['misses']}, "
              f"timeouts {lat['timeouts']}; watchdog trips "
              f"{result.summary['watchdog']['trips']}")
        for p in result.log_paths:
            print(f"log: {p}")
        if done is not None:
            print(done.table, end="")
            if done.metrics_path is not None:
                print(f"metrics: {done.metrics_path}")
    if not result.ok:
        print(f"stewart hil: {result.reason}", file=sys.stderr)
    return 0 if result.ok else EXIT_DEVICE


# -- stewart emulate ------------------------------------------------------------------------
def _configure_emulate(parser: argparse.ArgumentParser) -> None:
    where = parser.add_mutually_exclusive_group()
    where.add_argument("--pty", action="store_true",
                       help="open a pseudo-terminal and print its path (the default)")
    where.add_argument("--port", default=None,
                       help="serve on an existing serial device or pyserial URL instead")
    parser.add_argument("--model", choices=("reduced", "full"), default="reduced",
                        help="ball model: exact reduced (fast, default) or full Pinocchio")
    add_vector_option(parser, "--ball", count=2, default=(0.03, -0.02), metavar="X,Y",
                      help="the ball's start position on the film [m]")
    parser.add_argument("--noise", type=float, default=0.0,
                        help="measurement noise per axis [m] (thesis: 2.5e-3)")
    add_vector_option(parser, "--base-tilt-deg", count=2, default=(0.0, 0.0),
                      metavar="TX,TY", help="base tilt about x and y [deg]")
    add_vector_option(parser, "--servo-offsets-deg", count=6, default=None,
                      metavar="D1,...,D6", help="the servos' true zero offsets [deg]")
    parser.add_argument("--faults", action="append", default=None, metavar="SPEC",
                        help="faults to inject: NAME=VALUE[,...] with corrupt, drop, garbage, "
                             "outlier (probabilities), outlier_size [m], jitter [s], "
                             "blackout=START:DURATION, lift=START:DURATION [s]; or 'all' "
                             f"({ALL_FAULTS})")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--duration", type=float, default=None,
                        help="stop after this long [s] (default: until SIGINT/SIGTERM)")
    parser.add_argument("--servo-map", default=None, metavar="FILE",
                        help="the firmware's servo mapping (TOML)")
    add_vector_option(parser, "--hidden-sign", count=6, default=None, metavar="S1,...,S6",
                      help="the servos' true signs, +1 or -1, replacing the map's (a platform "
                           "not set up yet: docs/servo_setup.md)")
    add_vector_option(parser, "--hidden-zero-deg", count=6, default=None,
                      metavar="D1,...,D6", help="the servos' true zeros: the firmware angle "
                      "with each arm horizontal [deg], replacing the map's")
    parser.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                        help="SCHED_FIFO priority of the emulator (needs root or "
                             "CAP_SYS_NICE; default 0: off)")
    parser.add_argument("--report", default=None, metavar="FILE.json",
                        help="write the final report here (default: print it as JSON)")
    parser.add_argument("--view", nargs="?", type=int, const=0, default=None, metavar="PORT",
                        help="serve a live view of the emulated platform (its true ball, "
                             "the measurement it sends, the plate) on PORT (default: any "
                             "free port); docs/live_view.md")


def _check_option(option: str, value: float, low: float, high: float, unit: str,
                  open_low: bool = False, open_high: bool = False, where: str = "") -> None:
    """Raise :class:`InputError` unless ``low <= value <= high`` (``<`` where open)."""
    ok = (math.isfinite(value) and (value > low if open_low else value >= low)
          and (value < high if open_high else value <= high))
    if not ok:
        interval = f"{'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"
        raise InputError(f"{option} = {value:g} {unit}: allowed a finite number in {interval} "
                         f"{unit}{where}")


def check_emulate_args(args: argparse.Namespace, params) -> None:
    """The numeric options of ``stewart emulate``, checked before anything starts.

    Raises:
        InputError: the option, its value and the allowed range (exit code 2).
    """
    half = params.touch_film_half_size
    for axis, (name, v) in enumerate(zip("xy", args.ball, strict=True)):
        _check_option(f"--ball {name}", v, -half[axis], half[axis], "m",
                      where=" (on the touch film)")
    if args.duration is not None:
        _check_option("--duration", args.duration, 0.0, 1e7, "s", open_low=True)
    _check_option("--noise", args.noise, 0.0, 0.01, "m")
    limit = math.degrees(0.1)  # EmulatorSettings: |tilt|, |offset| < 0.1 rad
    for k, v in enumerate(args.base_tilt_deg):
        _check_option(f"--base-tilt-deg {'xy'[k]}", v, -limit, limit, "deg", open_low=True,
                      open_high=True)
    for k, v in enumerate(args.servo_offsets_deg or ()):
        _check_option(f"--servo-offsets-deg servo {k + 1}", v, -limit, limit, "deg",
                      open_low=True, open_high=True)
    if not 0 <= args.seed < 2**32:
        raise InputError(f"--seed = {args.seed}: allowed an integer in [0, 2^32)")
    if not 0 <= args.realtime <= 99:
        raise InputError(f"--realtime = {args.realtime}: allowed 0 (off) or 1 .. 99")
    if args.view is not None and not 0 <= args.view <= 65535:
        raise InputError(f"--view = {args.view}: allowed an HTTP port 0 (any) .. 65535")


def _run_emulate(args: argparse.Namespace) -> int:
    import os

    from stewart.hil.emulator.device import PlatformEmulator
    from stewart.hil.emulator.settings import EmulatorSettings
    from stewart.hil.emulator.terminal import open_pty
    from stewart.hil.servo_map import load_servo_map
    from stewart.hil.transport import Link, open_port

    params = _params(args)
    check_emulate_args(args, params)
    offsets = tuple(math.radians(v) for v in (args.servo_offsets_deg or (0.0,) * 6))
    settings = EmulatorSettings(
        model=args.model, noise=args.noise,
        base_tilt=tuple(math.radians(v) for v in args.base_tilt_deg),
        servo_offsets=offsets, ball=tuple(args.ball), seed=args.seed,
        faults=parse_faults(args.faults))
    from stewart.hil.emulator.truth import hidden_map

    servo_map = hidden_map(load_servo_map(args.servo_map), args.hidden_sign,
                           args.hidden_zero_deg)
    emulator = PlatformEmulator(params, servo_map, settings)
    feed = None
    if args.view is not None:
        from stewart.hil.live_feed import LiveFeed

        feed = LiveFeed(params, port=args.view, title="stewart emulate", labels={
            "measurement": "true ball", "estimate": "measurement sent", "reference": None,
            "tick": "emulator work per period"})
    if args.realtime:
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.realtime))
        except (OSError, AttributeError) as exc:
            print(f"stewart emulate: no real-time priority ({exc})", file=sys.stderr)
    slave = None
    try:
        if args.port:
            port = open_port(args.port)
            print(f"PORT {args.port}", flush=True)
        else:
            port, path, slave = open_pty()
            print(f"PTY {path}", flush=True)
    except BaseException:
        if feed is not None:
            feed.close()
        raise
    if feed is not None:
        print(f"live view: {feed.url}", flush=True)
    stop = threading.Event()
    handlers = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        report = emulator.serve(Link(port), args.duration, stop.is_set, feed=feed)
    finally:
        if feed is not None:
            feed.close()
        for sig, h in handlers.items():
            signal.signal(sig, h)
        port.close()
        if slave is not None:
            os.close(slave)
    text = json.dumps(report)
    if args.report:
        Path(args.report).write_text(text + "\n")
    else:
        print(f"REPORT {text}", flush=True)
    return 0


# -- stewart bench hil ----------------------------------------------------------------------
def _configure_bench(parser: argparse.ArgumentParser) -> None:
    from stewart.control.factory import CONTROLLERS, OBSERVERS

    parser.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    parser.add_argument("--controller", choices=CONTROLLERS, default="offset-free-mpc")
    parser.add_argument("--observer", choices=sorted(OBSERVERS), default="kf")
    parser.add_argument("--reference", default="square")
    parser.add_argument("--delay-compensation", action="store_true")
    parser.add_argument("--model", choices=("reduced", "full"), default="reduced",
                        help="the emulator's ball model")
    parser.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                        help="SCHED_FIFO priority of the loop thread (0: off)")
    parser.add_argument("--busy-wait", action="store_true",
                        help="the loop polls the port instead of sleeping between "
                             "measurements (not with --realtime)")
    parser.add_argument("--view", nargs="?", type=int, const=0, default=None, metavar="PORT",
                        help="serve the live view during the run (docs/live_view.md)")
    parser.add_argument("--out", default="reports/bench_hil", metavar="DIR",
                        help="folder for latency.png and summary.json")
    parser.add_argument("--json", action="store_true", help="print the summary as JSON")


def _run_bench(args: argparse.Namespace) -> int:
    from stewart.hil.bench import bench_hil

    summary = bench_hil(_params(args), args.params, duration=args.duration,
                        controller=args.controller, reference=args.reference,
                        delay_compensation=args.delay_compensation, model=args.model,
                        out=Path(args.out), realtime=args.realtime,
                        busy_wait=args.busy_wait, observer=args.observer,
                        view=args.view)
    if args.json:
        print(json.dumps(summary))
    else:
        lat, emu = summary["latency"], summary["emulator_answer_time_us"]
        print(f"{summary['ticks']} ticks over {summary['duration_s']:g} s at 200 Hz "
              f"({summary['controller']}, {summary['observer']}): measurement received -> "
              "setpoint written "
              f"median {lat['median_us']:.0f} us, p99 {lat['p99_us']:.0f} us, max "
              f"{lat['max_us']:.0f} us; misses (> {summary['deadline_ms']:g} ms) "
              f"{lat['misses']}, timeouts {lat['timeouts']}, stale {summary['stale']}; "
              f"emulator round trip median {emu.get('median', math.nan):.0f} us, p99 "
              f"{emu.get('p99', math.nan):.0f} us, unanswered "
              f"{summary['emulator_unanswered']}")
        print(f"load average before/after: {summary['machine']['load_before'][0]:.2f} / "
              f"{summary['machine']['load_after'][0]:.2f} on {summary['machine']['cpus']} "
              f"CPUs; figure: {summary['figure']}")
    return 0


# -- stewart replay ---------------------------------------------------------------------------
def _configure_replay(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", help="a control-loop log (.tlog or .npz)")
    parser.add_argument("--html", default=None, metavar="FILE.html",
                        help="file to write (default: LOG with .html)")
    parser.add_argument("--fps", type=int, default=25, help="frames per second of the replay")
    from stewart.hil.experiments import EXPERIMENTS

    parser.add_argument("--metrics", nargs="?", const="", default=None, metavar="EXPERIMENT",
                        help="print the thesis experiment's metrics of the log instead (the "
                             "experiment the log records, or "
                             f"{', '.join(EXPERIMENTS)}); with --html the replay too")
    parser.add_argument("--settings", default=None, metavar="FILE",
                        help="with --metrics: the control settings (default: the log's)")


def _run_replay(args: argparse.Namespace) -> int:
    from stewart.control.ticklog import load_log
    from stewart.hil.replay import write_replay
    from stewart.model import build_model

    log = load_log(args.log)
    if args.metrics is not None:
        from stewart.control.settings_file import load_settings
        from stewart.hil.experiments import measure_log

        settings = load_settings(args.settings) if args.settings else None
        print(measure_log(log, args.metrics or None, settings)[2], end="")
        if not args.html:
            return 0
    out = Path(args.html) if args.html else Path(args.log).with_suffix(".html")
    print(f"html: {write_replay(build_model(_params(args)), log, out, args.fps)}")
    return 0


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
    registry.add(Command(("hil",), "run a controller on the platform over the serial link "
                         "(200 Hz, fail-safe)", _configure_hil, _run_hil))
    registry.add(Command(("emulate",), "play the platform on a pty or port (protocol, ball "
                         "physics, faults)", _configure_emulate, _run_emulate))
    registry.add(Command(("replay",), "meshcat replay of a control-loop log (one HTML file)",
                         _configure_replay, _run_replay))
    registry.add(Command(("collect",), "collect calibration data over the serial "
                         "link: level rows by the ball, film marks, designed poses",
                         collect_command.configure, collect_command.run))
    registry.add(Command(("bench", "hil"), "latency of stewart hil against the emulator over "
                         "a pty (median, p99, max, misses)", _configure_bench, _run_bench))
