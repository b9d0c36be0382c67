"""A reference path around the keep-out circle: tangent, arc, tangent, timed and smoothed.

The obstacle MPC's horizon (0.1 s) sees the keep-out circle too late to plan a way around
it: alone, its keep-out rows can only brake at the circle's edge. :class:`DetourPlanner`
gives it a reference that goes round instead. When the set point jumps and the straight
line from the ball to it passes within the detour radius ``R = radius + margin`` of the
centre, the planner lays the shortest path around the disc of radius ``R`` (the straight
tangent from the ball to the circle, the arc, the tangent to the set point:
:func:`detour_path`), times it with a trapezoidal speed profile (from the ball's speed
along the path, at most ``speed`` and ``acceleration``; :func:`trapezoid_arc_length`),
and smooths the timed positions with a moving average over ``smoothing`` seconds, so that
the accelerations the MPC's feed-forward takes from the preview (plate angles) are
continuous and their rates bounded. Each tick then reads ``N + 1`` rows of that
trajectory, from the tick's time on, as the MPC's reference preview; after its end the
set point itself. A set point whose straight line keeps clear of the detour circle, or a
reference that moves (less than ``jump`` per tick), passes unchanged; a jump that the
preview shows ahead is held back until it comes (:meth:`DetourPlanner.rows`).

Which way round: the shorter one. A straight line through the centre (both ways equally
long, within 1e-9 rad of arc) goes counter-clockwise about the centre (seen from above
the plate, ``x`` to ``y``), so that the choice never depends on rounding.

A ball inside the detour circle first goes radially out to it (from the centre itself:
to the left of the line to the set point); a set point inside it shrinks the detour
radius to the set point's distance from the centre.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

#: Two ways round whose arcs differ by less than this [rad] are a tie (counter-clockwise).
TIE = 1e-9


def _angle(v: np.ndarray) -> float:
    return math.atan2(float(v[1]), float(v[0]))


def segment_distance(a: np.ndarray, b: np.ndarray, c: np.ndarray) -> float:
    """Distance [m] from the point ``c`` to the segment ``a``-``b`` (each (2,))."""
    ab = b - a
    length2 = float(ab @ ab)
    t = 0.0 if length2 == 0.0 else min(max(float((c - a) @ ab) / length2, 0.0), 1.0)
    return float(np.linalg.norm(a + t * ab - c))


def tangent_point(point: np.ndarray, centre: np.ndarray, radius: float, side: int
                  ) -> np.ndarray:
    """Where a line from ``point`` touches the circle, for travel round it ``side`` way.

    ``side = +1``: counter-clockwise about ``centre``; ``-1``: clockwise. ``point`` must
    lie outside the circle (or on it: then it is its own tangent point). The line from the
    point to the returned one is tangent to the circle, and a ball leaving along it goes
    round the circle the ``side`` way.
    """
    rel = point - centre
    d = float(np.hypot(*rel))
    phi = math.acos(min(radius / d, 1.0))
    theta = _angle(rel) + side * phi
    return centre + radius * np.array([math.cos(theta), math.sin(theta)])


@dataclass(frozen=True)
class DetourPath:
    """A path of straight pieces and at most one arc, by arc length.

    Attributes:
        pieces: ``("line", a, b)`` or ``("arc", centre, radius, theta0, sweep)`` (sweep
            signed: > 0 counter-clockwise) [m, rad].
        side: +1 counter-clockwise round the circle, -1 clockwise, 0 straight.
    """

    pieces: tuple
    side: int

    @property
    def lengths(self) -> np.ndarray:
        """Each piece's length [m]."""
        out = []
        for p in self.pieces:
            out.append(float(np.linalg.norm(p[2] - p[1])) if p[0] == "line"
                       else abs(p[4]) * p[2])
        return np.array(out)

    @property
    def length(self) -> float:
        """The whole path's length [m]."""
        return float(self.lengths.sum())

    @property
    def end(self) -> np.ndarray:
        """The path's last point (the set point)."""
        return self.position(np.array([self.length]))[0]

    def position(self, s: np.ndarray) -> np.ndarray:
        """Points (M, 2) at the arc lengths ``s`` (M,) [m] (clipped to the path)."""
        s = np.clip(np.asarray(s, float), 0.0, self.length)
        out = np.empty((len(s), 2))
        start = 0.0
        lengths = self.lengths
        for k, (piece, length) in enumerate(zip(self.pieces, lengths, strict=True)):
            last = k == len(self.pieces) - 1
            mask = (s >= start) & ((s <= start + length) if last else (s < start + length))
            u = s[mask] - start
            if piece[0] == "line":
                a, b = piece[1], piece[2]
                f = u / length if length > 0 else np.zeros_like(u)
                out[mask] = a + f[:, None] * (b - a)
            else:
                c, r, theta0, sweep = piece[1:]
                theta = theta0 + np.sign(sweep) * u / r
                out[mask] = c + r * np.column_stack([np.cos(theta), np.sin(theta)])
            start += length
        return out


