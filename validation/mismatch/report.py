"""Report sections of the mismatch study, for ``stewart study mismatch`` and ``validate``.

:func:`report_sections` builds the page's sections from a :class:`MismatchResult` and its
plots; :func:`write_study_report` runs nothing, it writes ``index.html`` and
``summary.json`` (via :func:`stewart.validation.report.write_report`).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.validation.mismatch.models import ABLATIONS, FLOOR_KEY, MODEL_LABELS, MODELS
from stewart.validation.mismatch.runs import MismatchSettings
from stewart.validation.mismatch.summary import ABLATION_ROWS, LINEAR, MismatchResult
from stewart.validation.report import Section, Table, write_report


def _mm(x: float | None) -> float:
    return math.nan if x is None or not math.isfinite(x) else x * 1e3


def _verdict_rows(result: MismatchResult) -> list[list]:
    s = result.settings
    rows = []
    for key in (LINEAR, "eq16@actual"):
        env = result.envelope(key)
        ranges = "; ".join(
            f"{e['frequency_hz']:g} Hz: A <= {math.degrees(e['max_amplitude_rad']):.2g} deg "
            f"({e['peak_rate_rad_s']:.2g} rad/s)" for e in env["per_frequency"]
            if e["max_amplitude_rad"] is not None) or "none"
        safe = env["safe_peak_rate_rad_s"]
        acc = env["safe_peak_angular_acceleration_rad_s2"]
        rows.append([f"linear model (eq. 16), {key.split('@')[1]} plate motion: within "
                     f"{s.tolerance * 1e3:g} mm over {s.horizons[0]:g} s",
                     f"{env['cells_passing']} of {env['cells_covered']} covered cells",
                     ranges, "-" if safe is None else f"{safe:.3g}",
                     "-" if acc is None else f"{acc:.3g}"])
    rows.append([f"the judge's own error ({FLOOR_KEY}): within "
                 f"{result.floor_tolerance * 1e3:g} mm over {result.floor_horizon:g} s",
                 f"worst window {_mm(result.floor()):.2g} mm: "
                 f"{'yes' if result.exact_agrees() else 'NO'}", "-", "-", "-"])
    return rows


def _model_table(result: MismatchResult, horizon: float, keys: list[str]) -> Table:
    rows = []
    for key in keys:
        model, drive = key.split("@")
        a = result.aggregate(key, horizon)
        rows.append([MODEL_LABELS.get(model, model), drive, _mm(a["grid_median"]),
                     _mm(a["grid_max"]), _mm(a["steps_ramps_max"]), _mm(a["square"]),
                     _mm(a["disturbance"])])
    stat = f"p{result.settings.cell_percentile:g}"
    return Table(["model", "plate motion", "wobble grid: median [mm]", "wobble grid: max [mm]",
                  "steps and ramps: max [mm]", "square (PD) [mm]", "disturbance (PD) [mm]"],
                 rows, caption=f"Position error over {horizon:g} s ({stat} of each run's "
                 "windows, then median / max over runs)", fmt=".3g")


def _representative_table(result: MismatchResult) -> Table:
    s = result.settings
    keys = [f"{m}@{d}" for d in ("commanded", "actual") for m in MODELS]
    rows = []
    for point in result.representative():
        for h in s.horizons:
            rows.append([f"{math.degrees(point['amplitude_rad']):.2g} deg, "
                         f"{point['frequency_hz']:g} Hz ({point['peak_rate_rad_s']:.2g} rad/s)",
                         f"{h:g}", point["coverage"][str(h)]]
                        + [_mm(point["errors_m"][k][str(h)]) for k in keys])
    header = ["wobble (peak rate)", "horizon [s]", "coverage"] + [
        f"{m} ({d[:3]}.) [mm]" for d in ("commanded", "actual") for m in MODELS]
    return Table(header, rows, caption="Representative wobbles (n/a: no window counted)",
                 fmt=".3g")


def _ablation_table(result: MismatchResult) -> Table:
    s = result.settings
    tables = {h: result.ablation_table(h) for h in s.horizons}
    rows = []
    for label, (_key, _, text) in ABLATION_ROWS.items():
        row: list = [label, text]
        for h in s.horizons:
            t = tables[h][label]
            row += [_mm(t["grid_median"]), _mm(t["square"]), _mm(t["disturbance"])]
        rows.append(row)
    header = ["removed", "what"] + [f"{name} {h:g} s [mm]" for h in s.horizons
                                    for name in ("grid median", "square", "disturbance")]
    return Table(header, rows, caption="Cost of each simplification: the exact model with it, "
                 "against the full model", fmt=".3g")


def _runs_table(result: MismatchResult) -> Table:
    s = result.settings
    h0 = s.horizons[0]
    keys = [f"{m}@commanded" for m in MODELS] + ["exact@actual"]
    rows = []
    for r in result.cases:
        if r.case.kind == "sine":
            continue
        rows.append([r.case.label, r.run.stop, float(r.run.t[-1]), r.coverage(h0),
                     float(r.run.saturated.mean())]
                    + [_mm(result.figure(r, k, h0)) for k in keys])
    return Table(["run", "ended", "simulated [s]", f"coverage {h0:g} s", "servos saturated"]
                 + [f"{k} {h0:g} s [mm]" for k in keys], rows,
                 caption="Steps, ramps and closed-loop runs", fmt=".3g")


def _judge(s: MismatchSettings) -> SimulationSettings:
    return SimulationSettings(integrator=s.integrator, physics_dt=s.physics_dt)


def _method_paragraphs(result: MismatchResult) -> list[str]:
    s = result.settings
    t = result.timings
    return [
        "Judge: the full Pinocchio model (closed-loop mechanism, servo model with delay, "
        "quantisation, rate and torque limits, deadband and lag, rolling ball), commanded "
        f"through its IK every 5 ms; {_judge(s).describe()}, contact_refresh = 1. The "
        "judge's own error is the floor: the exact reduced model replayed along the plate "
        "motion the full model recorded at every physics "
        f"step ({FLOOR_KEY}), worst {result.floor_horizon:g}-s window "
        f"{_mm(result.floor()):.2g} mm (bound {result.floor_tolerance * 1e3:g} mm). The "
        "'actual' drive below samples that motion every 5 ms: its error (exact@actual) is "
        "the floor of the ablations.",
        "Plate motions: circular wobbles alpha = A cos(2 pi f t), beta = A sin(2 pi f t) "
        "on the amplitude x frequency grid (peak rate 2 pi f A); steps and ramps of both "
        "angles; closed-loop-like runs whose command comes from a rate-limited PD on the "
        f"ball (beta = -({s.pd_gain:g} e_x + {s.pd_damping:g} e_x'), alpha = "
        f"+({s.pd_gain:g} e_y + {s.pd_damping:g} e_y'), {s.pd_rate_limit:g} rad/s): a "
        f"square of side {2 * s.square_half_side * 1e3:g} mm tracked with fifth-order "
        f"polynomials, and a disturbance of {s.disturbance:g} rad on both angles for "
        f"{s.disturbance_time:g} s. The recorded command is replayed open loop.",
        "Drives: COMMANDED = what an MPC designed on a reduced model assumes (the analytic "
        "wobble; otherwise the 5-ms targets joined by straight lines, zero angular "
        "acceleration; the target sent at t_k is the pose for t_k + 5 ms); ACTUAL = the full "
        "model's plate: pose from observe(), rates from the simulator's v, the mid-step "
        "pose by cubic Hermite interpolation and, per 5-ms step, the mean acceleration "
        "(rate change / 5 ms). The reduced models are integrated by RK4 at 5 ms.",
        "Windows: from start times every "
        f"{' / '.join(f'{w * 1e3:g} ms' for w in s.window_spacing)} (per horizon), after "
        f"{s.settle_time:g} s of servo settling, each model starts from the full model's "
        "ball state (x, x', y, y', spin) and predicts; the window's error is the largest "
        "distance between predicted and full-model ball positions. The ball starts at rest "
        "(centre, or the square's corner); a run ends when the ball leaves the touch film "
        f"or the plate tilts beyond {s.max_plate_tilt:g} rad; a window counts only if the "
        "ball stays on the film and in contact (no lift-off). A run's figure is the "
        f"{s.cell_percentile:g}th percentile of its windows (the maximum is in "
        "summary.json).",
        f"Run time {result.runtime:.0f} s ({t.get('workers', 1)} process(es); full model "
        f"{t['full_model_s']:.0f} s, predictions {t['predictions_s']:.0f} s of CPU) for "
        f"{t['simulated_s']:.0f} s simulated in {len(result.cases)} runs.",
    ]


def _findings(result: MismatchResult) -> list[str]:
    s = result.settings
    h0 = s.horizons[0]
    ranking = result.ranking(h0)
    square = result.find("square")
    text = [f"Ranking over {h0:g} s on the closed-loop runs (largest first): "
            + ", ".join(ranking) + ". Over the wobble grid (median): "
            + ", ".join(result.ranking(h0, "grid_median")) + "."]
    if square is not None:
        run = square.run
        jitter = (run.rate[1:, 3:5] - (run.command[1:, 3:5] - run.command[:-1, 3:5])
                  / float(run.t[1] - run.t[0])).std()
        text.append(f"Servo chatter: in the gentle square run the plate's actual rates "
                    f"differ from the commanded ones by {jitter:.2g} rad/s rms (deadband, "
                    "quantisation and delay of the servo model). Through the ball's "
                    "coupling to the plate's angular acceleration (5/7 (h + 2/5 r) = "
                    "0.022 m) and the plate's translation this costs the exact model "
                    f"{_mm(result.figure(square, 'exact@commanded', h0)):.2g} mm over "
                    f"{h0:g} s when it assumes the commanded motion, against "
                    f"{_mm(result.figure(square, 'exact@actual', h0)):.2g} mm with the "
                    "actual one.")
    stopped = [r.case.label for r in result.cases if r.run.stop.startswith("plate beyond")]
    if stopped:
        text.append(f"{len(stopped)} runs were stopped because the plate tilted beyond "
                    f"{s.max_plate_tilt:g} rad: the servos saturate at their torque limit and "
                    "the plate is thrown far from its command (" + "; ".join(stopped[:4])
                    + ("; ..." if len(stopped) > 4 else "") + ").")
    text.append("Eq. 14 as printed is run as printed: its gravity terms have the wrong sign "
                "for eq. 3's angles, so on a still tilted plate it predicts the ball rolling "
                "uphill; eq. 14 corrected equals the exact model under the commanded motion "
                "(no translation, no yaw), as it should.")
    return text


def _envelope_text(result: MismatchResult) -> str:
    s = result.settings
    h0 = s.horizons[0]
    lin, exact = result.sine_map(LINEAR, h0), result.sine_map("exact@commanded", h0)
    low = slice(0, min(2, lin.shape[1]))
    ratio = float(np.nanmedian(lin[:, low] / exact[:, low]))
    return (f"At the lowest frequencies the linear model's error is {ratio:.2g} times the "
            "exact model's under the same commanded motion: there the floor is the servos "
            "(deadband, quantisation, compliance under the ball's load), not eq. 16's "
            "simplifications. At higher frequencies the missing angular-acceleration "
            "(transport) term, the servo lag and, beyond the servos' torque, saturation take "
            "over; the 'actual' panel removes the servos and keeps eq. 16's own errors.")


#: Every discrepancy of the printed eqs. 13-16 (details: docs/eq14_discrepancies.md).
EQ14_DISCREPANCIES = Table(
    ["equation", "printed", "correct (project conventions)", "kind"],
    [
        ["13", "V = m g^T p, g = [0, 0, -g] (= -m g z)", "V = +m g z", "sign: the source of "
         "every gravity sign below"],
        ["14a", "-5/7 g sin(beta)", "+5/7 g sin(beta)", "sign"],
        ["14a", "+2/7 r beta''", "-5/7 (h + 2/5 r) beta'' cos(alpha)", "sign and factor; "
         "transport term -5/7 h beta'' missing"],
        ["14a", "-5/7 alpha' beta' y_b", "-10/7 alpha' beta' cos(alpha) y_b",
         "factor 2 (Euler rates used as body rates)"],
        ["14a", "+5/7 beta'^2 x_b, factor 5/7", "the same", "right"],
        ["14a", "(none)", "+2/7 r alpha' omega_n; -5/7 a_ox; third-order terms",
         "missing: spin coupling (a fifth state), plate translation"],
        ["14b", "+5/7 g cos(beta) sin(alpha)", "-5/7 g cos(beta) sin(alpha)", "sign"],
        ["14b", "+2/7 r alpha''", "+5/7 (h + 2/5 r) alpha''", "factor; transport term "
         "missing"],
        ["14b", "-5/7 alpha' beta' x_b", "0 (cancels for eq. 3's rotation order)", "extra"],
        ["14b", "+5/7 alpha'^2 y_b", "the same (leading order)", "right"],
        ["14b", "(none)", "+2/7 r beta' cos(alpha) omega_n; -5/7 a_oy; omega_n' = -(alpha' "
         "x_b' + beta' cos(alpha) y_b')/r", "missing"],
        ["15", "x'' = -5/7 beta g, y'' = +5/7 alpha g", "+5/7 g beta, -5/7 g alpha", "sign"],
        ["16", "A row 3 = [0 0 1 0]", "[0 0 0 1]", "typo"],
        ["16", "B = [[0,0],[0,-5/7g],[0,0],[5/7g,0]]", "[[0,0],[5/7g,0],[0,0],[0,-5/7g]]",
         "columns swapped (u = [alpha, beta]) and sign"],
        ["IV-C", "B_di 4x2, C_di 2x4", "6x2 and 2x2 for model (21)", "dimension, sign"],
    ], caption="The thesis's ball equations, term by term (h: ball centre above the plate "
    "frame origin, 35 mm here)")


def report_sections(result: MismatchResult, plots: list[Path], brief: bool = False
                    ) -> list[Section]:
    """The report's sections; ``brief``: one section (for ``stewart validate``)."""
    s = result.settings
    names = [p.name for p in plots]
    verdict = Table(["verdict", "cells", f"envelope per frequency (A, peak rate) over "
                     f"{s.horizons[0]:g} s", "safe peak rate [rad/s]",
                     "safe peak angular acceleration [rad/s^2]"], _verdict_rows(result),
                    caption="Where the simplified model predicts the ball within the "
                    "tolerance (every amplitude up to A passes at that frequency; 'safe': "
                    "every covered cell below passes)")
    keys = [f"{m}@{d}" for d in ("commanded", "actual") for m in MODELS]
    if brief:
        first = [n for n in names if n.startswith(("mismatch_maps_", "mismatch_ranking",
                                                    "mismatch_envelope"))][:3]
        return [Section("Model mismatch (reduced ball models against the full model)",
                        paragraphs=_method_paragraphs(result)[:1] + _findings(result),
                        tables=[verdict, _model_table(result, s.horizons[0], keys),
                                _ablation_table(result), EQ14_DISCREPANCIES], images=first)]
    return [
        Section("Verdict", paragraphs=_findings(result), tables=[verdict]),
        Section("Method", paragraphs=_method_paragraphs(result)),
        Section("The models over the MPC horizon and over 1 s",
                tables=[_model_table(result, h, keys) for h in s.horizons]
                + [_representative_table(result)],
                images=[n for n in names if n.startswith("mismatch_maps_")]),
        Section("Which simplification costs most",
                paragraphs=[f"{k}: {v}" for k, v in ABLATIONS.items()],
                tables=[_ablation_table(result)],
                images=[n for n in names if n.startswith(("mismatch_ablations",
                                                          "mismatch_ranking"))]),
        Section("Envelope of the linear model", paragraphs=[_envelope_text(result)],
                images=[n for n in names if n.startswith("mismatch_envelope")]),
        Section("Steps, ramps and closed-loop runs", tables=[_runs_table(result)],
                images=[n for n in names if n.startswith("mismatch_closed_loop")]),
        Section("The errors of eq. 14", tables=[EQ14_DISCREPANCIES],
                paragraphs=["Details, and which convention would make each printed term "
                            "right: docs/eq14_discrepancies.md."]),
    ]


def write_study_report(result: MismatchResult, plots: list[Path], folder: str | Path
                       ) -> dict:
    """Write ``index.html`` and ``summary.json`` into ``folder``; return the summary."""
    summary = result.summary()
    write_report(folder, f"Model-mismatch study: platform '{result.platform}'",
                 report_sections(result, plots), summary)
    return summary
