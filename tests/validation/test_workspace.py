import io
import json
import math

import numpy as np
import pinocchio as pin
import pytest

from stewart import geometry as geo
from stewart.exceptions import InputError
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.collision import (
    BASE_PAIR_CATEGORIES,
    DEFAULT_PAIR_CATEGORIES,
    CollisionChecker,
)
from stewart.kinematics.inverse import leg_reach
from stewart.kinematics.results import SolverSettings
from stewart.model import build_model
from stewart.params import LinkParams
from stewart.validation.workspace import (
    Flag,
    Reason,
    WorkspaceSettings,
    reason_from_flags,
    run_workspace_study,
    write_plots,
)


@pytest.fixture(scope="module")
def quick_result(params):
    return run_workspace_study(params, WorkspaceSettings.quick())


@pytest.fixture(scope="module")
def checker(stewart):
    return CollisionChecker(stewart)


@pytest.fixture(scope="module")
def limited_kin(stewart):
    """The project's IK with its own limit checks (independent of the study's)."""
    return Kinematics(stewart, SolverSettings(check_limits=True))


def _tilt_pose(result, i, j):
    return np.array([0.0, 0.0, result.home_pose[2], result.tilt.u[i], result.tilt.v[j], 0.0])


def _xy_pose(result, i, j):
    return np.array([result.translation.u[i], result.translation.v[j], result.home_pose[2],
                     0.0, 0.0, 0.0])


# ------------------------------------------------------------------ home and the box


