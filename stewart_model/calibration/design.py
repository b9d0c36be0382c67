"""Pose design: which poses to measure so that the chosen parameters become identifiable.

Candidates are random poses inside the workspace (the nominal analytic IK reaches them
within the servo limits, and the closed-loop IK within every passive joint's limits). Each
candidate gives rows of the identification Jacobian (at the nominal geometry, scaled by the
parameters' typical errors and weighted by the noise). A greedy D-optimal selection adds,
one at a time, the candidate that most increases ``log det(J^T J + I)`` (the prior ``I`` of
one typical error per parameter keeps the criterion finite while the design is
still rank-deficient), via the matrix determinant lemma.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart.calibration.data import CalibrationData, Kind
from stewart.calibration.identify import Identifiability, identifiability
from stewart.calibration.model import (
    PARAMETER_NAMES,
    MeasurementModel,
    NoiseLevels,
    params_to_vector,
    typical_scale,
)
from stewart.calibration.synthetic import workspace_poses
from stewart.exceptions import InputError
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import PlatformParams


@dataclass(frozen=True)
class DesignResult:
    """A proposed set of experiments.

    Attributes:
        poses: the chosen plate poses (nominal geometry), shape (n, 6).
        data: the experiments to run: kind and commanded servo angles per row, the
            measurement columns NaN (to be filled in), ``n`` rows.
        identifiability: what the design determines (at the noise levels given).
        random_identifiability: the same for ``n`` random workspace poses, for comparison.
        log_det: ``log det(J^T J + I)`` of the design and of the random poses.
    """

    poses: np.ndarray
    data: CalibrationData
    identifiability: Identifiability
    random_identifiability: Identifiability
    log_det: tuple[float, float]


def _jacobian(params: PlatformParams, kind: Kind, poses: np.ndarray,
              free: np.ndarray, noise: NoiseLevels) -> tuple[CalibrationData, np.ndarray]:
    commanded = analytic_ik(params, poses).servo_angles - params.servo_zero_offsets_array
    n = poses.shape[0]
    nan = np.full((n, 6), np.nan)
    data = CalibrationData(np.full(n, kind.value), commanded, nan, nan[:, :2], nan[:, :2],
                           tuple(f"design row {i + 1}" for i in range(n)), "design")
    model = MeasurementModel(params, data, noise)
    jac = model.jacobian_at(params, params_to_vector(params), poses) / model.sigmas()[:, None]
    return data, jac[:, free]


def propose_poses(params: PlatformParams, n: int, free: tuple[str, ...],
                  kind: Kind | str = Kind.TILT, noise: NoiseLevels | None = None,
                  candidates: int = 400, seed: int = 0, min_information: float = 1.0
                  ) -> DesignResult:
    """Choose ``n`` workspace poses that make the ``free`` parameters identifiable.

    Args:
        params: the nominal platform.
        n: number of experiments to propose.
        free: parameter names to identify (the kinematic ones: offsets, lengths, joints,
            base tilt; film parameters need film rows, which need no poses).
        kind: ``pose`` (a tracker) or ``tilt`` (an inclinometer).
        candidates: random candidates to choose from.
    """
    kind = Kind(kind)
    if kind not in (Kind.POSE, Kind.TILT):
        raise InputError(f"design kind {kind.value!r}: allowed 'pose' or 'tilt' (level rows "
                         "come from the ball-equilibrium search, film rows need no pose)")
    if not 1 <= n <= candidates:
        raise InputError(f"design size {n}: allowed [1, {candidates}] (the candidates)")
    noise = noise or NoiseLevels()
    idx = np.array([PARAMETER_NAMES.index(name) for name in free], dtype=int)
    rng = np.random.default_rng(seed)
    # A margin for the real geometry: the box is 80% of what the nominal model reaches.
    pool = workspace_poses(params, 2 * candidates, rng, translation=0.010,
                           tilt=np.radians(10.0), yaw=np.radians(6.0))
    # Inside every joint limit (universal and spherical too: the closed-loop IK checks).
    kin = Kinematics(build_model(params))
    pool = pool[[kin.inverse(pose).found for pose in pool]][:candidates]
    if pool.shape[0] < max(n, candidates // 2):
        raise InputError(f"only {pool.shape[0]} candidate poses respect the joint limits")
    candidates = pool.shape[0]
    scale = np.array([typical_scale(PARAMETER_NAMES[i]) for i in idx])
    _, jac = _jacobian(params, kind, pool, idx, noise)
    rows_per = jac.shape[0] // candidates
    blocks = (jac * scale).reshape(candidates, rows_per, idx.size)
    info = np.eye(idx.size)
    chosen: list[int] = []
    available = np.ones(candidates, bool)
    for _ in range(n):
        inv = np.linalg.inv(info)
        gain = np.full(candidates, -np.inf)
        for c in np.flatnonzero(available):
            b = blocks[c]
            gain[c] = np.linalg.slogdet(np.eye(rows_per) + b @ inv @ b.T)[1]
        best = int(np.argmax(gain))
        chosen.append(best)
        available[best] = False
        info += blocks[best].T @ blocks[best]
    poses = pool[chosen]
    data, jac_design = _jacobian(params, kind, poses, idx, noise)
    random_poses = pool[rng.choice(candidates, n, replace=False)]
    _, jac_random = _jacobian(params, kind, random_poses, idx, noise)
    names = tuple(PARAMETER_NAMES[i] for i in idx)

    def log_det(j: np.ndarray) -> float:
        js = j * scale
        return float(np.linalg.slogdet(np.eye(idx.size) + js.T @ js)[1])

    return DesignResult(poses=poses, data=data,
                        identifiability=identifiability(jac_design, names, min_information),
                        random_identifiability=identifiability(jac_random, names,
                                                               min_information),
                        log_det=(log_det(jac_design), log_det(jac_random)))
