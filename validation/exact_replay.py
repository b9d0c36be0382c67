"""The exact reduced ball model replayed along the plate motion the full model produced.

The judge of the full model's integration: :class:`stewart.dynamics.simulator.Simulator`
records its state and accelerations at the end of every physics step
(``Simulator.step_log``); :func:`plate_track` turns the plate's part into pose, pose rate and
pose acceleration samples, and :class:`Replay` integrates the independently derived exact
rolling model (:func:`stewart.ball.exact.exact_rhs`) along that motion, joined
between the samples by quintic Hermite polynomials (pose, rate and acceleration match at
both ends, so each interval hands the ball exactly the change of pose and of rate the full
model had), with RK4 and ``substeps`` steps per interval. The difference to the full
model's own ball is the full model's error in moving the ball on its plate, its
integration error: the two models agree exactly in continuous time (rolling without slip,
no lift-off; the exact model assumes a level base).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import pinocchio as pin

from stewart.ball.base import BallParams, PlateMotion
from stewart.ball.exact import exact_rhs, plate_kinematics
from stewart.exceptions import InputError
from stewart.model import StewartModel


@dataclass(frozen=True)
class PlateTrack:
    """The plate's recorded motion and the full model's ball at the same times (K + 1).

    Attributes:
        t: sample times [s], increasing, (K + 1,).
        pose: plate pose ``[x, y, z, alpha, beta, gamma]`` [m, rad], (K + 1, 6).
        rate: its time derivative, (K + 1, 6).
        accel: its second time derivative, (K + 1, 6).
        ball: the full model's ball state ``[x, x', y, y', omega_n]`` (plate frame),
            (K + 1, 5).
    """

    t: np.ndarray
    pose: np.ndarray
    rate: np.ndarray
    accel: np.ndarray
    ball: np.ndarray

    def index(self, times: np.ndarray) -> np.ndarray:
        """Sample indices of ``times`` [s] (M,), which must be sample times (to 1 us)."""
        i = np.clip(np.searchsorted(self.t, np.asarray(times) - 1e-6), 0, self.t.size - 1)
        if np.any(np.abs(self.t[i] - times) > 1e-6):
            raise InputError("the track has no sample at some of the times asked for")
        return i


def _euler_rates_and_accelerations(pose: np.ndarray, omega: np.ndarray,
                                   omega_dot: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Euler-angle rates and accelerations (3,) from body ``omega``, ``omega'`` (3,).

    ``omega = E e'`` and ``omega' = E e'' + p(e, e')`` for eq. 3's angles (the product
    terms ``p`` as in :func:`stewart.ball.exact.plate_kinematics`).
    """
    a, b = pose[3], pose[4]
    sa, ca, sb, cb = np.sin(a), np.cos(a), np.sin(b), np.cos(b)
    e = np.array([[1.0, 0.0, -sb], [0.0, ca, sa * cb], [0.0, -sa, ca * cb]])
    ad, bd, cd = np.linalg.solve(e, omega)
    products = np.array([-cb * bd * cd,
                         -sa * ad * bd + (ca * cb * ad - sa * sb * bd) * cd,
                         -ca * ad * bd - (sa * cb * ad + ca * sb * bd) * cd])
    return np.array([ad, bd, cd]), np.linalg.solve(e, omega_dot - products)


def plate_track(stewart: StewartModel, rows: Sequence[tuple]) -> PlateTrack:
    """The plate's motion and the ball from ``(t, q (nq,), v (nv,), a (nv,))`` rows.

    ``rows``: the start state and its accelerations, then ``Simulator.step_log``.
    """
    idx = stewart.index
    t = np.array([r[0] for r in rows], dtype=float)
    if t.size < 2 or np.any(np.diff(t) <= 0):
        raise InputError("a plate track needs two or more samples at increasing times")
    pose, rate, accel, ball = (np.empty((t.size, n)) for n in (6, 6, 6, 5))
    for k, (_, q, v, a) in enumerate(rows):
        placement_plate = pin.XYZQUATToSE3(q[idx.plate_q])
        rot = placement_plate.rotation
        pose[k] = stewart.plate_pose(q)
        v_lin, w = v[idx.plate_v[:3]], v[idx.plate_v[3:]]
        a_lin, w_dot = a[idx.plate_v[:3]], a[idx.plate_v[3:]]
        rates, accels = _euler_rates_and_accelerations(pose[k], w, w_dot)
        rate[k] = np.concatenate([rot @ v_lin, rates])
        accel[k] = np.concatenate([rot @ (a_lin + np.cross(w, v_lin)), accels])
        # The ball relative to the plate, in plate axes (as Simulator.observe does).
        ball_rot = pin.XYZQUATToSE3(q[idx.ball_q]).rotation
        centre = placement_plate.actInv(q[idx.ball_q[:3]])
        v_ball = ball_rot @ v[idx.ball_v[:3]]
        v_point = rot @ (v_lin + np.cross(w, centre))
        rel = rot.T @ (v_ball - v_point)
        spin = (rot.T @ (ball_rot @ v[idx.ball_v[3:]]))[2]
        ball[k] = [centre[0], rel[0], centre[1], rel[1], spin]
    return PlateTrack(t, pose, rate, accel, ball)


