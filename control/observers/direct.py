"""The simplest observer: the measured position and its difference quotient.

What the thesis's PID uses without an observer (eq. 18). An invalid measurement keeps the
last estimate, moved on by its velocity.
"""

from __future__ import annotations

import numpy as np

from stewart.control.interfaces import Estimate, Measurement, Observer


class DirectObserver(Observer):
    """Position from the film, velocity by backward difference; no disturbance estimate."""

    def __init__(self, sample_time: float = 0.005) -> None:
        self.sample_time = sample_time
        self._last = np.zeros(4)

    def reset(self, measurement: Measurement) -> Estimate:
        self._last = np.array([measurement.ball[0], 0.0, measurement.ball[1], 0.0])
        return Estimate(x=self._last.copy())

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray) -> Estimate:
        previous = self._last
        if not measurement.valid:
            self._last = previous + self.sample_time * np.array(
                [previous[1], 0.0, previous[3], 0.0])
            return Estimate(x=self._last.copy(), outlier=True)
        x, y = measurement.ball
        self._last = np.array([x, (x - previous[0]) / self.sample_time,
                               y, (y - previous[2]) / self.sample_time])
        return Estimate(x=self._last.copy())
