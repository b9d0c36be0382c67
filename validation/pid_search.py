"""``stewart study pid-search``: the gains of section V-B's PID, searched on the full model.

Every candidate ``(kp, ki, kd)`` of a grid (with one derivative filter ``T_f`` for all) runs
the runs of the thesis study's section V-B on the full Pinocchio model: V-B1
(``offset_free``: the ball held at the centre under the static offset ``d = (0.1, -0.1)``
rad, with the touch film's and the process noise, one run per Monte-Carlo seed) and V-B2
(``offset_free_square``: the square under the same offset, no noise), with the study's
Kalman filter as the observer (:func:`stewart.validation.thesis.study.experiment_specs`).
The runs are the study's own :class:`~stewart.validation.thesis.study.RunSpec` with the
candidate's gains in their settings' ``[pid]`` and the study's ``pd`` controller, which is
``PID(control.pid)``; they run on the project's parallel runner
(:func:`stewart.validation.thesis.parallel.run_specs`).

Three stages: every candidate first runs V-B2 and the first seed of V-B1; only those that
hold the ball in both run the remaining seeds; then the candidates that held every run, best
first, run V-B1 on as many fresh seeds (the check), until one holds the ball in all of them:
the answer. (The noisy runs decide between neighbours of the grid; a candidate picked on
eight seeds alone may owe its place to them.) Each candidate's score (:func:`score_candidate`)
from the true ball states: whether it held the ball in every run, the largest excursion
from the reference, the time after which V-B1's error (averaged over a trailing 0.2 s: the
process noise jitters the ball by millimetres) stays below 2 mm, the integrated
absolute error (IAE) of V-B1 and of V-B2. :func:`best` ranks the candidates that held every
run by their V-B1 IAE (ties: the smaller excursion) and skips those the check refuted.

:func:`loop_margins` gives the crossover and the phase margin of a PID on a linear model
of the ball on the tilting plate (with the plate's height) with the servo's delay and lag,
the measurements docs/pid_search.md uses to say why the printed gains cannot hold the ball.
"""

from __future__ import annotations

import csv
import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from stewart.control.controllers.pid import PIDSettings
from stewart.control.metrics import finite_stat, settle_time
from stewart.control.settings_file import DEFAULT_SETTINGS
from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams
from stewart.validation.thesis.study import (
    RunResult,
    RunSpec,
    StudySettings,
    experiment_specs,
)

#: The experiments of section V-B.
SEARCH_EXPERIMENTS = ("offset_free", "offset_free_square")
#: V-B1's settling band [m] and the trailing window its error is averaged over [s].
SETTLE_BAND, SETTLE_WINDOW = 2e-3, 0.2
#: The derivative filter of every candidate [s] (pid.py: the unfiltered derivative passes the
#: film's noise to the servos).
DERIVATIVE_FILTER = 0.05

Runner = Callable[..., list[RunResult]]


@dataclass(frozen=True)
class SearchSettings:
    """The grid and the runs of a search.

    Attributes:
        kp: proportional gains [rad/m].
        ki: integral gains [rad/m per sample] (eq. 17; ``ki / 0.005`` per second).
        kd: derivative gains [rad s/m].
        derivative_filter: every candidate's derivative low-pass [s].
        seeds: Monte-Carlo seeds of V-B1 (``0 .. seeds - 1``).
        check_seeds: fresh V-B1 seeds of the check (``seeds .. seeds + check_seeds - 1``;
            0: no check).
        quick: the study's short runs (V-B1 5 s, V-B2 1.5 laps).
    """

    kp: tuple[float, ...] = (1.5, 2.0, 2.5)
    ki: tuple[float, ...] = (0.01, 0.02, 0.04)
    kd: tuple[float, ...] = (0.8, 1.0, 1.2)
    derivative_filter: float = DERIVATIVE_FILTER
    seeds: int = 8
    check_seeds: int = 8
    quick: bool = False

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            values = tuple(float(v) for v in getattr(self, name))
            if not values or len(values) > 20:
                raise InputError(f"pid search {name}: give 1 to 20 values, got {len(values)}")
            object.__setattr__(self, name, values)
        if not (isinstance(self.seeds, int) and 1 <= self.seeds <= 100):
            raise InputError(f"pid search seeds = {plain(self.seeds)}: allowed 1..100")
        if not (isinstance(self.check_seeds, int) and 0 <= self.check_seeds <= 100):
            raise InputError(f"pid search check_seeds = {plain(self.check_seeds)}: allowed "
                             "0..100")
        for c in self.candidates():      # checks every gain
            del c

    @classmethod
    def quick_grid(cls) -> SearchSettings:
        """A 2 x 1 x 2 grid, one seed, short runs (the slow test's)."""
        return cls(kp=(1.0, 2.0), ki=(0.02,), kd=(0.6, 1.0), seeds=1, check_seeds=1,
                   quick=True)

    def candidates(self) -> list[PIDSettings]:
        """Every grid point, kp slowest."""
        return [PIDSettings(kp=kp, ki=ki, kd=kd, use_estimated_velocity=True,
                            derivative_filter=self.derivative_filter)
                for kp, ki, kd in itertools.product(self.kp, self.ki, self.kd)]


