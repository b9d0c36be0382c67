"""Derived geometry of the rotary 6-6 platform, in closed form (numpy only).

Frames:
    * base frame ``O_b``: origin at the centre of the circle of servo rotation centres, z
      up, x and y as in the thesis's Fig. 20c (servo 3 sits on +x).
    * plate frame ``O_p``: origin at the plate centre in the plane of the rod-to-plate
      joints, z along the plate normal. The plate's pose in the base frame is
      ``[x, y, z, alpha, beta, gamma]`` with ``R = Rz(gamma) Ry(beta) Rx(alpha)`` (eq. 3).

Servo angle convention (:data:`SERVO_ANGLE_CONVENTION`): ``q_i`` is the physical crank
angle, 0 with the arm horizontal and pointing away from its pair partner (servos 1-2, 3-4,
5-6 are the pairs), positive when the arm tip rises. The arm's horizontal direction is
``u_i = s_i [-sin r_ti, cos r_ti, 0]`` with ``s_i = +1`` for odd and ``-1`` for even servos:
eq. 34's direction for the odd servos, mirrored for the even ones (the thesis's "mirrored
operating range"). The arm tip is ``m_i(q) = b_i + r_m (cos q u_i + sin q z)`` and the
servo axis is ``u_i x z`` (right-hand rule: a positive rotation lifts the tip).

``MIRROR_SIGNS`` (``+1`` for the odd servos, ``-1`` for the even ones) and
:func:`home_leg_heights` are defined with the parameters (their check that the mechanism
assembles needs them) and are names of this module as well.

Per-leg geometry: every function reads the per-leg arrays of :class:`PlatformParams`
(``arm_lengths_array``, ``rod_lengths_array``, ``base_radii_array``,
``plate_joint_radii_array``), which equal the uniform values unless a calibration set them.

Servo zero offsets: every angle in this module, in :mod:`stewart.kinematics.closed_loop` and in
:mod:`stewart.kinematics.analytic` is the physical crank angle. A calibrated platform's
servos reach ``physical = commanded + servo_zero_offsets``; the mapping happens at the
hardware edge with :func:`commanded_servo_angles` (physical -> what to send) and
:func:`physical_servo_angles` (what was sent -> physical).

Note on the thesis: its text defines ``m_i = b_i + Rz(r_t) Ry(-q) [r_m, 0, 0]``, which
points the arm along ``[cos r_t, sin r_t]``, 90 degrees from eq. 34's
``[-sin r_t, cos r_t]``. Eq. 34 is the one consistent with eq. 36 and with the physical
layout (tips near the plate joints' angles); the text's rotation order is a typo.
"""

from __future__ import annotations

import numpy as np

from stewart.exceptions import InputError
from stewart.params import MIRROR_SIGNS, N_LEGS, PlatformParams, home_leg_heights

SERVO_ANGLE_CONVENTION = (
    "q_i is the physical crank angle of servo i (thesis numbering 1-6, array index i-1) in "
    "radians: 0 with the arm horizontal and pointing away from its pair partner (pairs 1-2, "
    "3-4, 5-6), positive when the arm tip rises; the arm's horizontal direction is "
    "s_i*[-sin r_ti, cos r_ti, 0] with s_i = +1 for odd and -1 for even servos, and the "
    "servo axis is that direction crossed with +z."
)

#: Largest plate translation a pose may name [m], per axis: no platform that a parameter
#: file allows reaches farther (r_b + r_m + d + r_p <= 3.5 m); a larger number is a typo,
#: and squares of numbers near 1e308 would overflow into warnings and infinities.
MAX_POSE_TRANSLATION = 5.0


def rotation_matrix(alpha: np.ndarray | float, beta: np.ndarray | float,
                    gamma: np.ndarray | float) -> np.ndarray:
    """``Rz(gamma) Ry(beta) Rx(alpha)`` (thesis eq. 3), vectorised.

    Args:
        alpha, beta, gamma: angles [rad], scalars or arrays of one shape ``S``.

    Returns:
        Rotation matrices of shape ``S + (3, 3)``.
    """
    a, b, g = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float),
                                  np.asarray(gamma, float))
    ca, sa, cb, sb, cg, sg = np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g), np.sin(g)
    rot = np.empty((*a.shape, 3, 3))
    rot[..., 0, 0] = cg * cb
    rot[..., 0, 1] = cg * sb * sa - sg * ca
    rot[..., 0, 2] = cg * sb * ca + sg * sa
    rot[..., 1, 0] = sg * cb
    rot[..., 1, 1] = sg * sb * sa + cg * ca
    rot[..., 1, 2] = sg * sb * ca - cg * sa
    rot[..., 2, 0] = -sb
    rot[..., 2, 1] = cb * sa
    rot[..., 2, 2] = cb * ca
    return rot


