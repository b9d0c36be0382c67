"""The metrics of ``stewart study thesis``: one row of figures per run and experiment.

Each experiment's analysis reads its runs' true ball states (the touch film's noise is not
part of a controller's performance) and gives the figures of the thesis's tables and
figures: overshoot, rise and settling times and NMSE, the rejection of a push, the
intrusion into the keep-out circle, the tracking error per lap, the time the offset-free
MPC's estimate finds the offset.
"""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, replace

import numpy as np

from stewart.control.metrics import finite_stat as _finite
from stewart.control.metrics import settle_time as _settle
from stewart.control.metrics import step_metrics
from stewart.validation.thesis.study import (
    OBSTACLE_GOAL,
    SQUARE_SIDE_TIME,
    THESIS_OFFSET,
    RunResult,
)


def run_times(r: RunResult) -> np.ndarray:
    """The time of each tick of a run [s], (N,)."""
    return np.arange(len(r.true_state)) * 0.005


def tracking_error(r: RunResult, reference: np.ndarray | None = None) -> np.ndarray:
    """|ball - reference| per tick [m]; the reference defaults to the log's."""
    ref = r.log["reference"] if reference is None else reference
    n = min(len(ref), len(r.true_state))
    return np.linalg.norm(r.true_state[:n, [0, 2]] - ref[:n], axis=1)


def _failed(r: RunResult) -> str:
    return r.failure or ("" if not r.events else f"{len(r.events)} contact events")


# -- per-experiment analysis ------------------------------------------------------------


def analyse_stabilisation(runs: list[RunResult]) -> list[dict]:
    rows = []
    by_plant = defaultdict(list)
    for r in runs:
        by_plant[r.spec.plant].append(r)
    for plant, group in by_plant.items():
        mses = {}
        for r in group:
            x = r.true_state[:, 0]
            t = run_times(r)
            if r.failure or not np.all(np.isfinite(x)):
                rows.append({"plant": plant, "controller": r.spec.label, "PO %": np.nan,
                             "RT s": np.nan, "ST s": np.nan, "NMSE": np.nan,
                             "note": _failed(r)})
                continue
            m = step_metrics(t, x, 0.0, start=r.spec.start[0])
            mses[r.spec.label] = m.mse
            rows.append({"plant": plant, "controller": r.spec.label, "PO %": m.overshoot,
                         "RT s": m.rise_time, "ST s": m.settling_time, "NMSE": m.mse,
                         "note": _failed(r)})
        # Table I's NMSE: divided by the worst of PD, MPC and aMPC (the printed-gain PD and
        # the platform MPC are shown on that scale but do not set it).
        reference = {k: v for k, v in mses.items() if k in ("pd", "mpc", "ampc")} or mses
        worst = max(reference.values(), default=0.0)
        for row in rows:
            if row["plant"] == plant and row["controller"] in mses:
                row["NMSE"] = mses[row["controller"]] / worst if worst > 0 else 0.0
    return rows


def analyse_disturbance(runs: list[RunResult]) -> list[dict]:
    rows = []
    for r in runs:
        e = tracking_error(r)
        t = run_times(r)[:len(e)]
        rows.append({"plant": r.spec.plant, "controller": r.spec.label,
                     "peak |e| mm": 1e3 * float(np.nanmax(e)),
                     "peak at s": float(t[np.nanargmax(e)]),
                     "back within 1 mm s": _settle(t, e, 1e-3),
                     "mean |e| mm": 1e3 * float(np.nanmean(e)), "note": _failed(r)})
    return rows


def analyse_obstacle(runs: list[RunResult]) -> list[dict]:
    rows = []
    for r in runs:
        p = r.true_state[:, [0, 2]]
        dist = np.linalg.norm(p, axis=1)
        t = run_times(r)
        goal = np.linalg.norm(p - np.array(OBSTACLE_GOAL), axis=1)
        rows.append({"plant": r.spec.plant, "controller": r.spec.label,
                     "closest to centre mm": 1e3 * float(np.nanmin(dist)),
                     "deepest intrusion mm": 1e3 * max(0.0, 0.05 - float(np.nanmin(dist))),
                     "within 2 mm of goal s": _settle(t, goal, 2e-3),
                     "final error mm": 1e3 * float(goal[-1]), "note": _failed(r)})
    return rows


