"""Closed-form kinematics of the calibration: leg constraints, their derivatives, tilts.

The leg constraints ``C_i = |R p_i + t - m_i(q_i + o_i)|^2 - d_i^2`` and their derivatives
with respect to the plate's spatial twist ``xi = (dt, d omega)`` and to the 42 geometric
parameters give the pose sensitivity by implicit differentiation,
``d xi / d theta = -(dC/d xi)^-1 dC/d theta``. A damped Newton on the same constraints
(:func:`leg_length_forward`) seeds Pinocchio's forward kinematics when its path from home
fails (:class:`stewart.kinematics.closed_loop.Kinematics` uses it): this module is closed
form and imports no solver.
"""

from __future__ import annotations

import numpy as np

from stewart import geometry as geo
from stewart.calibration.parameters import LEG_PARAMETERS, N_GEOMETRY
from stewart.params import N_LEGS, PlatformParams


def euler_rate_matrix(angles: np.ndarray) -> np.ndarray:
    """``E`` with ``omega_spatial = E [d alpha, d beta, d gamma]`` for eq. 3, (..., 3, 3)."""
    a = np.asarray(angles, float)
    beta, gamma = a[..., 1], a[..., 2]
    cb, sb, cg, sg = np.cos(beta), np.sin(beta), np.cos(gamma), np.sin(gamma)
    out = np.zeros((*a.shape[:-1], 3, 3))
    out[..., 0, 0], out[..., 1, 0], out[..., 2, 0] = cg * cb, sg * cb, -sb   # Rz Ry e_x
    out[..., 0, 1], out[..., 1, 1] = -sg, cg                                # Rz e_y
    out[..., 2, 2] = 1.0                                                     # e_z
    return out


def tilt_rotation(tilt: np.ndarray) -> np.ndarray:
    """The base's orientation in the world ``Ry(tilt_y) Rx(tilt_x)``, (3, 3)."""
    return geo.rotation_matrix(tilt[0], tilt[1], 0.0)


def tilt_twist_matrix(tilt: np.ndarray) -> np.ndarray:
    """Spatial angular velocity of the base per tilt rate ``[d tilt_x, d tilt_y]``, (3, 2)."""
    return euler_rate_matrix(np.array([tilt[0], tilt[1], 0.0]))[:, :2]


def world_angles(poses: np.ndarray, tilt: np.ndarray) -> np.ndarray:
    """Eq. 3 angles of the plate in the world for base-frame poses (N, 6), shape (N, 3)."""
    rot = tilt_rotation(tilt) @ geo.rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])
    return geo.angles_from_rotation(rot)


