"""Subcommands owned by :mod:`stewart_model`: geometry, urdf, ik, fk, view, bench kinematics."""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path

import numpy as np

from stewart.cli.app import Command, Registry
from stewart.cli.options import add_vector_option, parse_vector
from stewart.exceptions import InputError
from stewart.params import load_params


def _floats(text: str, count: int, name: str) -> np.ndarray:
    """``count`` finite numbers from comma- or space-separated text, shape (count,)."""
    try:
        return np.array(parse_vector(text, count, name))
    except ValueError as exc:
        raise InputError(str(exc)) from None


def read_rows(path: str, count: int, name: str) -> np.ndarray:
    """Rows of ``count`` numbers from a CSV file, shape (N, count).

    Blank lines, ``#`` comments and one header line of non-numbers are skipped.
    """
    try:
        lines = Path(path).read_text(encoding="utf-8").splitlines()
    except OSError as exc:
        raise InputError(f"cannot read {path}: {exc.strerror}") from None
    rows = []
    for number, line in enumerate(lines, start=1):
        text = line.split("#", 1)[0].strip()
        if not text:
            continue
        try:
            rows.append(_floats(text, count, f"{path} line {number}"))
        except InputError:
            if not rows and number == 1 and not any(c.isdigit() for c in text):
                continue  # a header line
            raise
    if not rows:
        raise InputError(f"{path} holds no rows of {count} numbers ({name})")
    return np.array(rows)


def _angles_to_rad(values: np.ndarray, columns: slice, deg: bool, name: str = "angles",
                   limit_deg: float = 180.0) -> np.ndarray:
    """``values`` with the angle ``columns`` converted to radians when ``deg``.

    Degrees are checked in degrees (``|angle| <= limit_deg``), so that a bad angle is
    reported in the unit the user typed.
    """
    out = np.array(values, dtype=float)
    if deg:
        angles = out[..., columns]
        bad = np.argwhere(np.abs(angles) > limit_deg)
        if bad.size:
            where = tuple(bad[0])
            raise InputError(f"{name}: angle {float(angles[where]):g} deg: allowed "
                             f"[-{limit_deg:g}, {limit_deg:g}] deg")
        out[..., columns] = np.radians(angles)
    return out


def _json_list(values: np.ndarray) -> list:
    return [None if not math.isfinite(v) else float(v) for v in np.asarray(values, float)]