def detour_path(start: np.ndarray, goal: np.ndarray, centre: np.ndarray,
                radius: float) -> DetourPath:
    """The shortest path from ``start`` to ``goal`` that keeps out of the open disc.

    The disc is ``|p - centre| < radius``; all points (2,) [m]. A straight line that keeps
    out is the path; otherwise tangent, arc, tangent, the shorter way round (the module
    docstring: ties go counter-clockwise). A ``start`` inside the disc first goes radially
    out to its edge; a ``goal`` inside shrinks the radius to the goal's distance.
    """
    start, goal, centre = (np.asarray(v, float) for v in (start, goal, centre))
    radius = min(float(radius), float(np.hypot(*(goal - centre))))
    if radius <= 0.0 or segment_distance(start, goal, centre) >= radius:
        return DetourPath((("line", start, goal),), 0)
    pieces: list = []
    rel = start - centre
    d = float(np.hypot(*rel))
    if d < radius:
        if d > 1e-12:
            out = rel / d
        else:                                   # at the centre: out to the left
            to_goal = (goal - centre) / np.hypot(*(goal - centre))
            out = np.array([-to_goal[1], to_goal[0]])
        exit_point = centre + radius * out
        pieces.append(("line", start, exit_point))
        start = exit_point
    sweeps = {}
    for side in (1, -1):
        t_in, t_out = (tangent_point(start, centre, radius, side),
                       tangent_point(goal, centre, radius, -side))
        theta0, theta1 = _angle(t_in - centre), _angle(t_out - centre)
        sweeps[side] = (side * ((side * (theta1 - theta0)) % (2 * math.pi)), t_in, t_out,
                        theta0)
    side = 1 if abs(sweeps[1][0]) <= abs(sweeps[-1][0]) + TIE else -1
    sweep, t_in, t_out, theta0 = sweeps[side]
    pieces += [("line", start, t_in), ("arc", centre, radius, theta0, sweep),
               ("line", t_out, goal)]
    return DetourPath(tuple(pieces), side)


def trapezoid_arc_length(length: float, v0: float, speed: float, acceleration: float,
                         t: np.ndarray) -> tuple[np.ndarray, float]:
    """Arc length ``s(t)`` (M,) [m] of a trapezoidal profile, and its end time [s].

    From the speed ``v0`` (clipped to ``[0, speed]``) up to at most ``speed`` at
    ``acceleration``, down to rest at ``length``; a ``v0`` too fast to stop in
    ``length`` at ``acceleration`` stops there with the deceleration that does.
    """
    a = float(acceleration)
    v0 = min(max(float(v0), 0.0), float(speed))
    t = np.asarray(t, float)
    if length <= 0.0:
        return np.zeros_like(t), 0.0
    if v0 * v0 / (2 * a) >= length:             # braking only, harder if need be
        decel = v0 * v0 / (2 * length)
        end = v0 / decel
        tc = np.clip(t, 0.0, end)
        return np.minimum(v0 * tc - 0.5 * decel * tc * tc, length), end
    peak = min(float(speed), math.sqrt(a * length + 0.5 * v0 * v0))
    t1 = (peak - v0) / a
    s1 = (peak * peak - v0 * v0) / (2 * a)
    s3 = peak * peak / (2 * a)
    t2 = t1 + (length - s1 - s3) / peak
    end = t2 + peak / a
    tc = np.clip(t, 0.0, end)
    s = np.where(tc < t1, v0 * tc + 0.5 * a * tc * tc,
                 np.where(tc < t2, s1 + peak * (tc - t1),
                          length - 0.5 * a * (end - tc) ** 2))
    return np.minimum(s, length), end


@dataclass(frozen=True)
class DetourSettings:
    """The detour's geometry and timing (see the module docstring).

    Attributes:
        centre, radius: the keep-out circle [m].
        margin: the detour circle's radius beyond the keep-out radius [m].
        speed: the highest path speed [m/s].
        acceleration: the path acceleration [m/s^2] (also bounds the arc's speed:
            ``speed^2 / R <= acceleration``).
        smoothing: the moving average's width [s].
        jump: a set point that moves more than this in one tick is new [m].
        dt: the tick [s].
    """

    centre: tuple[float, float]
    radius: float
    margin: float
    speed: float
    acceleration: float
    smoothing: float
    jump: float = 2e-3
    dt: float = 0.005