def candidate_specs(candidate: PIDSettings, seeds: Sequence[int], square: bool,
                    quick: bool = False) -> list[RunSpec]:
    """The study's V-B runs of the ``pid`` controller, with ``candidate``'s gains.

    Args:
        seeds: the V-B1 seeds to run.
        square: also the V-B2 run.
    """
    study = StudySettings(experiments=SEARCH_EXPERIMENTS, plants=("full",),
                          seeds=max(seeds) + 1 if seeds else 1, quick=quick)
    control = replace(DEFAULT_SETTINGS, pid=candidate)
    out = []
    for spec in experiment_specs(study):
        if spec.label != "pid":
            continue
        if spec.experiment == "offset_free" and spec.seed not in seeds:
            continue
        if spec.experiment == "offset_free_square" and not square:
            continue
        out.append(replace(spec, controller="pd", control=control))
    return out


def _error(r: RunResult) -> tuple[np.ndarray, np.ndarray]:
    ref = r.log["reference"]
    n = min(len(ref), len(r.true_state))
    e = np.linalg.norm(r.true_state[:n, [0, 2]] - ref[:n], axis=1)
    return np.arange(n) * r.spec.control.pid.sample_time, e


def _trailing_mean(e: np.ndarray, t: np.ndarray) -> np.ndarray:
    n = max(1, round(SETTLE_WINDOW / (t[1] - t[0]))) if len(t) > 1 else 1
    total = np.cumsum(np.concatenate([[0.0], e]))
    k = np.arange(1, len(e) + 1)
    return (total[k] - total[np.maximum(k - n, 0)]) / np.minimum(k, n)


def _iae(t: np.ndarray, e: np.ndarray) -> float:
    if len(t) < 2 or not np.all(np.isfinite(e)):
        return float("nan")
    return float(np.sum(e[1:]) * (t[1] - t[0]))


def score_candidate(results: Sequence[RunResult]) -> dict:
    """One candidate's figures from its runs (module docstring).

    Returns:
        ``runs``, ``held`` (runs that kept the ball), ``held_all``, ``max_excursion_mm``
        (largest |ball - reference| over the runs, true state, until a failure),
        ``settle_s`` (V-B1's mean time to stay within 2 mm, trailing mean, NaN if a run
        never does),
        ``iae_vb1_mm_s`` (mean over V-B1's runs), ``iae_vb2_mm_s``, ``failure`` (the first).
    """
    if not results:
        raise InputError("score_candidate: no runs")
    settle, iae1, iae2, peak = [], [], [], []
    failures = [r.failure for r in results if r.failure]
    for r in results:
        t, e = _error(r)
        peak.append(finite_stat(np.max, list(e)))
        if r.spec.experiment == "offset_free_square":
            keep = t >= r.spec.reference_start
            iae2.append(_iae(t[keep], e[keep]))
        else:
            settle.append(settle_time(t, _trailing_mean(e, t), SETTLE_BAND)
                          if not r.failure else math.nan)
            iae1.append(_iae(t, e))
    held = len(results) - len(failures)
    return {"runs": len(results), "held": held, "held_all": held == len(results),
            "max_excursion_mm": 1e3 * finite_stat(np.max, peak),
            "settle_s": float(np.mean(settle)) if settle else math.nan,
            "iae_vb1_mm_s": 1e3 * float(np.mean(iae1)) if iae1 else math.nan,
            "iae_vb2_mm_s": 1e3 * float(np.mean(iae2)) if iae2 else math.nan,
            "failure": failures[0] if failures else ""}