def angles_from_rotation(rotation: np.ndarray) -> np.ndarray:
    """Inverse of :func:`rotation_matrix` for ``|beta| < pi/2``.

    Args:
        rotation: rotation matrices, shape ``S + (3, 3)``.

    Returns:
        ``[alpha, beta, gamma]`` [rad], shape ``S + (3,)``.
    """
    r = np.asarray(rotation, float)
    beta = -np.arcsin(np.clip(r[..., 2, 0], -1.0, 1.0))
    alpha = np.arctan2(r[..., 2, 1], r[..., 2, 2])
    gamma = np.arctan2(r[..., 1, 0], r[..., 0, 0])
    return np.stack([alpha, beta, gamma], axis=-1)


def check_poses(poses: np.ndarray | list, name: str = "pose") -> np.ndarray:
    """Validate plate poses ``[x, y, z, alpha, beta, gamma]``.

    Args:
        poses: shape (6,) or (N, 6); metres and radians.

    Returns:
        A float array of shape (N, 6).

    Raises:
        InputError: wrong shape, a non-finite entry, a translation beyond
            :data:`MAX_POSE_TRANSLATION`, or an angle with magnitude ``>= pi/2``.
    """
    arr = np.asarray(poses, dtype=float) if not isinstance(poses, np.ndarray) else poses
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != 6:
        raise InputError(f"{name} must have 6 entries [x, y, z, alpha, beta, gamma] "
                         f"(or shape (N, 6)); got shape {np.shape(poses)}")
    arr = arr.astype(float, copy=False)
    bad = ~np.isfinite(arr)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{name}[{row}] entry {col} is {float(arr[row, col])}: every entry "
                         "must be a finite number")
    far = np.abs(arr[:, :3]) > MAX_POSE_TRANSLATION
    if far.any():
        row, col = np.argwhere(far)[0]
        raise InputError(f"{name}[{row}] {'xyz'[col]} = {float(arr[row, col]):.6g} m: allowed "
                         f"[-{MAX_POSE_TRANSLATION:g}, {MAX_POSE_TRANSLATION:g}] m")
    big = np.abs(arr[:, 3:6]) >= np.pi / 2
    if big.any():
        row, col = np.argwhere(big)[0]
        raise InputError(f"{name}[{row}] angle {'alpha beta gamma'.split()[col]} = "
                         f"{arr[row, 3 + col]:.6g} rad is outside (-pi/2, pi/2)")
    return arr


def check_servo_angles(servo_angles: np.ndarray | list, name: str = "servo angles"
                       ) -> np.ndarray:
    """Validate servo angles: shape (6,) or (N, 6), finite, within (-pi, pi].

    Returns:
        A float array of shape (N, 6).
    """
    arr = np.asarray(servo_angles, dtype=float)
    if arr.ndim == 1:
        arr = arr[None, :]
    if arr.ndim != 2 or arr.shape[1] != N_LEGS:
        raise InputError(f"{name} must have 6 entries (or shape (N, 6)); got shape "
                         f"{np.shape(servo_angles)}")
    bad = ~np.isfinite(arr) | (np.abs(arr) > np.pi)
    if bad.any():
        row, col = np.argwhere(bad)[0]
        raise InputError(f"{name}[{row}] servo {col + 1} = {float(arr[row, col])} rad: "
                         "allowed a finite angle in [-pi, pi]")
    return arr


def physical_servo_angles(p: PlatformParams, commanded: np.ndarray) -> np.ndarray:
    """Crank angles the servos reach for commanded angles: ``commanded + offsets``.

    Args:
        commanded: commanded angles [rad], shape (..., 6).

    Returns:
        Physical crank angles [rad], shape (..., 6).
    """
    return np.asarray(commanded, float) + p.servo_zero_offsets_array


def commanded_servo_angles(p: PlatformParams, physical: np.ndarray) -> np.ndarray:
    """Angles to command for physical crank angles: ``physical - offsets``, shape (..., 6)."""
    return np.asarray(physical, float) - p.servo_zero_offsets_array


