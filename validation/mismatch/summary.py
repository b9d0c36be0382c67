"""Results of the mismatch study: maps, the verdict envelope, the ablation ranking, summary.

:class:`MismatchResult` holds one :class:`CaseResult` (the prediction errors along one run)
per full-model run and derives every figure from their window errors. A cell of a map is one wobble
(amplitude x frequency); its value, like every run's figure, is the
``settings.cell_percentile`` (95th) percentile of its counted windows' errors: nearly the
worst window, robust to a single one (NaN when no window counted, see the coverage map).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np

from stewart.validation.mismatch import models as mm

if TYPE_CHECKING:  # pragma: no cover
    from stewart.validation.mismatch.runs import Case, FullRun, MismatchSettings

#: The ablation table: label -> (predictor key, on the tilted-base runs) and what it drops.
ABLATION_ROWS: dict[str, tuple[str, bool, str]] = {
    "none (exact model)": ("exact@actual", False, "the exact model itself on the 5-ms "
                           "samples of the actual motion: the floor of the ablations (the "
                           "judge's own error is exact@replay)"),
    **{name: (f"{name}@actual", False, text) for name, text in mm.ABLATIONS.items()},
    "servo_dynamics_and_delay": ("exact@commanded", False, "the exact model driven by the "
                                 "commanded instead of the actual plate motion (servo "
                                 "delay, rate limit, lag, deadband, compliance)"),
    "base_tilt": ("exact@actual", True, "the full model on a base tilted by base_tilt, the "
                  "exact model assuming a level base"),
}
LINEAR = mm.LINEAR_KEY


def _finite_max(values: list[float] | np.ndarray) -> float:
    arr = np.asarray(values, float)
    arr = arr[np.isfinite(arr)]
    return float(arr.max()) if arr.size else math.nan


def _finite_median(values: np.ndarray) -> float:
    arr = np.asarray(values, float)
    arr = arr[np.isfinite(arr)]
    return float(np.median(arr)) if arr.size else math.nan


def _json_float(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


@dataclass(frozen=True)
class CaseResult:
    """Prediction errors along one run.

    Attributes:
        run: the full-model run.
        starts: per horizon [s], start times of the counted windows [s], (W,).
        planned: per horizon, the number of windows the planned run would have had.
        errors: per predictor key (``"model@drive"``) and horizon, the error of each
            counted window [m], (W,).
        examples: per predictor key, the positions ``[x, y]`` predicted over the longest
            horizon from the first counted window, (n + 1, 2) (closed-loop runs only).
    """

    run: FullRun
    starts: dict[float, np.ndarray]
    planned: dict[float, int]
    errors: dict[str, dict[float, np.ndarray]]
    examples: dict[str, np.ndarray] = field(default_factory=dict)

    @property
    def case(self) -> Case:
        return self.run.case

    def coverage(self, horizon: float) -> float:
        planned = self.planned[horizon]
        return self.starts[horizon].size / planned if planned else math.nan

    def worst(self, key: str, horizon: float, percentile: float = 100.0) -> float:
        """A percentile (default: the maximum) of the window errors [m]; NaN if none."""
        e = self.errors.get(key, {}).get(horizon)
        return float(np.percentile(e, percentile)) if e is not None and e.size else math.nan


@dataclass(frozen=True)
class MismatchResult:
    """Everything the mismatch study found (see ``study.run_mismatch_study``).

    Attributes:
        platform: the platform's name.
        settings: the settings used.
        cases: one result per full-model run.
        runtime: wall time of the study [s].
        timings: ``full_model_s``, ``predictions_s``, ``simulated_s``.
    """

    platform: str
    settings: MismatchSettings
    cases: tuple[CaseResult, ...]
    runtime: float
    timings: dict[str, float]

    # ------------------------------------------------------------------ access
    def find(self, kind: str, amplitude: float | None = None,
             frequency: float | None = None, tilted: bool = False) -> CaseResult | None:
        """The first case result of that kind (and amplitude, frequency), or None."""
        for r in self.cases:
            c = r.case
            if c.kind == kind and c.tilted == tilted and \
                    (amplitude is None or math.isclose(c.amplitude, amplitude)) and \
                    (frequency is None or math.isclose(c.frequency, frequency)):
                return r
        return None

    @property
    def predictor_keys(self) -> list[str]:
        """Every predictor key of the level-base runs, in evaluation order."""
        first = next(r for r in self.cases if not r.case.tilted)
        return list(first.errors)

    def _grid(self, value: Any, tilted: bool = False) -> np.ndarray:
        s = self.settings
        out = np.full((len(s.amplitudes), len(s.frequencies)), math.nan)
        for i, a in enumerate(s.amplitudes):
            for j, f in enumerate(s.frequencies):
                r = self.find("sine", a, f, tilted)
                if r is not None:
                    out[i, j] = value(r)
        return out

    def figure(self, r: CaseResult, key: str, horizon: float) -> float:
        """A run's error figure [m]: the settings' percentile of its window errors."""
        return r.worst(key, horizon, self.settings.cell_percentile)

    def sine_map(self, key: str, horizon: float, tilted: bool = False,
                 percentile: float | None = None) -> np.ndarray:
        """Error figure [m] per wobble, (len(amplitudes), len(frequencies))."""
        q = self.settings.cell_percentile if percentile is None else percentile
        return self._grid(lambda r: r.worst(key, horizon, q), tilted)

    def coverage_map(self, horizon: float, tilted: bool = False) -> np.ndarray:
        """Counted / planned windows per wobble, (len(amplitudes), len(frequencies))."""
        return self._grid(lambda r: r.coverage(horizon), tilted)

    def saturation_map(self) -> np.ndarray:
        """Fraction of each wobble's samples with a servo at its torque limit."""
        return self._grid(lambda r: float(np.mean(r.run.saturated)))

    @property
    def peak_rates(self) -> np.ndarray:
        """Peak plate rate ``2 pi f A`` [rad/s] per wobble, (n_amplitudes, n_frequencies)."""
        s = self.settings
        return 2 * math.pi * np.outer(s.amplitudes, s.frequencies)

    @property
    def peak_accelerations(self) -> np.ndarray:
        """Peak plate angular acceleration ``(2 pi f)^2 A`` [rad/s^2], like peak_rates."""
        s = self.settings
        return (2 * math.pi) ** 2 * np.outer(s.amplitudes, np.square(s.frequencies))

    # ------------------------------------------------------------------ figures
    def aggregate(self, key: str, horizon: float, tilted: bool = False) -> dict[str, float]:
        """Error figures [m] of one predictor, summarised by group of runs.

        Keys: ``grid_median`` and ``grid_max`` (over the wobble cells), ``steps_ramps_max``,
        ``square``, ``disturbance``, ``closed_loop_max``.
        """
        grid = self.sine_map(key, horizon, tilted)
        others = [r for r in self.cases if r.case.tilted == tilted]
        steps = [self.figure(r, key, horizon) for r in others
                 if r.case.kind in ("step", "ramp")]
        square = [self.figure(r, key, horizon) for r in others if r.case.kind == "square"]
        dist = [self.figure(r, key, horizon) for r in others if r.case.kind == "disturbance"]
        return {"grid_median": _finite_median(grid), "grid_max": _finite_max(grid),
                "steps_ramps_max": _finite_max(steps), "square": _finite_max(square),
                "disturbance": _finite_max(dist), "closed_loop_max": _finite_max(square + dist)}

    def ablation_table(self, horizon: float) -> dict[str, dict[str, float]]:
        """:meth:`aggregate` for every row of :data:`ABLATION_ROWS`."""
        return {label: self.aggregate(key, horizon, tilted)
                for label, (key, tilted, _) in ABLATION_ROWS.items()}

    def ranking(self, horizon: float, by: str = "closed_loop_max") -> list[str]:
        """Ablations (not the floor) ordered by decreasing cost in column ``by``."""
        table = self.ablation_table(horizon)
        rows = [(v[by], k) for k, v in table.items() if k != "none (exact model)"
                and math.isfinite(v[by])]
        return [k for _, k in sorted(rows, reverse=True)]

    @property
    def floor_tolerance(self) -> float:
        """Bound on the judge's own error [m] (``settings.floor_tolerance``)."""
        return self.settings.floor_tolerance

    @property
    def floor_horizon(self) -> float:
        """The horizon of the floor's windows [s]: the longest."""
        return max(self.settings.horizons)

    def floor(self) -> float:
        """The judge's own error [m]: the exact model's worst window along the plate.

        The exact model replayed along the plate motion of every physics step
        (:data:`~stewart.validation.mismatch.models.FLOOR_KEY`), over :attr:`floor_horizon`, every
        level-base run.
        """
        h = self.floor_horizon
        return _finite_max([r.worst(mm.FLOOR_KEY, h) for r in self.cases
                            if not r.case.tilted])

    def exact_agrees(self) -> bool:
        """The exact reduced model reproduces the full model (floor within tolerance).

        Two independent derivations of the rolling ball agree: :meth:`floor` is at most
        :attr:`floor_tolerance` (and some window was counted).
        """
        return bool(self.floor() <= self.floor_tolerance)

    def envelope(self, key: str = LINEAR, horizon: float | None = None,
                 tolerance: float | None = None) -> dict[str, Any]:
        """Where ``key`` predicts every counted window within ``tolerance``.

        Per frequency, the largest amplitude up to which every amplitude passes (None if
        the smallest fails or has no window), with its peak rate ``2 pi f A`` and peak
        angular acceleration ``(2 pi f)^2 A``. ``safe_peak_rate``: the largest peak rate
        of a passing cell below which every covered cell passes (likewise
        ``safe_peak_acceleration``).
        """
        s = self.settings
        horizon = s.horizons[0] if horizon is None else horizon
        tol = s.tolerance if tolerance is None else tolerance
        err = self.sine_map(key, horizon)
        ok = np.isfinite(err) & (err <= tol)
        covered = np.isfinite(err)
        per_frequency = []
        for j, f in enumerate(s.frequencies):
            best = None
            for i, a in enumerate(s.amplitudes):
                if not ok[i, j]:
                    break
                best = a
            per_frequency.append({
                "frequency_hz": f, "max_amplitude_rad": best,
                "peak_rate_rad_s": None if best is None else mm.peak_rate(best, f),
                "peak_angular_acceleration_rad_s2":
                    None if best is None else (2 * math.pi * f) ** 2 * best})

        def safe(measure: np.ndarray) -> float | None:
            failing = measure[covered & ~ok]
            limit = failing.min() * (1 - 1e-9) if failing.size else math.inf
            passing = measure[ok & (measure < limit)]
            return float(passing.max()) if passing.size else None

        return {"predictor": key, "horizon_s": horizon, "tolerance_m": tol,
                "cells_passing": int(ok.sum()), "cells_covered": int(covered.sum()),
                "cells_total": int(err.size), "non_empty": bool(ok.any()),
                "per_frequency": per_frequency,
                "passing_cells": [[s.amplitudes[i], s.frequencies[j]]
                                  for i, j in zip(*np.nonzero(ok), strict=True)],
                "safe_peak_rate_rad_s": safe(self.peak_rates),
                "safe_peak_angular_acceleration_rad_s2": safe(self.peak_accelerations)}

    def representative(self) -> list[dict[str, Any]]:
        """Errors of every predictor at the settings' representative (A, f) cells."""
        s = self.settings
        out = []
        for a, f in s.representative:
            i = int(np.argmin(np.abs(np.array(s.amplitudes) - a)))
            j = int(np.argmin(np.abs(np.log(np.array(s.frequencies) / f))))
            r = self.find("sine", s.amplitudes[i], s.frequencies[j])
            if r is None:
                continue
            out.append({"amplitude_rad": s.amplitudes[i], "frequency_hz": s.frequencies[j],
                        "peak_rate_rad_s": mm.peak_rate(s.amplitudes[i], s.frequencies[j]),
                        "coverage": {str(h): _json_float(r.coverage(h)) for h in s.horizons},
                        "errors_m": {k: {str(h): _json_float(self.figure(r, k, h))
                                         for h in s.horizons} for k in r.errors}})
        return out

    def summary(self) -> dict[str, Any]:
        """Key figures, JSON-serialisable (metres, radians, seconds, Hz)."""
        s = self.settings
        keys = self.predictor_keys
        hz = [str(h) for h in s.horizons]
        cases = []
        for r in self.cases:
            if r.case.kind == "sine" and not r.case.tilted:
                continue
            cases.append({"case": r.case.label, "stop": r.run.stop,
                          "simulated_s": float(r.run.t[-1]), "events": len(r.run.events),
                          "coverage": {str(h): _json_float(r.coverage(h)) for h in s.horizons},
                          "error_m": {k: {str(h): _json_float(self.figure(r, k, h))
                                          for h in s.horizons} for k in r.errors},
                          "max_error_m": {k: {str(h): _json_float(r.worst(k, h))
                                              for h in s.horizons} for k in r.errors}})
        lift_offs = sum(1 for r in self.cases for e in r.run.events if "lift-off" in e)

        def grid(a: np.ndarray) -> list:
            return [[_json_float(v) for v in row] for row in a]

        return {
            "platform": self.platform,
            "judge": "full Pinocchio model (servo model, closed-loop kinematics, rolling "
                     f"ball; {s.integrator}, physics_dt {s.physics_dt} s, contact_refresh 1)",
            "settings": {k: v for k, v in asdict(s).items()},
            "runtime_s": self.runtime, "timings_s": self.timings,
            "runs": len(self.cases), "lift_off_events": lift_offs,
            "amplitudes_rad": list(s.amplitudes), "frequencies_hz": list(s.frequencies),
            "peak_rates_rad_s": grid(self.peak_rates),
            "coverage": {h: grid(self.coverage_map(float(h))) for h in hz},
            "cell_statistic": f"percentile {s.cell_percentile:g} of the window errors",
            "maps_error_m": {h: {k: grid(self.sine_map(k, float(h))) for k in keys}
                             for h in hz},
            "maps_max_error_m": {h: {k: grid(self.sine_map(k, float(h), percentile=100.0))
                                     for k in keys} for h in hz},
            "models": {k: {h: {n: _json_float(v) for n, v in
                               self.aggregate(k, float(h)).items()} for h in hz}
                       for k in keys},
            "representative": self.representative(),
            "other_runs": cases,
            "ablations": {h: {label: {n: _json_float(v) for n, v in row.items()}
                              for label, row in self.ablation_table(float(h)).items()}
                          for h in hz},
            "ablation_ranking": {h: {"closed_loop_max": self.ranking(float(h)),
                                     "grid_median": self.ranking(float(h), "grid_median")}
                                 for h in hz},
            "exact_model_floor_m": _json_float(self.floor()),
            "exact_model_agrees": self.exact_agrees(),
            "envelope": self.envelope(),
            "envelope_actual_drive": self.envelope("eq16@actual"),
        }
