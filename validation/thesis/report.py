"""Tables, figures and the report of ``stewart study thesis``.

Each experiment of :mod:`stewart.validation.thesis.study` gets one table with our figures
per plant and controller beside the thesis's, and one figure like the thesis's. The figures
are the metrics of :mod:`stewart.validation.thesis.analysis`, computed on the plant's true
ball state (the touch film's noise is not part of a controller's performance).
"""

from __future__ import annotations

from collections import defaultdict
from pathlib import Path

import numpy as np

from stewart.bench import machine_info, machine_line
from stewart.validation.report import Section, Table, write_report
from stewart.validation.thesis.analysis import (
    analyse,
    goals_table,
    is_variant_run,
    run_times,
    tracking_error,
    variant_table,
)
from stewart.validation.thesis.study import (
    AGGRESSIVE_POSITION_WEIGHT,
    OBSTACLE_GOAL,
    OFFSET_PID,
    SQUARE_SIDE,
    SQUARE_SIDE_TIME,
    THESIS_OFFSET,
    RunResult,
)

#: The thesis's figures (section V), for the tables.
THESIS = {
    "stabilisation": {"pd": {"PO %": 0.70, "RT s": 0.28, "ST s": 0.46, "NMSE": 0.527},
                      "mpc": {"PO %": 0.40, "RT s": 0.39, "ST s": 0.70, "NMSE": 0.596},
                      "ampc": {"PO %": 3.63, "RT s": 0.27, "ST s": 0.59, "NMSE": 1.000}},
    "square": {"mpc-preview": {"max |e| mm": 0.11, "mean |e| mm": 0.06},
               "pd": {"max |e| mm": 1.44, "mean |e| mm": 0.73}},
    "offset_free": {"offset-free-mpc": {"d found s": 1.7}},
}

LABELS = {"pd": "PD", "pd-thesis": "PD (thesis gains 15.2/4.2)", "mpc": "MPC",
          "ampc": "aggressive MPC", "mpc-preview": "MPC (preview)", "pid": "PID",
          "offset-free-mpc": "offset-free MPC", "offset-free-mpc-preview":
          "offset-free MPC (preview)", "unconstrained": "MPC, no keep-out",
          "obstacle-mpc": "MPC with keep-out circle, round it",
          "obstacle-mpc-direct": "MPC with keep-out circle, braking", "pmpc": "platform MPC",
          "pmpc-preview": "platform MPC (preview)", "pmpc-of": "platform offset-free MPC",
          "pmpc-of-vi-c1": "platform offset-free MPC, VI-C1 schedule",
          "pmpc-of-preview": "platform offset-free MPC (preview)",
          "pmpc-of-preview-vi-c1": "platform offset-free MPC (preview), VI-C1 schedule"}


TITLES = {
    "stabilisation": "1. Stabilisation (V-A1, Fig. 8, Table I)",
    "disturbance": "2. Disturbance rejection: 0.1 rad for 0.1 s (V-A2, Fig. 9)",
    "obstacle": "3. Setpoint across a keep-out circle of 0.05 m (V-A3, Fig. 10)",
    "square": "4. Square tracking with a 20-sample preview (V-A4, Fig. 11)",
    "offset_free": "5. Offset-free stabilisation, d = (0.1, -0.1) rad, with noise (V-B1, "
                   "Fig. 12)",
    "offset_free_square": "6. Offset-free square tracking, d = (0.1, -0.1) rad (V-B2, "
                          "Fig. 13)",
}

