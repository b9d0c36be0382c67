"""Ball position references with preview: setpoints, fifth-order moves, the square.

Every reference maps time to a ball position ``[x_ref, y_ref]`` [m] in the plate frame and
gives a preview of ``N + 1`` samples (this tick and the next N), which the MPC uses and the
PID reads only at row 0 (section V-A4).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from stewart.exceptions import InputError, plain


def quintic(s: np.ndarray) -> np.ndarray:
    """The fifth-order smooth step ``10 s^3 - 15 s^4 + 6 s^5`` on [0, 1], clipped outside.

    Zero velocity and acceleration at both ends.
    """
    s = np.minimum(np.maximum(s, 0.0), 1.0)
    return s * s * s * (10.0 - 15.0 * s + 6.0 * s * s)


class Reference(ABC):
    """A ball position reference."""

    @abstractmethod
    def position(self, t: np.ndarray) -> np.ndarray:
        """Reference positions at times ``t`` (K,), shape (K, 2) [m]."""

    def preview(self, t: float, horizon: int, dt: float = 0.005) -> np.ndarray:
        """Positions for this tick and the next ``horizon``: shape (horizon + 1, 2)."""
        return self.position(t + dt * np.arange(horizon + 1))


def _point(value: tuple[float, float] | np.ndarray, name: str) -> np.ndarray:
    p = np.asarray(value, dtype=float)
    if p.shape != (2,) or not np.all(np.isfinite(p)) or np.any(np.abs(p) > 0.2):
        raise InputError(f"{name} = {plain(value)}: allowed two finite positions within +-0.2 m")
    return p


@dataclass(frozen=True)
class Setpoint(Reference):
    """A constant position (after ``start`` [s]; the centre before)."""

    target: tuple[float, float] = (0.0, 0.0)
    start: float = 0.0

    def __post_init__(self) -> None:
        _point(self.target, "setpoint")

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        out = np.zeros((t.size, 2))
        out[t >= self.start] = self.target
        return out


@dataclass(frozen=True)
class QuinticMove(Reference):
    """From ``start_point`` to ``end_point`` in ``duration`` seconds from ``start``."""

    start_point: tuple[float, float] = (0.0, 0.0)
    end_point: tuple[float, float] = (0.05, 0.0)
    start: float = 0.0
    duration: float = 1.0

    def __post_init__(self) -> None:
        _point(self.start_point, "start_point")
        _point(self.end_point, "end_point")
        if not 0.01 <= self.duration <= 100:
            raise InputError(f"duration = {plain(self.duration)} s: allowed [0.01, 100]")

    def position(self, t: np.ndarray) -> np.ndarray:
        s = quintic((np.atleast_1d(np.asarray(t, float)) - self.start) / self.duration)
        a, b = np.array(self.start_point), np.array(self.end_point)
        return a + np.outer(s, b - a)


@dataclass(frozen=True)
class Square(Reference):
    """The square of the thesis's Fig. 11, counter-clockwise and repeated.

    Corners ``(+-h, +-h)`` with ``h = side / 2``; each side is a fifth-order move of
    ``side_time`` seconds, starting from ``(h, -h)``, which is also the reference before
    ``start``.
    """

    side: float = 0.1
    side_time: float = 1.0
    start: float = 0.0
    corners: np.ndarray = field(init=False, repr=False, compare=False)
    _tables: dict = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 0.0 < self.side <= 0.18:
            raise InputError(f"square side = {plain(self.side)} m: allowed (0, 0.18] (the film)")
        if not 0.05 <= self.side_time <= 100:
            raise InputError(f"side_time = {plain(self.side_time)} s: allowed [0.05, 100]")
        h = self.side / 2
        object.__setattr__(self, "corners", np.array([[h, -h], [h, h], [-h, h], [-h, -h]]))
        object.__setattr__(self, "_tables", {})

    def preview(self, t: float, horizon: int, dt: float = 0.005) -> np.ndarray:
        """As :meth:`Reference.preview`; on the tick grid, read from one period's table.

        A control loop asks at ``t = k dt``: when ``start`` and the period
        ``4 side_time`` are whole ticks too, the samples repeat every period, so they are
        looked up in a table of one period (built on first use per ``dt``) instead of
        evaluating the quintics (15 us a tick). The table's times are ``start + i dt``
        rather than ``t + j dt``: the positions agree to the rounding of the time (1e-14 m
        after a minute on the thesis's square).
        """
        table = self._tables.get(dt)
        if table is None:
            table = self._tables[dt] = self._table(dt)
        k = (t - self.start) / dt
        i = round(k) if k >= 0.0 else -1
        if table is False or i < 0 or abs(k - i) > 1e-9 or horizon + 1 > len(table):
            return super().preview(t, horizon, dt)
        i %= len(table)
        if i + horizon + 1 <= len(table):
            return table[i:i + horizon + 1].copy()
        return np.concatenate([table[i:], table[:i + horizon + 1 - len(table)]])

    def _table(self, dt: float) -> np.ndarray | bool:
        """One period's positions on the grid ``start + i dt`` (P, 2).

        False when the period is no whole number of ticks.
        """
        period = 4.0 * self.side_time / dt
        if not (dt > 0 and abs(period - round(period)) < 1e-9 and 2 <= period <= 1e6):
            return False
        return self.position(self.start + dt * np.arange(round(period)))

    def position(self, t: np.ndarray) -> np.ndarray:
        # (before the start: tau = 0, the first corner)
        tau = np.maximum(np.atleast_1d(np.asarray(t, float)) - self.start, 0.0) / self.side_time
        whole = np.floor(tau)
        side = whole.astype(int) % 4
        s = quintic(tau - whole)[:, None]
        a = self.corners[side]
        return a + s * (self.corners[(side + 1) % 4] - a)
