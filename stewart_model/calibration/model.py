"""The calibration's parameter vector, its measurement model and the analytic Jacobian.

Parameters (:data:`PARAMETER_NAMES`, 50): per servo ``i = 1..6`` the zero offset
``servo_zero_offset_i`` [rad] (physical crank angle = commanded + offset), ``arm_length_i``
and ``rod_length_i`` [m], the servo rotation centre ``base_radius_i`` [m] and
``base_angle_i`` [rad], the rod-to-plate joint ``plate_radius_i`` [m] and
``plate_angle_i`` [rad]; the base tilt ``base_tilt_x``, ``base_tilt_y`` [rad] (base rotated
by ``Ry(tilt_y) Rx(tilt_x)`` in the world); the touch film's map ``film_a11 .. film_b2``.

Prediction: Pinocchio's closed-loop forward kinematics (:class:`Kinematics` on the model
built from the parameters) gives the plate pose for the physical servo angles. The
derivative of the pose with respect to the geometric parameters comes from implicit
differentiation of the leg-length constraints

    C_i = |R p_i + t - m_i(q_i + o_i)|^2 - d_i^2 = 0,

``d xi / d theta = -(dC/d xi)^-1 dC/d theta`` with ``xi = (dt, d omega)`` the plate's
spatial twist: exact at the assembled pose and in closed form.

Residuals are weighted by the noise levels (dimensionless, about one each when the model
fits to the noise): tilt and level rows 2 each, pose rows 6, film rows 2.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.calibration.data import CalibrationData, Kind
from stewart.calibration.kinematics import (
    constraint_derivatives,
    euler_rate_matrix,
    leg_length_forward,
    pose_sensitivity,
    tilt_rotation,
    tilt_twist_matrix,
    world_angles,
)
from stewart.calibration.parameters import (
    ANGLE_PARAMETERS,
    FILM_INDEX,
    FILM_PARAMETERS,
    GROUPS,
    LEG_PARAMETERS,
    N_GEOMETRY,
    PARAMETER_NAMES,
    TILT_INDEX,
    is_angle,
    is_length,
    params_to_vector,
    resolve_names,
    typical_scale,
    vector_to_params,
)
from stewart.exceptions import InputError, plain
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import FKResult, SolverSettings
from stewart.model import build_model
from stewart.params import PlatformParams

#: Re-exported: the parameter definitions and the kinematic helpers live in
#: :mod:`stewart.calibration.parameters` and :mod:`stewart.calibration.kinematics`.
__all__ = [
    "ANGLE_PARAMETERS", "FILM_INDEX", "FILM_PARAMETERS", "GROUPS", "LEG_PARAMETERS",
    "N_GEOMETRY", "PARAMETER_NAMES", "TILT_INDEX", "UNASSEMBLED", "MeasurementModel",
    "NoiseLevels", "constraint_derivatives", "euler_rate_matrix", "is_angle", "is_length",
    "leg_length_forward", "params_to_vector", "pose_sensitivity", "resolve_names",
    "tilt_rotation", "tilt_twist_matrix", "typical_scale", "vector_to_params",
    "world_angles",
]


def cold_forward(kin: Kinematics, p: PlatformParams, commanded: np.ndarray,
                 start: np.ndarray | None = None) -> FKResult:
    """Pinocchio FK from the configuration that the leg-length Newton's pose gives."""
    fk = kin.forward(geo.physical_servo_angles(p, commanded))
    if fk.found:
        return fk
    pose = leg_length_forward(p, commanded, start)
    if pose is None:
        return fk
    ik = kin.inverse(pose)
    if not ik.loops_closed:
        return fk
    return kin.forward(geo.physical_servo_angles(p, commanded), q_init=ik.q)


# ------------------------------------------------------------------------ the model
@dataclass(frozen=True)
class NoiseLevels:
    """Standard deviations of the measurements (the residuals' weights).

    Attributes:
        tilt: inclinometer angle noise [rad] (0.03 deg, a good digital inclinometer).
        level: how level the ball-equilibrium search leaves the plate [rad].
        position: tracker position noise [m].
        angle: tracker angle noise [rad].
        film: touch-film reading noise [m].
    """

    tilt: float = np.radians(0.03)
    level: float = np.radians(0.05)
    position: float = 1e-4
    angle: float = np.radians(0.03)
    film: float = 5e-4

    def __post_init__(self) -> None:
        for name, high in (("tilt", 0.1), ("level", 0.1), ("position", 0.01),
                           ("angle", 0.1), ("film", 0.01)):
            value = getattr(self, name)
            if not 0.0 < value <= high:
                raise InputError(f"noise level {name} = {plain(value)}: allowed (0, {high:g}]")


