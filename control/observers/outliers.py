"""The outlier gate of the Kalman filters and the MHE (thesis VI-A).

A measurement whose innovation lies outside ``factor`` standard deviations of a window of
the last accepted innovations is skipped (prediction only) and flagged in
:attr:`stewart.control.interfaces.Estimate.outlier`. :class:`OutlierSettings` holds the test's
choices, :class:`OutlierGate` the window and the test (with a C twin, ``window_gate`` of
the control fast path).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.fastpath import FAST

#: The thesis's outlier threshold (VI-A) [standard deviations]; the default is 3 (see
#: :class:`OutlierSettings`).
THESIS_OUTLIER_FACTOR = 2.0


@dataclass(frozen=True)
class OutlierSettings:
    """Outlier rejection (VI-A).

    Attributes:
        enabled: reject outliers at all.
        window: number of accepted innovations the spread is taken over (>= 2; the
            thesis: 15).
        factor: a measurement more than ``factor`` standard deviations off is an outlier
            (> 0). The default is 3, not the thesis's 2 (:data:`THESIS_OUTLIER_FACTOR`): at
            2 the gate skips 8-13 % of clean measurements and worsens the position error
            by 15-50 %; at 3 it skips under 1 %, costs about 3 %, and still catches
            faults from about 1.2 cm (the innovation's spread is about 3 mm).
        min_samples: the window's spread is used once it holds this many innovations
            (2 <= min_samples <= window); before, only the filter's predicted spread.
        max_consecutive: after this many rejections in a row the next measurement is
            accepted whatever its innovation (>= 1; not in the thesis). Without it the gate
            can lock out: a few noisy readings tilt the velocity estimate, the prediction
            runs off, and every reading is rejected while the error grows as fast as the
            predicted spread. With process noise as large as the thesis's Q this happened
            for 30 ticks at 3 sigma (78 mm error) and for good at 2 sigma (position RMS
            20-150 mm instead of 1.4 mm); 5 (25 ms) removes it.
    """

    enabled: bool = True
    window: int = 15
    factor: float = 3.0
    min_samples: int = 5
    max_consecutive: int = 5

    def __post_init__(self) -> None:
        if not (isinstance(self.window, int) and self.window >= 2):
            raise InputError(f"OutlierSettings.window = {plain(self.window)}: allowed an "
                             "integer >= 2")
        if not (math.isfinite(self.factor) and self.factor > 0):
            raise InputError(f"OutlierSettings.factor = {plain(self.factor)}: allowed a finite "
                             "value > 0 [standard deviations]")
        if not (isinstance(self.min_samples, int) and 2 <= self.min_samples <= self.window):
            raise InputError(f"OutlierSettings.min_samples = {plain(self.min_samples)}: allowed an "
                             f"integer in [2, window = {self.window}]")
        if not (isinstance(self.max_consecutive, int) and self.max_consecutive >= 1):
            raise InputError(f"OutlierSettings.max_consecutive = {plain(self.max_consecutive)}: "
                             "allowed an integer >= 1")


class OutlierGate:
    """The VI-A test on innovations ``e = y - C xi_{k|k-1}`` [m], per axis.

    Axis i is off when ``|e_i - mean_i| > factor * sigma_i``, with ``mean_i`` and the sample
    standard deviation taken over the window of accepted innovations, and ``sigma_i`` never
    below the filter's own predicted innovation spread ``sqrt(S_ii)``. The floor matters:
    rejected innovations stay out of the window, so without it the window's spread shrinks
    (a normal sample cut at 2 sigma has a 12 % smaller spread), the gate tightens, and it
    settles at rejecting about 15 % of clean measurements. A measurement is off if either
    axis is. After ``max_consecutive`` rejections in a row the next one is accepted (see
    :class:`OutlierSettings`). Innovations rather than raw measurements are windowed, since
    a moving ball's positions spread by their motion.
    """

    def __init__(self, settings: OutlierSettings, n_outputs: int = 2) -> None:
        self.settings = settings
        self.n_outputs = n_outputs
        self._buffer = np.zeros((settings.window, n_outputs))   # ring buffer [m]
        self._ones = np.ones(settings.window)
        # [count, next, run]: accepted innovations in the window, the next slot to write,
        # rejections in a row (an array, so that the C tick of the Kalman filter
        # (KalmanFilter.gated_step) updates them in place)
        self._counters = np.zeros(3, dtype=np.int64)
        # (the settings for that C tick: enabled, factor, min_samples, max_consecutive)
        self._c_settings = np.array([float(settings.enabled), settings.factor,
                                     settings.min_samples, settings.max_consecutive])

    def reset(self) -> None:
        self._counters[:] = 0

    @property
    def window(self) -> np.ndarray:
        """The accepted innovations in the window, (count, p) [m] (in no particular order)."""
        return self._buffer[:int(self._counters[0])].copy()

    def is_outlier(self, innovation: np.ndarray, S: np.ndarray) -> bool:
        """Whether ``innovation`` (p,) with predicted covariance ``S`` (p, p) is an outlier.

        Call it once per measurement: it counts the rejections in a row.
        """
        s = self.settings
        if not s.enabled:
            return False
        outlier = self._window_test(innovation, S)
        outlier = outlier and int(self._counters[2]) < s.max_consecutive
        self._counters[2] = self._counters[2] + 1 if outlier else 0
        return outlier

    def _window_test(self, innovation: np.ndarray, S: np.ndarray) -> bool:
        """The window test of :meth:`is_outlier` without its count of rejections."""
        s, count = self.settings, int(self._counters[0])
        if FAST is not None:              # the same test in C (fastpath.py)
            window = self._buffer[:count] if count >= s.min_samples else self._buffer[:0]
            try:
                return FAST.window_gate(window, innovation, S, s.factor)
            except (TypeError, ValueError):    # (a non-contiguous input: Python below)
                pass
        # (in Python floats, per axis: p = 2 numbers, where numpy's calls cost more than
        # the arithmetic; the window's sums as two products)
        sigma = [math.sqrt(v) for v in S.diagonal().tolist()]
        centre = [0.0] * self.n_outputs
        if count >= s.min_samples:
            window = self._buffer[:count]
            ones = self._ones[:count]
            sums = (ones @ window).tolist()
            squares = (ones @ (window * window)).tolist()
            for i in range(self.n_outputs):
                centre[i] = sums[i] / count
                variance = max(squares[i] - sums[i] * centre[i], 0.0) / (count - 1)
                sigma[i] = max(sigma[i], math.sqrt(variance))
        factor = s.factor
        return any(not abs(e - c) <= factor * sd     # (an outlier if NaN, as before)
                   for e, c, sd in zip(innovation.tolist(), centre, sigma, strict=True))

    def accept(self, innovation: np.ndarray) -> None:
        """Add an accepted innovation (p,) to the window."""
        count, at, _ = self._counters.tolist()
        self._buffer[at] = innovation
        self._counters[:2] = (min(count + 1, len(self._buffer)),
                              (at + 1) % len(self._buffer))
