"""The detour round the keep-out circle: its geometry in closed form, its timing, the planner,
and the obstacle MPC that follows it on the MPC's own linear model."""

from __future__ import annotations

import math

import numpy as np
import pytest

from stewart.control.controllers.mpc_settings import MPCSettings
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.controllers.obstacle_path import (
    DetourPlanner,
    DetourSettings,
    detour_path,
    segment_distance,
    tangent_point,
    trapezoid_arc_length,
)
from stewart.control.interfaces import Estimate
from stewart.exceptions import InputError
from tests.control.test_mpc import A_TRUE, B_TRUE

C0 = np.zeros(2)


def _dense(path, n=4001):
    return path.position(np.linspace(0.0, path.length, n))


@pytest.mark.parametrize("side", [1, -1])
def test_the_tangent_point_is_the_closed_form_one(side):
    # From (d, 0) to the circle of radius r at the origin: (r^2/d, +-r sqrt(d^2 - r^2)/d).
    d, r = 0.08, 0.05
    t = tangent_point(np.array([d, 0.0]), C0, r, side)
    np.testing.assert_allclose(t, [r * r / d, side * r * math.sqrt(d * d - r * r) / d],
                               atol=1e-15)
    assert abs(np.dot(t - [d, 0.0], t)) < 1e-15          # the line touches: at right angles
    # shifted and rotated: the same geometry
    c, angle = np.array([0.01, -0.02]), 0.7
    rot = np.array([[math.cos(angle), -math.sin(angle)], [math.sin(angle), math.cos(angle)]])
    t2 = tangent_point(c + rot @ [d, 0.0], c, r, side)
    np.testing.assert_allclose(t2, c + rot @ t, atol=1e-15)


def test_a_line_through_the_centre_goes_counter_clockwise_with_the_closed_form_length():
    d, r = 0.08, 0.06
    start, goal = np.array([d, 0.0]), np.array([-d, 0.0])
    path = detour_path(start, goal, C0, r)
    assert path.side == 1                                   # the documented tie-break
    tangent = math.sqrt(d * d - r * r)
    arc = r * (math.pi - 2 * math.acos(r / d))
    assert path.length == pytest.approx(2 * tangent + arc, rel=1e-12)
    p = _dense(path)
    assert np.all(p[1:-1, 1] > 0)                           # over the top (+y): CCW
    np.testing.assert_allclose(p[0], start, atol=1e-15)
    np.testing.assert_allclose(p[-1], goal, atol=1e-15)
    assert np.min(np.hypot(*p.T)) >= r - 1e-12
    # the same line the other way is the mirror image: still counter-clockwise
    back = detour_path(goal, start, C0, r)
    assert back.side == 1 and np.all(_dense(back)[1:-1, 1] < 0)


def test_the_detour_is_the_shorter_way_round_and_keeps_out():
    r = 0.065
    start, goal = np.array([-0.06, -0.04]), np.array([0.03, 0.07])
    path = detour_path(start, goal, C0, r)
    # the other way round, built by hand from the tangent points
    other = -path.side
    t_in, t_out = tangent_point(start, C0, r, other), tangent_point(goal, C0, r, -other)
    sweep = (other * (math.atan2(*t_out[::-1]) - math.atan2(*t_in[::-1]))) % (2 * math.pi)
    other_length = (np.linalg.norm(t_in - start) + r * sweep + np.linalg.norm(goal - t_out))
    assert path.length < other_length
    p = _dense(path)
    assert np.min(np.hypot(*p.T)) >= r - 1e-12
    steps = np.hypot(*np.diff(p, axis=0).T)                 # continuous, evenly spaced
    np.testing.assert_allclose(steps, path.length / (len(p) - 1), rtol=1e-6)


def test_a_clear_line_is_the_path_and_a_start_inside_goes_out_first():
    start, goal = np.array([0.07, 0.06]), np.array([-0.07, 0.07])
    assert segment_distance(start, goal, C0) > 0.06
    path = detour_path(start, goal, C0, 0.06)
    assert path.side == 0 and path.length == pytest.approx(np.linalg.norm(goal - start))
    inside = detour_path(np.array([0.02, 0.0]), np.array([-0.08, 0.0]), C0, 0.06)
    p = _dense(inside)
    out = int(np.argmax(np.hypot(*p.T) >= 0.06 - 1e-12))
    np.testing.assert_allclose(p[:out, 1], 0.0, atol=1e-12)   # radially out along +x
    assert np.min(np.hypot(*p[out:].T)) >= 0.06 - 1e-12


def test_the_trapezoid_reaches_the_end_within_its_speed_and_acceleration():
    dt = 1e-3
    for v0 in (0.0, 0.1, 0.3):
        length, speed, accel = 0.2, 0.15, 0.4
        _, end = trapezoid_arc_length(length, v0, speed, accel, np.zeros(1))
        t = np.arange(0.0, end + 0.2, dt)
        s, _ = trapezoid_arc_length(length, v0, speed, accel, t)
        v = np.diff(s) / dt
        assert s[0] == 0.0 and s[-1] == pytest.approx(length, abs=1e-12)
        assert np.all(v >= -1e-9) and np.max(v) <= speed + 1e-9
        assert np.max(np.abs(np.diff(v) / dt)) <= accel * 1.01
        assert v[0] == pytest.approx(min(v0, speed), abs=accel * dt)
    s, end = trapezoid_arc_length(0.01, 0.15, 0.15, 0.4, np.array([0.0, 1.0]))
    assert s[-1] == pytest.approx(0.01) and end == pytest.approx(2 * 0.01 / 0.15)


