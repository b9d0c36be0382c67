"""Subcommands owned by :mod:`validation`: ``stewart validate``, ``stewart study mismatch``."""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import sys
from collections.abc import Iterator
from pathlib import Path

from stewart.cli.app import Command, Registry
from stewart.params import load_params


def _configure_validate(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/validate", metavar="DIR",
                        help="report folder (default: reports/validate)")
    parser.add_argument("--quick", action="store_true",
                        help="coarse grids and few samples (about 20 s)")
    parser.add_argument("--no-view", action="store_true", help="skip the 3-D view HTML")
    parser.add_argument("--no-progress", action="store_true", help="no progress bars")


def _run_validate(args: argparse.Namespace) -> int:
    from stewart.validation.validate import ValidateSettings, run_validate

    params = load_params(args.params)
    summary = run_validate(params, Path(args.out), ValidateSettings(
        quick=args.quick, view=not args.no_view, progress=not args.no_progress))
    verdicts = summary["verdicts"]
    print(f"report: {Path(args.out) / 'index.html'}")
    print(json.dumps(verdicts, indent=2))
    return 0 if all(verdicts.values()) else 1


def _configure_mismatch(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/mismatch", metavar="DIR",
                        help="report folder (default: reports/mismatch)")
    parser.add_argument("--quick", action="store_true",
                        help="a coarse grid and short runs (about 15 s)")
    parser.add_argument("--workers", type=int, default=None, metavar="N",
                        help="processes running the full model (default: 2, with --quick 1)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_mismatch(args: argparse.Namespace) -> int:
    from tqdm import tqdm

    from stewart.exceptions import InputError
    from stewart.validation.mismatch.plots import write_plots
    from stewart.validation.mismatch.report import write_study_report
    from stewart.validation.mismatch.study import MismatchSettings, run_mismatch_study

    workers = args.workers if args.workers is not None else (1 if args.quick else 2)
    if not 1 <= workers <= 64:
        raise InputError(f"--workers {workers}: allowed 1..64")
    params = load_params(args.params)
    settings = MismatchSettings.quick() if args.quick else MismatchSettings()
    out = Path(args.out)
    with tqdm(desc="mismatch study", unit="run", disable=args.no_progress) as bar:
        result = run_mismatch_study(params, settings, progress=bar, workers=workers)
    summary = write_study_report(result, write_plots(result, out), out)
    print(f"report: {out / 'index.html'}")
    print(json.dumps({"envelope": {k: summary["envelope"][k] for k in (
        "predictor", "horizon_s", "tolerance_m", "cells_passing", "cells_covered",
        "safe_peak_rate_rad_s")}, "ablation_ranking": summary["ablation_ranking"][
        str(settings.horizons[0])]}, indent=2))
    return 0


def _configure_thesis(parser: argparse.ArgumentParser) -> None:
    from stewart.validation.thesis.study import EXPERIMENTS, PLANTS

    parser.add_argument("--out", default="reports/thesis", metavar="DIR",
                        help="report folder (default: reports/thesis)")
    parser.add_argument("--quick", action="store_true",
                        help="short runs, one noise seed (about 30 s)")
    parser.add_argument("--experiments", default=",".join(EXPERIMENTS), metavar="LIST",
                        help=f"comma-separated subset of {','.join(EXPERIMENTS)}")
    parser.add_argument("--plants", default=",".join(PLANTS), metavar="LIST",
                        help="comma-separated subset of reduced,full (default both)")
    parser.add_argument("--seeds", type=int, default=None, metavar="N",
                        help="Monte-Carlo noise seeds of the noisy experiment (default 8, "
                             "with --quick 1)")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="local processes (joblib; default 2)")
    parser.add_argument("--cluster", default=None, metavar="ADDRESS",
                        help="run on a cluster instead: 'dask' (a local Dask cluster), "
                             "'tcp://HOST:PORT' (a Dask scheduler), 'ray' or "
                             "'ray://HOST:PORT'")
    parser.add_argument("--settings", default=None, metavar="FILE",
                        help="control settings file (docs/settings.md): its [pid], [mpc], "
                             "[obstacle] and [kalman] retune the runs where they apply")
    parser.add_argument("--no-variants", action="store_true",
                        help="skip the model-variant runs (the platform MPC with each "
                             "model option alone on the full plant)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_thesis(args: argparse.Namespace) -> int:
    import time

    from tqdm import tqdm

    from stewart.control.settings_file import load_settings
    from stewart.validation.thesis.parallel import run_specs
    from stewart.validation.thesis.report import (
        format_goals,
        format_tables,
        write_thesis_report,
    )
    from stewart.validation.thesis.study import StudySettings, experiment_specs

    seeds = args.seeds if args.seeds is not None else (1 if args.quick else 8)
    settings = StudySettings(
        experiments=tuple(e.strip() for e in args.experiments.split(",") if e.strip()),
        plants=tuple(p.strip() for p in args.plants.split(",") if p.strip()),
        seeds=seeds, quick=args.quick, control=load_settings(args.settings),
        variants=not args.no_variants)
    params = load_params(args.params)
    specs = experiment_specs(settings)
    t0 = time.perf_counter()
    with tqdm(total=len(specs), desc="thesis study", unit="run",
              disable=args.no_progress) as bar:
        results = run_specs(params, specs, workers=args.workers, cluster=args.cluster,
                            progress=bar.update)
    summary = write_thesis_report(results, args.out, time.perf_counter() - t0)
    print(format_tables(summary["tables"]))
    print(format_goals(summary["goals"], summary["variants"]))
    print(f"report: {Path(args.out) / 'index.html'}")
    return 0


def _configure_pid_search(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/pid_search", metavar="DIR",
                        help="folder of pid_search.csv, .md and .png (default "
                             "reports/pid_search)")
    parser.add_argument("--quick", action="store_true",
                        help="a 2 x 1 x 2 grid, one seed, short runs (about 1 min)")
    for name, unit in (("kp", "rad/m"), ("ki", "rad/m per sample"), ("kd", "rad s/m")):
        parser.add_argument(f"--{name}", default=None, metavar="LIST",
                            help=f"comma-separated {name} values [{unit}] (default: the "
                                 "grid of docs/pid_search.md)")
    parser.add_argument("--derivative-filter", type=float, default=None, metavar="S",
                        help="every candidate's derivative low-pass [s] (default 0.05)")
    parser.add_argument("--seeds", type=int, default=None, metavar="N",
                        help="Monte-Carlo seeds of V-B1 (default 8, with --quick 1)")
    parser.add_argument("--check-seeds", type=int, default=None, metavar="N",
                        help="fresh V-B1 seeds the best candidates must hold too (default 8, "
                             "with --quick 1; 0: no check)")
    parser.add_argument("--resume", default=None, metavar="CSV",
                        help="take the first two stages from a search's pid_search.csv "
                             "(same grid) and run only the check")
    parser.add_argument("--workers", type=int, default=2, metavar="N",
                        help="local processes (joblib; default 2)")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")


def _run_pid_search(args: argparse.Namespace) -> int:
    import time
    from dataclasses import replace

    from tqdm import tqdm

    from stewart.validation.pid_search import (
        SearchSettings,
        check,
        format_table,
        read_csv,
        run_search,
        runs_needed,
        write_outputs,
    )

    settings = SearchSettings.quick_grid() if args.quick else SearchSettings()
    changes: dict = {}
    for name in ("kp", "ki", "kd"):
        text = getattr(args, name)
        if text is not None:
            changes[name] = tuple(float(v) for v in text.split(",") if v.strip())
    if args.derivative_filter is not None:
        changes["derivative_filter"] = args.derivative_filter
    for name in ("seeds", "check_seeds"):
        if getattr(args, name) is not None:
            changes[name] = getattr(args, name)
    settings = replace(settings, **changes)
    params = load_params(args.params)
    total = settings.check_seeds if args.resume else runs_needed(settings)
    with tqdm(total=total, desc="pid search", unit="run", disable=args.no_progress) as bar:
        if args.resume:
            t0 = time.perf_counter()
            result = read_csv(args.resume, settings)
            check(params, result, workers=args.workers, progress=bar.update)
            result.wall_time = time.perf_counter() - t0
        else:
            result = run_search(params, settings, workers=args.workers, progress=bar.update)
        bar.total = bar.n
        bar.refresh()
    paths = write_outputs(result, args.out)
    print(format_table(result.rows))
    top = result.best()
    print("best: " + (f"kp = {top['kp']:g}, ki = {top['ki']:g}, kd = {top['kd']:g}, "
                      f"derivative_filter = {top['derivative_filter_s']:g} s" if top else
                      "none held the ball in every run"))
    print(f"results: {paths['csv']}, {paths['table']}, {paths['plot']} "
          f"({result.wall_time:.0f} s)")
    return 0 if top else 1


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[None]:
    """File descriptor 1 sent to stderr meanwhile (so that a JSON result is alone on stdout).

    OSQP's C library prints notes on stdout (fd 1) whatever its verbosity.
    """
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def _configure_servo_lag(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default="reports/servo_lag", metavar="DIR",
                        help="folder of identification.json, .md and .png (default "
                             "reports/servo_lag)")
    parser.add_argument("--duration", type=float, default=8.0, metavar="S",
                        help="the compliance's closed-loop square [s] (default 8, allowed "
                             "[2, 60])")


def _run_servo_lag(args: argparse.Namespace) -> int:
    from stewart.model import build_model
    from stewart.validation.servo_study import run_servo_study, write_servo_study

    study = run_servo_study(build_model(load_params(args.params)), args.duration)
    paths = write_servo_study(study, args.out)
    print("\n".join(study.lines()))
    print(f"written: {paths['json']}, {paths['table']}, {paths['plot']}")
    return 0


def _configure_bench_control(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=10_000,
                        help="closed-loop ticks per case (default 10000)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: per case and part, median, p99, max [us]")
    parser.add_argument("--plot", metavar="FILE.png", default="reports/bench_control.png",
                        help="distributions of the tick times (default reports/)")
    parser.add_argument("--unpaced", action="store_true",
                        help="run the ticks back to back instead of on the 5 ms grid "
                        "(faster; for solver comparisons, not for the real-time goals)")
    parser.add_argument("--realtime", type=int, default=0, metavar="PRIO",
                        help="SCHED_FIFO priority 1-99 of the loop thread (paced only; "
                        "needs root or CAP_SYS_NICE; default 0: normal scheduling)")
    parser.add_argument("--busy-wait", action="store_true",
                        help="paced: spin until the next tick instead of sleeping (the "
                        "thread keeps its core and its caches)")
    parser.add_argument("--cases", nargs="+", metavar="CASE",
                        help="run only these cases (default: all; see the table)")
    parser.add_argument("--repeats", type=int, default=1, metavar="N",
                        help="runs of each case, the same closed loop (default 1): the "
                        "goals' worst tick is per tick the least CPU time of the runs "
                        "(tick_cpu_best); 3 for the goals")
    parser.add_argument("--no-floor", action="store_true",
                        help="skip the machine floor (a tick of fixed arithmetic, paced "
                        "the same way, timed before the cases)")


def _run_bench_control(args: argparse.Namespace) -> int:
    from stewart.exceptions import InputError
    from stewart.validation.bench_control import (
        format_table,
        plot_distributions,
        run_control_benchmark,
    )

    if not 100 <= args.ticks <= 1_000_000:
        raise InputError(f"--ticks = {args.ticks}: allowed [100, 1000000]")
    if not 0 <= args.realtime <= 99:
        raise InputError(f"--realtime = {args.realtime}: allowed 0 (off) or 1-99")
    params = load_params(args.params)
    options = {"paced": not args.unpaced, "realtime": args.realtime, "cases": args.cases,
               "busy_wait": args.busy_wait, "floor": not args.no_floor,
               "repeats": args.repeats}
    if args.json:
        with _stdout_to_stderr():
            figures = run_control_benchmark(params, args.ticks, progress=False, **options)
    else:
        figures = run_control_benchmark(params, args.ticks, progress=True, **options)
    path = plot_distributions(figures, args.plot)
    figures.pop("_logs")
    if args.json:
        print(json.dumps(figures))
    else:
        print(format_table(figures))
        print(f"plot: {path}")
    return 0


def _configure_bench_qp(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--ticks", type=int, default=500,
                        help="closed-loop ticks whose QPs are recorded (default 500)")
    parser.add_argument("--repeats", type=int, default=3,
                        help="replays per backend, interleaved (default 3)")
    parser.add_argument("--backends", nargs="+", metavar="NAME",
                        help="replay only these backends (default: all installed)")
    parser.add_argument("--json", action="store_true",
                        help="print one JSON object: per backend, median, p99, max [us]")


def _run_bench_qp(args: argparse.Namespace) -> int:
    from stewart.exceptions import InputError
    from stewart.validation.bench_qp import format_table, run_qp_benchmark

    if not 10 <= args.ticks <= 100_000:
        raise InputError(f"--ticks = {args.ticks}: allowed [10, 100000]")
    if not 1 <= args.repeats <= 100:
        raise InputError(f"--repeats = {args.repeats}: allowed [1, 100]")
    with _stdout_to_stderr():
        figures = run_qp_benchmark(load_params(args.params), args.ticks, args.repeats,
                                   args.backends)
    print(json.dumps(figures) if args.json else format_table(figures))
    return 0


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
    registry.add(Command(("validate",), "run every validation on a platform and write a "
                         "report (HTML + summary.json)", _configure_validate, _run_validate))
    registry.add(Command(("study", "mismatch"), "model-mismatch study: the reduced ball "
                         "models (eq. 16, eq. 14 printed and corrected, exact) against the "
                         "full model; report (HTML + summary.json)", _configure_mismatch,
                         _run_mismatch))
    registry.add(Command(("study", "thesis"), "the thesis's section V experiments (PID, MPC, "
                         "offset-free MPC, obstacle, square) on the reduced and the full "
                         "model, beside the thesis's figures", _configure_thesis,
                         _run_thesis))
    registry.add(Command(("study", "pid-search"), "section V-B's PID: a grid of (kp, ki, kd) "
                         "scored on the full model over the V-B runs; CSV, table, heat map",
                         _configure_pid_search, _run_pid_search))
    registry.add(Command(("study", "servo-lag"), "the servos as the controllers see them: "
                         "the lag and delay from the full model's plate-angle steps, the "
                         "plate's compliance from a closed loop; JSON, table, plot",
                         _configure_servo_lag, _run_servo_lag))
    registry.add(Command(("bench", "control"), "per-part tick times of the estimators and "
                         "controllers (median, p99, max), the QP backends compared",
                         _configure_bench_control, _run_bench_control))
    registry.add(Command(("bench", "qp"), "the MPC's QPs recorded in a closed loop and "
                         "replayed per QP backend (median, p99, max, ratio to the best)",
                         _configure_bench_qp, _run_bench_qp))