def constraint_derivatives(p: PlatformParams, commanded: np.ndarray, poses: np.ndarray
                           ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The leg constraints and their derivatives at assembled poses.

    Args:
        p: the platform (the calibration parameters in it).
        commanded: commanded servo angles [rad], shape (N, 6).
        poses: plate poses in the base frame, shape (N, 6).

    Returns:
        ``C`` (N, 6) [m^2], ``dC/d xi`` (N, 6, 6) with ``xi = (dt, d omega)`` the plate's
        spatial twist, and ``dC/d theta`` (N, 6, 42) over the geometric parameters.
    """
    n = poses.shape[0]
    phys = geo.physical_servo_angles(p, commanded)                       # (N, 6)
    u = geo.arm_directions(p)                                            # (6, 3)
    z = np.array([0.0, 0.0, 1.0])
    arm = p.arm_lengths_array
    radial = np.cos(phys)[..., None] * u + np.sin(phys)[..., None] * z   # (N, 6, 3)
    tangent = -np.sin(phys)[..., None] * u + np.cos(phys)[..., None] * z
    tips = geo.base_points(p) + arm[:, None] * radial
    rot = geo.rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])     # (N, 3, 3)
    rp = np.einsum("nij,kj->nki", rot, geo.plate_points(p))              # (N, 6, 3)
    e = rp + poses[:, None, :3] - tips
    c = np.sum(e * e, axis=-1) - p.rod_lengths_array**2
    dc_dxi = np.concatenate([2 * e, 2 * np.cross(rp, e)], axis=-1)
    ab, ap = p.servo_position_angles_array, p.plate_joint_angles_array
    rb, rpl = p.base_radii_array, p.plate_joint_radii_array
    zeros = np.zeros(N_LEGS)
    dir_b = np.stack([np.cos(ab), np.sin(ab), zeros], 1)
    tan_b = np.stack([-np.sin(ab), np.cos(ab), zeros], 1) * rb[:, None]
    dir_p = np.einsum("nij,kj->nki", rot, np.stack([np.cos(ap), np.sin(ap), zeros], 1))
    tan_p = np.einsum("nij,kj->nki", rot, np.stack([-np.sin(ap), np.cos(ap), zeros], 1)
                      * rpl[:, None])
    per_leg = np.stack([
        -2 * arm * np.sum(e * tangent, -1),                 # servo zero offset
        -2 * np.sum(e * radial, -1),                        # arm length
        np.broadcast_to(-2 * p.rod_lengths_array, (n, N_LEGS)),   # rod length
        -2 * np.sum(e * dir_b, -1),                         # base radius
        -2 * np.sum(e * tan_b, -1),                         # base angle
        2 * np.sum(e * dir_p, -1),                          # plate radius
        2 * np.sum(e * tan_p, -1),                          # plate angle
    ], axis=-1)                                             # (N, 6 legs, 7 kinds)
    dc_dtheta = np.zeros((n, N_LEGS, N_GEOMETRY))
    legs = np.arange(N_LEGS)
    for k in range(len(LEG_PARAMETERS)):
        dc_dtheta[:, legs, k * N_LEGS + legs] = per_leg[..., k]
    return c, dc_dxi, dc_dtheta


def pose_sensitivity(p: PlatformParams, commanded: np.ndarray, poses: np.ndarray
                     ) -> np.ndarray:
    """``d xi / d theta`` (N, 6, 42): the plate twist per geometric parameter change."""
    _, dc_dxi, dc_dtheta = constraint_derivatives(p, commanded, poses)
    return -np.linalg.solve(dc_dxi, dc_dtheta)


def leg_length_forward(p: PlatformParams, commanded: np.ndarray,
                       start: np.ndarray | None = None, iterations: int = 60
                       ) -> np.ndarray | None:
    """Plate pose (6,) for commanded angles (6,) by damped Newton on the leg constraints.

    A seed for Pinocchio's FK (whose path from home can fail after a parameter change);
    starts from ``start`` (a pose, e.g. the last solution) or home; ``None`` when it does
    not converge (the angles cannot be assembled).
    """
    pose = geo.home_pose(p) if start is None else np.array(start, float)
    q = np.asarray(commanded, float)[None]

    def norm(x: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        c, dc_dxi, _ = constraint_derivatives(p, q, x[None])
        return float(np.max(np.abs(c))), c[0], dc_dxi[0]

    err, c, dc_dxi = norm(pose)
    for _ in range(iterations):
        if err < 1e-16:
            return pose
        try:
            xi = -np.linalg.solve(dc_dxi, c)
        except np.linalg.LinAlgError:
            return None
        biggest = np.max(np.abs(xi))
        if biggest > 0.02:
            xi *= 0.02 / biggest
        rot = geo.rotation_matrix(*pose[3:])
        for _ in range(20):          # backtracking: the leg residual must decrease
            trial = pose.copy()
            trial[:3] += xi[:3]
            trial[3:] = geo.angles_from_rotation(_exp(xi[3:]) @ rot)
            err_t, c_t, d_t = norm(trial)
            if err_t < err:
                break
            xi = xi / 2
        else:
            return None
        pose, err, c, dc_dxi = trial, err_t, c_t, d_t
        if np.any(np.abs(pose[3:5]) > 1.0):
            return None
    return pose if err < 1e-12 else None


def _exp(omega: np.ndarray) -> np.ndarray:
    """Rotation matrix of a rotation vector (Rodrigues), (3, 3)."""
    angle = float(np.linalg.norm(omega))
    k = np.array([[0, -omega[2], omega[1]], [omega[2], 0, -omega[0]], [-omega[1], omega[0], 0]])
    if angle < 1e-12:
        return np.eye(3) + k
    return (np.eye(3) + np.sin(angle) / angle * k
            + (1 - np.cos(angle)) / angle**2 * k @ k)