def _planner(**kw):
    s = dict(centre=(0.0, 0.0), radius=0.05, margin=0.015, speed=0.15, acceleration=0.4,
             smoothing=0.1)
    return DetourPlanner(DetourSettings(**{**s, **kw}))


def test_the_planner_lays_a_detour_on_a_jump_across_and_passes_the_rest():
    planner = _planner()
    ball, rest = np.array([0.07, 0.02]), np.zeros(2)
    planner.update(np.array([0.07, 0.02]), ball, rest)   # the ball's own set point
    assert not planner.active
    goal = np.array([-0.07, -0.02])
    planner.update(goal, ball, rest)                      # across the circle
    assert planner.active and planner.plans == 1 and planner.path.side == 1
    rows = planner.rows(np.tile(goal, (21, 1)))
    np.testing.assert_allclose(rows[0], ball, atol=1e-4)  # from the ball, moving off
    assert np.all(np.diff(np.hypot(*(rows - ball).T)) >= 0)
    for _ in range(2000):                                  # held: no new plan
        planner.update(goal, ball, rest)
    assert not planner.active and planner.plans == 1      # ended at the set point
    np.testing.assert_allclose(planner.rows(np.tile(goal, (21, 1))), np.tile(goal, (21, 1)))
    planner.update(np.array([-0.07, 0.07]), goal, rest)  # a jump clear of the circle
    assert not planner.active and planner.plans == 1


def test_the_planner_holds_back_a_jump_in_the_preview():
    planner = _planner()
    ball = np.array([0.07, 0.02])
    planner.update(ball, ball, np.zeros(2))
    preview = np.tile(ball, (21, 1))
    preview[12:] = [-0.07, -0.02]
    np.testing.assert_allclose(planner.rows(preview), np.tile(ball, (21, 1)))
    smooth = ball + np.outer(np.arange(21) * 5e-4, [1.0, 0.0])    # a moving reference
    np.testing.assert_allclose(planner.rows(smooth), smooth)


def test_obstacle_settings_check_the_planner_fields():
    with pytest.raises(InputError, match="planner"):
        ObstacleSettings(planner="around")
    with pytest.raises(InputError, match="margin"):
        ObstacleSettings(margin=-0.01)
    with pytest.raises(InputError, match="path_speed"):
        ObstacleSettings(path_speed=0.0)
    with pytest.raises(InputError, match="offset_free"):
        ObstacleSettings(offset_free=1)
    assert ObstacleMPC(obstacle=ObstacleSettings()).planner is None   # the braking MPC
    assert ObstacleMPC(obstacle=ObstacleSettings(offset_free=True)).uses_disturbance


@pytest.mark.parametrize("start, goal", [((0.07, 0.02), (-0.07, -0.02)),
                                         ((-0.06, -0.04), (0.03, 0.07))])
def test_the_detour_mpc_goes_round_and_reaches_the_goal(start, goal):
    """On the MPC's own linear model: the braking MPC stops in front of the circle on the
    line through the centre; the detour goes round and arrives."""
    results = {}
    for planner in ("direct", "detour"):
        mpc = ObstacleMPC(MPCSettings(preview=False), ObstacleSettings(planner=planner))
        x = np.array([start[0], 0.0, start[1], 0.0, 0.0, 0.0])
        xs = [x]
        for _ in range(800):                                         # 4 s
            out = mpc.compute(Estimate(x[:4].copy()), np.array(goal), x[4:].copy())
            x = A_TRUE @ x + B_TRUE @ out.plate_rates
            xs.append(x)
        xs = np.array(xs)
        results[planner] = (np.min(np.hypot(xs[:, 0], xs[:, 2])),
                            np.hypot(*(xs[-1, [0, 2]] - goal)))
    closest, final = results["detour"]
    assert closest > 0.05 + 0.01 and final < 1e-3
    if start == (0.07, 0.02):
        assert results["direct"][1] > 0.05                 # stuck in front of the circle


def test_a_detour_from_a_ball_short_of_its_set_point_starts_without_a_jump():
    """The feed-forward's differences start afresh with a new detour: the reference history
    (the old set point, 30 mm from the ball) is not differenced against the detour's start
    (the ball), which would ask for the full rate bound in the first tick."""
    mpc = ObstacleMPC(MPCSettings(preview=False), ObstacleSettings(planner="detour"))
    ball = np.array([0.07, 0.0, 0.05, 0.0])                  # held, 30 mm short
    for _ in range(3):
        mpc.compute(Estimate(ball.copy()), np.array([0.07, 0.08]), np.zeros(2))
    out = mpc.compute(Estimate(ball.copy()), np.array([-0.07, -0.02]), np.zeros(2))
    assert mpc.planner.active
    assert np.max(np.abs(out.plate_rates)) < 1.0            # the bound is 5 rad/s
