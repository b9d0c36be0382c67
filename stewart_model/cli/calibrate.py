"""The ``stewart calibrate`` subcommand.

``stewart calibrate DATA.csv`` identifies the geometry from measurements and writes the
report folder (:mod:`stewart.calibration.report`); ``--example`` runs on the bundled
generated example; ``--make-example FILE`` regenerates that example; ``--design N`` proposes
N poses to measure (a CSV to fill in). Degrees at this edge only, labelled.
"""

from __future__ import annotations

import argparse
import json
import math
from importlib import resources
from pathlib import Path

import numpy as np

from stewart.angles import wrap_angle
from stewart.cli.app import Command, Registry
from stewart.exceptions import InputError
from stewart.params import load_params

#: The bundled, generated example data set.
EXAMPLE_PATH = Path(str(resources.files("stewart.platforms")
                        / "example_calibration.csv"))


def _noise(args: argparse.Namespace):
    from stewart.calibration.model import NoiseLevels

    return NoiseLevels(tilt=math.radians(args.sigma_tilt_deg),
                       level=math.radians(args.sigma_level_deg),
                       position=args.sigma_position_mm * 1e-3,
                       angle=math.radians(args.sigma_angle_deg), film=args.sigma_film_mm * 1e-3)


def _configure(parser: argparse.ArgumentParser) -> None:
    from stewart.calibration.model import GROUPS, NoiseLevels

    noise = NoiseLevels()
    parser.add_argument("data", nargs="?", metavar="DATA",
                        help="experiments, CSV or NPZ (columns: kind, q1_deg..q6_deg, x, y, "
                             "z, alpha_deg, beta_deg, gamma_deg, ball_x, ball_y, film_x, "
                             "film_y; see the README)")
    parser.add_argument("--example", action="store_true",
                        help="calibrate the bundled example (generated, synthetic data)")
    parser.add_argument("--make-example", metavar="FILE",
                        help="write the generated example data set to FILE and exit")
    parser.add_argument("--design", type=int, metavar="N",
                        help="propose N poses to measure (writes design.csv into --out)")
    parser.add_argument("--design-kind", choices=("tilt", "pose"), default="tilt",
                        help="the instrument of the design: inclinometer (tilt) or tracker")
    parser.add_argument("--out", default="reports/calibration", metavar="DIR",
                        help="report folder (default reports/calibration)")
    parser.add_argument("--free", default=None, metavar="LIST",
                        help="parameters to estimate, comma-separated names or groups ("
                             + ", ".join(["all", *GROUPS]) + "); default: what the data's "
                             "kinds can address")
    parser.add_argument("--fix", default="", metavar="LIST",
                        help="parameters kept at their nominal value (names or groups)")
    parser.add_argument("--loss", default="soft_l1",
                        choices=("linear", "soft_l1", "huber", "cauchy", "arctan"),
                        help="robust loss (default soft_l1)")
    parser.add_argument("--f-scale", type=float, default=3.0,
                        help="where the robust loss turns linear [noise deviations]")
    parser.add_argument("--min-information", type=float, default=1.0,
                        help="a parameter combination is identifiable when the data "
                             "determine it to 1/this of a typical error or better "
                             "(default 1: better than the prior)")
    parser.add_argument("--sigma-tilt-deg", type=float, default=math.degrees(noise.tilt),
                        help="inclinometer noise [deg]")
    parser.add_argument("--sigma-level-deg", type=float, default=math.degrees(noise.level),
                        help="level error of the ball-equilibrium search [deg]")
    parser.add_argument("--sigma-position-mm", type=float, default=noise.position * 1e3,
                        help="tracker position noise [mm]")
    parser.add_argument("--sigma-angle-deg", type=float, default=math.degrees(noise.angle),
                        help="tracker angle noise [deg]")
    parser.add_argument("--sigma-film-mm", type=float, default=noise.film * 1e3,
                        help="touch-film noise [mm]")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    parser.add_argument("--json", action="store_true", help="print summary.json")
    parser.add_argument("--verbose", action="store_true", help="show the solver's progress")


def _make_example(path: str, params) -> int:
    from stewart.calibration.data import write_calibration_csv
    from stewart.calibration.model import PARAMETER_NAMES, params_to_vector
    from stewart.calibration.synthetic import EXAMPLE_COUNTS, EXAMPLE_SEED, Perturbation, example

    true, data = example(params)
    x = params_to_vector(true) - params_to_vector(params)
    e = Perturbation()
    truth = []
    for name, dx in zip(PARAMETER_NAMES, x, strict=True):
        if name.startswith(("servo_zero_offset", "base_angle", "plate_angle")):
            dx = wrap_angle(dx)
            truth.append(f"  {name} {math.degrees(dx):+.4f} deg")
        elif name.startswith("base_tilt"):
            truth.append(f"  {name} {dx:+.6f} rad")
        elif name.startswith("film_a"):
            truth.append(f"  {name} {dx:+.5f}")
        else:
            truth.append(f"  {name} {dx * 1e3:+.4f} mm")
    comment = (
        "SYNTHETIC example calibration data, GENERATED (not measured) by\n"
        "  stewart calibrate --make-example stewart_model/platforms/example_calibration.csv\n"
        f"from the default platform perturbed at random (seed {EXAMPLE_SEED}; errors uniform "
        f"within +-{math.degrees(e.offset):g} deg servo offsets,\n"
        f"+-{e.length * 1e3:g} mm lengths and radii, +-{math.degrees(e.angle):g} deg joint "
        f"angles, +-{e.tilt:g} rad base tilt, +-{e.film_gain:g} film gains, "
        f"+-{e.film_offset * 1e3:g} mm film offsets)\n"
        f"and simulated sensors: {EXAMPLE_COUNTS}; noise (1 sigma): inclinometer 0.03 deg, "
        "level search 0.05 deg,\ntracker 0.1 mm and 0.03 deg, touch film 0.5 mm. Commands "
        "are the nominal analytic IK of random workspace poses.\n"
        "True errors (true - nominal):\n" + "\n".join(truth) + "\n"
        "Columns: see the README (stewart calibrate).")
    print(write_calibration_csv(data, path, comment))
    return 0


