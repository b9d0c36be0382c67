"""Validation of the thesis's analytic servo IK (eq. 6) against the Pinocchio closed-loop IK.

The judge is :class:`stewart.kinematics.closed_loop.Kinematics.inverse`: Newton on the six loop
closures of the full Pinocchio model, started from home (or the neighbouring pose), with
no knowledge of eq. 6. Every variant of eq. 6 (:class:`stewart.kinematics.analytic.Variant`)
is evaluated on the same poses:

* the operating box ``|alpha|, |beta| <= 0.2 rad`` at the home height (a grid, corners
  included);
* random poses in the box with translations and yaw (eq. 6 is exact geometry, so it must
  hold there too, although the thesis introduces it under small-angle assumptions);
* a wide tilt grid out to and beyond the workspace boundary, where the legs stop closing.

For each variant: the largest servo-angle error where both it and Pinocchio give an angle,
how often it gives no angle where the loops do close (and the reverse), and what the error
is (:mod:`stewart.validation.ik_validation.result`; the error maps:
:mod:`stewart.validation.ik_validation.plots`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from stewart import geometry as geo
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import Variant, analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import SolverSettings
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams
from stewart.validation.ik_validation.result import (
    DESCRIPTIONS,
    IKValidationResult,
    PoseSet,
    ReachableComparison,
    VariantStats,
)


@dataclass(frozen=True)
class IKValidationSettings:
    """What the IK validation samples.

    Attributes:
        box_tilt: half-width of the operating box in alpha and beta [rad].
        box_grid: grid points per axis over the box (odd keeps 0 on the grid).
        random_poses: random poses in the box with translation and yaw.
        random_shift: translation range of the random poses, +- [m].
        random_yaw: yaw range of the random poses, +- [rad].
        wide_tilt: half-width of the wide grid [rad], beyond the workspace boundary.
        wide_grid: grid points per axis of the wide grid.
        seed: random seed.
    """

    box_tilt: float = 0.2
    box_grid: int = 21
    random_poses: int = 500
    random_shift: float = 0.01
    random_yaw: float = 0.15
    wide_tilt: float = 0.8
    wide_grid: int = 41
    seed: int = 0

    def __post_init__(self) -> None:
        checks = [("box_tilt", self.box_tilt, 0.0, 1.0), ("wide_tilt", self.wide_tilt, 0.0, 1.4),
                  ("random_shift", self.random_shift, -1e-12, 0.05),
                  ("random_yaw", self.random_yaw, -1e-12, 1.0)]
        for name, value, low, high in checks:
            if not low < value <= high:
                raise InputError(f"{name} = {plain(value)}: allowed ({low:g}, {high:g}]")
        for name, value in (("box_grid", self.box_grid), ("wide_grid", self.wide_grid)):
            if not 2 <= value <= 401:
                raise InputError(f"{name} = {plain(value)}: allowed [2, 401]")
        if not 0 <= self.random_poses <= 100_000:
            raise InputError(f"random_poses = {plain(self.random_poses)}: allowed [0, 100000]")

    @classmethod
    def quick(cls) -> IKValidationSettings:
        """A coarse preset for tests and ``stewart validate --quick``."""
        return cls(box_grid=9, random_poses=60, wide_grid=17)


def _grid_poses(home: np.ndarray, tilt: float, n: int) -> np.ndarray:
    """Serpentine (alpha, beta) grid at the home height, row-major in alpha; (n*n, 6)."""
    values = np.linspace(-tilt, tilt, n)
    poses = np.tile(home, (n * n, 1))
    aa, bb = np.meshgrid(values, values, indexing="ij")
    poses[:, 3] = aa.ravel()
    poses[:, 4] = bb.ravel()
    return poses


def _serpentine(n: int) -> np.ndarray:
    order = np.arange(n * n).reshape(n, n)
    order[1::2] = order[1::2, ::-1]
    return order.ravel()


def solve_pinocchio(kin: Kinematics, poses: np.ndarray, order: np.ndarray | None = None,
                    progress: Callable[[int], None] | None = None
                    ) -> tuple[np.ndarray, np.ndarray, list[float]]:
    """Pinocchio IK for each pose, warm-started along ``order`` from the last success.

    Returns:
        servo angles (N, 6) with NaN rows where the loops do not close, closed (N,), and the
        solve times [s].
    """
    n = poses.shape[0]
    servo = np.full((n, 6), np.nan)
    closed = np.zeros(n, bool)
    times = []
    q_prev = None
    for k in order if order is not None else range(n):
        result = kin.inverse(poses[k], q_init=q_prev)
        if not result.loops_closed and q_prev is not None:
            result = kin.inverse(poses[k])  # a cold start may still close it
        times.append(result.solve_time)
        if result.loops_closed:
            servo[k] = result.servo_angles
            closed[k] = True
            q_prev = result.q
        if progress is not None:
            progress(1)
    return servo, closed, times


def run_ik_validation(params: PlatformParams, settings: IKValidationSettings | None = None,
                      stewart: StewartModel | None = None,
                      progress: Callable[[int], None] | None = None) -> IKValidationResult:
    """Compare every variant of eq. 6 with the Pinocchio IK (see the module docstring).

    Args:
        params: the platform.
        settings: what to sample (default :class:`IKValidationSettings`).
        stewart: a model built from ``params`` (built here if ``None``).
        progress: called with the number of poses just solved.
    """
    import time

    s = settings or IKValidationSettings()
    sm = stewart or build_model(params)
    # A tighter tolerance than the default: near the legs' singular boundary the servo
    # angle is ill-conditioned, and the judge must not be the less accurate of the two.
    kin = Kinematics(sm, SolverSettings(check_limits=False, tolerance=1e-14))
    home = geo.home_pose(params)
    rng = np.random.default_rng(s.seed)
    random = np.column_stack([
        rng.uniform(-s.random_shift, s.random_shift, (s.random_poses, 3)),
        rng.uniform(-s.box_tilt, s.box_tilt, (s.random_poses, 2)),
        rng.uniform(-s.random_yaw, s.random_yaw, s.random_poses),
    ]) + home
    specs = [("box_grid", _grid_poses(home, s.box_tilt, s.box_grid), _serpentine(s.box_grid),
              (s.box_grid, s.box_grid)),
             ("box_random", random, None, None),
             ("wide_grid", _grid_poses(home, s.wide_tilt, s.wide_grid),
              _serpentine(s.wide_grid), (s.wide_grid, s.wide_grid))]
    low, high = params.servo.angle_min, params.servo.angle_max
    pose_sets = []
    all_times: list[float] = []
    found_corrected = []
    for name, poses, order, shape in specs:
        servo, closed, times = solve_pinocchio(kin, poses, order, progress)
        all_times += times
        with np.errstate(invalid="ignore"):
            within = closed & np.all((servo >= low) & (servo <= high), axis=1)
        results = {v.value: analytic_ik(params, poses, v) for v in Variant}
        found_corrected.append(results[Variant.CORRECTED.value].found)
        analytic = {k: v.servo_angles for k, v in results.items()}
        pose_sets.append(PoseSet(name, poses, servo, closed, within, analytic, shape))

    t0 = time.perf_counter()
    analytic_ik(params, pose_sets[-1].poses)
    per_pose = (time.perf_counter() - t0) / pose_sets[-1].poses.shape[0]

    within_all = np.concatenate([ps.within_servo_limits for ps in pose_sets])
    corrected_errors = np.concatenate([ps.errors(Variant.CORRECTED.value) for ps in pose_sets])
    reachable_errors = corrected_errors[within_all]
    closed_all = np.concatenate([ps.closed for ps in pose_sets])
    found_all = np.concatenate(found_corrected)
    reachable = ReachableComparison(
        poses=int(within_all.sum()),
        max_error=float(np.max(reachable_errors)) if reachable_errors.size else float("nan"),
        reachability_agrees=bool(np.array_equal(found_all, within_all)),
        disagreements=int(np.sum(found_all != within_all)),
        closed_beyond_servo_limits=int(np.sum(closed_all & ~within_all)),
    )
    stats = []
    for variant in Variant:
        errors = np.concatenate([ps.errors(variant.value) for ps in pose_sets])
        box_errors = np.concatenate([ps.errors(variant.value) for ps in pose_sets[:2]])
        has = np.concatenate([np.all(np.isfinite(ps.analytic[variant.value]), axis=1)
                              for ps in pose_sets])
        closed = np.concatenate([ps.closed for ps in pose_sets])
        finite = errors[np.isfinite(errors)]
        finite_box = box_errors[np.isfinite(box_errors)]
        stats.append(VariantStats(
            variant=variant.value, description=DESCRIPTIONS[variant],
            max_error=float(finite.max()) if finite.size else float("nan"),
            median_error=float(np.median(finite)) if finite.size else float("nan"),
            max_error_box=float(finite_box.max()) if finite_box.size else float("nan"),
            compared=int(finite.size), missing=int(np.sum(closed & ~has)),
            spurious=int(np.sum(~closed & has)),
            reachability_agrees=bool(np.array_equal(has, closed)),
        ))
    return IKValidationResult(params_name=params.name, pose_sets=pose_sets, stats=stats,
                              reachable=reachable,
                              pinocchio_time_median=float(np.median(all_times)),
                              analytic_time_per_pose=per_pose)