@dataclass
class SearchResult:
    """A search's rows (one per candidate, in grid order) and its settings."""

    settings: SearchSettings
    rows: list[dict] = field(default_factory=list)
    wall_time: float = 0.0

    def best(self) -> dict | None:
        """The best row (:func:`best`)."""
        return best(self.rows)


def ranked(rows: Sequence[dict]) -> list[dict]:
    """The rows that held every run and were not refuted by the check, best first."""
    held = [r for r in rows if r["held_all"] and np.isfinite(r["iae_vb1_mm_s"])
            and r.get("confirmed") is not False]
    return sorted(held, key=lambda r: (r["iae_vb1_mm_s"], r["max_excursion_mm"]))


def best(rows: Sequence[dict]) -> dict | None:
    """The first of :func:`ranked` (after the check: the one it confirmed), or None."""
    top = ranked(rows)
    return top[0] if top else None


def pid_of(row: dict) -> PIDSettings:
    """The candidate of a row."""
    return PIDSettings(kp=row["kp"], ki=row["ki"], kd=row["kd"], use_estimated_velocity=True,
                       derivative_filter=row["derivative_filter_s"])


def check(params: PlatformParams, result: SearchResult, workers: int = 2,
          progress: Callable[[int], None] | None = None, runner: Runner | None = None
          ) -> dict | None:
    """Run the third stage (module docstring); returns the confirmed row or None.

    Fills ``check_held`` and ``confirmed`` of the rows it runs.
    """
    if runner is None:
        from stewart.validation.thesis.parallel import run_specs as runner
    s = result.settings
    seeds = list(range(s.seeds, s.seeds + s.check_seeds))
    if not seeds:
        return best(result.rows)
    while (row := best(result.rows)) is not None:
        specs = candidate_specs(pid_of(row), seeds, False, s.quick)
        score = score_candidate(runner(params, specs, workers=workers, progress=progress))
        row["check_held"] = f"{score['held']}/{score['runs']}"
        row["confirmed"] = score["held_all"]
        if row["confirmed"]:
            return row
    return None


def _gains(pid: PIDSettings) -> tuple[float, float, float]:
    return (pid.kp, pid.ki, pid.kd)


def run_search(params: PlatformParams, settings: SearchSettings = SearchSettings(),
               workers: int = 2, progress: Callable[[int], None] | None = None,
               runner: Runner | None = None) -> SearchResult:
    """Run the grid in two stages (module docstring) and score every candidate.

    Args:
        runner: ``runner(params, specs, workers=, progress=)`` -> results in the specs'
            order (default :func:`stewart.validation.thesis.parallel.run_specs`).
    """
    import time

    if runner is None:
        from stewart.validation.thesis.parallel import run_specs as runner
    t0 = time.perf_counter()
    s = settings
    candidates = s.candidates()
    first = [spec for c in candidates for spec in candidate_specs(c, [0], True, s.quick)]
    results: dict[tuple, list[RunResult]] = {_gains(c): [] for c in candidates}
    for r in runner(params, first, workers=workers, progress=progress):
        results[_gains(r.spec.control.pid)].append(r)
    survivors = [c for c in candidates if not any(r.failure for r in results[_gains(c)])]
    rest = [spec for c in survivors for spec in candidate_specs(c, list(range(1, s.seeds)),
                                                                False, s.quick)]
    if rest:
        for r in runner(params, rest, workers=workers, progress=progress):
            results[_gains(r.spec.control.pid)].append(r)
    rows = []
    for c in candidates:
        row = {"kp": c.kp, "ki": c.ki, "ki_per_s": c.ki / c.sample_time, "kd": c.kd,
               "derivative_filter_s": c.derivative_filter, "check_held": "",
               "confirmed": None}
        row.update(score_candidate(results[_gains(c)]))
        rows.append(row)
    result = SearchResult(s, rows)
    check(params, result, workers, progress, runner)
    result.wall_time = time.perf_counter() - t0
    return result


def runs_needed(settings: SearchSettings) -> int:
    """The runs of a search if every candidate ran the first two stages and one the check."""
    return len(settings.candidates()) * (settings.seeds + 1) + settings.check_seeds


# -- the linear loop --------------------------------------------------------------------


def rolling_height(params: PlatformParams) -> float:
    """The plate-height term's length ``h + 2 r / 5`` [m] (:func:`loop_margins`).

    ``h`` is the ball centre's height above the plate's rotation axis (the joints' plane):
    the surface height plus the ball's radius.
    """
    return params.plate_surface_height + params.ball_radius + 0.4 * params.ball_radius


