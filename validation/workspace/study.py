"""The workspace study: the grids, rays and operating box classified pose by pose.

:func:`run_workspace_study` scans the tilt and translation grids (serpentine, each solve
warm-started from a solved neighbour), the operating box's exact corners and edges, and the
rays from home (scanned outward, each limit's first failure bisected), then cross-checks
loop closure and servo angles on the grids against the closed form (eq. 6).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable
from typing import Any

import numpy as np

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.collision import (
    BASE_PAIR_CATEGORIES,
    DEFAULT_PAIR_CATEGORIES,
    CollisionChecker,
)
from stewart.model import build_model
from stewart.params import PlatformParams
from stewart.validation.workspace.classifier import ClassifiedPose, Classifier
from stewart.validation.workspace.reasons import CRITERIA, Flag, reason_from_flags
from stewart.validation.workspace.result import GridMap, PoseSet, RaySet, WorkspaceResult
from stewart.validation.workspace.settings import WorkspaceSettings

_FLAG_OF_CRITERION = {"loop": Flag.LOOP, "servo": Flag.SERVO, "universal": Flag.UNIVERSAL,
                      "spherical": Flag.SPHERICAL, "collision": Flag.COLLISION}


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


def _scan_grid(clf: Classifier, poses: np.ndarray, with_condition: bool,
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


def _ray(clf: Classifier, start: np.ndarray, direction: np.ndarray, step: float,
         max_length: float, tolerance: float, q_start: np.ndarray) -> np.ndarray:
    """First failure distance along ``start + s * direction`` per test, shape (6,).

    Tests: the five :data:`CRITERIA`, then ill-conditioning (:meth:`Classifier.
    ill_conditioned`). Scans outward in steps until the loops stop closing (or
    ``max_length``), then bisects each test's first failure between its last passing and
    its first failing sample (a pose whose loops do not close fails every test).
    """
    tests: list[Callable[[ClassifiedPose], bool]] = [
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


def _ray_set(clf: Classifier, start: np.ndarray, q_start: np.ndarray, angles: np.ndarray,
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
    clf = Classifier(sm, checker, s.condition_limit)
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
