"""Model-mismatch study: how well the reduced ball models predict the full Pinocchio model.

The judge is the full model (:class:`stewart.dynamics.simulator.Simulator`: the closed-loop
mechanism, the servo model and the rolling ball in one Pinocchio model). It runs plate
motions commanded through its IK every 5 ms:

* open loop: circular wobbles ``alpha = A cos(2 pi f t)``, ``beta = A sin(2 pi f t)`` (the
  plate normal circles at tilt A, so every coupling term is exercised) on an amplitude x
  frequency grid; steps and ramps of both angles;
* closed loop, like the thesis's experiments: a square reference tracked by the ball and a
  disturbance rejection (``[beta, alpha] += 0.1 rad`` for 0.1 s), the plate command coming
  from a rate-limited PD on the ball state (``beta = -(kp e_x + kd e_x')``,
  ``alpha = +(kp e_y + kd e_y')``); the recorded command is replayed open loop on the
  reduced models.

From many start times along each run, each reduced model (:mod:`stewart.validation.mismatch.models`)
starts from the full model's ball state and predicts over the MPC horizon (20 x 5 ms) and
over 1 s; the error of a window is the largest distance between the predicted and the
full model's ball position. The reduced models are driven by the COMMANDED plate motion
(what an MPC designed on them assumes) and by the ACTUAL motion the full model produced
(isolates the ball-model simplifications from the servos), see
:class:`~stewart.validation.mismatch.models.StageMotion`.

The ball leaving the plate: every run starts with the ball at rest (at the centre, or at
the square's first corner) and ends when the ball leaves the touch film (or the plate,
thrown by torque-saturated servos, tilts beyond ``max_plate_tilt``); a window counts only
if the ball stays on the film (``|x| <= 0.09``, ``|y| <= 0.11`` m for the default
platform) and in contact (no lift-off) over the whole window, and starts after
``settle_time`` (the servos settle from the rest state). Coverage = counted / planned
windows, reported per cell. A run's figure is the 95th percentile of its windows' errors.

Which simplification costs most: ablations of the exact model, each removing one thing
(:data:`~stewart.validation.mismatch.models.ABLATIONS`), driven by the actual plate motion; the
servos are the exact model under the commanded motion; the base tilt is the exact model on
runs of the full model standing on a tilted base.

Modules: :mod:`~stewart.validation.mismatch.runs` (settings, cases, full-model runs),
:mod:`~stewart.validation.mismatch.models` (reduced models, ablations, drives, RK4),
:mod:`~stewart.validation.mismatch.summary` (:class:`CaseResult`, :class:`MismatchResult`:
maps, envelope, ranking, summary), :mod:`~stewart.validation.mismatch.plots` and
:mod:`~stewart.validation.mismatch.report`.

The judge's own error (the verdict of ``stewart validate``): the exact model replayed along
the plate motion the full model recorded at every physics step
(:mod:`stewart.validation.exact_replay`, key :data:`~stewart.validation.mismatch.models.FLOOR_KEY`),
from the start of every window over the longest horizon, against the full model's ball. The
"actual" drive above samples the same motion every 5 ms; its error is the floor of the
ablations, not of the judge.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from stewart import geometry as geo
from stewart.ball.models import BallParams
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams
from stewart.validation.exact_replay import Replay
from stewart.validation.mismatch import models as mm
from stewart.validation.mismatch.runs import (
    CLOSED_LOOP,
    OPEN_LOOP,
    Case,
    FullRun,
    MismatchSettings,
    actual_motion,
    commanded_motion,
    run_full_model,
    study_cases,
)
from stewart.validation.mismatch.summary import CaseResult, MismatchResult

__all__ = ["CLOSED_LOOP", "OPEN_LOOP", "Case", "CaseResult", "FullRun", "MismatchResult",
           "MismatchSettings", "evaluate_run", "run_case", "run_full_model",
           "run_mismatch_study", "study_cases"]


# ---------------------------------------------------------------------------------------
# Prediction windows


def _windows(run: FullRun, s: MismatchSettings, horizon: float, spacing: float
             ) -> tuple[np.ndarray, int]:
    """Start indices of the counted windows, and the planned count."""
    h = float(run.t[1] - run.t[0])
    n, every, first = round(horizon / h), max(1, round(spacing / h)), math.ceil(
        s.settle_time / h - 1e-9)
    planned = list(range(first, run.planned_steps - n + 1, every))
    bad = np.concatenate([[0], np.cumsum(~run.good)])
    ok = [k for k in planned if k + n <= run.steps and bad[k + n + 1] - bad[k] == 0]
    return np.array(ok, dtype=int), len(planned)


def evaluate_run(run: FullRun, predictors: Sequence[mm.Predictor], s: MismatchSettings,
                 home: np.ndarray, keep_examples: bool = False,
                 ball: BallParams | None = None) -> CaseResult:
    """Predict every counted window of ``run`` with every predictor.

    With ``ball`` and the run's track, also the exact model along the plate motion of
    every physics step (:data:`~stewart.validation.mismatch.models.FLOOR_KEY`), over the longest
    horizon (the floor's).
    """
    h = float(run.t[1] - run.t[0])
    motions = {"commanded": commanded_motion(run, home), "actual": actual_motion(run)}
    windows = {hz: _windows(run, s, hz, sp) for hz, sp in zip(s.horizons, s.window_spacing,
                                                               strict=True)}
    cache: dict[tuple[str, int], list] = {}
    errors: dict[str, dict[float, np.ndarray]] = {}
    examples: dict[str, np.ndarray] = {}
    for pred in predictors:
        key = (pred.drive, id(pred.prepare))
        if key not in cache:
            cache[key] = pred.inputs(motions[pred.drive])
        inputs = cache[key]
        errors[pred.key] = {}
        for horizon, (starts, _) in windows.items():
            n = round(horizon / h)
            errs = np.empty(starts.size)
            for i, k in enumerate(starts):
                states = mm.predict(pred, inputs, run.ball[k], int(k), n, h)
                errs[i] = mm.position_error(states, run.ball[k:k + n + 1])
                if keep_examples and i == 0 and horizon == max(s.horizons):
                    examples[pred.key] = states[:, [0, 2]]
            errors[pred.key][horizon] = errs
    if ball is not None and run.track is not None:
        replay = Replay(run.track, ball)
        ticks = run.track.index(run.t)
        horizon = max(s.horizons)
        starts, n = windows[horizon][0], round(horizon / h)
        errors[mm.FLOOR_KEY] = {horizon: np.array([
            mm.position_error(replay.run(ticks[k], ticks[k + n])[ticks[k:k + n + 1]
                                                                 - ticks[k]],
                              run.ball[k:k + n + 1]) for k in starts])}
    return CaseResult(run, {hz: h * w[0] for hz, w in windows.items()},
                      {hz: w[1] for hz, w in windows.items()}, errors, examples)


def predictors_for(case: Case, ball: BallParams) -> list[mm.Predictor]:
    """Every model under both drives and the ablations; only the exact model if tilted."""
    if case.tilted:
        return [mm.exact_predictor(ball, "actual")]
    return mm.model_predictors(ball) + mm.ablation_predictors(ball)


def run_case(stewart: StewartModel, case: Case, s: MismatchSettings,
             predictors: Sequence[mm.Predictor] | None = None) -> CaseResult:
    """Run one case on the full model and evaluate its windows."""
    ball = BallParams.from_platform(stewart.params)
    run = run_full_model(stewart, case, s)
    preds = predictors if predictors is not None else predictors_for(case, ball)
    return evaluate_run(run, preds, s, geo.home_pose(stewart.params),
                        keep_examples=case.closed_loop, ball=None if case.tilted else ball)


class _Progress:
    """Adapter for a tqdm-like object (``update``), a ``callable(done, total)`` or None."""

    def __init__(self, progress: Any, total: int) -> None:
        self.progress, self.total, self.done = progress, total, 0
        if progress is not None and hasattr(progress, "update") and \
                getattr(progress, "total", None) in (None, 0):
            progress.total = total
            if hasattr(progress, "refresh"):
                progress.refresh()

    def step(self, label: str = "") -> None:
        self.done += 1
        p = self.progress
        if p is None:
            return
        if hasattr(p, "update"):
            if label and hasattr(p, "set_postfix_str"):
                p.set_postfix_str(label, refresh=False)
            p.update(1)
        else:
            p(self.done, self.total)


_WORKER: dict[str, Any] = {}


def _init_worker(params: PlatformParams) -> None:
    _WORKER["model"] = build_model(params)


def _work(case: Case, s: MismatchSettings) -> tuple[CaseResult, float]:
    t0 = time.perf_counter()
    return run_case(_WORKER["model"], case, s), time.perf_counter() - t0


def run_mismatch_study(params: PlatformParams, settings: MismatchSettings | None = None,
                       progress: Any = None, stewart: StewartModel | None = None,
                       workers: int = 1) -> MismatchResult:
    """Run the whole study (see the module docstring).

    Args:
        params: the platform.
        settings: what to run (default: the full study, a few minutes).
        progress: a tqdm instance (its total is set), ``callable(done, total)`` or None;
            advanced once per full-model run.
        stewart: the platform model, if already built (used when ``workers == 1``).
        workers: processes running the cases (each builds its own model); the results do
            not depend on it.
    """
    s = settings or MismatchSettings()
    t_start = time.perf_counter()
    cases = study_cases(s)
    prog = _Progress(progress, len(cases))
    results: list[CaseResult | None] = [None] * len(cases)
    busy = 0.0
    if workers <= 1:
        sm = stewart or build_model(params)
        for i, case in enumerate(cases):
            t0 = time.perf_counter()
            results[i] = run_case(sm, case, s)
            busy += time.perf_counter() - t0
            prog.step(case.label)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed

        context = multiprocessing.get_context("spawn")
        with ProcessPoolExecutor(workers, mp_context=context, initializer=_init_worker,
                                 initargs=(params,)) as pool:
            # Longest runs first: the pool's tail stays short.
            order = sorted(range(len(cases)), key=lambda i: -cases[i].duration)
            futures = {pool.submit(_work, cases[i], s): i for i in order}
            for future in as_completed(futures):
                i = futures[future]
                results[i], seconds = future.result()
                busy += seconds
                prog.step(cases[i].label)
    done = tuple(r for r in results if r is not None)
    sim_time = sum(r.run.wall_time for r in done)
    runtime = time.perf_counter() - t_start
    return MismatchResult(params.name, s, done, runtime,
                          {"full_model_s": sim_time, "predictions_s": busy - sim_time,
                           "simulated_s": float(sum(r.run.t[-1] for r in done)),
                           "workers": workers})