def _quintic(p0: np.ndarray, v0: np.ndarray, a0: np.ndarray, p1: np.ndarray,
             v1: np.ndarray, a1: np.ndarray, h: float) -> np.ndarray:
    """Coefficients (6, n) in ``s = t - t0`` of the quintic Hermite interpolant."""
    d = p1 - p0 - v0 * h - 0.5 * a0 * h * h
    e = v1 - v0 - a0 * h
    f = a1 - a0
    c3 = (10.0 * d - 4.0 * e * h + 0.5 * f * h * h) / h**3
    c4 = (-15.0 * d + 7.0 * e * h - f * h * h) / h**4
    c5 = (6.0 * d - 3.0 * e * h + 0.5 * f * h * h) / h**5
    return np.array([p0, v0, 0.5 * a0, c3, c4, c5])


def _motion(c: np.ndarray, s: float) -> PlateMotion:
    powers = s ** np.arange(6)
    pose = powers @ c
    rate = (np.arange(1, 6) * powers[:5]) @ c[1:]
    accel = (np.array([2.0, 6.0, 12.0, 20.0]) * powers[:4]) @ c[2:]
    return PlateMotion(pose, rate, accel)


class Replay:
    """The exact model along a :class:`PlateTrack` (see the module docstring).

    The plate's kinematics on every RK4 stage are computed once; :meth:`run` then
    integrates from any sample.

    Args:
        track: the recorded plate motion and ball.
        ball: the ball's parameters (``BallParams.from_platform``).
        substeps: RK4 steps per track interval.
    """

    def __init__(self, track: PlateTrack, ball: BallParams, substeps: int = 2) -> None:
        if not 1 <= substeps <= 1000:
            raise InputError(f"substeps = {substeps!r}: allowed [1, 1000]")
        self.track, self.ball, self.substeps = track, ball, substeps
        self._stages: list[tuple[float, object, object, object]] = []
        for k in range(track.t.size - 1):
            h = float(track.t[k + 1] - track.t[k])
            c = _quintic(track.pose[k], track.rate[k], track.accel[k], track.pose[k + 1],
                         track.rate[k + 1], track.accel[k + 1], h)
            dt = h / substeps
            for j in range(substeps):
                s = j * dt
                self._stages.append((dt, *(plate_kinematics(_motion(c, s + f * dt))
                                           for f in (0.0, 0.5, 1.0))))

    def run(self, start: int = 0, stop: int | None = None) -> np.ndarray:
        """Ball states ``[x, x', y, y', omega_n]`` (M, 5) at samples ``start .. stop``.

        Starts from the full model's ball state at sample ``start``.
        """
        stop = self.track.t.size - 1 if stop is None else stop
        if not 0 <= start <= stop < self.track.t.size:
            raise InputError(f"replay samples {start}..{stop}: allowed 0..{self.track.t.size - 1}")
        x = self.track.ball[start].copy()
        out = [x.copy()]
        ball, n = self.ball, self.substeps
        for k in range(start, stop):
            for dt, k0, k1, k2 in self._stages[k * n:(k + 1) * n]:
                d1 = exact_rhs(x, k0, ball)
                d2 = exact_rhs(x + 0.5 * dt * d1, k1, ball)
                d3 = exact_rhs(x + 0.5 * dt * d2, k1, ball)
                d4 = exact_rhs(x + dt * d3, k2, ball)
                x = x + dt / 6.0 * (d1 + 2.0 * (d2 + d3) + d4)
            out.append(x.copy())
        return np.array(out)


def ball_error(track: PlateTrack, replayed: np.ndarray, start: int = 0) -> np.ndarray:
    """Distance [m] between the full model's and the replayed ball positions, (M,)."""
    full = track.ball[start:start + replayed.shape[0]]
    return np.hypot(full[:, 0] - replayed[:, 0], full[:, 2] - replayed[:, 2])