def _design(args: argparse.Namespace, params) -> int:
    from stewart.calibration.data import write_calibration_csv
    from stewart.calibration.design import propose_poses
    from stewart.calibration.model import resolve_names

    free = resolve_names(args.free or ("geometry,base_tilt" if args.design_kind == "tilt"
                                       else "geometry"))
    free = tuple(n for n in free if n not in set(resolve_names(args.fix))
                 and not n.startswith("film"))
    if not free:
        raise InputError("--design: no kinematic parameter is free")
    result = propose_poses(params, args.design, free, args.design_kind, _noise(args),
                           min_information=args.min_information)
    out = Path(args.out)
    path = write_calibration_csv(
        result.data, out / "design.csv",
        f"Proposed {args.design} {args.design_kind} experiments for {params.name} (D-optimal "
        "from random workspace poses).\nCommand each row's servo angles, then fill in the "
        "measurement columns.")
    ident, rand = result.identifiability, result.random_identifiability
    info = {"design": str(path), "kind": args.design_kind, "free": list(free),
            "log_det": {"design": result.log_det[0], "random": result.log_det[1]},
            "not_identifiable": {"design": list(ident.fixed), "random": list(rand.fixed)},
            "smallest_singular_value": {"design": float(ident.singular_values[-1]),
                                        "random": float(rand.singular_values[-1])},
            "poses": result.poses.tolist()}
    (out / "design.json").write_text(json.dumps(info, indent=2) + "\n", encoding="utf-8")
    if args.json:
        print(json.dumps(info))
    else:
        print(f"wrote {path}: {args.design} {args.design_kind} poses; log det "
              f"{result.log_det[0]:.1f} (random poses {result.log_det[1]:.1f}); "
              f"not identifiable: {len(ident.fixed)} of {len(free)} "
              f"(random poses: {len(rand.fixed)})")
        for line in ident.describe():
            print("  " + line)
    return 0


def _run(args: argparse.Namespace) -> int:
    from stewart.calibration.data import load_calibration_data
    from stewart.calibration.identify import CalibrationProblem, CalibrationSettings, calibrate
    from stewart.calibration.model import resolve_names
    from stewart.calibration.report import summary, write_report

    params = load_params(args.params)
    if args.make_example:
        return _make_example(args.make_example, params)
    if args.design is not None:
        return _design(args, params)
    if args.example == bool(args.data):
        raise InputError("give a data file (CSV or NPZ) or --example (not both)")
    data = load_calibration_data(EXAMPLE_PATH if args.example else args.data)
    settings = CalibrationSettings(
        free=resolve_names(args.free) if args.free else None, fix=resolve_names(args.fix),
        noise=_noise(args), loss=args.loss, f_scale=args.f_scale,
        min_information=args.min_information)
    result = calibrate(CalibrationProblem(params, data, settings), progress=args.verbose)
    paths = write_report(result, data, args.out, plots=not args.no_plots)
    info = summary(result, data)
    if args.json:
        print(json.dumps(info))
    else:
        print(f"calibrated {len(data)} experiments ({data.source}): {result.message}")
        for kind, parts in info["residuals"].items():
            for quantity, v in parts.items():
                print(f"  {kind:5s} {quantity:8s} RMS {v['rms_before']:9.4f} -> "
                      f"{v['rms_after']:8.4f} {v['unit']} (noise {v['noise']:.4g})")
        for line in result.identifiability.describe():
            print("  " + line)
        if result.outliers:
            print("  outliers (residual > 5 noise deviations): " + ", ".join(result.outliers))
        if result.identifiability.fixed:
            print("  kept at nominal (not identifiable): "
                  + ", ".join(result.identifiability.fixed))
        print(f"  base tilt {np.round(result.params.base_tilt, 5).tolist()} rad; servo zero "
              "offsets " + ", ".join(f"{math.degrees(v):+.3f}"
                                     for v in result.params.servo_zero_offsets) + " deg")
        print(f"wrote {paths['params']} (use it with --params) and the report in {args.out}")
    return 0 if result.found else 1


def register(registry: Registry) -> None:
    """Register the calibration subcommands."""
    registry.add(Command(("calibrate",), "identify the platform's geometry, servo zero "
                         "offsets, base tilt and touch-film map from measurements",
                         _configure, _run))