def _lap_errors(r: RunResult) -> tuple[np.ndarray, np.ndarray]:
    e = tracking_error(r)
    t = run_times(r)[:len(e)]
    return t, e


def analyse_square(runs: list[RunResult]) -> list[dict]:
    rows = []
    lap = 4 * SQUARE_SIDE_TIME
    for r in runs:
        t, e = _lap_errors(r)
        after = t >= min(lap, t[-1] / 2)        # after the first lap (the start transient)
        rows.append({"plant": r.spec.plant, "controller": r.spec.label,
                     "max |e| mm": 1e3 * float(np.nanmax(e[after])),
                     "mean |e| mm": 1e3 * float(np.nanmean(e[after])), "note": _failed(r)})
    return rows


def analyse_offset_free(runs: list[RunResult]) -> list[dict]:
    groups = defaultdict(list)
    for r in runs:
        groups[(r.spec.plant, r.spec.label)].append(r)
    d_true = np.array(THESIS_OFFSET)
    rows = []
    for (plant, label), group in groups.items():
        d_found, settle, final, peak, failures = [], [], [], [], 0
        for r in group:
            t = run_times(r)
            # The estimate, averaged over a trailing 0.2 s (the raw estimate carries the
            # 2.5 mm film noise: about 0.02 rad rms), against the true offset.
            d_hat = r.log["disturbance"]
            window = 40
            kernel = np.ones(window) / window
            smooth = np.column_stack([np.convolve(d_hat[:, j], kernel)[:len(d_hat)]
                                      for j in range(2)])
            smooth[:window] = d_hat[:window]
            d_err = np.linalg.norm(smooth - d_true, axis=1)
            d_found.append(_settle(t[:len(d_err)], d_err, 0.1 * np.linalg.norm(d_true)))
            e = tracking_error(r)
            settle.append(_settle(t[:len(e)], e, 2e-3))
            final.append(1e3 * float(np.sqrt(_finite(np.mean, list(e[-200:] ** 2)))))
            peak.append(1e3 * _finite(np.max, list(e)))
            failures += bool(r.failure)
        rows.append({"plant": plant, "controller": label, "runs": len(group),
                     "d found s": _finite(np.mean, d_found) if label != "pid" else np.nan,
                     "d found s (std)": _finite(np.std, d_found) if label != "pid" else np.nan,
                     "|e| < 2 mm from s": _finite(np.mean, settle),
                     "final rms |e| mm": _finite(np.mean, final),
                     "max |e| mm (lowest)": _finite(np.min, peak),
                     "max |e| mm (highest)": _finite(np.max, peak),
                     "failed runs": failures,
                     "note": "; ".join(sorted({_failed(r) for r in group if r.failure}))[:120]})
    return rows


def analyse_offset_free_square(runs: list[RunResult]) -> list[dict]:
    rows = []
    lap = 4 * SQUARE_SIDE_TIME
    for r in runs:
        t, e = _lap_errors(r)
        keep = t >= r.spec.reference_start            # laps from the square's start
        t, e = t[keep] - r.spec.reference_start, e[keep]
        laps = int(np.floor(t[-1] / lap + 1e-9))
        per_lap = [1e3 * _finite(np.mean, list(e[(t >= k * lap) & (t < (k + 1) * lap)]))
                   for k in range(max(laps, 1))]
        last = t >= t[-1] - lap
        rows.append({"plant": r.spec.plant, "controller": r.spec.label,
                     "mean |e| per lap mm": ", ".join(f"{v:.2f}" for v in per_lap),
                     "last lap max |e| mm": 1e3 * _finite(np.max, list(e[last])),
                     "last lap mean |e| mm": 1e3 * _finite(np.mean, list(e[last])),
                     "note": _failed(r)})
    return rows


ANALYSES = {"stabilisation": analyse_stabilisation, "disturbance": analyse_disturbance,
            "obstacle": analyse_obstacle, "square": analyse_square,
            "offset_free": analyse_offset_free,
            "offset_free_square": analyse_offset_free_square}


def is_variant_run(r: RunResult) -> bool:
    """Whether a run is one of the model-variant table's (label ``<controller>@<variant>``)."""
    return "@" in r.spec.label


