"""What the IK validation found: the poses, each variant's errors, the reachable comparison.

:class:`PoseSet` holds one set of poses with Pinocchio's and every eq. 6 variant's servo
angles; :class:`VariantStats` how one variant compares over all sets;
:class:`ReachableComparison` the corrected eq. 6 where the platform can reach the pose;
:class:`IKValidationResult` all of it and its key figures (:meth:`IKValidationResult.summary`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stewart.angles import wrap_angle
from stewart.kinematics.analytic import Variant

#: What each variant of eq. 6 is, and what its error is.
DESCRIPTIONS = {
    Variant.CORRECTED: "eq. 6 with |l|^2 = l^T l and the odd/even branches swapped back: the "
                       "project's reference formula.",
    Variant.AS_PRINTED: "eq. 6 exactly as printed: ||l|| defined as l^T l (a squared length, "
                        "so |l|^4 enters c_i) and branch 6a for odd servos, 6b for even.",
    Variant.LENGTH_FIXED: "printed branches with |l|^2 fixed: isolates the branch error (each "
                          "servo gets the other intersection of its arm circle with the rod "
                          "sphere, the arm folded back).",
    Variant.BRANCH_FIXED: "branches fixed but ||l|| = l^T l kept: isolates the squared-length "
                          "error (dimensionally wrong c_i, |c/R| > 1 for most poses).",
}



@dataclass(frozen=True)
class PoseSet:
    """Poses and what Pinocchio and each eq. 6 variant say about them.

    Attributes:
        name: ``"box_grid"``, ``"box_random"`` or ``"wide_grid"``.
        poses: (N, 6) plate poses.
        pinocchio: (N, 6) servo angles from Pinocchio (NaN where the loops do not close).
        closed: (N,) the loops close (Pinocchio).
        within_servo_limits: (N,) closed and every servo within its limits.
        analytic: variant name -> (N, 6) servo angles (NaN where eq. 36 has no solution).
        grid_shape: (n_alpha, n_beta) for grids, else ``None``.
    """

    name: str
    poses: np.ndarray
    pinocchio: np.ndarray
    closed: np.ndarray
    within_servo_limits: np.ndarray
    analytic: dict[str, np.ndarray]
    grid_shape: tuple[int, int] | None = None

    def errors(self, variant: str) -> np.ndarray:
        """Per pose, the largest |analytic - Pinocchio| [rad] (NaN where either is missing)."""
        diff = np.abs(wrap_angle(self.analytic[variant] - self.pinocchio))
        with np.errstate(invalid="ignore"):
            out = np.max(diff, axis=1)
        out[np.any(np.isnan(diff), axis=1)] = np.nan
        return out


@dataclass(frozen=True)
class VariantStats:
    """How one variant of eq. 6 compares with Pinocchio over all pose sets.

    Attributes:
        variant: the variant's name.
        description: what the variant is and what its error is.
        max_error: largest servo-angle error where both give angles [rad] (NaN if none),
            including poses beyond the servo limits near the legs' singular boundary, where
            the angle is ill-conditioned (d q / d c ~ 1 / sqrt(1 - (c/R)^2)).
        median_error: median of the per-pose largest error [rad].
        max_error_box: the same, over the operating box only (grid and random) [rad].
        compared: poses where both gave angles.
        missing: poses where the loops close but the variant gives no angle.
        spurious: poses where the variant gives angles but the loops do not close.
        reachability_agrees: the variant's "has a solution" equals Pinocchio's "loops close"
            at every pose (eq. 6 knows no universal joint: where a rod would have to swing
            more than 90 degrees from its home direction, the loops cannot close but eq. 6
            still has a solution; such poses are far beyond the servo limits).
    """

    variant: str
    description: str
    max_error: float
    median_error: float
    max_error_box: float
    compared: int
    missing: int
    spurious: int
    reachability_agrees: bool


@dataclass(frozen=True)
class ReachableComparison:
    """The corrected eq. 6 against Pinocchio where the platform can reach the pose.

    Reachable means: the loops close and every servo is within its limits.

    Attributes:
        poses: reachable poses compared.
        max_error: largest servo-angle error over them [rad].
        reachability_agrees: eq. 6's ``found`` (every leg solvable, within servo limits)
            equals Pinocchio's reachability at every pose, reachable or not.
        disagreements: poses where they differ.
        closed_beyond_servo_limits: poses where the loops close only with a servo beyond
            its limits (near the legs' singular boundary; compared in ``VariantStats``).
    """

    poses: int
    max_error: float
    reachability_agrees: bool
    disagreements: int
    closed_beyond_servo_limits: int


@dataclass(frozen=True)
class IKValidationResult:
    """Everything the IK validation found.

    Attributes:
        params_name: the platform's name.
        pose_sets: the three :class:`PoseSet` objects.
        stats: one :class:`VariantStats` per variant.
        pinocchio_time_median: median Pinocchio IK solve time [s].
        analytic_time_per_pose: corrected eq. 6, vectorised, time per pose [s].
    """

    params_name: str
    pose_sets: list[PoseSet]
    stats: list[VariantStats]
    reachable: ReachableComparison
    pinocchio_time_median: float
    analytic_time_per_pose: float
    notes: list[str] = field(default_factory=list)

    def stat(self, variant: Variant | str) -> VariantStats:
        return next(s for s in self.stats if s.variant == Variant(variant).value)

    def summary(self) -> dict:
        """JSON-serialisable key figures."""

        def num(x: float) -> float | None:
            return None if not np.isfinite(x) else float(x)

        reach = self.reachable
        return {
            "corrected_on_reachable_poses": {
                "poses": reach.poses, "max_error_rad": num(reach.max_error),
                "reachability_agrees": reach.reachability_agrees,
                "disagreements": reach.disagreements,
                "agrees_to_1e-9": bool(reach.max_error <= 1e-9 and reach.reachability_agrees),
            },
            "poses_closing_beyond_servo_limits": reach.closed_beyond_servo_limits,
            "max_error_rad": {s.variant: num(s.max_error) for s in self.stats},
            "max_error_box_rad": {s.variant: num(s.max_error_box) for s in self.stats},
            "missing_angles": {s.variant: s.missing for s in self.stats},
            "spurious_angles": {s.variant: s.spurious for s in self.stats},
            "poses_compared": self.stat(Variant.CORRECTED).compared,
            "poses_total": int(sum(ps.poses.shape[0] for ps in self.pose_sets)),
            "pinocchio_ik_median_time_us": self.pinocchio_time_median * 1e6,
            "analytic_ik_time_per_pose_us": self.analytic_time_per_pose * 1e6,
        }