def loop_margins(pid: PIDSettings, params: PlatformParams, extra_delay: float | None = None,
                 plate_height: bool = True) -> dict:
    """Crossover and phase margin of ``pid``'s loop on a linear model with the servos.

    The loop per axis: the ball on the tilting plate, linearised: with the plate angle
    ``u``, ``x'' = 5/7 (g u - h_r u'')`` (Lagrange, rolling without slip, the ball centre
    ``h`` above the rotation axis, ``h_r = h + 2 r / 5``, :func:`rolling_height`; without
    ``plate_height`` it is eq. 16's ``x'' = 5/7 g u``); the PID in continuous form
    (``ki / Ts`` per second, the derivative through its filter); the servo's second-order
    lag (``[servo_model]`` natural frequency and damping) and a pure delay: the servo's
    transport delay plus ``extra_delay`` (default 1.5 ticks: the tick's latency and the
    zero-order hold). The Kalman filter is not in it.

    The plate-height term makes the plant's gain ``5/7 (g / w^2 + h_r)``: it no longer
    falls below ``5/7 h_r``, so ``kd`` keeps the loop's gain above 1 up to where the servo's
    lag or the derivative filter cuts it.

    Up to the Nyquist frequency ``pi / Ts`` only (above it the sampled loop has no
    meaning).

    Returns:
        ``crossover_rad_s``: the highest frequency below Nyquist where ``|L|`` falls through
        1 (NaN if ``|L| > 1`` at Nyquist: the loop never rolls off); ``phase_margin_deg``
        at it; ``gain_at_nyquist``; ``modulus_margin``: ``min |1 + L|`` below Nyquist (the
        distance of the Nyquist curve to -1); ``delay_s`` (the pure delay used) and
        ``delay_phase_deg`` (what the delay alone takes at the crossover).
    """
    sm = params.servo_model
    ts = pid.sample_time
    delay = sm.transport_delay + (1.5 * ts if extra_delay is None else extra_delay)
    w = np.logspace(-1, math.log10(math.pi / ts), 20000)
    s = 1j * w
    h = rolling_height(params) if plate_height else 0.0
    plant = 5.0 / 7.0 * (9.81 - h * s ** 2) / s ** 2
    c = pid.kp + pid.ki / ts / s + pid.kd * s / (1 + pid.derivative_filter * s)
    wn, zeta = sm.natural_frequency, sm.damping_ratio
    servo = wn ** 2 / (s ** 2 + 2 * zeta * wn * s + wn ** 2)
    loop = plant * c * servo * np.exp(-s * delay)
    gain = np.abs(loop)
    out = {"crossover_rad_s": math.nan, "phase_margin_deg": math.nan,
           "gain_at_nyquist": float(gain[-1]),
           "modulus_margin": float(np.min(np.abs(1.0 + loop))), "delay_s": delay,
           "delay_phase_deg": math.nan}
    falls = np.flatnonzero((gain[:-1] >= 1.0) & (gain[1:] < 1.0))
    if gain[-1] < 1.0 and falls.size:
        k = falls[-1]
        margin = 180.0 + math.degrees(float(np.angle(loop[k])))
        out.update(crossover_rad_s=float(w[k]),
                   phase_margin_deg=(margin + 180.0) % 360.0 - 180.0,
                   delay_phase_deg=float(math.degrees(w[k] * delay)))
    return out


# -- outputs ----------------------------------------------------------------------------

COLUMNS = ("kp", "ki", "ki_per_s", "kd", "derivative_filter_s", "runs", "held", "held_all",
           "max_excursion_mm", "settle_s", "iae_vb1_mm_s", "iae_vb2_mm_s", "failure",
           "check_held", "confirmed")


def write_csv(result: SearchResult, path: str | Path) -> Path:
    """The rows as CSV (:data:`COLUMNS`)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=COLUMNS)
        writer.writeheader()
        for row in result.rows:
            writer.writerow({k: (f"{row[k]:.4g}" if isinstance(row[k], float) else row[k])
                             for k in COLUMNS})
    return path


def read_csv(path: str | Path, settings: SearchSettings) -> SearchResult:
    """A search's rows back from its CSV (to rerun the check on them: ``--resume``)."""
    rows = []
    with Path(path).open(newline="") as f:
        for raw in csv.DictReader(f):
            row: dict = {}
            for k in COLUMNS:
                v = raw.get(k, "")
                if k in ("runs", "held"):
                    row[k] = int(v)
                elif k in ("held_all", "confirmed"):
                    row[k] = {"True": True, "False": False}.get(v)
                elif k in ("failure", "check_held"):
                    row[k] = v
                else:
                    row[k] = float(v) if v not in ("", "nan") else math.nan
            rows.append(row)
    if not rows:
        raise InputError(f"{path}: no rows")
    return SearchResult(settings, rows)


