"""The thesis's analytic servo IK (eq. 6, Appendix C eqs. 32-37), vectorised over poses.

For each leg, eqs. 35-36 reduce the loop closure to ``c_i = a_i sin q_i + b_i cos q_i`` with

    a_i = -l_z,   b_i = l_x sin r_ti - l_y cos r_ti,   c_i = (d^2 - |l|^2 - r_m^2) / (2 r_m),

``l = p_i^b - b_i^b`` the virtual leg (eq. 33), and the angle measured as in eq. 34, i.e.
from the arm direction ``u~_i = [-sin r_ti, cos r_ti, 0]`` for every servo. Since
``a sin q + b cos q = R sin(q + phi)`` with ``R = sqrt(a^2 + b^2)``, ``phi = atan2(b, a)``,
the two solutions are ``q = asin(c/R) - phi`` (eq. 6a) and ``q = pi - asin(c/R) - phi``
(eq. 6b). The formula is exact geometry: it holds for any pose (translations and yaw
included), not only under the small-angle assumptions the thesis attributes to it.

What the printed version gets wrong (shown side by side by ``stewart.validation.ik_validation``):

1. **A squared length written as a length.** The thesis defines the virtual length as
   ``||l|| = (p^b - b^b)^T (p^b - b^b)``, which is ``|l|^2``; with it, ``c_i`` contains
   ``|l|^4`` (m^4 in a formula of m^2). The corrected ``c_i`` uses ``|l|^2 = l^T l``.
2. **The odd and even branches are swapped.** With the plate above the servos
   (``l_z > 0``, so ``a_i < 0``), ``phi`` lies in the second or third quadrant and eq. 6a
   returns the solution with the arm folded back through the base (``q ~ pi`` in eq. 34's
   measure, the arm pointing along ``-u~``); the arm of an odd servo points along ``+u~``
   (eq. 34), near ``q = 0``, which is eq. 6b. So odd servos need eq. 6b and even servos,
   whose arms are mirrored, eq. 6a. (Equivalently: eq. 34's arm direction has the wrong
   sign for the printed assignment; either way eq. 6 and eq. 34 disagree as printed.)
3. **Two angle conventions.** The thesis's even-servo angles are measured from ``+u~``
   while the arm points along ``-u~``: the physical angle (project convention, see
   :mod:`stewart.geometry`) is ``q = pi - q_thesis`` for even servos, ``q_thesis``
   for odd ones. This is a convention, not an error; both variants below convert.
The lengths are per leg (``arm_lengths_array``, ``rod_lengths_array``), so a calibrated
parameter file is used exactly. The angles returned are physical crank angles; a calibrated
platform's servo zero offsets are removed at the hardware edge
(:func:`stewart.geometry.commanded_servo_angles`: command = physical - offset).

4. (Cosmetic) ``||d||^2`` for the scalar rod length ``d``, and the text's
   ``m_i = b_i + Rz(r_t) Ry(-q) [r_m, 0, 0]^T`` is 90 degrees from eq. 34 (noted in
   :mod:`stewart.geometry`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import StrEnum

import numpy as np

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.fastpath import FAST
from stewart.params import PlatformParams


class Variant(StrEnum):
    """Which version of eq. 6 to evaluate."""

    CORRECTED = "corrected"          #: both fixes: |l|^2 and the swapped branches
    AS_PRINTED = "as_printed"        #: eq. 6 exactly as printed
    LENGTH_FIXED = "length_fixed"    #: printed branches, |l|^2 fixed
    BRANCH_FIXED = "branch_fixed"    #: printed |l| (squared), branches fixed


@dataclass(frozen=True)
class AnalyticIKResult:
    """Eq. 6 over N poses.

    Attributes:
        servo_angles: crank angles in the project convention [rad], shape (N, 6); entries
            of legs that cannot close (``|c/R| > 1``) are NaN, and only those.
        leg_found: per pose and leg, whether eq. 36 has a solution (``|c/R| <= 1``), (N, 6).
        found: per pose, every leg has a solution and every angle is within the servo
            limits, shape (N,).
        ratio: ``c/R`` per pose and leg, shape (N, 6): beyond +-1 the leg cannot close.
    """

    servo_angles: np.ndarray
    leg_found: np.ndarray
    found: np.ndarray
    ratio: np.ndarray

    def reasons(self, params: PlatformParams) -> list[str]:
        """One sentence per pose: "" when found, otherwise which leg fails and why."""
        out = []
        low, high = params.servo.angle_min, params.servo.angle_max
        for row in range(self.found.size):
            if self.found[row]:
                out.append("")
                continue
            bad = np.flatnonzero(~self.leg_found[row])
            if bad.size:
                leg = int(bad[0])
                out.append(f"leg {leg + 1} cannot close: |c/R| = {abs(self.ratio[row, leg]):.6g}"
                           " > 1 in eq. 36")
                continue
            q = self.servo_angles[row]
            leg = int(np.flatnonzero((q < low) | (q > high))[0])
            out.append(f"servo {leg + 1} would need {q[leg]:.4f} rad, outside its limits "
                       f"[{low:.4f}, {high:.4f}] rad")
        return out


def analytic_ik(params: PlatformParams, poses: np.ndarray | list,
                variant: Variant | str = Variant.CORRECTED) -> AnalyticIKResult:
    """Evaluate eq. 6 for many plate poses at once.

    Args:
        params: the platform.
        poses: ``[x, y, z, alpha, beta, gamma]`` per row, shape (N, 6) or (6,); metres and
            radians, rotation ``Rz(gamma) Ry(beta) Rx(alpha)`` (eq. 3).
        variant: see :class:`Variant`.

    Returns:
        An :class:`AnalyticIKResult` with N rows.
    """
    variant = Variant(variant)
    poses_arr = geo.check_poses(poses)
    legs = geo.leg_vectors(params, poses_arr)                       # (N, 6, 3)
    rt = params.servo_mount_angles_array
    a = -legs[..., 2]
    b = legs[..., 0] * np.sin(rt) - legs[..., 1] * np.cos(rt)
    length_sq = np.sum(legs * legs, axis=-1)                        # |l|^2
    if variant in (Variant.AS_PRINTED, Variant.BRANCH_FIXED):
        # Printed: ||l|| := l^T l, then squared again in c_i.
        length_term = length_sq**2
    else:
        length_term = length_sq
    arm, rod = params.arm_lengths_array, params.rod_lengths_array   # per leg, (6,)
    c = (rod**2 - length_term - arm**2) / (2 * arm)
    ratio = c / np.hypot(a, b)
    leg_found = np.abs(ratio) <= 1.0
    with np.errstate(invalid="ignore"):
        asin = np.arcsin(np.where(leg_found, ratio, np.nan))
    phi = np.arctan2(b, a)
    eq6a = asin - phi
    eq6b = np.pi - asin - phi
    odd = geo.MIRROR_SIGNS > 0                                      # servos 1, 3, 5
    if variant in (Variant.AS_PRINTED, Variant.LENGTH_FIXED):
        q_thesis = np.where(odd, eq6a, eq6b)                        # as printed
    else:
        q_thesis = np.where(odd, eq6b, eq6a)                        # corrected branches
    # Thesis angle (measured from +u~ for every servo) -> physical crank angle.
    servo = wrap_angle(np.where(odd, q_thesis, np.pi - q_thesis))
    low, high = params.servo.angle_min, params.servo.angle_max
    with np.errstate(invalid="ignore"):
        in_limits = (servo >= low) & (servo <= high)
    found = np.all(leg_found & in_limits, axis=1)
    return AnalyticIKResult(servo_angles=servo, leg_found=leg_found, found=found, ratio=ratio)


class CorrectedIK:
    """The corrected eq. 6 for one pose at a time, constants precomputed (the 200 Hz loop).

    Same result as ``analytic_ik(params, pose, Variant.CORRECTED)`` (a test checks it to
    1e-12 rad), without the batch machinery: about a third of its time per pose.

    Args:
        params: the platform.
    """

    def __init__(self, params: PlatformParams) -> None:
        self.params = params
        self._base = geo.base_points(params)                       # (6, 3)
        self._plate = geo.plate_points(params)                     # (6, 3)
        rt = params.servo_mount_angles_array
        self._sin_rt, self._cos_rt = np.sin(rt), np.cos(rt)
        arm, rod = params.arm_lengths_array, params.rod_lengths_array
        self._c0 = (rod**2 - arm**2) / (2 * arm)
        self._inv_2arm = 1.0 / (2 * arm)
        self._odd = geo.MIRROR_SIGNS > 0
        self._phi_sign = np.where(self._odd, 1.0, -1.0)   # odd: pi - asin - phi, even: + phi
        self._low, self._high = params.servo.angle_min, params.servo.angle_max

    def servo_angles(self, pose: np.ndarray) -> np.ndarray | None:
        """Physical crank angles (6,) [rad] for a pose (6,), or None if unreachable.

        Unreachable: a leg without a solution (``|c/R| > 1``) or an angle beyond the servo
        limits. (:func:`analytic_ik` gives the reason.) ``pose`` must be finite.
        """
        if FAST is not None:              # the same arithmetic in C (fastpath.py)
            out = np.empty(6)
            try:
                ok = FAST.servo_ik(pose, self._plate, self._base, self._sin_rt,
                                   self._cos_rt, self._c0, self._inv_2arm, self._phi_sign,
                                   self._low, self._high, out)
            except (TypeError, ValueError):    # (a list or a non-contiguous pose: numpy)
                pass
            else:
                return out if ok else None
        x, y, z, alpha, beta, gamma = np.asarray(pose, dtype=float).tolist()
        ca, sa = math.cos(alpha), math.sin(alpha)
        cb, sb = math.cos(beta), math.sin(beta)
        cg, sg = math.cos(gamma), math.sin(gamma)
        rot = np.array([[cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa],
                        [sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa],
                        [-sb, cb * sa, cb * ca]])
        legs = self._plate @ rot.T + (x, y, z) - self._base          # (6, 3)
        a = -legs[:, 2]
        b = legs[:, 0] * self._sin_rt - legs[:, 1] * self._cos_rt
        c = self._c0 - (legs * legs).sum(axis=1) * self._inv_2arm
        ratio = c / np.hypot(a, b)
        if (np.abs(ratio) > 1.0).any():          # (array methods: a tick's few us count)
            return None
        asin = np.arcsin(ratio)
        phi = np.arctan2(b, a)
        # corrected branches: odd servos eq. 6b, even 6a, then the even angle is pi - q
        q = np.pi - asin - self._phi_sign * phi
        q = wrap_angle(q)
        if (q < self._low).any() or (q > self._high).any():
            return None
        return q