# ---------------------------------------------------------------------------- geometry
def _configure_geometry(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--json", action="store_true", help="print JSON (SI units, radians)")


def _run_geometry(args: argparse.Namespace) -> int:
    from stewart.geometry import geometry_summary
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.kinematics.loops import condition_number
    from stewart.model import build_model

    params = load_params(args.params)
    summary = geometry_summary(params)
    sm = build_model(params)
    kin = Kinematics(sm)
    jac = kin.platform_jacobian(sm.q_home)
    summary["home_condition_number"] = condition_number(jac, params.plate_joint_radius)
    summary["condition_length_scale"] = params.plate_joint_radius
    if args.json:
        print(json.dumps(summary, indent=2))
        return 0
    print(f"platform {params.name!r} from {params.source}")
    for key in ("base_radius", "plate_joint_radius", "arm_length", "rod_length",
                "plate_surface_height", "ball_radius"):
        print(f"  {key:22s} {summary[key]:.4f} m")
    home = summary["home_pose"]
    print(f"  home height            {home[2]:.4f} m (plate level, arms horizontal)")
    print(f"  home condition number  {summary['home_condition_number']:.2f} "
          f"(translations scaled by r_p = {params.plate_joint_radius:.3f} m)")
    print("  servo  base point [m]                 plate point [m]          r_t [deg]")
    for i in range(6):
        b, p = summary["base_points"][i], summary["plate_points"][i]
        rt_deg = math.degrees(params.servo_mount_angles[i])
        print(f"  {i + 1}      [{b[0]:+.4f} {b[1]:+.4f} {b[2]:+.4f}]   "
              f"[{p[0]:+.4f} {p[1]:+.4f} {p[2]:+.4f}]   {rt_deg:6.1f}")
    print("  convention: " + summary["servo_angle_convention"])
    return 0


# ---------------------------------------------------------------------------- urdf
def _configure_urdf(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--out", default=None, metavar="DIR",
                        help="folder to write into (default: the checkout's urdf/)")
    parser.add_argument("--check", action="store_true",
                        help="do not write: exit 1 if the file on disk differs "
                             "(numbers compared to 1e-12)")


def _run_urdf(args: argparse.Namespace) -> int:
    from stewart.description.urdf import (
        URDF_DIR,
        URDF_FILENAME,
        generate_urdf,
        urdf_texts_match,
        write_urdf,
    )

    params = load_params(args.params)
    folder = Path(args.out) if args.out else URDF_DIR
    if args.check:
        name = URDF_FILENAME if params.name == "default" else f"stewart_{params.name}.urdf"
        path = folder / name
        current = path.read_text(encoding="utf-8") if path.exists() else ""
        if not urdf_texts_match(current, generate_urdf(params)):
            print(f"{path} is out of date: run `stewart urdf`", file=sys.stderr)
            return 1
        print(f"{path} is up to date")
        return 0
    print(write_urdf(params, folder))
    return 0


# ---------------------------------------------------------------------------- ik
def _configure_ik(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group(required=True)
    add_vector_option(group, "--pose", count=6, metavar="X,Y,Z,ALPHA,BETA,GAMMA",
                      help="plate pose in the base frame: metres, radians (degrees with "
                           "--deg); R = Rz(gamma) Ry(beta) Rx(alpha)")
    group.add_argument("--poses", metavar="FILE",
                       help="CSV file, one pose a line; prints one JSON object a line")
    parser.add_argument("--deg", action="store_true", help="input angles are in degrees")
    parser.add_argument("--json", action="store_true", help="print JSON (radians)")


def ik_record(kin, params, pose: np.ndarray, q_init=None) -> tuple[dict, np.ndarray]:
    """The JSON record of ``stewart ik`` for one pose, and the configuration reached."""
    from stewart.kinematics.analytic import Variant, analytic_ik
    from stewart.kinematics.results import RULE_NAMES

    result = kin.inverse(pose, q_init=q_init)
    corrected = analytic_ik(params, pose, Variant.CORRECTED)
    printed = analytic_ik(params, pose, Variant.AS_PRINTED)
    record = {
        "pose": _json_list(pose),
        "reachable": bool(result.found),
        "reason": result.reason,
        "servo_angles": {
            "pinocchio": _json_list(result.servo_angles) if result.found else None,
            "analytic": _json_list(corrected.servo_angles[0]),
            "analytic_as_printed": _json_list(printed.servo_angles[0]),
        },
        "analytic_reachable": bool(corrected.found[0]),
        "residual": result.residual,
        "iterations": result.iterations,
        "loops_closed": bool(result.loops_closed),
        "rule": RULE_NAMES[int(result.rule)],
        "leg": result.leg,
    }
    if result.found:
        diff = corrected.servo_angles[0] - result.servo_angles
        record["difference"] = {
            "analytic_minus_pinocchio": _json_list(diff),
            "analytic_as_printed_minus_pinocchio": _json_list(
                printed.servo_angles[0] - result.servo_angles),
            "max_abs_analytic": float(np.nanmax(np.abs(diff))),
        }
    return record, result.q


def _run_ik(args: argparse.Namespace) -> int:
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import build_model

    params = load_params(args.params)
    kin = Kinematics(build_model(params))
    if args.poses:
        poses = _angles_to_rad(read_rows(args.poses, 6, "poses"), slice(3, 6), args.deg,
                               args.poses, 90.0)
        all_found = True
        q_prev = None
        for pose in poses:
            record, q = ik_record(kin, params, pose, q_init=q_prev)
            q_prev = q if record["reachable"] else None
            all_found &= record["reachable"]
            print(json.dumps(record))
        return 0 if all_found else 1
    pose = _angles_to_rad(np.array(args.pose), slice(3, 6), args.deg, "--pose", 90.0)
    record, _ = ik_record(kin, params, pose)
    if args.json:
        print(json.dumps(record, indent=2))
        return 0 if record["reachable"] else 1
    print(f"pose [m, rad]: {np.round(pose, 6).tolist()}")
    if not record["reachable"]:
        print(f"NOT REACHABLE: {record['reason']}")
    print("servo   pinocchio [rad]  analytic [rad]  printed eq.6 [rad]  pinocchio [deg]")
    sa = record["servo_angles"]
    for i in range(6):
        pv = sa["pinocchio"][i] if sa["pinocchio"] else None
        an, pr = sa["analytic"][i], sa["analytic_as_printed"][i]
        fmt = lambda v: f"{v:+.9f}" if v is not None else "   (none)   "  # noqa: E731
        deg = f"{math.degrees(pv):+9.4f}" if pv is not None else "     -"
        print(f"  {i + 1}     {fmt(pv)}     {fmt(an)}    {fmt(pr)}        {deg}")
    if "difference" in record:
        print(f"max |analytic - pinocchio| = {record['difference']['max_abs_analytic']:.3e} rad")
    return 0 if record["reachable"] else 1


# ---------------------------------------------------------------------------- fk
def _configure_fk(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group(required=True)
    add_vector_option(group, "--servos", count=6, metavar="Q1,...,Q6",
                      help="six servo angles: radians (degrees with --deg), project "
                           "convention (0 = arm horizontal, positive lifts the tip)")
    group.add_argument("--poses", "--servos-file", dest="poses", metavar="FILE",
                       help="CSV file, six servo angles a line; prints one JSON object a line")
    parser.add_argument("--deg", action="store_true", help="servo angles are in degrees")
    parser.add_argument("--json", action="store_true", help="print JSON (SI, radians)")


def fk_record(kin, servo: np.ndarray, q_init=None) -> tuple[dict, np.ndarray]:
    """The JSON record of ``stewart fk`` for one set of servo angles.

    ``reachable`` is the verdict of the one reachability rule that IK applies too
    (:meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration`); ``rule`` names the
    first rule violated and ``leg`` its leg; ``pose`` is null unless reachable.
    """
    from stewart.kinematics.results import RULE_NAMES

    result = kin.forward(servo, q_init=q_init)
    return {
        "servo_angles": _json_list(servo),
        "reachable": bool(result.found),
        "reason": result.reason,
        "pose": _json_list(result.pose) if result.found else None,
        "residual": result.residual,
        "iterations": result.iterations,
        "loops_closed": bool(result.loops_closed),
        "rule": RULE_NAMES[int(result.rule)],
        "leg": result.leg,
    }, result.q


def _run_fk(args: argparse.Namespace) -> int:
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import build_model

    params = load_params(args.params)
    kin = Kinematics(build_model(params))
    if args.poses:
        rows = _angles_to_rad(read_rows(args.poses, 6, "servo angles"), slice(0, 6), args.deg,
                              args.poses)
        ok = True
        q_prev = None
        for servo in rows:
            record, q = fk_record(kin, servo, q_init=q_prev)
            q_prev = q if record["reachable"] else None
            ok &= record["reachable"]
            print(json.dumps(record))
        return 0 if ok else 1
    servo = _angles_to_rad(np.array(args.servos), slice(0, 6), args.deg, "--servos")
    record, _ = fk_record(kin, servo)
    if args.json:
        print(json.dumps(record, indent=2))
    elif record["reachable"]:
        pose = record["pose"]
        print("pose: x, y, z [m] = " + ", ".join(f"{v:+.9f}" for v in pose[:3]))
        print("      alpha, beta, gamma [rad] = " + ", ".join(f"{v:+.9f}" for v in pose[3:])
              + "  [deg] = " + ", ".join(f"{math.degrees(v):+.5f}" for v in pose[3:]))
        print(f"loop residual {record['residual']:.2e} m after {record['iterations']} "
              "iterations")
    else:
        print(f"NOT REACHABLE: {record['reason']}")
    return 0 if record["reachable"] else 1


# ---------------------------------------------------------------------------- bench
def _configure_bench(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--samples", type=int, default=2000,
                        help="solves per case (default 2000)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def _run_bench(args: argparse.Namespace) -> int:
    from stewart.bench import format_table, run_kinematics_benchmark

    if not 10 <= args.samples <= 1_000_000:
        raise InputError(f"--samples = {args.samples}: allowed [10, 1000000]")
    figures = run_kinematics_benchmark(load_params(args.params), samples=args.samples)
    print(json.dumps(figures, indent=2) if args.json else format_table(figures))
    return 0


def _configure_bench_sim(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--seconds", type=float, default=10.0,
                        help="simulated time (default 10 s)")
    parser.add_argument("--physics-dt", type=float, default=None,
                        help="longest integration step [s] (default: the simulator's, "
                             "0.0025)")
    parser.add_argument("--integrator", choices=("rk4", "euler"), default=None,
                        help="integration method (default: the simulator's, rk4)")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")


def _run_bench_sim(args: argparse.Namespace) -> int:
    from stewart.bench import format_simulation_table, run_simulation_benchmark

    if not 0.05 <= args.seconds <= 600:
        raise InputError(f"--seconds = {args.seconds}: allowed [0.05, 600]")
    if args.physics_dt is not None and not 1e-5 <= args.physics_dt <= 0.005:
        raise InputError(f"--physics-dt = {args.physics_dt!r} s: allowed [1e-05, 0.005]")
    figures = run_simulation_benchmark(load_params(args.params), args.seconds,
                                       args.physics_dt, args.integrator)
    print(json.dumps(figures, indent=2) if args.json else format_simulation_table(figures))
    return 0


def _configure_sim(parser: argparse.ArgumentParser) -> None:
    from stewart.cli.sim import configure_parser

    configure_parser(parser)


def _run_sim(args: argparse.Namespace) -> int:
    from stewart.cli.sim import run

    return run(args)


def _configure_mjcf(parser: argparse.ArgumentParser) -> None:
    from stewart.description.mjcf import configure_parser

    configure_parser(parser)


def _run_mjcf(args: argparse.Namespace) -> int:
    from stewart.description.mjcf import run

    return run(args)


# ---------------------------------------------------------------------------- view
def _configure_view(parser: argparse.ArgumentParser) -> None:
    group = parser.add_mutually_exclusive_group()
    add_vector_option(group, "--pose", count=6, metavar="X,Y,Z,ALPHA,BETA,GAMMA",
                      help="plate pose to show (metres, radians; degrees with --deg); "
                           "default: home")
    add_vector_option(group, "--servos", count=6, metavar="Q1,...,Q6",
                      help="servo angles to show (through FK) instead of a pose")
    parser.add_argument("--deg", action="store_true", help="angles are in degrees")
    parser.add_argument("--sweep", action="store_true",
                        help="animate a tilt sweep around the operating box")
    parser.add_argument("--html", metavar="FILE",
                        help="write a self-contained HTML file instead of serving meshcat")
    parser.add_argument("--hold", type=float, default=None, metavar="SECONDS",
                        help="with the live viewer: keep it open this long (default: until "
                             "Ctrl-C)")


def _run_view(args: argparse.Namespace) -> int:
    from stewart.view import run

    return run(args)


def register(registry: Registry) -> None:
    """Register this package's subcommands."""
    registry.add(Command(("geometry",), "print the resolved platform geometry",
                         _configure_geometry, _run_geometry))
    registry.add(Command(("urdf",), "write (or --check) the URDF generated from the "
                         "parameter file", _configure_urdf, _run_urdf))
    registry.add(Command(("ik",), "servo angles for a plate pose: Pinocchio, eq. 6 corrected "
                         "and eq. 6 as printed", _configure_ik, _run_ik))
    registry.add(Command(("fk",), "plate pose for six servo angles (closed-loop Pinocchio "
                         "FK)", _configure_fk, _run_fk))
    registry.add(Command(("bench", "kinematics"), "time FK and IK solves (median, p99)",
                         _configure_bench, _run_bench))
    registry.add(Command(("view",), "show the platform in meshcat, or write an HTML file",
                         _configure_view, _run_view))
    registry.add(Command(("bench", "sim"), "real-time factor of the full model",
                         _configure_bench_sim, _run_bench_sim))
    registry.add(Command(("sim",), "run the full model on a plate motion: CSV, plots, 3-D "
                         "replay", _configure_sim, _run_sim))
    registry.add(Command(("mjcf",), "export the mechanism as MJCF (MuJoCo) with the loop "
                         "closures as equality constraints", _configure_mjcf, _run_mjcf))