#: Weighted residual of a row that the trial parameters cannot assemble (the solver then
#: rejects the step).
UNASSEMBLED = 1e4


class MeasurementModel:
    """Predicted measurements, weighted residuals and their Jacobian for one data set."""

    def __init__(self, nominal: PlatformParams, data: CalibrationData,
                 noise: NoiseLevels | None = None) -> None:
        self.nominal = nominal
        self.data = data
        self.noise = noise or NoiseLevels()
        self._q_warm: list[np.ndarray | None] = [None] * len(data)
        self._cache: tuple[bytes, PlatformParams, np.ndarray] | None = None
        kinds = data.kinds
        self._rows = {k: np.flatnonzero(kinds == k.value) for k in Kind}
        self._kin_rows = np.flatnonzero(data.kinematic)
        sizes = {Kind.POSE: 6, Kind.TILT: 2, Kind.LEVEL: 2, Kind.FILM: 2}
        # Residual layout: per row a block, rows in file order.
        self.row_of_residual = np.concatenate(
            [np.full(sizes[Kind(k)], i) for i, k in enumerate(kinds)]).astype(int)
        starts = np.concatenate([[0], np.cumsum([sizes[Kind(k)] for k in kinds])])
        self._start = starts[:-1]
        self.n_residuals = int(starts[-1])

    # -------------------------------------------------------------- forward kinematics
    def poses(self, x: np.ndarray, strict: bool | None = None
              ) -> tuple[PlatformParams, np.ndarray]:
        """The platform for ``x`` (50,) and the FK plate pose of every row, (N, 6).

        Args:
            strict: raise :class:`InputError` naming the row when a row cannot be
                assembled; otherwise its pose is NaN (a trial point of the solver, whose
                residuals are then large). Default: strict on the first evaluation only.

        Film rows' poses are NaN.
        """
        key = np.asarray(x, float).tobytes()
        if self._cache is not None and self._cache[0] == key:
            return self._cache[1], self._cache[2]
        strict = self._cache is None if strict is None else strict
        p = vector_to_params(self.nominal, x)
        poses = np.full((len(self.data), 6), np.nan)
        if self._kin_rows.size:
            # Identification evaluates the model at trial parameters: assembly only.
            kin = Kinematics(build_model(p), SolverSettings(check_limits=False))
            phys = geo.physical_servo_angles(p, self.data.commanded)
            for i in self._kin_rows:
                fk = kin.forward(phys[i], q_init=self._q_warm[i])
                if not fk.found:
                    start = None if self._cache is None else self._cache[2][i]
                    fk = cold_forward(kin, p, self.data.commanded[i],
                                       None if start is None or np.isnan(start[0]) else start)
                if not fk.found:
                    if strict:
                        raise InputError(
                            f"{self.data.labels[i]}: the platform cannot reach the commanded "
                            "servo angles "
                            f"{np.round(np.degrees(self.data.commanded[i]), 3).tolist()} deg: "
                            f"{fk.reason}")
                    continue
                self._q_warm[i] = fk.q
                poses[i] = fk.pose
        self._cache = (key, p, poses)
        return p, poses

    def unassembled(self, x: np.ndarray) -> np.ndarray:
        """Indices of the kinematic rows that cannot be assembled at ``x``."""
        _, poses = self.poses(x)
        return self._kin_rows[np.isnan(poses[self._kin_rows, 0])]

    # -------------------------------------------------------------- residuals
    def predict(self, x: np.ndarray) -> np.ndarray:
        """Predicted measurement per residual entry (SI, radians), shape (M,)."""
        _, poses = self.poses(x)
        out = np.zeros(self.n_residuals)
        d, s = self.data, self._start
        tilt = np.asarray(x, float)[TILT_INDEX]
        for kind in (Kind.TILT, Kind.LEVEL):
            rows = self._rows[kind]
            if rows.size:
                w = world_angles(poses[rows], tilt)
                out[s[rows][:, None] + np.arange(2)] = w[:, :2]
        rows = self._rows[Kind.POSE]
        if rows.size:
            out[s[rows][:, None] + np.arange(6)] = poses[rows]
        rows = self._rows[Kind.FILM]
        if rows.size:
            film = np.asarray(x, float)[FILM_INDEX].reshape(2, 3)
            out[s[rows][:, None] + np.arange(2)] = d.ball[rows] @ film[:, :2].T + film[:, 2]
        return out

    def measured(self) -> np.ndarray:
        """The measurement per residual entry (SI, radians), shape (M,)."""
        out = np.zeros(self.n_residuals)
        d, s = self.data, self._start
        for kind, values in ((Kind.TILT, d.pose[:, 3:5]), (Kind.POSE, d.pose),
                             (Kind.FILM, d.film)):
            rows = self._rows[kind]
            if rows.size:
                width = values.shape[1]
                out[s[rows][:, None] + np.arange(width)] = values[rows]
        return out    # level rows: zero tilt

    def sigmas(self) -> np.ndarray:
        """The noise level of each residual entry, shape (M,)."""
        out = np.zeros(self.n_residuals)
        n, s = self.noise, self._start
        per_kind = {Kind.TILT: [n.tilt] * 2, Kind.LEVEL: [n.level] * 2,
                    Kind.POSE: [n.position] * 3 + [n.angle] * 3, Kind.FILM: [n.film] * 2}
        for kind, values in per_kind.items():
            rows = self._rows[kind]
            if rows.size:
                out[s[rows][:, None] + np.arange(len(values))] = values
        return out

    def raw_residuals(self, x: np.ndarray) -> np.ndarray:
        """Predicted minus measured (SI, radians; angles wrapped), shape (M,)."""
        r = self.predict(x) - self.measured()
        angle = self.angle_mask()
        r[angle] = wrap_angle(r[angle])
        return r

    def angle_mask(self) -> np.ndarray:
        """Which residual entries are angles, shape (M,)."""
        out = np.zeros(self.n_residuals, bool)
        s = self._start
        for kind in (Kind.TILT, Kind.LEVEL):
            out[s[self._rows[kind]][:, None] + np.arange(2)] = True
        out[s[self._rows[Kind.POSE]][:, None] + np.arange(3, 6)] = True
        return out

    def residuals(self, x: np.ndarray) -> np.ndarray:
        """Residuals divided by their noise levels (dimensionless), shape (M,).

        Rows that cannot be assembled at ``x`` get residuals of :data:`UNASSEMBLED`.
        """
        r = self.raw_residuals(x) / self.sigmas()
        return np.where(np.isfinite(r), r, UNASSEMBLED)

    # -------------------------------------------------------------- the Jacobian
    def jacobian(self, x: np.ndarray) -> np.ndarray:
        """``d residuals / d x`` (M, 50), analytic (implicit differentiation of the loops)."""
        p, poses = self.poses(x)
        jac = self.jacobian_at(p, np.asarray(x, float), poses) / self.sigmas()[:, None]
        return np.where(np.isfinite(jac), jac, 0.0)

    def jacobian_at(self, p: PlatformParams, x: np.ndarray, poses: np.ndarray) -> np.ndarray:
        """Unweighted ``d predict / d x`` (M, 50) at known assembled poses (N, 6)."""
        jac = np.zeros((self.n_residuals, len(PARAMETER_NAMES)))
        d, s = self.data, self._start
        kin_rows = self._kin_rows
        if kin_rows.size:
            sens = np.zeros((len(d), 6, N_GEOMETRY))
            sens[kin_rows] = pose_sensitivity(p, d.commanded[kin_rows], poses[kin_rows])
        tilt = x[TILT_INDEX]
        for kind in (Kind.TILT, Kind.LEVEL):
            rows = self._rows[kind]
            if not rows.size:
                continue
            w = world_angles(poses[rows], tilt)
            e_inv = np.linalg.inv(euler_rate_matrix(w))                    # (n, 3, 3)
            geo_part = np.einsum("nij,jk,nkl->nil", e_inv, tilt_rotation(tilt),
                                 sens[rows, 3:])
            tilt_part = np.einsum("nij,jk->nik", e_inv, tilt_twist_matrix(tilt))
            idx = s[rows][:, None] + np.arange(2)
            jac[idx, :N_GEOMETRY] = geo_part[:, :2]
            jac[idx[:, :, None], TILT_INDEX[None, None, :]] = tilt_part[:, :2]
        rows = self._rows[Kind.POSE]
        if rows.size:
            e_inv = np.linalg.inv(euler_rate_matrix(poses[rows, 3:]))
            jac[s[rows][:, None] + np.arange(3), :N_GEOMETRY] = sens[rows, :3]
            jac[s[rows][:, None] + np.arange(3, 6), :N_GEOMETRY] = np.einsum(
                "nij,njk->nik", e_inv, sens[rows, 3:])
        rows = self._rows[Kind.FILM]
        if rows.size:
            ball = d.ball[rows]
            block = np.stack([ball[:, 0], ball[:, 1], np.ones(rows.size)], axis=1)
            jac[s[rows], FILM_INDEX[0]:FILM_INDEX[0] + 3] = block
            jac[s[rows] + 1, FILM_INDEX[3]:FILM_INDEX[3] + 3] = block
        return jac