def test_home_is_reachable_and_collision_free(quick_result, stewart, checker):
    n = quick_result.settings.tilt_points
    assert quick_result.tilt.u[n // 2] == 0.0
    assert quick_result.tilt.reason[n // 2, n // 2] == Reason.REACHABLE
    assert quick_result.home_colliding_pairs == ()
    assert checker.colliding_pairs(stewart.q_home) == []
    # Nothing that the study checks touches at home, even with the base pairs and without
    # excluding touching pairs: the exclusion rule is not what makes home collision-free.
    strict = CollisionChecker(stewart, DEFAULT_PAIR_CATEGORIES + BASE_PAIR_CATEGORIES,
                              exclude_touching_at_reference=False)
    assert strict.colliding_pairs(stewart.q_home) == []
    assert not [e for e in checker.excluded if e.reason.startswith("touches")]
    distance, _ = checker.min_distance(stewart.q_home)
    assert distance > 0.002
    assert quick_result.home_condition < 30


def test_operating_box_is_reachable(quick_result):
    figures = quick_result.box_figures()
    assert quick_result.box_reachable, f"operating box not reachable: {figures}"
    assert figures["beyond_singularity"] == 0
    corners = quick_result.box.poses[:4, 3:5]
    b = quick_result.settings.operating_box
    assert np.array_equal(np.abs(corners), np.full((4, 2), b))


def test_operating_box_reachable_by_independent_checks(params, stewart, limited_kin, checker):
    """The project's own IK with limits, plus collisions, on an 11 x 11 grid of the box."""
    home = geo.home_pose(params)
    b = 0.2
    failures = []
    for a in np.linspace(-b, b, 11):
        for c in np.linspace(-b, b, 11):
            ik = limited_kin.inverse(home + np.array([0, 0, 0, a, c, 0]))
            if not ik.found:
                failures.append((a, c, ik.reason))
            elif checker.colliding_pairs(ik.q):
                failures.append((a, c, checker.colliding_pairs(ik.q)))
    assert not failures, failures


# ------------------------------------------------------------------ classification


def test_far_pose_is_a_loop_failure_matching_leg_reach(quick_result, params):
    last = quick_result.settings.tilt_points - 1
    pose = _tilt_pose(quick_result, last, last)  # alpha = beta = 0.6 rad
    assert quick_result.tilt.reason[last, last] == Reason.LOOP
    assert np.max(leg_reach(params, pose)) > 0
    # Every grid pose that a rod cannot reach geometrically is a loop failure, and the
    # closed form agrees with the Pinocchio model on loop closure and on the angles.
    for grid, pose_of in ((quick_result.tilt, _tilt_pose), (quick_result.translation,
                                                            _xy_pose)):
        for i, j in zip(*np.nonzero(grid.loop_deficit > 0), strict=True):
            assert grid.reason[i, j] == Reason.LOOP
            assert np.max(leg_reach(params, pose_of(quick_result, i, j))) > 0
    assert quick_result.analytic_loop_disagreements == 0
    assert quick_result.analytic_max_servo_difference < 1e-6


def test_servo_limit_points_really_exceed_the_servo_limit(quick_result, params, limited_kin):
    grid = quick_result.tilt
    low, high = params.servo.angle_min, params.servo.angle_max
    idx = np.argwhere(grid.reason == Reason.SERVO)
    assert idx.size
    for i, j in idx:
        pose = _tilt_pose(quick_result, i, j)
        servo = grid.servo_angles[i, j]
        assert np.any((servo < low) | (servo > high))
        ana = analytic_ik(params, pose)
        assert np.all(ana.leg_found) and not ana.found  # eq. 6: closes, but beyond limits
        assert np.max(np.abs(ana.servo_angles[0] - servo)) < 1e-6
        ik = limited_kin.inverse(pose)
        assert not ik.found
        if ik.loops_closed:  # the solver may stop at a universal joint past 90 deg first
            assert "servo" in ik.reason


def test_universal_limit_points_agree_with_the_solver(quick_result, params, limited_kin):
    grid = quick_result.tilt
    idx = np.argwhere(grid.reason == Reason.UNIVERSAL)
    assert idx.size
    for i, j in idx[:: max(1, len(idx) // 8)]:
        assert grid.universal_max[i, j] > params.universal_joint_max_angle
        assert grid.servo_max[i, j] <= max(-params.servo.angle_min, params.servo.angle_max)
        ik = limited_kin.inverse(_tilt_pose(quick_result, i, j))
        if ik.loops_closed:  # from home the solver may not reach the far side
            assert not ik.found and "universal" in ik.reason


def test_reachable_points_are_found_by_the_solver(quick_result, limited_kin, checker):
    grid = quick_result.tilt
    idx = np.argwhere(grid.reachable & (np.abs(grid.u)[:, None] < 0.3)
                      & (np.abs(grid.v)[None, :] < 0.3))
    assert len(idx) > 20
    for i, j in idx:
        ik = limited_kin.inverse(_tilt_pose(quick_result, i, j))
        assert ik.found, ik.reason
        assert checker.colliding_pairs(ik.q) == []
        assert np.max(np.abs(ik.servo_angles)) == pytest.approx(grid.servo_max[i, j],
                                                                abs=1e-8)


def test_reason_codes_follow_the_documented_order():
    assert reason_from_flags(0) == Reason.REACHABLE
    assert reason_from_flags(Flag.LOOP) == Reason.LOOP
    assert reason_from_flags(Flag.COLLISION | Flag.SPHERICAL) == Reason.SPHERICAL
    assert reason_from_flags(Flag.UNIVERSAL | Flag.SERVO) == Reason.SERVO
    codes = reason_from_flags(np.array([[0, Flag.COLLISION], [Flag.UNIVERSAL, 31]]))
    assert codes.tolist() == [[0, 5], [3, 1]]


def test_ray_figures_are_consistent(quick_result):
    summary = quick_result.summary()
    r = summary["max_full_circle_tilt_rad"]
    assert quick_result.settings.operating_box * math.sqrt(2) < r < 0.6
    by_criterion = [v for v in summary["full_circle_tilt_by_criterion_rad"].values()
                    if v is not None]
    assert r == pytest.approx(min(by_criterion))
    assert summary["max_full_circle_tilt_well_conditioned_rad"] <= r
    z0, z1 = summary["z_range_m"]
    assert z0 < quick_result.home_pose[2] < z1
    # The grid agrees with the rays: every grid point inside the full-circle radius
    # (minus the bisection tolerance and the ray spacing's slack) is reachable.
    a, b = np.meshgrid(quick_result.tilt.u, quick_result.tilt.v, indexing="ij")
    inside = np.hypot(a, b) < 0.9 * r
    assert np.all(quick_result.tilt.reachable[inside])


# ------------------------------------------------------------------ collisions


def test_plate_lowered_onto_the_servos_collides(stewart, checker):
    q = stewart.q_home.copy()
    q[stewart.index.plate_q[2]] = 0.0
    pairs = checker.colliding_pairs(q)
    plate_servo = {p for p in pairs if "plate" in p[0] + p[1] and "servo" in p[0] + p[1]}
    assert len(plate_servo) == 6
    assert checker.in_collision(q)
    assert checker.min_distance(q)[0] < 0


def _segment_distance(p0, p1, q0, q1):
    """Distance between segments [p0, p1] and [q0, q1] (dense sampling, for a test)."""
    s = np.linspace(0, 1, 201)
    a = p0 + s[:, None] * (p1 - p0)
    b = q0 + s[:, None] * (q1 - q0)
    return float(np.min(np.linalg.norm(a[:, None] - b[None], axis=2)))


def test_rod_rod_collisions_match_a_segment_distance(params, stewart, checker):
    """Swing rod 2 about its universal joint towards rod 3: coal agrees with geometry."""
    model, data = stewart.model, stewart.model.createData()
    ids = stewart.frame_ids
    radius = params.rod.radius
    ia, ib = stewart.index.ujoint_q[2], stewart.index.ujoint_q[3]
    seen = {True: 0, False: 0}
    for a in np.linspace(-1.2, 1.2, 25):
        for b in np.linspace(-1.2, 1.2, 25):
            q = stewart.q_home.copy()
            q[ia], q[ib] = a, b
            pin.framesForwardKinematics(model, data, q)
            ends = [(data.oMf[ids[f"rod_{k}"]].translation.copy(),
                     data.oMf[ids[f"rod_{k}_tip"]].translation.copy()) for k in (2, 3)]
            dist = _segment_distance(*ends[0], *ends[1])
            hit = ("rod_2_0", "rod_3_0") in checker.colliding_pairs(q)
            if abs(dist - 2 * radius) > 2e-4:  # away from grazing contact
                assert hit == (dist < 2 * radius), (a, b, dist)
                seen[hit] += 1
    assert seen[True] > 0 and seen[False] > 0


def test_closed_configuration_with_a_collision_is_flagged(params, stewart, checker):
    """A steep tilt whose loops close puts the plate into a servo body."""
    kin = Kinematics(stewart, SolverSettings(check_limits=False))
    home = geo.home_pose(params)
    direction = np.array([math.cos(math.radians(32)), math.sin(math.radians(32))])
    q = stewart.q_home
    hit = None
    for r in np.arange(0.3, 0.75, 0.01):
        ik = kin.inverse(home + np.r_[0, 0, 0, r * direction, 0], q)
        if not ik.loops_closed:
            break
        q = ik.q
        pairs = checker.colliding_pairs(q)
        if pairs:
            hit = pairs
            break
    assert hit, "no collision before the loops stopped closing"
    assert any("plate" in a + b and "servo" in a + b for a, b in hit)


def test_thick_rods_touch_at_home_and_are_excluded(params):
    thick = params.with_changes(rod=LinkParams(mass=params.rod.mass,
                                               inertia=params.rod.inertia, radius=0.02))
    sm = build_model(thick)
    chk = CollisionChecker(sm)
    touching = [e for e in chk.excluded if e.reason.startswith("touches")]
    assert any("rod" in e.first and "rod" in e.second for e in touching)
    assert chk.colliding_pairs(sm.q_home) == []
    strict = CollisionChecker(sm, exclude_touching_at_reference=False)
    assert any("rod" in a and "rod" in b for a, b in strict.colliding_pairs(sm.q_home))


def test_base_contacts_are_optional_and_named(stewart):
    with pytest.raises(InputError, match="unknown collision pair categories"):
        CollisionChecker(stewart, ["rod-ball"])
    default = CollisionChecker(stewart)
    with_base = CollisionChecker(stewart, DEFAULT_PAIR_CATEGORIES + BASE_PAIR_CATEGORIES)
    assert len(with_base.pairs) == len(default.pairs) + 12
    assert all("cross" not in a + b and "ball" not in a + b for a, b in default.pairs)
    assert not any(a.split("_")[:2] == b.split("_")[:2] for a, b in default.pairs
                   if a.startswith(("rod", "crank")) and b.startswith(("rod", "crank")))


# ------------------------------------------------------------------ outputs and API


def test_summary_is_json_serialisable(quick_result):
    summary = quick_result.summary()
    text = json.dumps(summary, allow_nan=False)
    back = json.loads(text)
    assert back["operating_box_reachable"] is True
    assert back["home_collision_free"] is True
    assert back["excluded_collision_pairs"]
    for key in ("operating_box_worst_condition_number",
                "operating_box_max_abs_servo_angle_rad", "max_full_circle_tilt_rad",
                "z_range_m", "home_condition_number", "xy_grid_reachable_x_extent_m"):
        assert back[key] is not None


def test_plots_are_written(quick_result, tmp_path):
    paths = write_plots(quick_result, tmp_path / "plots")
    assert len(paths) == 5
    for path in paths:
        data = path.read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n"
        assert len(data) > 10_000


def test_settings_are_validated():
    with pytest.raises(InputError, match="tilt_points"):
        WorkspaceSettings(tilt_points=1)
    with pytest.raises(InputError, match="tilt_extent"):
        WorkspaceSettings(tilt_extent=-0.1)
    with pytest.raises(InputError, match="translation_points"):
        WorkspaceSettings(translation_points=2.5)
    with pytest.raises(InputError, match="ray_tolerance_tilt"):
        WorkspaceSettings(tilt_ray_step=0.01, ray_tolerance_tilt=0.02)
    with pytest.raises(InputError, match="check_base_contacts"):
        WorkspaceSettings(check_base_contacts="yes")
    assert WorkspaceSettings.quick(tilt_points=9).tilt_points == 9


def test_progress_callable_and_tqdm(params):
    from tqdm import tqdm

    tiny = WorkspaceSettings.quick(tilt_points=5, translation_points=3, ray_directions=4,
                                   box_edge_points=2)
    calls = []
    run_workspace_study(params, tiny, progress=lambda done, total: calls.append((done, total)))
    assert calls and calls[-1][0] == calls[-1][1]
    assert [c[0] for c in calls] == list(range(1, len(calls) + 1))
    with tqdm(file=io.StringIO(), mininterval=0) as bar:
        run_workspace_study(params, tiny, progress=bar)
        assert bar.n == bar.total == calls[-1][1]