class DetourPlanner:
    """The reference preview round the keep-out circle (module docstring).

    Call :meth:`update` once per tick with the set point and the ball's position and
    velocity, then :meth:`rows` for the preview. :attr:`active` tells whether a detour is
    being followed; :attr:`path` is the last one laid.
    """

    def __init__(self, settings: DetourSettings) -> None:
        self.settings = settings
        self._centre = np.asarray(settings.centre, float)
        self.reset()

    def reset(self) -> None:
        """Forget the set point and any detour."""
        self._target: np.ndarray | None = None
        self._goal: np.ndarray | None = None
        self._trajectory: np.ndarray | None = None
        self._tick = 0
        self.path: DetourPath | None = None
        self.plans = 0

    @property
    def active(self) -> bool:
        return self._trajectory is not None

    def update(self, target: np.ndarray, ball: np.ndarray, velocity: np.ndarray) -> None:
        """Advance one tick; lay a new detour when the set point jumped (module docstring).

        ``target`` (2,): this tick's set point; ``ball``, ``velocity`` (2,): the ball's
        estimated position [m] and velocity [m/s].
        """
        s = self.settings
        jumped = self._target is None or float(np.hypot(*(target - self._target))) > s.jump
        self._target = np.array(target, float)
        if self._trajectory is not None:
            self._tick += 1
            moved = float(np.hypot(*(target - self._goal))) > s.jump
            if self._tick >= len(self._trajectory) or moved:
                self._trajectory = None
                jumped = jumped or moved
        if jumped and np.all(np.isfinite(ball)) and np.all(np.isfinite(velocity)):
            self._plan(self._target, np.asarray(ball, float), np.asarray(velocity, float))

    def _plan(self, target: np.ndarray, ball: np.ndarray, velocity: np.ndarray) -> None:
        s = self.settings
        big = s.radius + s.margin
        if segment_distance(ball, target, self._centre) >= big:
            return
        path = detour_path(ball, target, self._centre, big)
        if path.side == 0:
            return
        length = path.length
        direction = path.position(np.array([0.0, min(1e-3, length)]))
        tangent = direction[1] - direction[0]
        norm = float(np.hypot(*tangent))
        v0 = float(velocity @ tangent) / norm if norm > 0 else 0.0
        arc_radius = max(p[2] for p in path.pieces if p[0] == "arc")
        speed = min(s.speed, math.sqrt(s.acceleration * arc_radius))
        _, end = trapezoid_arc_length(length, v0, speed, s.acceleration, np.zeros(1))
        half = max(round(s.smoothing / s.dt / 2), 0)
        n = math.ceil(end / s.dt) + 1 + half   # (the last sample: the set point)
        t = np.arange(-half, n + half) * s.dt
        arc, _ = trapezoid_arc_length(length, v0, speed, s.acceleration, t)
        points = path.position(arc)
        before = t < 0                           # before the start: at the ball's speed
        points[before] = ball + np.outer(t[before], velocity)
        if half:
            kernel = np.ones(2 * half + 1) / (2 * half + 1)
            points = np.column_stack([np.convolve(points[:, j], kernel, mode="valid")
                                      for j in range(2)])
        self._trajectory = np.ascontiguousarray(points)
        self._goal = target.copy()
        self._tick = 0
        self.path = path
        self.plans += 1

    def rows(self, rows: np.ndarray) -> np.ndarray:
        """The preview: the detour's next ``len(rows)`` points, or ``rows`` without one.

        Without a detour, a preview that jumps (a row more than ``jump`` from the one
        before) holds the row before the jump: the MPC meets a set point's jump when it
        comes, with a detour if it needs one, instead of heading for it straight across
        the circle from the preview.
        """
        if self._trajectory is None:
            if len(rows) > 1:
                step = np.hypot(*np.diff(rows, axis=0).T)
                jumps = np.flatnonzero(step > self.settings.jump)
                if jumps.size:
                    rows = rows.copy()
                    rows[jumps[0] + 1:] = rows[jumps[0]]
            return rows
        n = len(rows)
        idx = np.minimum(np.arange(self._tick, self._tick + n), len(self._trajectory) - 1)
        return self._trajectory[idx]