def _cell(value: object, fmt: str) -> str:
    if isinstance(value, float) and not np.isfinite(value):
        return "-"
    return format(value, fmt) if isinstance(value, float) else str(value)


def format_table(rows: Sequence[dict]) -> str:
    """The rows as a Markdown table (the best marked)."""
    top = best(rows)
    lines = ["| kp | ki (per s) | kd | held | max excursion mm | within 2 mm from s | "
             "IAE V-B1 mm s | IAE V-B2 mm s | first failure | check seeds held |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        mark = " **best**" if r is top else ""
        lines.append(
            f"| {r['kp']:g} | {r['ki']:g} ({r['ki_per_s']:g}) | {r['kd']:g} | "
            f"{r['held']}/{r['runs']}{mark} | {_cell(r['max_excursion_mm'], '.0f')} | "
            f"{_cell(r['settle_s'], '.2f')} | {_cell(r['iae_vb1_mm_s'], '.1f')} | "
            f"{_cell(r['iae_vb2_mm_s'], '.1f')} | {r['failure'][:40]} | "
            f"{r.get('check_held') or ''} |")
    return "\n".join(lines)


def plot_heatmap(result: SearchResult, path: str | Path) -> Path:
    """The search as a heat map: per ki a kp x kd map of the V-B1 IAE.

    Coloured: the candidates that held every run ("check" and the runs held where the check
    refuted one); a cross where a run lost the ball (with the runs held); the best circled.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    s = result.settings
    rows = {(r["kp"], r["ki"], r["kd"]): r for r in result.rows}
    held = [r["iae_vb1_mm_s"] for r in result.rows if r["held_all"]]
    vmin, vmax = (min(held), max(held)) if held else (0.0, 1.0)
    top = result.best()
    fig, axes = plt.subplots(1, len(s.ki), figsize=(3.6 * len(s.ki) + 1.0, 3.4),
                             squeeze=False)
    image = None
    for ax, ki in zip(axes[0], s.ki, strict=True):
        grid = np.full((len(s.kp), len(s.kd)), np.nan)
        for i, kp in enumerate(s.kp):
            for j, kd in enumerate(s.kd):
                r = rows[(kp, ki, kd)]
                if r["held_all"] and r.get("confirmed") is False:
                    ax.text(j, i, f"check\n{r['check_held']}", ha="center", va="center",
                            color="white", fontsize=8)
                if r["held_all"]:
                    grid[i, j] = r["iae_vb1_mm_s"]
                else:
                    ax.text(j, i, f"x\n{r['held']}/{r['runs']}", ha="center",
                            va="center", color="0.3", fontsize=8)
                if top is r:
                    ax.scatter([j], [i], s=500, facecolors="none", edgecolors="red",
                               linewidths=2)
        image = ax.imshow(grid, origin="lower", cmap="viridis", vmin=vmin, vmax=vmax,
                          aspect="auto")
        ax.set_xticks(range(len(s.kd)), [f"{v:g}" for v in s.kd])
        ax.set_yticks(range(len(s.kp)), [f"{v:g}" for v in s.kp])
        ax.set_xlabel("kd [rad s/m]")
        ax.set_ylabel("kp [rad/m]")
        ax.set_title(f"ki = {ki:g} per sample ({ki / 0.005:g}/s)", fontsize=9)
    if image is not None:
        fig.colorbar(image, ax=list(axes[0]), label="IAE V-B1 [mm s]")
    fig.suptitle(f"PID gain search on the full model, T_f = {s.derivative_filter:g} s "
                 "(x: a run lost the ball; red: the best, held on the check seeds too)",
                 fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path


def write_outputs(result: SearchResult, out: str | Path) -> dict[str, Path]:
    """``pid_search.csv``, ``pid_search.md`` (the table) and ``pid_search.png`` in ``out``."""
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    table = out / "pid_search.md"
    table.write_text(format_table(result.rows) + "\n")
    return {"csv": write_csv(result, out / "pid_search.csv"), "table": table,
            "plot": plot_heatmap(result, out / "pid_search.png")}