NOTES = {
    "stabilisation": (
        "Ball from x = 50 mm to the centre, no noise, no preview; the reduced plant gives "
        "the controllers the true state, the full plant a noise-free Kalman filter. NMSE is "
        "normalised by the worst of PD, MPC and aMPC per plant (as Table I). Why our figures "
        "differ: (i) the thesis's standard MPC weights (Q = 5/2/0 per axis, R = 0.2) cannot "
        "give its rise time of 0.39 s. However cheap the input, the cost 5 x^2 + 2 x'^2 is "
        "minimised by x' = -sqrt(5/2) x, a first-order decay of time constant "
        "sqrt(2/5) = 0.63 s, whose 10-90 % rise time is 2.2 x 0.63 = 1.39 s: what we measure, "
        "and it stays 1.38-1.40 s when Q is scaled up 10^4 times. RT = 0.39 s needs a "
        "velocity weight about 13 times smaller relative to the position weight; the printed "
        "Q (or its units) is not what ran. Our aggressive MPC "
        f"(position weight {AGGRESSIVE_POSITION_WEIGHT:g}, chosen: the thesis gives none) "
        "lands near the thesis's MPC figures. (ii) The PD gains: the printed P = 15.2, "
        "D = 4.2 are stable on the reduced plant with the true state, but on the full model "
        "the first tick's 0.2 rad step (the output limit) throws the ball off the plate "
        "(lift-off events): they are shown, and our PD uses kp = 1, kd = 0.5."),
    "disturbance": (
        "The plate is pushed 0.1 rad about both axes for the first 0.1 s (the disturbed "
        "pose is what the servos receive, so on the full model the servo lag shapes the "
        "push). The thesis shows this only as Fig. 9 (no numbers): PID fastest to reject, "
        "aMPC overcompensates."),
    "obstacle": (
        "From (70, 20) mm to (-70, -20) mm across a keep-out circle of radius 50 mm at the "
        "centre, soft constraint (slack), one linearised QP per tick. Without the circle the "
        "MPC goes straight through the centre. 'braking': the keep-out rows alone (planner "
        "'direct', no offset estimate): the MPC sees the circle only 0.1 s ahead and brakes "
        "at its edge; the start, the centre and the set point lie on one line, so it "
        "intrudes, swings wide and is slow to reach the set point. Its slack penalties are "
        "(1e3, 1e5), ten times below the library's defaults: with those it brakes so hard "
        "(the plate swung from -0.04 to +0.2 rad in 40 ms) that on the full model the ball "
        "lifts off at 0.51 s and leaves the plate. 'round it' (the settings file's default): "
        "the same MPC follows a timed reference round the circle (tangent, arc of radius "
        "65 mm, tangent, at most 0.15 m/s and 0.4 m/s^2, counter-clockwise on this symmetric "
        "line) and plans with the Kalman filter's offset estimate. The plain MPC's final "
        "error on the full model is its static offset (servo compliance under the ball's "
        "load), which the offset estimate removes."),
    "square": (
        f"Square of side {1e3 * SQUARE_SIDE:.0f} mm, {SQUARE_SIDE_TIME:g} s per side, "
        "fifth-order moves (the thesis gives no size); errors after the first lap. The MPC "
        "uses the 21-sample preview with the dynamic feed-forward: the velocities, plate "
        "angles and rates that the preview asks for (control/mpc.py, reference_velocity="
        "'feedforward'); the PD acts on the current error with the reference's rate. On "
        "its own linear model (eq. 21) this MPC tracks the square at 0.18 / 0.11 mm max / "
        "mean (a test), the thesis's 0.11 / 0.06 mm; with velocity references only it "
        "lags by 31 / 20 mm, because the rate penalty R then pulls the plan towards zero "
        "rates. What remains here is model mismatch: the reduced model's transport terms "
        "and, on the full model, the servo lag, compliance and the plate's height."),
    "offset_free": (
        "Static offset d = (0.1, -0.1) rad, touch-film noise 2.5 mm and process noise "
        "0.01 rad per tick (the thesis's levels, see validation/disturbances.py for how "
        "they are read), Kalman filter as the disturbance observer with the thesis's "
        "weights, repeated over noise seeds (mean and std). 'd found': the time after which "
        "the estimate (averaged over a trailing 0.2 s) stays within 10 % of |d| (the "
        "thesis: about 1.7 s). PID: "
        f"kp = {OFFSET_PID.kp:g}, ki = {OFFSET_PID.ki:g}, kd = {OFFSET_PID.kd:g} on the "
        f"Kalman filter's state, derivative low-passed over {OFFSET_PID.derivative_filter:g} "
        "s: the gains of stewart study pid-search (docs/pid_search.md; the printed gains "
        "are not usable on this plant, see experiment 1)."),
    "offset_free_square": (
        "The square under the static offset, no noise; the ball starts at the centre and "
        "the square 2 s later (started at the first corner, 40 mm from the film's edge "
        "with d pushing it there, the ball leaves the full model's plate before the filter "
        "has found d). Laps count from the square's start. The offset-free MPC's last-lap "
        "error should match experiment 4's MPC (the thesis: equal in magnitude)."),
}


