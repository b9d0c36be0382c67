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
is.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from stewart import geometry as geo
from stewart.angles import wrap_angle
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import Variant, analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import SolverSettings
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams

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


def write_plots(result: IKValidationResult, folder: str | Path) -> list[Path]:
    """Error maps of every variant over the box and the wide grid, as PNG files."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    paths = []
    for ps in result.pose_sets:
        if ps.grid_shape is None:
            continue
        n_a, n_b = ps.grid_shape
        extent_deg = np.degrees([ps.poses[:, 4].min(), ps.poses[:, 4].max(),
                                 ps.poses[:, 3].min(), ps.poses[:, 3].max()])
        fig, axes = plt.subplots(1, len(Variant), figsize=(4.2 * len(Variant), 4.0),
                                 constrained_layout=True)
        for ax, variant in zip(axes, Variant, strict=True):
            err = ps.errors(variant.value).reshape(n_a, n_b)
            with np.errstate(divide="ignore"):
                image = np.log10(np.maximum(err, 1e-16))
            ax.set_facecolor("0.85")  # grey: the loops do not close
            shown = ax.imshow(image, origin="lower", extent=extent_deg, vmin=-16, vmax=1,
                              cmap="viridis", aspect="auto")
            closed = ps.closed.reshape(n_a, n_b)
            missing = closed & ~np.isfinite(err)
            if missing.any():
                ax.contourf(np.linspace(*extent_deg[:2], n_b), np.linspace(*extent_deg[2:], n_a),
                            missing.astype(float), levels=[0.5, 1.5], colors=["red"],
                            alpha=0.35)
            ax.contour(np.linspace(*extent_deg[:2], n_b), np.linspace(*extent_deg[2:], n_a),
                       closed.astype(float), levels=[0.5], colors="white", linewidths=1.5)
            if ps.name == "wide_grid":
                box = np.degrees(0.2)
                ax.plot([-box, box, box, -box, -box], [-box, -box, box, box, -box], "w--",
                        lw=1)
            ax.set_title(f"{variant.value}\nmax err {_fmt_err(err)}")
            ax.set_xlabel("beta [deg]")
            ax.set_ylabel("alpha [deg]")
        fig.colorbar(shown, ax=axes, label="log10 max |q - q_pinocchio| [rad]")
        fig.suptitle(f"Eq. 6 vs Pinocchio IK, {ps.name} (grey: the loops do not close; red: "
                     "they close but the variant gives no angle; dashed: operating box)")
        path = folder / f"ik_errors_{ps.name}.png"
        fig.savefig(path, dpi=90)
        plt.close(fig)
        paths.append(path)
    return paths


def _fmt_err(err: np.ndarray) -> str:
    finite = err[np.isfinite(err)]
    return f"{finite.max():.2e} rad" if finite.size else "n/a"
