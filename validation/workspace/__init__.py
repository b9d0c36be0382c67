"""Workspace study: which plate poses the full Pinocchio model reaches, and why not.

For a platform the study classifies plate poses with the closed-loop Pinocchio model
(:class:`stewart.kinematics.closed_loop.Kinematics`, limits checked here, not by the solver):

* a tilt map: poses ``[0, 0, z_home, alpha, beta, 0]`` on an (alpha, beta) grid;
* a translation map: poses ``[x, y, z_home, 0, 0, 0]`` on an (x, y) grid;
* rays from the home pose (tilt directions, translation directions, and up/down in z),
  scanned outward and bisected, which give the largest full-circle tilt and translation
  and the z range, and, per limit, where that limit alone would end the ray;
* the thesis's operating box ``|alpha|, |beta| <= 0.2 rad`` (corners and edges sampled
  exactly, in addition to the grid points inside it).

Each pose gets one reason code (:class:`Reason`): reachable, or the first failure in the
order loop closure, servo limit, universal-joint limit, spherical-joint limit, collision.
All failures of a closed pose are kept as a bit mask (:class:`Flag`), so that a plot can
show what would be reachable without one of the limits. "Loop closure" means: the loops
do not close in the home assembly mode (checked per leg, see :class:`_Classifier`); the
closed form (:func:`~stewart.kinematics.analytic.analytic_ik`) is used only as a cross-check
and as a last-resort starting guess, never for the verdict.

Separately from the classification, the study marks reachable poses that lie beyond a
forward-kinematic (type II) singularity seen from home (the determinant of the FK
Jacobian changed sign) and gives "well-conditioned" full-circle figures (condition number
at most ``condition_limit`` and no such singularity crossed).

Collisions are checked with coal through Pinocchio (:class:`CollisionChecker`) between the
bodies that must not touch; the pairs that are not checked are listed, with the reason,
in :attr:`WorkspaceResult.excluded_pairs`.

Tilt magnitudes are ``sqrt(alpha^2 + beta^2)`` in the (alpha, beta) plane of eq. 3's
angles (``R = Rz(0) Ry(beta) Rx(alpha)``); internally everything is radians and metres,
plots are labelled in degrees and millimetres.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.collision import (
    BASE_PAIR_CATEGORIES,
    DEFAULT_PAIR_CATEGORIES,
    CollisionChecker,
    ExcludedPair,
)
from stewart.kinematics.inverse import leg_reach
from stewart.kinematics.loops import condition_number
from stewart.kinematics.results import (
    CLOSURE_TOLERANCE,  # noqa: F401 (re-exported: the study's closure threshold)
    Rule,
    RuleFlag,
    SolverSettings,
)
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams

# ----------------------------------------------------------------------------------------
# Reason codes


#: Reason codes of a pose: reachable, or the first limit it violates (the kinematics'
#: :class:`~stewart.kinematics.results.Rule`: the study classifies with the same function,
#: :meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration`, as IK and FK).
Reason = Rule
#: Bit mask of every failure of one pose (``LOOP`` alone when the loops do not close).
Flag = RuleFlag


#: Human-readable label of each reason, indexed by :class:`Reason`.
REASON_LABELS = ("reachable", "rod cannot close (loop)", "servo limit",
                 "universal-joint limit", "spherical-joint limit", "collision")
#: Short names of the failure criteria, in the order of :class:`Reason` 1..5.
CRITERIA = ("loop", "servo", "universal", "spherical", "collision")
_FLAG_OF_CRITERION = {"loop": Flag.LOOP, "servo": Flag.SERVO, "universal": Flag.UNIVERSAL,
                      "spherical": Flag.SPHERICAL, "collision": Flag.COLLISION}
_REASON_ORDER = ((Flag.LOOP, Reason.LOOP), (Flag.SERVO, Reason.SERVO),
                 (Flag.UNIVERSAL, Reason.UNIVERSAL), (Flag.SPHERICAL, Reason.SPHERICAL),
                 (Flag.COLLISION, Reason.COLLISION))


def reason_from_flags(flags: int | np.ndarray) -> int | np.ndarray:
    """The :class:`Reason` code of a flag mask (scalar or integer array of any shape)."""
    arr = np.asarray(flags, dtype=np.int64)
    out = np.zeros(arr.shape, dtype=np.int8)
    for flag, reason in reversed(_REASON_ORDER):
        out = np.where(arr & int(flag), np.int8(reason), out)
    return int(out) if out.ndim == 0 else out


# ----------------------------------------------------------------------------------------
# Settings and result


@dataclass(frozen=True)
class WorkspaceSettings:
    """What the workspace study computes and how finely.

    Attributes:
        tilt_extent: the (alpha, beta) grid spans ``[-tilt_extent, tilt_extent]`` [rad].
        tilt_points: grid points per tilt axis (odd keeps the home pose on the grid).
        translation_extent: the (x, y) grid spans ``[-e, e]`` about the centre [m].
        translation_points: grid points per translation axis.
        operating_box: half-width of the operating box ``|alpha|, |beta| <= b`` [rad].
        box_edge_points: exact samples per edge of the operating box, corners included.
        ray_directions: directions of the tilt and translation rays (full circle).
        tilt_ray_step: scan step along a tilt ray before bisection [rad].
        translation_ray_step: scan step along translation rays and the z rays [m].
        ray_tolerance_tilt: bisection tolerance on tilt rays [rad].
        ray_tolerance_translation: bisection tolerance on translation and z rays [m].
        max_tilt: tilt rays stop here if nothing fails before [rad].
        max_translation: translation and z rays stop here [m].
        check_base_contacts: also check cranks and rods against the base plate (on by
            default: the base plate sits ``base.axis_height`` below the servo axes).
        condition_limit: condition number above which a pose counts as ill-conditioned
            for the "well-conditioned" figures (classification ignores it).
    """

    tilt_extent: float = 0.6
    tilt_points: int = 41
    translation_extent: float = 0.06
    translation_points: int = 41
    operating_box: float = 0.2
    box_edge_points: int = 21
    ray_directions: int = 90
    tilt_ray_step: float = 0.02
    translation_ray_step: float = 0.002
    ray_tolerance_tilt: float = 1e-4
    ray_tolerance_translation: float = 1e-5
    max_tilt: float = 1.2
    max_translation: float = 0.15
    check_base_contacts: bool = True
    condition_limit: float = 100.0

    def __post_init__(self) -> None:
        def check(name: str, ok: bool, allowed: str) -> None:
            if not ok:
                raise InputError(f"WorkspaceSettings.{name} = {plain(getattr(self, name))}: "
                                 f"allowed {allowed}")

        def number(name: str, low: float, high: float) -> None:
            v = getattr(self, name)
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and \
                math.isfinite(v) and low < v <= high
            check(name, ok, f"a number in ({low:g}, {high:g}]")

        def count(name: str, low: int, high: int) -> None:
            v = getattr(self, name)
            check(name, isinstance(v, int) and not isinstance(v, bool) and low <= v <= high,
                  f"an integer in [{low}, {high}]")

        number("tilt_extent", 0.0, 1.5)
        count("tilt_points", 3, 401)
        number("translation_extent", 0.0, 0.5)
        count("translation_points", 3, 401)
        number("operating_box", 0.0, 1.0)
        count("box_edge_points", 2, 1001)
        count("ray_directions", 4, 3600)
        number("tilt_ray_step", 0.0, 0.5)
        number("translation_ray_step", 0.0, 0.1)
        number("ray_tolerance_tilt", 0.0, 0.1)
        number("ray_tolerance_translation", 0.0, 0.01)
        number("max_tilt", 0.0, 1.5)
        number("max_translation", 0.0, 1.0)
        number("condition_limit", 1.0, 1e12)
        check("check_base_contacts", isinstance(self.check_base_contacts, bool), "a bool")
        check("operating_box", self.operating_box * math.sqrt(2) < 1.5,
              "a box whose corners keep |tilt| < 1.5 rad")
        check("ray_tolerance_tilt", self.ray_tolerance_tilt < self.tilt_ray_step,
              "a tolerance smaller than tilt_ray_step")
        check("ray_tolerance_translation",
              self.ray_tolerance_translation < self.translation_ray_step,
              "a tolerance smaller than translation_ray_step")

    @classmethod
    def quick(cls, **changes: Any) -> WorkspaceSettings:
        """A coarse preset for tests (a few seconds)."""
        base = dict(tilt_points=15, translation_points=11, box_edge_points=5,
                    ray_directions=16, tilt_ray_step=0.05, translation_ray_step=0.005,
                    ray_tolerance_tilt=1e-3, ray_tolerance_translation=1e-4)
        base.update(changes)
        return cls(**base)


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


# ----------------------------------------------------------------------------------------
# The classifier



@dataclass
class _Point:
    closed: bool
    flags: int
    q: np.ndarray | None
    servo_max: float = math.nan
    universal_max: float = math.nan
    spherical_max: float = math.nan
    deficit: float = 0.0
    condition: float = math.nan
    fk_sign: int = 0


class _Classifier:
    """Classifies poses with the Pinocchio model; counts its IK evaluations.

    The verdict on the configuration the solver returns is the kinematics' own,
    :meth:`~stewart.kinematics.closed_loop.Kinematics.check_configuration` (the rule IK, FK and
    the hardware's command guard apply): its loops count as closed only when (1) every
    loop residual is below :data:`CLOSURE_TOLERANCE` and (2) every leg is in its home
    assembly mode (the sign of the determinant of each leg's 3x3 block of the IK
    constraint Jacobian, servo and two universal-joint columns, equals its sign at home);
    this class adds (3) that the plate sits at the requested pose. The solver's own mode
    check compares with its start, so a chain of warm starts that slipped past a leg
    singularity would otherwise carry the other mode along.
    """

    def __init__(self, sm: StewartModel, checker: CollisionChecker,
                 condition_limit: float = math.inf) -> None:
        self.sm = sm
        self.condition_limit = condition_limit
        self.params = sm.params
        # The solver's own verdict is not used (check_limits off): evaluate() judges every
        # solution with check_configuration, with this study's collision checker.
        self.kin = Kinematics(sm, SolverSettings(check_limits=False), collision_checker=checker)
        self.checker = checker
        self.n_evaluations = 0
        self.n_other_mode = 0
        self._analytic_start = np.zeros(0)  # marker of the eq. 6 start in evaluate()
        self._data = sm.model.createData()
        self._ujoint_a_ids = [sm.model.getJointId(f"ujoint_{k + 1}_a") for k in range(6)]
        self.home_fk_sign = self.conditioning(sm.q_home)[1]

    def _closed_form_start(self, pose: np.ndarray) -> np.ndarray | None:
        """A configuration (nq,) at ``pose`` from eq. 6, or None where eq. 6 has none.

        The crank angles are eq. 6's home branch; each universal joint's two angles
        point its rod at the plate joint: with the joint frame ``R0`` (first axis x,
        second y, rod along z at zero angles) and the rod direction ``d`` in that frame,
        ``Rx(a) Ry(b) z = d`` gives ``b = asin(d_x)``, ``a = atan2(-d_y, d_z)``.
        """
        servo = analytic_ik(self.params, pose).servo_angles[0]
        if not np.all(np.isfinite(servo)):
            return None
        sm, data = self.sm, self._data
        q = sm.q_home.copy()
        sm.set_plate_pose(q, pose)
        q[sm.index.servo_q] = servo
        pin.forwardKinematics(sm.model, data, q)
        joints = geo.plate_points_in_base(self.params, pose[None])[0]
        for k in range(6):
            placement = data.oMi[self._ujoint_a_ids[k]]
            d = placement.rotation.T @ (joints[k] - placement.translation)
            d /= np.linalg.norm(d)
            i_a, i_b = sm.index.ujoint_q[2 * k], sm.index.ujoint_q[2 * k + 1]
            q[i_b] = math.asin(max(-1.0, min(1.0, d[0])))
            q[i_a] = math.atan2(-d[1], d[2])
        return q

    def evaluate(self, pose: np.ndarray, q_init: np.ndarray | None,
                 with_condition: bool = False) -> _Point:
        """Close the loops at ``pose`` (6,) from ``q_init`` and check every limit.

        With ``with_condition`` the condition number and the FK-Jacobian sign are added.
        """
        deficit = float(np.max(leg_reach(self.params, pose)))
        starts: list[np.ndarray | None] = [None] if q_init is None else [q_init, None]
        starts.append(self._analytic_start)
        q = None
        for k, start in enumerate(starts):
            if k and deficit > 0.0:
                break  # a rod cannot reach: no retry
            if start is self._analytic_start:
                # Last resort: eq. 6's crank angles of the home branch with the matching
                # universal-joint angles (only a starting guess; the Pinocchio solve and
                # the checks below decide).
                start = self._closed_form_start(pose)
                if start is None:
                    break
            self.n_evaluations += 1
            res = self.kin.inverse(pose, start)
            # The solver's verdict is not used: a solve that it rejects because a
            # universal joint bent past 90 degrees still closed the loops (the pose is
            # then beyond the universal-joint limit), and its mode check is relative.
            if not np.allclose(self.sm.plate_pose(res.q), pose, rtol=0.0, atol=1e-9):
                continue
            verdict = self.kin.check_configuration(res.q, collisions=True)
            if verdict.home_mode:
                q = res.q
                break
            if verdict.closed:
                self.n_other_mode += 1
        if q is None:
            return _Point(closed=False, flags=int(Flag.LOOP), q=None, deficit=deficit)
        usage = verdict.usage
        servo, uni, sph = usage["servo"], np.abs(usage["universal"]), usage["spherical"]
        pt = _Point(closed=True, flags=verdict.flags, q=q,
                    servo_max=float(np.max(np.abs(servo))), universal_max=float(uni.max()),
                    spherical_max=float(sph.max()), deficit=deficit)
        if with_condition:
            pt.condition, pt.fk_sign = self.conditioning(q)
        return pt

    def conditioning(self, q: np.ndarray) -> tuple[float, int]:
        """Condition number of the platform Jacobian and the sign of det(FK Jacobian)."""
        cond = condition_number(self.kin.platform_jacobian(q), self.params.plate_joint_radius)
        jac = self.kin.constraint_jacobian(q)[:, self.sm.index.fk_unknowns_v]
        return cond, int(np.sign(np.linalg.det(jac)))

    def ill_conditioned(self, pt: _Point) -> bool:
        """Closed but beyond the condition limit or across a type II singularity."""
        return pt.closed and (pt.condition > self.condition_limit
                              or pt.fk_sign != self.home_fk_sign)


class _Progress:
    """Adapter for a ``callable(n_done, n_total)``, a tqdm instance, or nothing."""

    def __init__(self, progress: Any, total: int) -> None:
        self.progress = progress
        self.total = total
        self.done = 0
        if progress is not None and not callable(progress) and hasattr(progress, "update"):
            if getattr(progress, "total", None) in (None, 0):
                progress.total = total
                if hasattr(progress, "refresh"):
                    progress.refresh()

    def step(self, n: int = 1) -> None:
        self.done += n
        p = self.progress
        if p is None:
            return
        if callable(p):
            p(self.done, self.total)
        else:
            p.update(n)


def _scan_grid(clf: _Classifier, poses: np.ndarray, with_condition: bool,
               progress: _Progress) -> dict[str, np.ndarray]:
    """Classify a grid of poses (n, m, 6) row by row in serpentine order.

    Each IK starts from the nearest already-solved neighbour whose loops closed (same row
    first, then the previous row), else from home.
    """
    n, m = poses.shape[:2]
    flags = np.zeros((n, m), dtype=np.int64)
    out = {k: np.full((n, m), np.nan) for k in ("servo_max", "universal_max",
                                                 "spherical_max", "condition")}
    fk_sign = np.zeros((n, m), dtype=np.int8)
    deficit = np.zeros((n, m))
    servo = np.full((n, m, 6), np.nan)
    qs: dict[tuple[int, int], np.ndarray] = {}
    for i in range(n):
        cols = range(m) if i % 2 == 0 else range(m - 1, -1, -1)
        step = 1 if i % 2 == 0 else -1
        for j in cols:
            q_init = None
            for key in ((i, j - step), (i - 1, j), (i - 1, j - step), (i - 1, j + step)):
                if key in qs:
                    q_init = qs[key]
                    break
            pt = clf.evaluate(poses[i, j], q_init, with_condition)
            flags[i, j] = pt.flags
            deficit[i, j] = pt.deficit
            if pt.closed:
                qs[(i, j)] = pt.q
                servo[i, j] = clf.sm.servo_angles(pt.q)
                out["servo_max"][i, j] = pt.servo_max
                out["universal_max"][i, j] = pt.universal_max
                out["spherical_max"][i, j] = pt.spherical_max
                out["condition"][i, j] = pt.condition
                fk_sign[i, j] = pt.fk_sign
            progress.step()
    out["flags"] = flags
    out["loop_deficit"] = deficit
    out["servo_angles"] = servo
    out["fk_sign"] = fk_sign
    return out


def _ray(clf: _Classifier, start: np.ndarray, direction: np.ndarray, step: float,
         max_length: float, tolerance: float, q_start: np.ndarray) -> np.ndarray:
    """First failure distance along ``start + s * direction`` per test, shape (6,).

    Tests: the five :data:`CRITERIA`, then ill-conditioning (:meth:`_Classifier.
    ill_conditioned`). Scans outward in steps until the loops stop closing (or
    ``max_length``), then bisects each test's first failure between its last passing and
    its first failing sample (a pose whose loops do not close fails every test).
    """
    tests: list[Callable[[_Point], bool]] = [
        (lambda pt, f=_FLAG_OF_CRITERION[name]: bool(pt.flags & f)) for name in CRITERIA]
    tests.append(lambda pt: not pt.closed or clf.ill_conditioned(pt))
    first = np.full(len(tests), np.inf)
    s_prev, q_prev = 0.0, q_start
    brackets: dict[int, tuple[float, float, np.ndarray]] = {}
    s = 0.0
    while s < max_length - 1e-12:
        s = min(s + step, max_length)
        pt = clf.evaluate(start + s * direction, q_prev, with_condition=True)
        for c, test in enumerate(tests):
            if c not in brackets and test(pt):
                brackets[c] = (s_prev, s, q_prev)
        if not pt.closed:
            break
        s_prev, q_prev = s, pt.q
    for c, (lo, hi, q_lo) in brackets.items():
        while hi - lo > tolerance:
            mid = 0.5 * (lo + hi)
            pt = clf.evaluate(start + mid * direction, q_lo, with_condition=c == len(CRITERIA))
            if not pt.closed or tests[c](pt):
                hi = mid
            else:
                lo, q_lo = mid, pt.q
        first[c] = 0.5 * (lo + hi)
    return first


def _ray_set(clf: _Classifier, start: np.ndarray, q_start: np.ndarray, angles: np.ndarray,
             directions: np.ndarray, step: float, max_length: float, tolerance: float,
             progress: _Progress) -> RaySet:
    first = np.empty((len(angles), len(CRITERIA) + 1))
    for k, d in enumerate(directions):
        first[k] = _ray(clf, start, d, step, max_length, tolerance, q_start)
        progress.step()
    crit = first[:, :len(CRITERIA)]
    limit = np.minimum(np.min(crit, axis=1), max_length)
    binding = np.where(np.isfinite(np.min(crit, axis=1)), np.argmin(crit, axis=1) + 1, 0)
    well = np.minimum(np.min(first, axis=1), max_length)
    return RaySet(directions=np.asarray(angles, float), first_failure=crit, limit=limit,
                  binding=binding.astype(np.int8), well_conditioned=well)


def _box_samples(b: float, n: int) -> np.ndarray:
    """(alpha, beta) samples on the box boundary, corners first, shape (K, 2)."""
    corners = np.array([[b, b], [-b, b], [-b, -b], [b, -b]])
    t = np.linspace(-b, b, n)[1:-1]
    edges = [np.stack([t, np.full_like(t, s)], 1) for s in (b, -b)]
    edges += [np.stack([np.full_like(t, s), t], 1) for s in (b, -b)]
    return np.concatenate([corners, *edges])


def _grid_map(u: np.ndarray, v: np.ndarray, scan: dict[str, np.ndarray]) -> GridMap:
    return GridMap(u=u, v=v, flags=scan["flags"], reason=reason_from_flags(scan["flags"]),
                   servo_max=scan["servo_max"], universal_max=scan["universal_max"],
                   spherical_max=scan["spherical_max"], condition=scan["condition"],
                   loop_deficit=scan["loop_deficit"], servo_angles=scan["servo_angles"],
                   fk_sign=scan["fk_sign"])


def _analytic_check(params: PlatformParams, maps: Iterable[tuple[np.ndarray, GridMap]]
                    ) -> tuple[int, float]:
    """Disagreements on loop closure and the largest servo difference vs eq. 6.

    Args:
        params: the platform.
        maps: pairs of grid poses (n, m, 6) and their :class:`GridMap`.
    """
    disagree, diff = 0, 0.0
    for poses, grid in maps:
        ana = analytic_ik(params, poses.reshape(-1, 6))
        ana_closed = np.all(ana.leg_found, axis=1)
        closed = (grid.flags.ravel() & Flag.LOOP) == 0
        disagree += int(np.count_nonzero(ana_closed != closed))
        both = closed & ana_closed
        if np.any(both):
            d = ana.servo_angles[both] - grid.servo_angles.reshape(-1, 6)[both]
            d = wrap_angle(d)
            diff = max(diff, float(np.max(np.abs(d))))
    return disagree, diff


# ----------------------------------------------------------------------------------------
# The study


def run_workspace_study(params: PlatformParams, settings: WorkspaceSettings | None = None,
                        progress: Callable[[int, int], Any] | Any | None = None
                        ) -> WorkspaceResult:
    """Run the workspace study on a platform.

    Args:
        params: the platform.
        settings: grids and tolerances; default :class:`WorkspaceSettings()`.
        progress: optional ``callable(n_done, n_total)`` or a tqdm instance (its ``total``
            is set when empty); one unit per grid point, ray and box sample.

    Returns:
        A :class:`WorkspaceResult`.
    """
    t0 = time.perf_counter()
    s = settings or WorkspaceSettings()
    sm = build_model(params)
    cats = DEFAULT_PAIR_CATEGORIES + (BASE_PAIR_CATEGORIES if s.check_base_contacts else ())
    checker = CollisionChecker(sm, cats)
    clf = _Classifier(sm, checker, s.condition_limit)
    home = geo.home_pose(params)
    z_home = float(home[2])
    box_ab = _box_samples(s.operating_box, s.box_edge_points)
    total = (s.tilt_points**2 + s.translation_points**2 + 2 * s.ray_directions + 2
             + len(box_ab) + 1)
    prog = _Progress(progress, total)

    home_pt = clf.evaluate(home, None)
    if not home_pt.closed:
        raise InputError(f"the home pose {home.tolist()} of platform {plain(params.name)} does "
                         "not close its loops in the Pinocchio model")
    q_home = home_pt.q
    home_cond = clf.conditioning(q_home)[0]
    home_pairs = tuple(checker.colliding_pairs(q_home))
    prog.step()

    # Tilt map.
    ang = np.linspace(-s.tilt_extent, s.tilt_extent, s.tilt_points)
    aa, bb = np.meshgrid(ang, ang, indexing="ij")
    tilt_poses = np.zeros((*aa.shape, 6))
    tilt_poses[..., 2] = z_home
    tilt_poses[..., 3], tilt_poses[..., 4] = aa, bb
    tilt_scan = _scan_grid(clf, tilt_poses, True, prog)
    tilt = _grid_map(ang, ang.copy(), tilt_scan)

    # Translation map.
    lin = np.linspace(-s.translation_extent, s.translation_extent, s.translation_points)
    xx, yy = np.meshgrid(lin, lin, indexing="ij")
    xy_poses = np.zeros((*xx.shape, 6))
    xy_poses[..., 0], xy_poses[..., 1], xy_poses[..., 2] = xx, yy, z_home
    xy_scan = _scan_grid(clf, xy_poses, True, prog)
    translation = _grid_map(lin, lin.copy(), xy_scan)

    # Operating box: exact corners and edges, warm-started along the boundary.
    box_poses = np.zeros((len(box_ab), 6))
    box_poses[:, 2] = z_home
    box_poses[:, 3:5] = box_ab
    n_box = len(box_ab)
    box_flags = np.zeros(n_box, dtype=np.int64)
    box_servo, box_cond = np.full(n_box, np.nan), np.full(n_box, np.nan)
    box_sign = np.zeros(n_box, dtype=np.int8)
    for k in range(n_box):
        pt = clf.evaluate(box_poses[k], q_home, with_condition=True)
        box_flags[k] = pt.flags
        if pt.closed:
            box_servo[k] = pt.servo_max
            box_cond[k] = pt.condition
            box_sign[k] = pt.fk_sign
        prog.step()
    box = PoseSet(poses=box_poses, flags=box_flags, reason=reason_from_flags(box_flags),
                  servo_max=box_servo, condition=box_cond, fk_sign=box_sign)

    # Rays.
    theta = np.linspace(0.0, 2 * np.pi, s.ray_directions, endpoint=False)
    tilt_dirs = np.zeros((len(theta), 6))
    tilt_dirs[:, 3], tilt_dirs[:, 4] = np.cos(theta), np.sin(theta)
    tilt_rays = _ray_set(clf, home, q_home, theta, tilt_dirs, s.tilt_ray_step, s.max_tilt,
                         s.ray_tolerance_tilt, prog)
    tr_dirs = np.zeros((len(theta), 6))
    tr_dirs[:, 0], tr_dirs[:, 1] = np.cos(theta), np.sin(theta)
    translation_rays = _ray_set(clf, home, q_home, theta, tr_dirs, s.translation_ray_step,
                                s.max_translation, s.ray_tolerance_translation, prog)
    z_dirs = np.zeros((2, 6))
    z_dirs[0, 2], z_dirs[1, 2] = 1.0, -1.0
    z_rays = _ray_set(clf, home, q_home, np.array([0.0, np.pi]), z_dirs,
                      s.translation_ray_step, min(s.max_translation, z_home),
                      s.ray_tolerance_translation, prog)

    # Cross-check loop closure and servo angles against the closed form.
    disagree, servo_diff = _analytic_check(params, [(tilt_poses, tilt),
                                                    (xy_poses, translation)])

    return WorkspaceResult(
        platform=params.name, settings=s, home_pose=home,
        servo_limits=(params.servo.angle_min, params.servo.angle_max),
        universal_limit=params.universal_joint_max_angle,
        spherical_limit=params.spherical_joint_max_angle,
        tilt=tilt, translation=translation, tilt_rays=tilt_rays,
        translation_rays=translation_rays, z_rays=z_rays, box=box,
        home_condition=home_cond, home_fk_sign=clf.home_fk_sign,
        home_colliding_pairs=home_pairs,
        checked_pairs=checker.pairs, excluded_pairs=checker.excluded,
        analytic_loop_disagreements=disagree, analytic_max_servo_difference=servo_diff,
        n_other_mode_solutions=clf.n_other_mode,
        runtime=time.perf_counter() - t0, n_evaluations=clf.n_evaluations)


def write_plots(result: WorkspaceResult, folder: str | Path) -> list[Path]:
    """Write the study's PNG plots into ``folder`` (see :mod:`.workspace_plots`)."""
    from stewart.validation.workspace.plots import write_plots as _write

    return _write(result, folder)
