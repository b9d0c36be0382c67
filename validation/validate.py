"""``stewart validate``: every validation the project has, on one platform, as one report.

Today: the platform's geometry and conditioning, the analytic IK (eq. 6) against the
Pinocchio closed-loop IK, the workspace study, kinematics timings, a short model-mismatch
study (the reduced ball models against the full model) and a 3-D view. The report
folder holds ``index.html`` (plots and tables), ``summary.json`` (the key figures, for
comparing runs by machine) and the plots as PNG.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stewart import geometry as geo
from stewart.bench import run_kinematics_benchmark
from stewart.kinematics.analytic import Variant
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.loops import condition_number
from stewart.model import build_model
from stewart.params import PlatformParams
from stewart.validation import ik_validation, workspace
from stewart.validation.figures import draw_platform
from stewart.validation.mismatch import study as mismatch
from stewart.validation.mismatch.plots import write_plots as write_mismatch_plots
from stewart.validation.mismatch.report import report_sections as mismatch_sections
from stewart.validation.report import Section, Table, write_report
from stewart.validation.thesis.report import offset_removed, thesis_sections, write_thesis_report
from stewart.validation.thesis.study import StudySettings, experiment_specs, run_specs


@dataclass(frozen=True)
class ValidateSettings:
    """What ``stewart validate`` runs.

    Attributes:
        quick: coarse grids and few samples (tests, a first look): about 10-20 s.
        view: also write the 3-D view (``view.html``, a tilt sweep that plays offline).
        bench_samples: solves per case in the timing section.
        progress: show progress bars (on stderr).
    """

    quick: bool = False
    view: bool = True
    bench_samples: int = 500
    progress: bool = True


def _geometry_section(params: PlatformParams, sm, kin: Kinematics, folder: Path
                      ) -> tuple[Section, dict]:
    home = geo.home_pose(params)
    cond = condition_number(kin.platform_jacobian(sm.q_home), params.plate_joint_radius)
    tips = geo.arm_tips(params, np.zeros(6))
    joints = geo.plate_points_in_base(params, home[None])[0]
    rods = joints - tips
    inclination = np.degrees(np.arccos(rods[:, 2] / np.linalg.norm(rods, axis=1)))
    picture = draw_platform(sm, sm.q_home, folder / "platform_home.png",
                            f"{params.name} platform at home")
    rows = [
        ["base radius r_b", params.base_radius, "m"],
        ["plate joint radius r_p", params.plate_joint_radius, "m"],
        ["arm length r_m", params.arm_length, "m"],
        ["rod length d", params.rod_length, "m"],
        ["home height (plate joint plane)", home[2], "m"],
        ["rod inclination from vertical at home", float(np.mean(inclination)), "deg"],
        ["platform Jacobian condition number at home", cond, f"(L = r_p = "
         f"{params.plate_joint_radius:g} m)"],
        ["servo limits", f"[{math.degrees(params.servo.angle_min):.0f}, "
         f"{math.degrees(params.servo.angle_max):.0f}]", "deg"],
    ]
    section = Section(
        "Platform geometry",
        paragraphs=[f"Parameter file: {params.source}. The condition number is that of "
                    "diag(1/L, 1/L, 1/L, 1, 1, 1) J, J the 6x6 map from servo rates to the "
                    "plate twist (from Pinocchio's constraint Jacobians), L = r_p: a plate "
                    "translation of r_p weighs as a rotation of 1 rad."],
        tables=[Table(["quantity", "value", "unit"], rows)],
        images=[picture.name],
    )
    summary = {"home_pose": home.tolist(), "home_condition_number": cond,
               "rod_inclination_deg": float(np.mean(inclination)),
               "condition_length_scale_m": params.plate_joint_radius}
    return section, summary


def _ik_section(result: ik_validation.IKValidationResult, plots: list[Path]) -> Section:
    rows = []
    for s in result.stats:
        rows.append([s.variant, s.max_error_box, s.max_error, s.median_error, s.compared,
                     s.missing, s.spurious, s.description])
    reach = result.reachable
    paragraphs = [
        "The judge is the Pinocchio closed-loop IK (Newton on the six loop closures, started "
        "from home or the neighbouring pose, tolerance 1e-14 m); eq. 6 is evaluated "
        "vectorised on the same poses. Pose sets: the operating box |alpha|, |beta| <= 0.2 "
        "rad at home height (grid, corners included), random poses in the box with "
        "translation and yaw, and a wide tilt grid beyond the workspace boundary.",
        f"Corrected eq. 6 on the {reach.poses} reachable poses (loops close, servos within "
        f"limits): max error {reach.max_error:.2e} rad; it says 'not reachable' exactly "
        f"where Pinocchio does: {reach.reachability_agrees} ({reach.disagreements} "
        "disagreements).",
        "Thesis errors shown here: (1) the virtual length ||l|| is defined as "
        "(p-b)^T(p-b), a squared length, so c_i holds |l|^4; (2) with the plate above the "
        "servos (a_i = -l_z < 0) eq. 6a gives the folded-back arm, so the odd/even formulas "
        "are swapped relative to eq. 34's arm direction; (3) the even servos' thesis angle "
        "is pi minus the physical crank angle (a convention, converted in every variant). "
        "The thesis introduces eq. 6 under small-angle assumptions, but it is exact "
        "geometry: the corrected formula holds with translation and yaw too.",
        "'missing' counts poses whose loops close but where the variant gives no angle "
        "(|c/R| > 1); 'spurious' counts poses where the variant gives angles but the loops "
        "cannot close (a rod would swing more than 90 degrees from its home direction, "
        "folding its universal joint: eq. 6 knows no universal joint; all such poses are "
        "far beyond the servo limits).",
    ]
    return Section(
        "Analytic IK (eq. 6) against Pinocchio",
        paragraphs=paragraphs,
        tables=[Table(["variant", "max error in box [rad]", "max error, all [rad]",
                       "median error [rad]", "poses compared", "missing", "spurious",
                       "what it is"], rows, fmt=".3g")],
        images=[p.name for p in plots],
    )


def _workspace_section(ws: dict, plots: list[Path]) -> Section:
    deg = math.degrees
    rows = [
        ["operating box |alpha|, |beta| <= 0.2 rad reachable (grid, edges, corners)",
         ws["operating_box_reachable"], f"{ws['operating_box_points']} poses"],
        ["worst condition number in the box", ws["operating_box_worst_condition_number"],
         f"home {ws['home_condition_number']:.3g}"],
        ["largest |servo angle| in the box [deg]", ws["operating_box_max_abs_servo_angle_deg"],
         f"limits {deg(ws['servo_limits_rad'][0]):.0f} / {deg(ws['servo_limits_rad'][1]):.0f}"],
        ["largest full-circle tilt [deg]", ws["max_full_circle_tilt_deg"],
         f"bound by the {ws['max_full_circle_tilt_binding']}"],
        ["largest full-circle tilt, well conditioned [deg]",
         ws["max_full_circle_tilt_well_conditioned_deg"],
         f"condition number <= {ws['condition_limit']:g}, no singularity crossed"],
        ["z range at x = y = 0 [mm]",
         f"{ws['z_range_m'][0] * 1e3:.1f} .. {ws['z_range_m'][1] * 1e3:.1f}",
         " / ".join(ws["z_range_binding"])],
        ["largest full-circle translation at home height [mm]",
         ws["max_full_circle_translation_m"] * 1e3,
         f"bound by the {ws['max_full_circle_translation_binding']}"],
        ["collision pairs checked", ws["collision_pairs_checked"],
         f"{len(ws['excluded_collision_pairs'])} excluded (listed in summary.json)"],
    ]
    by_criterion = [[k, deg(v) if v is not None else float("nan")]
                    for k, v in ws["full_circle_tilt_by_criterion_rad"].items()]
    return Section(
        "Workspace",
        paragraphs=["Every verdict comes from the Pinocchio model: IK on the loop closures "
                    "(working mode checked against home per leg), then the servo, "
                    "universal-joint and spherical-joint limits of the parameter file, then "
                    "coal collisions between the bodies of different legs, the plate and the "
                    "base plate. Rays from home give the full-circle figures; 'by criterion' "
                    "says where each limit alone would end the tilt."],
        tables=[Table(["figure", "value", "note"], rows, fmt=".4g"),
                Table(["criterion alone", "full-circle tilt [deg]"], by_criterion, fmt=".3g",
                      caption="Where each limit alone ends the full-circle tilt")],
        images=[p.name for p in plots],
    )


def _bench_section(figures: dict) -> Section:
    rows = [[case, f["median_us"], f.get("p99_us", float("nan")),
             f.get("max_us", float("nan")), f.get("median_iterations", float("nan"))]
            for case, f in figures.items() if "median_us" in f]
    m = figures["machine"]
    return Section(
        "Kinematics timings",
        paragraphs=[f"Machine: {m['platform']}, {m['cpus']} CPUs, Python {m['python']}. "
                    "Shared machine: timings are noisy; `stewart bench kinematics` runs the "
                    "full benchmark. Warm = started from the previous sample of a 200 Hz "
                    "tilt trajectory."],
        tables=[Table(["case", "median [us]", "p99 [us]", "max [us]", "median iterations"],
                      rows, fmt=".1f")],
    )


def run_validate(params: PlatformParams, out_dir: str | Path,
                 settings: ValidateSettings | None = None) -> dict:
    """Run every validation on ``params`` and write the report into ``out_dir``.

    Returns:
        The summary (also written as ``summary.json``).
    """
    s = settings or ValidateSettings()
    folder = Path(out_dir)
    folder.mkdir(parents=True, exist_ok=True)
    t_start = time.perf_counter()
    timings: dict[str, float] = {}
    sm = build_model(params)
    kin = Kinematics(sm)
    sections: list[Section] = []
    summary: dict = {"platform": params.name, "params_file": params.source,
                     "quick": s.quick}

    stages = tqdm(total=6 + int(s.view), desc="stewart validate", unit="stage",
                  disable=not s.progress, position=0)

    def stage(name: str) -> None:
        stages.set_postfix_str(name)

    stage("geometry")
    section, summary["geometry"] = _geometry_section(params, sm, kin, folder)
    sections.append(section)
    stages.update()

    stage("analytic IK")
    t0 = time.perf_counter()
    ik_settings = (ik_validation.IKValidationSettings.quick() if s.quick
                   else ik_validation.IKValidationSettings())
    n_poses = ik_settings.box_grid**2 + ik_settings.random_poses + ik_settings.wide_grid**2
    with tqdm(total=n_poses, desc="IK validation", unit="pose", leave=False,
              disable=not s.progress, position=1) as bar:
        ik_result = ik_validation.run_ik_validation(params, ik_settings, sm, bar.update)
    plots = ik_validation.write_plots(ik_result, folder)
    sections.append(_ik_section(ik_result, plots))
    summary["ik_validation"] = ik_result.summary()
    timings["ik_validation_s"] = time.perf_counter() - t0
    stages.update()

    stage("workspace")
    t0 = time.perf_counter()
    ws_settings = (workspace.WorkspaceSettings.quick() if s.quick
                   else workspace.WorkspaceSettings())
    with tqdm(desc="workspace", unit="pose", leave=False, disable=not s.progress,
              position=1) as bar:
        ws_result = workspace.run_workspace_study(params, ws_settings, progress=bar)
    ws_plots = workspace.write_plots(ws_result, folder)
    sections.append(_workspace_section(ws_result.summary(), ws_plots))
    summary["workspace"] = ws_result.summary()
    timings["workspace_s"] = time.perf_counter() - t0
    stages.update()

    stage("timings")
    t0 = time.perf_counter()
    figures = run_kinematics_benchmark(params, samples=100 if s.quick else s.bench_samples)
    sections.append(_bench_section(figures))
    summary["kinematics_timings_us"] = {
        case: {k: v for k, v in f.items() if k.endswith("_us")}
        for case, f in figures.items() if "median_us" in f}
    summary["machine"] = figures["machine"]
    timings["bench_s"] = time.perf_counter() - t0
    stages.update()

    stage("model mismatch")
    t0 = time.perf_counter()
    with tqdm(desc="mismatch study", unit="run", leave=False, disable=not s.progress,
              position=1) as bar:
        mm_result = mismatch.run_mismatch_study(params, mismatch.MismatchSettings.quick(),
                                                progress=bar, stewart=sm)
    sections.extend(mismatch_sections(mm_result, write_mismatch_plots(mm_result, folder),
                                      brief=True))
    summary["mismatch"] = mm_result.summary()
    timings["mismatch_s"] = time.perf_counter() - t0
    stages.update()

    stage("thesis experiments")
    t0 = time.perf_counter()
    study = StudySettings(quick=True, seeds=1) if s.quick else StudySettings(seeds=2)
    specs = experiment_specs(study)
    with tqdm(total=len(specs), desc="thesis experiments", unit="run", leave=False,
              disable=not s.progress, position=1) as bar:
        thesis_results = run_specs(params, specs, workers=2, progress=bar.update)
    thesis = write_thesis_report(thesis_results, folder / "thesis",
                                 time.perf_counter() - t0)
    sections.extend(thesis_sections(thesis, "thesis"))
    summary["thesis_experiments"] = thesis["tables"]
    timings["thesis_s"] = time.perf_counter() - t0
    stages.update()

    if s.view:
        stage("3-D view")
        from stewart.view import write_html

        write_html(sm, folder / "view.html", sweep=True)
        sections.append(Section("3-D view", paragraphs=[
            "A meshcat scene of the mechanism with a tilt sweep of 0.2 rad; the file plays "
            "without a server (open it in a browser)."], links=[("view.html", "view.html")]))
        stages.update()
    stages.close()

    timings["total_s"] = time.perf_counter() - t_start
    summary["run_time_s"] = timings
    verdicts = {
        "corrected_ik_agrees_to_1e-9": summary["ik_validation"]["corrected_on_reachable_poses"][
            "agrees_to_1e-9"],
        "operating_box_reachable": bool(summary["workspace"].get("operating_box_reachable")),
        "exact_ball_model_agrees_with_full_model": mm_result.exact_agrees(),
        "offset_free_mpc_removes_the_offset": offset_removed(thesis["tables"]),
    }
    summary["verdicts"] = verdicts
    printed_max = ik_result.stat(Variant.AS_PRINTED).max_error_box
    sections.insert(0, Section("Verdicts", tables=[Table(
        ["check", "result"],
        [["corrected eq. 6 agrees with Pinocchio to 1e-9 rad where reachable",
          verdicts["corrected_ik_agrees_to_1e-9"]],
         ["eq. 6 as printed: max error in the operating box [rad]", printed_max],
         ["operating box |alpha|, |beta| <= 0.2 rad reachable at home height",
          verdicts["operating_box_reachable"]],
         [f"exact reduced ball model, driven by the full model's plate motion (every "
          f"physics step), within {mm_result.floor_tolerance * 1e3:g} mm of the full model "
          f"over {mm_result.floor_horizon:g} s (worst window: "
          f"{mm_result.floor() * 1e3:.3g} mm)",
          verdicts["exact_ball_model_agrees_with_full_model"]],
         [f"linear model (eq. 16) within {mm_result.settings.tolerance * 1e3:g} mm over "
          f"{mm_result.settings.horizons[0]:g} s: wobble cells passing (quick grid)",
          f"{summary['mismatch']['envelope']['cells_passing']} of "
          f"{summary['mismatch']['envelope']['cells_covered']}"],
         ["offset-free MPC holds the ball within 3 mm rms of the centre under a 0.1 rad "
          "offset with the thesis's noise, on both plants",
          verdicts["offset_free_mpc_removes_the_offset"]],
         ["run time [s]", timings["total_s"]]], fmt=".3g")]))
    write_report(folder, f"Validation report: platform '{params.name}'", sections, summary)
    return summary