def analyse(results: list[RunResult]) -> dict[str, list[dict]]:
    """Per experiment, the metric rows (see ``ANALYSES``); the model-variant runs apart."""
    by_experiment = defaultdict(list)
    for r in results:
        if not is_variant_run(r):
            by_experiment[r.spec.experiment].append(r)
    return {name: ANALYSES[name](runs) for name, runs in by_experiment.items()}


def offset_removed(tables: dict[str, list[dict]], tolerance_mm: float = 3.0) -> bool:
    """Whether the offset-free MPC held the ball near the centre under the offset.

    True if, in every plant of the ``offset_free`` experiment, it stayed within
    ``tolerance_mm`` rms over the last 1 s, with no failed run.
    """
    rows = [r for r in tables.get("offset_free", []) if r["controller"] == "offset-free-mpc"]
    return bool(rows) and all(r["failed runs"] == 0 and r["final rms |e| mm"] < tolerance_mm
                              for r in rows)


# -- the goals of the platform controllers, and the model-variant table --------------------

#: Per experiment, the figures the goals and the model-variant table show: (what, format
#: of an analysis row).
METRICS = {
    "stabilisation": ("rise / settling time", "{RT s:.2f} / {ST s:.2f} s"),
    "disturbance": ("back within 1 mm", "{back within 1 mm s:.2f} s"),
    "obstacle": ("intrusion into the 50 mm circle / within 2 mm of the goal",
                 "{deepest intrusion mm:.1f} mm / {within 2 mm of goal s:.2f} s"),
    "square": ("max / mean error", "{max |e| mm:.2f} / {mean |e| mm:.2f} mm"),
    "offset_free": ("d within 10 % / the ball's largest excursion",
                    "{d found s:.2f} +- {d found s (std):.2f} s / "
                    "{max |e| mm (lowest):.0f}-{max |e| mm (highest):.0f} mm"),
    "offset_free_square": ("last lap max / mean error",
                           "{last lap max |e| mm:.2f} / {last lap mean |e| mm:.2f} mm"),
    "pid_v_b": ("runs that lost the ball (V-B1 and V-B2)", "{failed runs:.0f} of {runs:.0f}"),
}


@dataclass(frozen=True)
class Goal:
    """A goal of the platform controllers on one experiment.

    Attributes:
        experiment: a key of :data:`METRICS` (``pid_v_b``: V-B's PID over both V-B
            experiments).
        keys, limits: the analysis row's figures and their upper limits (all must hold).
        today, new: the labels of today's controllers and of the new ones.
        goal: the goal as the table says it.
    """

    experiment: str
    keys: tuple[str, ...]
    limits: tuple[float, ...]
    today: tuple[str, ...]
    new: tuple[str, ...]
    goal: str


#: The goals table's rows (docs/platform_mpc.md). The obstacle row sets the braking obstacle
#: MPC (``obstacle-mpc-direct``, the thesis's) beside the one that plans round the circle
#: (``obstacle-mpc``, docs/obstacle.md); the PID row measures V-B's PID (its gains are
#: :data:`stewart.validation.thesis.study.OFFSET_PID`, found by ``stewart study pid-search``).
GOALS = (
    Goal("square", ("max |e| mm", "mean |e| mm"), (2.0, 1.0), ("mpc-preview",),
         ("pmpc-preview",), "<= 2 / <= 1 mm"),
    Goal("obstacle", ("deepest intrusion mm", "within 2 mm of goal s"), (2.0, 4.0),
         ("obstacle-mpc-direct",), ("obstacle-mpc",), "<= 2 mm / within 4 s"),
    Goal("offset_free", ("d found s", "max |e| mm (highest)"), (2.0, 20.0),
         ("offset-free-mpc",), ("pmpc-of", "pmpc-of-vi-c1"), "<= 2 s / <= 20 mm"),
    Goal("disturbance", ("back within 1 mm s",), (0.8,), ("ampc", "mpc", "pd"), ("pmpc",),
         "MPC <= 0.8 s"),
    Goal("stabilisation", ("RT s", "ST s"), (0.27, 0.59), ("ampc",), ("pmpc",),
         "the thesis's aMPC: 0.27 / 0.59 s"),
    Goal("pid_v_b", ("failed runs",), (0.0,), ("pid",), ("pid",), "holds the ball in every run"),
)


