"""The thesis's hardware figures (section VI) from a control-loop log.

A run on the platform has no true ball state: the figures are computed on the ball
position the observer estimated (``estimate``, the film's reading filtered; the
controller acts on it), against the logged ``reference``, with the step-response
functions of :mod:`stewart.control.metrics` that ``stewart study thesis`` uses. Every
function takes a log's loop channels (:data:`stewart.control.ticklog.CHANNELS`, as
:func:`stewart.control.ticklog.load_log` returns them or a run's ``loop`` arrays) and gives
one row of figures (a dict, JSON-ready: NaN where a figure does not exist).

* :func:`stabilisation_row` (Table I): per axis, overshoot, 10-90 % rise time and 2 %
  settling time of the move from where the ball was released to the centre, and the MSE.
* :func:`square_row` (Fig. 18): the tracking error after the first lap, max and mean.
* :func:`offset_free_row` (VI-C1, Fig. 17): when the offset estimate settled, its final
  value, when the ball stayed within 2 mm, the mean and final errors.
* :func:`obstacle_row` (Fig. 19): how close the ball came to the keep-out circle's centre,
  how deep and how long it was inside, and how many setpoints it reached.
"""

from __future__ import annotations

import itertools
import math

import numpy as np

from stewart.control.metrics import finite_stat, settle_time, step_metrics
from stewart.exceptions import InputError

#: Smallest release distance from the centre that gives a step to measure [m].
MIN_STEP = 0.005

#: Window of the offset estimate's moving average [ticks] (0.2 s at 200 Hz).
SMOOTHING = 40


def ball_track(log: dict) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(t (N,), estimated ball (N, 2), reference (N, 2))`` of a log [s, m]."""
    for key in ("t", "estimate", "reference"):
        if key not in log:
            raise InputError(f"the log has no {key!r} channel: not a control-loop log")
    t = np.asarray(log["t"], float)
    est = np.asarray(log["estimate"], float)
    ref = np.asarray(log["reference"], float)
    n = min(len(t), len(est), len(ref))
    if n < 3:
        raise InputError(f"the log has {n} ticks: too short to measure")
    return t[:n], est[:n][:, [0, 2]], ref[:n]


def tracking_error(log: dict) -> tuple[np.ndarray, np.ndarray]:
    """``(t, |ball - reference|)`` per tick [s, m]."""
    t, ball, ref = ball_track(log)
    return t, np.linalg.norm(ball - ref, axis=1)


def _mm(value: float) -> float:
    return 1e3 * value if math.isfinite(value) else float("nan")


def stabilisation_row(log: dict) -> dict:
    """Table I's figures per axis: ``PO x %``, ``RT x s``, ``ST x s``, ``MSE x mm^2``, and y."""
    t, ball, _ = ball_track(log)
    t = t - t[0]
    row: dict = {}
    notes = []
    for j, axis in enumerate("xy"):
        y = ball[:, j]
        if not np.all(np.isfinite(y)) or abs(y[0]) < MIN_STEP:
            row.update({f"PO {axis} %": math.nan, f"RT {axis} s": math.nan,
                        f"ST {axis} s": math.nan, f"MSE {axis} mm^2": math.nan})
            notes.append(f"{axis}: released {1e3 * abs(y[0]):.1f} mm from the centre "
                         f"(< {1e3 * MIN_STEP:g} mm: no step)")
            continue
        m = step_metrics(t, y, 0.0)
        row.update({f"PO {axis} %": m.overshoot, f"RT {axis} s": m.rise_time,
                    f"ST {axis} s": m.settling_time, f"MSE {axis} mm^2": 1e6 * m.mse})
    row["released at mm"] = [round(1e3 * float(v), 2) for v in ball[0]]
    row["note"] = "; ".join(notes)
    return row


def square_row(log: dict, lap: float) -> dict:
    """Tracking error after the first lap of ``lap`` seconds: ``max |e| mm``, ``mean |e| mm``."""
    t, e = tracking_error(log)
    t = t - t[0]
    after = t >= min(lap, t[-1] / 2)        # after the first lap (the start transient)
    return {"max |e| mm": _mm(finite_stat(np.max, list(e[after]))),
            "mean |e| mm": _mm(finite_stat(np.mean, list(e[after]))), "note": ""}


def offset_free_row(log: dict, tail: float = 1.0) -> dict:
    """VI-C1's figures.

    ``d settled s``: the time after which the offset estimate (its moving average over
    :data:`SMOOTHING` ticks) stays within 10 % of its final value (the mean over the last
    ``tail`` s; at least 2 mrad); ``d final rad``; ``|e| < 2 mm from s``; ``mean |e| mm``
    over the run after that; ``final rms |e| mm`` over the last ``tail`` s.
    """
    t, e = tracking_error(log)
    t = t - t[0]
    tail_rows = t >= t[-1] - tail
    row: dict = {}
    if "disturbance" in log:
        d = np.asarray(log["disturbance"], float)[:len(t)]
        kernel = np.ones(SMOOTHING) / SMOOTHING
        smooth = np.column_stack([np.convolve(d[:, j], kernel)[:len(d)] for j in range(2)])
        smooth[:SMOOTHING] = d[:SMOOTHING]
        final = np.array([finite_stat(np.mean, list(d[tail_rows, j])) for j in range(2)])
        tol = max(0.1 * float(np.linalg.norm(final)), 2e-3)
        row["d settled s"] = settle_time(t, np.linalg.norm(smooth - final, axis=1), tol)
        row["d final rad"] = [round(float(v), 4) for v in final]
    else:
        row["d settled s"], row["d final rad"] = math.nan, []
    settled = settle_time(t, e, 2e-3)
    row["|e| < 2 mm from s"] = settled
    after = t >= (settled if math.isfinite(settled) else t[-1] / 2)
    row["mean |e| mm"] = _mm(finite_stat(np.mean, list(e[after])))
    row["final rms |e| mm"] = _mm(math.sqrt(finite_stat(np.mean, list(e[tail_rows] ** 2))))
    row["note"] = "" if math.isfinite(settled) else "never within 2 mm for good"
    return row


def hop_times(log: dict) -> np.ndarray:
    """The times the logged reference jumped, and the start of the run [s]."""
    t, _, ref = ball_track(log)
    jumps = np.flatnonzero(np.linalg.norm(np.diff(ref, axis=0), axis=1) > 1e-3) + 1
    return np.concatenate([[0.0], t[jumps] - t[0]])


def obstacle_row(log: dict, centre: tuple[float, float], radius: float,
                 reach: float = 2e-3) -> dict:
    """Fig. 19's figures for a keep-out circle at ``centre`` of ``radius`` [m].

    ``closest to centre mm``, ``deepest intrusion mm``, ``time inside s``, and ``hops
    reached`` (the ball came within ``reach`` of the setpoint before the reference jumped
    on, :func:`hop_times`) out of ``hops``.
    """
    t, ball, ref = ball_track(log)
    t = t - t[0]
    dist = np.linalg.norm(ball - np.asarray(centre, float), axis=1)
    closest = finite_stat(np.min, list(dist))
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.0
    row = {"closest to centre mm": _mm(closest),
           "deepest intrusion mm": _mm(max(0.0, radius - closest)),
           "time inside s": float(np.sum(dist < radius)) * dt}
    goal = np.linalg.norm(ball - ref, axis=1)
    edges = [*hop_times(log), math.inf]
    row["hops reached"] = int(sum(bool(np.any(goal[(t >= a) & (t < b)] < reach))
                                  for a, b in itertools.pairwise(edges)))
    row["hops"] = len(edges) - 1
    row["note"] = ""
    return row