def base_points(p: PlatformParams) -> np.ndarray:
    """Servo rotation centres ``b_i`` in the base frame [m], shape (6, 3)."""
    r = p.servo_position_angles_array
    radii = p.base_radii_array
    return np.stack([radii * np.cos(r), radii * np.sin(r), np.zeros(6)], 1)


def plate_points(p: PlatformParams) -> np.ndarray:
    """Rod-to-plate joint centres ``p_i`` in the plate frame [m], shape (6, 3)."""
    r = p.plate_joint_angles_array
    radii = p.plate_joint_radii_array
    return np.stack([radii * np.cos(r), radii * np.sin(r), np.zeros(6)], 1)


def arm_directions(p: PlatformParams) -> np.ndarray:
    """Horizontal unit direction ``u_i`` of each arm at ``q_i = 0``, shape (6, 3)."""
    rt = p.servo_mount_angles_array
    return MIRROR_SIGNS[:, None] * np.stack([-np.sin(rt), np.cos(rt), np.zeros(6)], 1)


def servo_axes(p: PlatformParams) -> np.ndarray:
    """Unit servo rotation axes ``u_i x z`` in the base frame, shape (6, 3)."""
    return np.cross(arm_directions(p), np.array([0.0, 0.0, 1.0]))


def arm_tips(p: PlatformParams, servo_angles: np.ndarray) -> np.ndarray:
    """Arm-tip joint centres ``m_i(q_i)`` in the base frame.

    Args:
        servo_angles: ``q`` [rad], shape (..., 6).

    Returns:
        Positions [m], shape (..., 6, 3).
    """
    q = np.asarray(servo_angles, float)[..., None]
    u = arm_directions(p)
    z = np.array([0.0, 0.0, 1.0])
    return base_points(p) + p.arm_lengths_array[:, None] * (np.cos(q) * u + np.sin(q) * z)


def plate_points_in_base(p: PlatformParams, poses: np.ndarray) -> np.ndarray:
    """Plate joint centres in the base frame for plate poses.

    Args:
        poses: ``[x, y, z, alpha, beta, gamma]``, shape (N, 6).

    Returns:
        Positions [m], shape (N, 6, 3).
    """
    rot_plate_in_base = rotation_matrix(poses[:, 3], poses[:, 4], poses[:, 5])
    p_joint_in_plate = plate_points(p)
    return np.einsum("nij,kj->nki", rot_plate_in_base, p_joint_in_plate) + poses[:, None, :3]


def home_pose(p: PlatformParams) -> np.ndarray:
    """The home pose: plate level and centred, arms horizontal (on average) [m, rad], (6,)."""
    return np.array([0.0, 0.0, float(np.mean(home_leg_heights(p))), 0.0, 0.0, 0.0])


def leg_vectors(p: PlatformParams, poses: np.ndarray) -> np.ndarray:
    """Virtual leg vectors ``l_i = p_i^b - b_i`` (eq. 33), shape (N, 6, 3) [m]."""
    return plate_points_in_base(p, poses) - base_points(p)


def geometry_summary(p: PlatformParams) -> dict:
    """The resolved geometry in SI units, as printed by ``stewart geometry --json``."""
    return {
        "name": p.name,
        "source": p.source,
        "base_points": base_points(p).tolist(),
        "plate_points": plate_points(p).tolist(),
        "servo_mount_angles": list(p.servo_mount_angles),
        "servo_position_angles": list(p.servo_position_angles),
        "plate_joint_angles": list(p.plate_joint_angles),
        "arm_directions": arm_directions(p).tolist(),
        "servo_axes": servo_axes(p).tolist(),
        "base_radius": p.base_radius,
        "plate_joint_radius": p.plate_joint_radius,
        "arm_length": p.arm_length,
        "rod_length": p.rod_length,
        "arm_lengths": p.arm_lengths_array.tolist(),
        "rod_lengths": p.rod_lengths_array.tolist(),
        "servo_zero_offsets": list(p.servo_zero_offsets),
        "base_tilt": list(p.base_tilt),
        "home_pose": home_pose(p).tolist(),
        "servo_angle_limits": [p.servo.angle_min, p.servo.angle_max],
        "servo_max_speed": p.servo.max_speed,
        "ball_radius": p.ball_radius,
        "ball_mass": p.ball_mass,
        "plate_surface_height": p.plate_surface_height,
        "plate_size": list(p.plate_size),
        "touch_film_half_size": list(p.touch_film_half_size),
        "servo_angle_convention": SERVO_ANGLE_CONVENTION,
        "units": "SI: metres, radians, kilograms, seconds",
    }