# -- figures ----------------------------------------------------------------------------


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_experiment(name: str, runs: list[RunResult], path: Path) -> Path:
    """The experiment's figure (like the thesis's), one column per plant."""
    plt = _plt()
    plants = sorted({r.spec.plant for r in runs}, key=["reduced", "full"].index)
    spatial = name in ("obstacle", "square", "offset_free_square")
    fig, axes = plt.subplots(2 if not spatial else 1, len(plants),
                             figsize=(6.5 * len(plants), 7 if not spatial else 5.5),
                             squeeze=False, constrained_layout=True)
    for col, plant in enumerate(plants):
        group = [r for r in runs if r.spec.plant == plant and r.spec.seed == 0]
        if spatial:
            ax = axes[0, col]
            if name == "obstacle":
                ax.add_patch(plt.Circle((0, 0), 50, color="0.85"))
                for k, r in enumerate(group):
                    p = 1e3 * r.true_state[:, [0, 2]]
                    v = np.linalg.norm(r.true_state[:, [1, 3]], axis=1)
                    sc = ax.scatter(p[:, 0], p[:, 1], c=v, s=3, cmap="viridis")
                    ax.annotate(LABELS.get(r.spec.label, r.spec.label),
                                p[min(100 * (k + 1), len(p) - 1)], fontsize=8)  # (k+1)/2 s
                fig.colorbar(sc, ax=ax, label="speed [m/s]")
                ax.plot(*(1e3 * np.array(group[0].spec.start)), "ko")
                ax.plot(*(1e3 * np.array(OBSTACLE_GOAL)), "kx", ms=10)
            else:
                ref = 1e3 * group[0].log["reference"]
                ax.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
                for r in group:
                    p = 1e3 * r.true_state[:, [0, 2]]
                    ax.plot(p[:, 0], p[:, 1], lw=1, label=LABELS.get(r.spec.label,
                                                                     r.spec.label))
                ax.legend(fontsize=8)
            ax.set_aspect("equal")
            ax.set_xlabel("x_b [mm]")
            ax.set_ylabel("y_b [mm]")
            ax.set_title(f"{plant} plant")
            continue
        top, bottom = axes[0, col], axes[1, col]
        for r in group:
            t = run_times(r)
            label = LABELS.get(r.spec.label, r.spec.label)
            if name == "stabilisation":
                top.plot(t, 1e3 * r.true_state[:, 0], label=label)
                bottom.semilogy(t, np.maximum(1e3 * np.abs(r.true_state[:, 0]), 1e-4),
                                label=label)
                top.set_ylabel("x_b [mm]")
                bottom.set_ylabel("|x_b| [mm]")
            elif name == "disturbance":
                e = tracking_error(r)
                top.plot(t, 1e3 * r.true_state[:, 0], label=f"{label} x_b")
                top.plot(t, 1e3 * r.true_state[:, 2], "--", label=f"{label} y_b")
                bottom.plot(t[:len(e)], 1e3 * e, label=label)
                top.set_ylabel("ball [mm]")
                bottom.set_ylabel("|e| [mm]")
            else:   # offset_free
                e = tracking_error(r)
                top.plot(t[:len(e)], 1e3 * e, label=label)
                top.set_ylabel("|e| (true state) [mm]")
                if r.spec.label.startswith("offset-free"):
                    d = r.log["disturbance"]
                    bottom.plot(t[:len(d)], d[:, 0], label="d_beta estimate")
                    bottom.plot(t[:len(d)], d[:, 1], label="d_alpha estimate")
                    for v in THESIS_OFFSET:
                        bottom.axhline(v, color="k", ls=":", lw=1)
                    bottom.set_ylabel("disturbance estimate [rad]")
        top.set_title(f"{plant} plant")
        bottom.set_xlabel("t [s]")
        top.legend(fontsize=8)
        bottom.legend(fontsize=8)
    fig.suptitle(TITLES[name])
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def plot_goals(results: list[RunResult], path: Path) -> Path | None:
    """Today's and the platform controllers on the full plant: the square, the offset."""
    full = [r for r in results if r.spec.plant == "full" and r.spec.seed == 0
            and not is_variant_run(r)]
    square = [r for r in full if r.spec.experiment == "square"
              and r.spec.label in ("mpc-preview", "pmpc-preview")]
    offset = [r for r in full if r.spec.experiment == "offset_free"
              and r.spec.label in ("offset-free-mpc", "pmpc-of", "pmpc-of-vi-c1")]
    if not square and not offset:
        return None
    plt = _plt()
    fig, (left, right) = plt.subplots(1, 2, figsize=(13, 5.5), constrained_layout=True)
    if square:
        ref = 1e3 * square[0].log["reference"]
        left.plot(ref[:, 0], ref[:, 1], "k--", lw=1, label="reference")
        for r in square:
            p = 1e3 * r.true_state[:, [0, 2]]
            left.plot(p[:, 0], p[:, 1], lw=1, label=LABELS.get(r.spec.label, r.spec.label))
        left.set_aspect("equal")
        left.set_xlabel("x_b [mm]")
        left.set_ylabel("y_b [mm]")
        left.legend(fontsize=8)
    left.set_title("square with preview (V-A4), full plant")
    for r in offset:
        e = tracking_error(r)
        right.plot(run_times(r)[:len(e)], 1e3 * e, lw=1,
                   label=LABELS.get(r.spec.label, r.spec.label))
    right.axhline(20, color="k", ls=":", lw=1, label="goal: 20 mm")
    right.set_xlabel("t [s]")
    right.set_ylabel("|e| (true state) [mm]")
    right.set_title("offset-free, d = (0.1, -0.1) rad, noise (V-B1), full plant, seed 0")
    right.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