def _pid_rows(tables: dict[str, list[dict]]) -> list[dict]:
    """V-B's PID over both V-B experiments: runs and runs that lost the ball, per plant."""
    out: dict[str, dict] = {}
    for row in tables.get("offset_free", []):
        if row["controller"] == "pid":
            entry = out.setdefault(row["plant"], {"plant": row["plant"], "controller": "pid",
                                                  "runs": 0, "failed runs": 0})
            entry["runs"] += row["runs"]
            entry["failed runs"] += row["failed runs"]
    for row in tables.get("offset_free_square", []):
        if row["controller"] == "pid":
            entry = out.setdefault(row["plant"], {"plant": row["plant"], "controller": "pid",
                                                  "runs": 0, "failed runs": 0})
            entry["runs"] += 1
            entry["failed runs"] += int("s: " in row["note"])   # "<t> s: <why>"
    return list(out.values())


def _show(experiment: str, row: dict) -> str:
    try:
        return METRICS[experiment][1].format_map(row)
    except (KeyError, ValueError, TypeError):
        return "n/a"


def goals_table(tables: dict[str, list[dict]]) -> dict[str, list[dict]]:
    """The goals (:data:`GOALS`) against the analysed tables, per plant.

    Returns ``{plant: [row, ...]}``, a row per goal and new controller: ``experiment``,
    ``metric``, ``today`` (today's controllers' figures), ``new`` (the new one's),
    ``goal`` and ``met`` ("yes", "no", or "not run" when the new controller's row is
    missing). A figure that is NaN (the ball left, or never settled) misses its goal.
    """
    tables = {**tables, "pid_v_b": _pid_rows(tables)}
    plants = [p for p in ("reduced", "full")
              if any(r["plant"] == p for rows in tables.values() for r in rows)]
    out: dict[str, list[dict]] = {}
    for plant in plants:
        rows = []
        for goal in GOALS:
            found = {r["controller"]: r for r in tables.get(goal.experiment, [])
                     if r["plant"] == plant}
            if not found:
                continue
            today = ", ".join(f"{c}: {_show(goal.experiment, found[c])}"
                              for c in goal.today if c in found) or "not run"
            for new in goal.new:
                row = found.get(new)
                if row is None:
                    met = "not run"
                else:
                    values = [row.get(k, np.nan) for k in goal.keys]
                    ok = all(np.isfinite(v) and v <= lim + 1e-12
                             for v, lim in zip(values, goal.limits, strict=True))
                    met = "yes" if ok else "no"
                rows.append({"experiment": goal.experiment,
                             "metric": METRICS[goal.experiment][0], "today": today,
                             "new": f"{new}: " + (_show(goal.experiment, row) if row
                                                  else "not run"),
                             "goal": goal.goal, "met": met})
        out[plant] = rows
    return out


def variant_table(results: list[RunResult]) -> list[dict]:
    """The model-variant table: the full plant's platform controllers per model variant.

    One row per experiment and variant (the main runs are ``all``; ``today``: the
    experiment's eq. 21 MPC with the thesis's weights), with the experiment's figures
    (:data:`METRICS`) and the controller's median tick time [us] over the runs.
    """
    from stewart.validation.thesis.study import (
        MODEL_VARIANTS,
        PLATFORM_RUNS,
        TODAY,
        variant_label,
    )

    full = [r for r in results if r.spec.plant == "full"]
    if not any(is_variant_run(r) for r in full):
        return []
    rows = []
    for experiment in PLATFORM_RUNS:
        label = variant_label(experiment)
        groups = [("today", TODAY[experiment])] + [
            (v, label if v == "all" else f"{label}@{v}") for v in MODEL_VARIANTS]
        for variant, name in groups:
            group = [r for r in full if r.spec.experiment == experiment and r.spec.label == name
                     and r.spec.seed == 0]          # (the variant runs have the first seed)
            if not group:
                continue
            analysed = ANALYSES[experiment]([replace(r, spec=replace(r.spec, label=name))
                                             for r in group])
            ticks = np.concatenate([r.log["controller_time"] for r in group])
            rows.append({"experiment": experiment, "variant": variant, "controller": name,
                         "figures": _show(experiment, analysed[0]),
                         "controller tick median us": 1e6 * float(np.median(ticks)),
                         "failed runs": sum(bool(r.failure) for r in group)})
    return rows
