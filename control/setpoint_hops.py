"""Setpoints that hop: the reference of the thesis's hardware obstacle run (Fig. 19).

:class:`SetpointHops` holds each of its points for ``dwell`` seconds, then jumps to the
next, and starts over after the last. Fig. 19's setpoints were drawn at random outside the
keep-out circle; :data:`FIG19_HOPS` is a fixed sequence of that kind (the straight line of
every hop but the return crosses the circle of radius 0.05 m at the centre, 11-35 mm from
it), so that runs compare.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart.control.references import Reference, _point
from stewart.exceptions import InputError, plain

#: Setpoints on opposite sides of the keep-out circle (radius 0.05 m at the centre) [m].
FIG19_HOPS = ((0.07, 0.02), (-0.06, -0.04), (0.03, 0.07), (0.02, -0.07), (-0.07, 0.03),
              (0.06, -0.05))


@dataclass(frozen=True)
class SetpointHops(Reference):
    """Each point of ``points`` for ``dwell`` s in turn, repeated.

    Attributes:
        points: the setpoints ``((x, y), ...)`` [m].
        dwell: how long each is held [s].
    """

    points: tuple[tuple[float, float], ...] = FIG19_HOPS
    dwell: float = 3.0

    def __post_init__(self) -> None:
        if len(self.points) < 1:
            raise InputError("setpoint hops: give at least one point")
        for k, p in enumerate(self.points):
            _point(p, f"setpoint hop {k + 1}")
        if not 0.05 <= self.dwell <= 600:
            raise InputError(f"dwell = {plain(self.dwell)} s: allowed [0.05, 600]")

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        index = np.floor(np.maximum(t, 0.0) / self.dwell + 1e-9).astype(int) % len(self.points)
        return np.asarray(self.points, float)[index]

    def hop_times(self, duration: float) -> np.ndarray:
        """The start of each hold within ``[0, duration)`` [s]."""
        return np.arange(0.0, duration - 1e-9, self.dwell)