GOALS_NOTE = (
    "Today's controllers (the eq. 21 MPCs with the thesis's weights, the PD) beside the "
    "platform controllers (the MPC on the platform model, control/controllers/"
    "mpc_platform.py, with the settings' [platform_mpc] Q, by default (500, 5) per axis, "
    "its offset-free variant on the platform "
    "Kalman filter, with and without VI-C1's schedule), measured in the same runs, and the "
    "goals (docs/platform_mpc.md explains each miss). The reduced plant's platform model "
    "has the pivot only (its plate follows the command: no lag, no compliance); the full "
    "plant's has the servo lag and delay, the pivot and the compliance.")
VARIANTS_NOTE = (
    "The full plant's platform controllers with each option of the platform model alone "
    "(lag: the servo lag and delay; pivot: the plate's rotation about a point below the "
    "ball; compliance: the plate's tilt under the ball's weight), all of them, none "
    "(eq. 21 with the platform MPC's weights and reference), and today's eq. 21 MPC with "
    "the thesis's weights; the first noise seed; the controller's median tick time.")


def _goals_tables(goals: dict[str, list[dict]]) -> list[Table]:
    return [Table(["plant", "experiment", "metric", "today", "new", "goal", "met?"],
                  [[plant, g["experiment"], g["metric"], g["today"], g["new"], g["goal"],
                    g["met"]] for g in rows]) for plant, rows in goals.items()]


def _variants_table(rows: list[dict]) -> Table:
    return Table(["experiment", "model variant", "controller", "figures",
                  "controller tick median us", "failed runs"],
                 [[r["experiment"], r["variant"], r["controller"], r["figures"],
                   r["controller tick median us"], r["failed runs"]] for r in rows], fmt=".3g")


def format_goals(goals: dict[str, list[dict]], variants: list[dict] | None = None) -> str:
    """The goals table per plant (and the model-variant table) as plain text."""
    lines = []
    for plant, rows in goals.items():
        lines.append(f"Goals of the platform controllers, {plant} plant")
        lines.append("  experiment | metric | today | new | goal | met?")
        for g in rows:
            lines.append(f"  {g['experiment']} | {g['metric']} | {g['today']} | {g['new']} | "
                         f"{g['goal']} | {g['met']}")
        lines.append("")
    if variants:
        lines.append("Model variants (full plant): experiment | variant | figures | "
                     "controller tick median us")
        for r in variants:
            lines.append(f"  {r['experiment']} | {r['variant']} | {r['figures']} | "
                         f"{r['controller tick median us']:.0f}"
                         + (f" | {r['failed runs']} failed" if r["failed runs"] else ""))
        lines.append("")
    return "\n".join(lines)


