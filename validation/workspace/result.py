"""What the workspace study found: grid maps, rays, the operating box, and their summary.

:class:`GridMap` classifies a 2-D grid of poses, :class:`RaySet` the boundaries along rays
from home, :class:`PoseSet` a list of poses (the operating box's corners and edges);
:class:`WorkspaceResult` holds them all and derives the key figures
(:meth:`WorkspaceResult.summary`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from stewart.kinematics.collision import ExcludedPair
from stewart.validation.workspace.reasons import CRITERIA, REASON_LABELS, Reason
from stewart.validation.workspace.settings import WorkspaceSettings


@dataclass(frozen=True)
class RaySet:
    """Boundaries along rays from a start pose.

    Attributes:
        directions: ray direction angles in their plane [rad], shape (K,); for tilt rays
            ``(alpha, beta) = r (cos t, sin t)``, for translation rays
            ``(x, y) = r (cos t, sin t)``, for the z rays ``t = 0`` up, ``t = pi`` down.
        first_failure: per ray and criterion (:data:`CRITERIA` order), the smallest
            distance [rad or m] at which that criterion fails, ``inf`` when it does not
            fail before the ray ends (loop closure failing or the maximum length),
            shape (K, 5).
        limit: per ray, the distance up to which every pose is reachable (the minimum of
            ``first_failure`` over the criteria, capped at the ray's maximum), (K,).
        binding: per ray, the :class:`Reason` code of the criterion that ends it, or 0
            when the ray ran to its maximum length, shape (K,).
        well_conditioned: per ray, the distance up to which every pose is reachable,
            the platform-Jacobian condition number stays at most the settings'
            ``condition_limit`` and no forward-kinematic (type II) singularity is
            crossed (the sign of the determinant of the FK Jacobian stays home's), (K,).
    """

    directions: np.ndarray
    first_failure: np.ndarray
    limit: np.ndarray
    binding: np.ndarray
    well_conditioned: np.ndarray

    def worst(self) -> tuple[float, int, float]:
        """``(smallest limit, its binding reason, its direction angle)``."""
        k = int(np.argmin(self.limit))
        return float(self.limit[k]), int(self.binding[k]), float(self.directions[k])

    def well_conditioned_worst(self) -> tuple[float, float]:
        """``(smallest well-conditioned distance, its direction angle)``."""
        k = int(np.argmin(self.well_conditioned))
        return float(self.well_conditioned[k]), float(self.directions[k])

    def criterion_minimum(self) -> dict[str, float | None]:
        """Per criterion, the smallest first-failure distance over the rays (None: never)."""
        mins = np.min(self.first_failure, axis=0)
        return {c: (float(v) if np.isfinite(v) else None) for c, v in zip(CRITERIA, mins,
                                                                          strict=True)}


@dataclass(frozen=True)
class PoseSet:
    """Classification of a list of poses (the operating box's corners and edges).

    Attributes:
        poses: plate poses, shape (N, 6).
        flags: :class:`Flag` masks, shape (N,).
        reason: :class:`Reason` codes, shape (N,).
        servo_max: largest |servo angle| [rad], NaN where the loops do not close, (N,).
        condition: condition number of the platform Jacobian (translations scaled by
            r_p), NaN where the loops do not close, shape (N,).
        fk_sign: sign of det(FK Jacobian), 0 where the loops do not close, (N,).
    """

    poses: np.ndarray
    flags: np.ndarray
    reason: np.ndarray
    servo_max: np.ndarray
    condition: np.ndarray
    fk_sign: np.ndarray


@dataclass(frozen=True)
class GridMap:
    """Classification of a 2-D grid of poses.

    Arrays are indexed ``[i, j]`` with ``i`` along :attr:`u` and ``j`` along :attr:`v`.

    Attributes:
        u, v: grid axes (alpha and beta [rad], or x and y [m]), shapes (n,) and (m,).
        flags: :class:`Flag` masks, shape (n, m).
        reason: :class:`Reason` codes, shape (n, m).
        servo_max: largest |servo angle| [rad], NaN where the loops do not close, (n, m).
        universal_max: largest universal-joint bend [rad], NaN likewise, (n, m).
        spherical_max: largest spherical-joint cone angle [rad], NaN likewise, (n, m).
        condition: platform-Jacobian condition number, NaN likewise, (n, m).
        loop_deficit: per pose the largest :func:`leg_reach` [m] (0 when every rod can
            geometrically close), shape (n, m).
        servo_angles: the Pinocchio IK's crank angles [rad], NaN likewise, (n, m, 6).
        fk_sign: sign of the determinant of the forward-kinematics Jacobian (the loop
            Jacobian's universal-joint and plate columns), 0 where the loops do not
            close, shape (n, m). A sign other than home's means a forward-kinematic
            (type II) singularity lies between the pose and home.
    """

    u: np.ndarray
    v: np.ndarray
    flags: np.ndarray
    reason: np.ndarray
    servo_max: np.ndarray
    universal_max: np.ndarray
    spherical_max: np.ndarray
    condition: np.ndarray
    loop_deficit: np.ndarray
    servo_angles: np.ndarray
    fk_sign: np.ndarray

    @property
    def reachable(self) -> np.ndarray:
        """Boolean mask of reachable poses, shape (n, m)."""
        return self.reason == Reason.REACHABLE

    def counts(self) -> dict[str, int]:
        """Number of grid points per reason label."""
        return {REASON_LABELS[r]: int(np.count_nonzero(self.reason == r)) for r in Reason}


@dataclass(frozen=True)
class WorkspaceResult:
    """Everything the workspace study found. See :func:`run_workspace_study`.

    Attributes:
        platform: name of the platform.
        settings: the settings used.
        home_pose: ``[0, 0, z_home, 0, 0, 0]`` [m, rad], shape (6,).
        servo_limits: ``(angle_min, angle_max)`` [rad].
        universal_limit, spherical_limit: passive joint limits [rad].
        tilt: the (alpha, beta) map at the home height.
        translation: the (x, y) map at zero tilt and the home height.
        tilt_rays: boundaries along tilt directions from the home pose.
        translation_rays: boundaries along (x, y) directions from the home pose.
        z_rays: boundaries straight up (index 0) and down (index 1) from the home pose.
        box: the operating box's exact corner and edge samples.
        home_condition: condition number at the home pose.
        home_fk_sign: sign of det(FK Jacobian) at home (see :attr:`GridMap.fk_sign`).
        home_colliding_pairs: checked pairs colliding at home (must be empty).
        checked_pairs: names of the collision pairs checked.
        excluded_pairs: pairs not checked and why.
        analytic_loop_disagreements: tilt- and translation-grid points where the closed
            form (corrected eq. 6) and the Pinocchio IK disagree about loop closure.
        analytic_max_servo_difference: largest |servo angle| difference between eq. 6
            and the Pinocchio IK over the closed grid points [rad].
        n_other_mode_solutions: IK solves that closed the loops in another assembly mode
            than home's (rejected; retried from home when they were warm starts).
        runtime: wall time of the study [s].
        n_evaluations: number of IK evaluations.
    """

    platform: str
    settings: WorkspaceSettings
    home_pose: np.ndarray
    servo_limits: tuple[float, float]
    universal_limit: float
    spherical_limit: float
    tilt: GridMap
    translation: GridMap
    tilt_rays: RaySet
    translation_rays: RaySet
    z_rays: RaySet
    box: PoseSet
    home_condition: float
    home_fk_sign: int
    home_colliding_pairs: tuple[tuple[str, str], ...]
    checked_pairs: tuple[tuple[str, str], ...]
    excluded_pairs: tuple[ExcludedPair, ...]
    analytic_loop_disagreements: int
    analytic_max_servo_difference: float
    n_other_mode_solutions: int
    runtime: float
    n_evaluations: int

    # ------------------------------------------------------------------ box figures
    def _box_mask(self) -> np.ndarray:
        b = self.settings.operating_box + 1e-12
        a, bb = np.meshgrid(self.tilt.u, self.tilt.v, indexing="ij")
        return (np.abs(a) <= b) & (np.abs(bb) <= b)

    @property
    def box_reachable(self) -> bool:
        """Every tilt-grid point inside the operating box and every exact box sample."""
        inside = self._box_mask()
        return bool(np.all(self.tilt.reachable[inside]) and np.all(self.box.reason == 0))

    def box_figures(self) -> dict[str, Any]:
        """Worst condition number, largest |servo| and failures in the operating box."""
        inside = self._box_mask()
        cond = np.concatenate([self.tilt.condition[inside], self.box.condition])
        servo = np.concatenate([self.tilt.servo_max[inside], self.box.servo_max])
        reasons = np.concatenate([self.tilt.reason[inside], self.box.reason])
        signs = np.concatenate([self.tilt.fk_sign[inside], self.box.fk_sign])
        beyond = int(np.count_nonzero((reasons == Reason.REACHABLE)
                                      & (signs != self.home_fk_sign)))
        with np.errstate(invalid="ignore"):
            worst_cond = float(np.nanmax(cond)) if np.any(np.isfinite(cond)) else None
            max_servo = float(np.nanmax(servo)) if np.any(np.isfinite(servo)) else None
        failures = {REASON_LABELS[r]: int(np.count_nonzero(reasons == r))
                    for r in Reason if r != Reason.REACHABLE and np.any(reasons == r)}
        return {"reachable": self.box_reachable, "n_points": int(reasons.size),
                "worst_condition_number": worst_cond, "max_abs_servo_angle": max_servo,
                "failures": failures, "beyond_singularity": beyond}

    # ------------------------------------------------------------------ summary
    def summary(self) -> dict[str, Any]:
        """Key figures as a JSON-serialisable dict (radians, metres; a few degrees too)."""
        box = self.box_figures()
        tilt_r, tilt_bind, tilt_dir = self.tilt_rays.worst()
        tr_r, tr_bind, tr_dir = self.translation_rays.worst()
        tilt_well, tilt_well_dir = self.tilt_rays.well_conditioned_worst()
        tr_well, tr_well_dir = self.translation_rays.well_conditioned_worst()

        def beyond(grid: GridMap) -> int:
            return int(np.count_nonzero(grid.reachable & (grid.fk_sign != self.home_fk_sign)))

        z_home = float(self.home_pose[2])
        up, down = self.z_rays.limit
        tr_reach = self.translation.reachable
        xs, ys = np.meshgrid(self.translation.u, self.translation.v, indexing="ij")

        def extent(values: np.ndarray) -> list[float] | None:
            return [float(values.min()), float(values.max())] if values.size else None

        def deg(x: float | None) -> float | None:
            return None if x is None else math.degrees(x)

        excluded_specific = [
            {"pair": [e.first, e.second], "reason": e.reason} for e in self.excluded_pairs
            if e.reason.startswith(("same-leg", "touches"))]
        groups: dict[str, int] = {}
        for e in self.excluded_pairs:
            if not e.reason.startswith(("same-leg", "touches")):
                groups[e.reason] = groups.get(e.reason, 0) + 1
        return {
            "platform": self.platform,
            "home_pose": [float(v) for v in self.home_pose],
            "home_condition_number": self.home_condition,
            "home_collision_free": not self.home_colliding_pairs,
            "operating_box_rad": self.settings.operating_box,
            "operating_box_reachable": box["reachable"],
            "operating_box_points": box["n_points"],
            "operating_box_failures": box["failures"],
            "operating_box_worst_condition_number": box["worst_condition_number"],
            "operating_box_max_abs_servo_angle_rad": box["max_abs_servo_angle"],
            "operating_box_max_abs_servo_angle_deg": deg(box["max_abs_servo_angle"]),
            "servo_limits_rad": list(self.servo_limits),
            "universal_joint_limit_rad": self.universal_limit,
            "spherical_joint_limit_rad": self.spherical_limit,
            "max_full_circle_tilt_rad": tilt_r,
            "max_full_circle_tilt_deg": math.degrees(tilt_r),
            "max_full_circle_tilt_binding": REASON_LABELS[tilt_bind],
            "max_full_circle_tilt_direction_rad": tilt_dir,
            "full_circle_tilt_by_criterion_rad": self.tilt_rays.criterion_minimum(),
            "condition_limit": self.settings.condition_limit,
            "max_full_circle_tilt_well_conditioned_rad": tilt_well,
            "max_full_circle_tilt_well_conditioned_deg": math.degrees(tilt_well),
            "max_full_circle_tilt_well_conditioned_direction_rad": tilt_well_dir,
            "operating_box_beyond_singularity": box["beyond_singularity"],
            "tilt_grid_reachable_beyond_singularity": beyond(self.tilt),
            "z_range_m": [z_home - float(down), z_home + float(up)],
            "z_range_binding": [REASON_LABELS[int(self.z_rays.binding[1])],
                                REASON_LABELS[int(self.z_rays.binding[0])]],
            "max_full_circle_translation_m": tr_r,
            "max_full_circle_translation_binding": REASON_LABELS[tr_bind],
            "max_full_circle_translation_direction_rad": tr_dir,
            "full_circle_translation_by_criterion_m":
                self.translation_rays.criterion_minimum(),
            "max_full_circle_translation_well_conditioned_m": tr_well,
            "max_full_circle_translation_well_conditioned_direction_rad": tr_well_dir,
            "xy_grid_reachable_beyond_singularity": beyond(self.translation),
            "xy_grid_reachable_x_extent_m": extent(xs[tr_reach]),
            "xy_grid_reachable_y_extent_m": extent(ys[tr_reach]),
            "tilt_grid_counts": self.tilt.counts(),
            "xy_grid_counts": self.translation.counts(),
            "tilt_grid_max_condition_number_reachable": _nanmax(
                self.tilt.condition[self.tilt.reachable]),
            "collision_pairs_checked": len(self.checked_pairs),
            "excluded_collision_pairs": excluded_specific,
            "excluded_collision_groups": groups,
            "analytic_loop_disagreements": self.analytic_loop_disagreements,
            "analytic_max_servo_difference_rad": self.analytic_max_servo_difference,
            "n_other_assembly_mode_solutions": self.n_other_mode_solutions,
            "n_ik_evaluations": self.n_evaluations,
            "runtime_s": self.runtime,
            "settings": {k: getattr(self.settings, k)
                         for k in self.settings.__dataclass_fields__},
        }


def _nanmax(values: np.ndarray) -> float | None:
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else None
