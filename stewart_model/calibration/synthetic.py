"""Synthetic calibration data: a perturbed "true" platform and simulated measurements.

Used by the bundled example (``stewart calibrate --make-example``), by the pose design and
by the tests. The simulated user commands the nominal analytic IK of poses inside the
workspace; the true platform (Pinocchio's closed-loop FK of the perturbed geometry) goes
where it goes; the sensors add Gaussian noise. Level rows are the true platform's servo
angles (commanded, i.e. minus the true zero offsets) that make the plate level in the
world, tilted by the ball-equilibrium search's noise.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.calibration.data import CalibrationData, Kind
from stewart.calibration.model import (
    FILM_INDEX,
    N_GEOMETRY,
    TILT_INDEX,
    NoiseLevels,
    params_to_vector,
    tilt_rotation,
    vector_to_params,
    world_angles,
)
from stewart.exceptions import InputError
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import SolverSettings
from stewart.model import build_model
from stewart.params import N_LEGS, PlatformParams


@dataclass(frozen=True)
class Perturbation:
    """Largest errors of a random "true" geometry (uniform in +-the value).

    Attributes:
        offset: servo zero offsets [rad].
        length: arm and rod lengths, base and plate joint radii [m].
        angle: base and plate joint angles [rad].
        tilt: base tilt about x and y [rad].
        film_gain: touch-film scale and skew [-].
        film_offset: touch-film offset [m].
    """

    offset: float = np.radians(3.0)
    length: float = 1e-3
    angle: float = np.radians(1.0)
    tilt: float = 0.02
    film_gain: float = 0.03
    film_offset: float = 3e-3


def perturbed_params(nominal: PlatformParams, rng: np.random.Generator,
                     perturbation: Perturbation | None = None) -> PlatformParams:
    """A random "true" platform near ``nominal``."""
    e = perturbation or Perturbation()
    x = params_to_vector(nominal)
    per_leg = np.array([e.offset, e.length, e.length, e.length, e.angle, e.length, e.angle])
    x[:N_GEOMETRY] += (rng.uniform(-1, 1, (per_leg.size, N_LEGS)) * per_leg[:, None]).ravel()
    x[TILT_INDEX] += rng.uniform(-1, 1, 2) * e.tilt
    film = np.array([e.film_gain, e.film_gain, e.film_offset] * 2)
    x[FILM_INDEX] += rng.uniform(-1, 1, 6) * film
    return vector_to_params(nominal, x, name=f"{nominal.name}_true")


def workspace_poses(params: PlatformParams, n: int, rng: np.random.Generator,
                    translation: float = 0.008, tilt: float = np.radians(8.0),
                    yaw: float = np.radians(5.0), also: PlatformParams | None = None
                    ) -> np.ndarray:
    """``n`` random poses around home that the analytic IK reaches within the servo limits.

    Args:
        also: a second platform that must reach them too (the true one).

    Returns:
        Poses (n, 6).
    """
    home = geo.home_pose(params)
    half = np.array([translation] * 3 + [tilt, tilt, yaw])
    out: list[np.ndarray] = []
    for _ in range(50):
        cand = home + rng.uniform(-1, 1, (4 * n, 6)) * half
        ok = analytic_ik(params, cand).found
        if also is not None:
            ok &= analytic_ik(also, cand).found
        out.extend(cand[ok])
        if len(out) >= n:
            return np.array(out[:n])
    raise InputError(f"found only {len(out)} of {n} reachable poses in the workspace box")


def simulate(true: PlatformParams, nominal: PlatformParams, counts: dict[str, int],
             noise: NoiseLevels, rng: np.random.Generator) -> CalibrationData:
    """Simulated experiments on the true platform, commanded with the nominal model.

    Args:
        counts: rows per kind, e.g. ``{"pose": 30, "tilt": 30, "level": 10, "film": 12}``.
    """
    kin = Kinematics(build_model(true), SolverSettings(check_limits=False))
    rows: list[tuple[str, np.ndarray, np.ndarray, np.ndarray, np.ndarray]] = []
    nan6, nan2 = np.full(6, np.nan), np.full(2, np.nan)
    tilt = np.array(true.base_tilt)
    for kind in (Kind.POSE, Kind.TILT):
        n = counts.get(kind.value, 0)
        if not n:
            continue
        poses = workspace_poses(nominal, 2 * n, rng, also=true)
        commanded = analytic_ik(nominal, poses).servo_angles   # nominal: zero offsets
        done = 0
        for q in commanded:
            fk = kin.forward(geo.physical_servo_angles(true, q))
            if not fk.found:
                continue     # near the edge of the workspace: draw another pose
            if kind is Kind.POSE:
                meas = fk.pose + rng.normal(0, 1, 6) * ([noise.position] * 3
                                                        + [noise.angle] * 3)
            else:
                meas = nan6.copy()
                meas[3:5] = world_angles(fk.pose[None], tilt)[0, :2] + rng.normal(
                    0, noise.tilt, 2)
            rows.append((kind.value, q, meas, nan2, nan2))
            done += 1
            if done == n:
                break
        else:
            raise InputError(f"simulate: only {done} of {n} {kind.value} poses assemble")
    n = counts.get(Kind.LEVEL.value, 0)
    if n:
        poses = workspace_poses(nominal, n, rng, also=true)
        for pose in poses:
            # Level in the world (plus the search's error), at this position and yaw.
            err = rng.normal(0, noise.level, 2)
            world = geo.rotation_matrix(err[0], err[1], pose[5])
            level = pose.copy()
            level[3:] = geo.angles_from_rotation(tilt_rotation(tilt).T @ world)
            ik = analytic_ik(true, level)
            if not ik.found[0]:
                raise InputError(f"the true platform cannot level the plate at {level}")
            q = geo.commanded_servo_angles(true, ik.servo_angles[0])
            rows.append((Kind.LEVEL.value, q, nan6.copy(), nan2, nan2))
    n = counts.get(Kind.FILM.value, 0)
    if n:
        half = np.array(true.touch_film_half_size) * 0.9
        ball = rng.uniform(-1, 1, (n, 2)) * half
        film = true.touch_film_map_array
        reading = ball @ film[:, :2].T + film[:, 2] + rng.normal(0, noise.film, (n, 2))
        for b, r in zip(ball, reading, strict=True):
            rows.append((Kind.FILM.value, nan6.copy(), nan6.copy(), b, r))
    if not rows:
        raise InputError("simulate: counts ask for no experiments")
    kinds, commanded, pose, ball_arr, film_arr = (np.array(v) for v in zip(*rows, strict=True))
    return CalibrationData(kinds.astype(str), commanded, pose, ball_arr, film_arr,
                           tuple(f"synthetic row {i + 1}" for i in range(len(rows))),
                           "synthetic")


#: The bundled example: its seed, experiment counts and noise (documented in its header).
EXAMPLE_SEED = 2026
EXAMPLE_COUNTS = {"pose": 30, "tilt": 30, "level": 12, "film": 16}


def example(nominal: PlatformParams) -> tuple[PlatformParams, CalibrationData]:
    """The generated example data set and the "true" platform it was generated from."""
    rng = np.random.default_rng(EXAMPLE_SEED)
    true = perturbed_params(nominal, rng)
    return true, simulate(true, nominal, EXAMPLE_COUNTS, NoiseLevels(), rng)