def goals_markdown(goals: dict[str, list[dict]], variants: list[dict]) -> str:
    """The goals tables and the model-variant table as Markdown (``goals.md``)."""
    lines = ["# Goals of the platform controllers", "", GOALS_NOTE, ""]
    for plant, rows in goals.items():
        lines += [f"## {plant} plant", "", "| experiment | metric | today | new | goal | met? |",
                  "|---|---|---|---|---|---|"]
        lines += [f"| {g['experiment']} | {g['metric']} | {g['today']} | {g['new']} | "
                  f"{g['goal']} | {g['met']} |" for g in rows]
        lines.append("")
    if variants:
        lines += ["## Model variants (full plant)", "", VARIANTS_NOTE, "",
                  "| experiment | model variant | controller | figures | controller tick "
                  "median us | failed runs |", "|---|---|---|---|---|---|"]
        lines += [f"| {r['experiment']} | {r['variant']} | {r['controller']} | {r['figures']} "
                  f"| {r['controller tick median us']:.0f} | {r['failed runs']} |"
                  for r in variants]
        lines.append("")
    return "\n".join(lines)


# -- report -----------------------------------------------------------------------------


def _table(name: str, rows: list[dict]) -> Table:
    keys = [k for k in rows[0] if k not in ("plant", "controller", "note")]
    header = ["plant", "controller", *keys, "note"]
    body = [[r["plant"], LABELS.get(r["controller"], r["controller"]),
             *[r[k] for k in keys], r["note"]] for r in rows]
    for controller, figures in THESIS.get(name, {}).items():
        body.append(["thesis (SIL)", LABELS.get(controller, controller),
                     *[figures.get(k, "") for k in keys], "printed"])
    return Table(header, body, fmt=".3g")


def format_tables(tables: dict[str, list[dict]]) -> str:
    """Plain-text tables for the terminal."""
    lines = []
    for name, rows in tables.items():
        lines.append(TITLES[name])
        t = _table(name, rows)
        for row in [t.header, *t.rows]:
            cells = [f"{c:.3g}" if isinstance(c, float) else str(c) for c in row[:-1]]
            lines.append("  " + " | ".join(cells))
        lines.append("")
    return "\n".join(lines)


def thesis_sections(summary: dict, folder: str) -> list[Section]:
    """The study's tables as sections of another report; figures from ``folder``."""
    out = []
    for name, rows in summary["tables"].items():
        out.append(Section(TITLES[name], [NOTES[name]], [_table(name, rows)],
                           [f"{folder}/{name}.png"]))
    return out


def write_thesis_report(results: list[RunResult], out: str | Path, wall_time: float
                        ) -> dict:
    """Write ``index.html``, ``summary.json`` and the figures into ``out``."""
    out = Path(out)
    tables = analyse(results)
    by_experiment = defaultdict(list)
    for r in results:
        if not is_variant_run(r):
            by_experiment[r.spec.experiment].append(r)
    sections = []
    goals = goals_table(tables)
    variants = variant_table(results)
    if goals:
        image = plot_goals(results, out / "goals.png")
        sections.append(Section("Goals of the platform controllers", [GOALS_NOTE],
                                _goals_tables(goals), [image.name] if image else []))
    if variants:
        sections.append(Section("Model variants (full plant)", [VARIANTS_NOTE],
                                [_variants_table(variants)]))
    for name, rows in tables.items():
        image = plot_experiment(name, by_experiment[name], out / f"{name}.png")
        sections.append(Section(TITLES[name], [NOTES[name]], [_table(name, rows)],
                                [image.name]))
    machine = machine_info()
    full = next((r.spec.simulation() for r in results if r.spec.plant == "full"), None)
    integration = (f"The full plant integrates with {full.describe()}. " if full else "")
    sections.append(Section("Runs", [
        f"{len(results)} closed-loop runs in {wall_time:.0f} s wall time. " + integration
        + machine_line(machine)]))
    summary = {"tables": tables, "goals": goals, "variants": variants, "runs": len(results),
               "wall_time_s": wall_time, "machine": machine}
    if full is not None:
        summary["full_plant_integration"] = {"integrator": full.integrator,
                                             "physics_dt_s": full.physics_dt}
    write_report(out, "The thesis's section V experiments, reproduced", sections, summary)
    if goals:
        (out / "goals.md").write_text(goals_markdown(goals, variants))
    return summary
