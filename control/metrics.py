"""The thesis's control performance metrics (section V): ST, PO, RT, NMSE.

For a response ``y(t)`` that moves from ``y0`` to a final value ``yf`` (a step of size
``D = yf - y0``):

* rise time (RT): from 10 % to 90 % of the step;
* overshoot (PO): the largest excursion beyond ``yf`` in the step's direction, as a
  percentage of ``|D|`` (the thesis divides by "its final value", which is zero when the
  ball is stabilised at the centre: the step size is the only meaningful scale);
* settling time (ST): the last time the response is outside a 2 % band (of ``|D|``)
  around ``yf``;
* NMSE: the mean squared tracking error over the run, normalised so that the worst of the
  compared controllers is 1 (as Table I does: aMPC 1.000).

They sit in :mod:`stewart.control` (below both) so that ``stewart study thesis``
(:mod:`stewart.validation.thesis.analysis`) and ``stewart hil --experiment``
(:mod:`stewart.control.log_metrics` on the run's log) measure with the same functions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart.exceptions import InputError


@dataclass(frozen=True)
class StepMetrics:
    """Step-response figures of one response.

    Attributes:
        rise_time: 10-90 % rise time [s] (NaN if never reached).
        overshoot: percentage of the step size [%].
        settling_time: 2 % settling time [s] (NaN if it never settles).
        mse: mean squared error against the final value [m^2].
    """

    rise_time: float
    overshoot: float
    settling_time: float
    mse: float


def step_metrics(t: np.ndarray, y: np.ndarray, final: float, start: float | None = None,
                 band: float = 0.02) -> StepMetrics:
    """Metrics of a response ``y`` (N,) at times ``t`` (N,) towards ``final``."""
    t = np.asarray(t, float)
    y = np.asarray(y, float)
    if t.shape != y.shape or t.ndim != 1 or t.size < 3:
        raise InputError(f"t and y must be 1-D arrays of one length >= 3; got {t.shape}, "
                         f"{y.shape}")
    y0 = float(y[0] if start is None else start)
    size = final - y0
    if abs(size) < 1e-12:
        raise InputError("the step size (final - start) is zero: no step to measure")
    progress = (y - y0) / size                       # 0 at the start, 1 at the final value
    t0 = t[0]

    def first(level: float) -> float:
        idx = np.flatnonzero(progress >= level)
        return float(t[idx[0]] - t0) if idx.size else float("nan")

    rise = first(0.9) - first(0.1)
    overshoot = max(0.0, float(np.max(progress) - 1.0)) * 100.0
    outside = np.flatnonzero(np.abs(progress - 1.0) > band)
    if outside.size == 0:
        settling = 0.0
    elif outside[-1] == t.size - 1:
        settling = float("nan")
    else:
        settling = float(t[outside[-1] + 1] - t0)
    mse = float(np.mean((y - final) ** 2))
    return StepMetrics(rise, overshoot, settling, mse)


def normalised_mse(mses: dict[str, float]) -> dict[str, float]:
    """Each MSE divided by the largest (Table I's NMSE)."""
    worst = max(mses.values())
    if not worst > 0:
        return {k: 0.0 for k in mses}
    return {k: v / worst for k, v in mses.items()}


def finite_stat(reduce, values) -> float:
    """``reduce`` (np.mean, np.max, np.std) of the finite values, NaN if there are none.

    (Without numpy's empty-slice warning.)
    """
    finite = [v for v in values if np.isfinite(v)]
    return float(reduce(finite)) if finite else float("nan")


def settle_time(t: np.ndarray, err: np.ndarray, tol: float) -> float:
    """The time after which ``err`` stays below ``tol`` (NaN if it never does)."""
    outside = np.flatnonzero(~(err < tol))
    if outside.size == 0:
        return float(t[0])
    if outside[-1] >= len(t) - 1:
        return float("nan")
    return float(t[outside[-1] + 1])
