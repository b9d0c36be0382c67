"""One reachability rule (``Kinematics.check_configuration``) for IK, FK, the workspace study,
the command guard and the emulator's safety monitor.

The independent truth: the same configuration gets the same verdict whichever way it was
reached (IK from a pose, FK from servo angles), the verdicts' angles are the configuration's
own joint angles compared with the parameter file's limits, and a limit violation found on a
configuration that assembles is really beyond that limit.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from stewart import geometry as geo
from stewart.hil.emulator.device import SafetyMonitor
from stewart.hil.failsafe import UNREACHABLE, CommandGuard, FailSafeSettings
from stewart.hil.servo_map import load_servo_map
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.results import Rule, RuleFlag, SolverSettings
from stewart.model import build_model

_LIMIT_FLAGS = (RuleFlag.SERVO, RuleFlag.UNIVERSAL, RuleFlag.SPHERICAL, RuleFlag.COLLISION)


@pytest.fixture(scope="module")
def free(stewart):
    """Kinematics that only closes the loops (the verdict is asked for separately)."""
    return Kinematics(stewart, SolverSettings(check_limits=False))


def _assert_same_verdict(kin, ik, fk):
    """IK's and FK's results for one configuration carry the same verdict."""
    assert np.allclose(fk.pose, kin.stewart.plate_pose(ik.q), atol=1e-7)
    assert np.allclose(fk.q[kin.stewart.index.servo_q], ik.servo_angles, atol=1e-9)
    assert fk.found == ik.found, (ik.reason, fk.reason)
    assert fk.rule == ik.rule and fk.leg == ik.leg, (ik.reason, fk.reason)
    assert kin.check_configuration(fk.q).flags == kin.check_configuration(ik.q).flags


def _verdict_is_the_joint_angles(kin, q):
    """Recompute the limit flags from the joint angles and the parameters (no solver)."""
    p = kin.stewart.params
    usage = kin.joint_usage(q)
    flags = 0
    servo = usage["servo"]
    if np.any((servo < p.servo.angle_min) | (servo > p.servo.angle_max)):
        flags |= RuleFlag.SERVO
    if np.any(np.abs(usage["universal"]) > p.universal_joint_max_angle):
        flags |= RuleFlag.UNIVERSAL
    if np.any(usage["spherical"] > p.spherical_joint_max_angle):
        flags |= RuleFlag.SPHERICAL
    if kin.collision_checker.in_collision(q):
        flags |= RuleFlag.COLLISION
    return flags


# ------------------------------------------------------------------ the reported case


def test_fk_of_a_folded_universal_joint_is_not_reachable(kin, stewart):
    """Servo angles whose loops close with universal joint 1 far beyond its 45 degrees."""
    servo = np.full(6, 1.2)
    fk = kin.forward(servo)
    assert fk.loops_closed and not fk.found and fk.rule == Rule.UNIVERSAL
    bend = np.max(np.abs(kin.joint_usage(fk.q)["universal"]), axis=1)
    assert bend[fk.leg - 1] > stewart.params.universal_joint_max_angle
    assert f"universal joint {fk.leg}" in fk.reason
    ik = kin.inverse(fk.pose)
    _assert_same_verdict(kin, ik, fk)


def test_the_rule_is_off_only_on_request(stewart):
    free = Kinematics(stewart, SolverSettings(check_limits=False))
    fk = free.forward(np.full(6, 1.2))
    assert fk.found and fk.loops_closed and fk.rule == Rule.REACHABLE
    judged = Kinematics(stewart).forward(np.full(6, 1.2), q_init=fk.q)
    assert not judged.found and judged.rule == Rule.UNIVERSAL
    assert not free.forward(np.full(6, 1.2), check_limits=True).found


def test_a_turned_over_universal_joint_is_the_same_configuration(kin, free, home):
    """``(a, b)`` and ``(a + pi, pi - b)`` point the rod the same way: one physical state,
    one verdict, and the solvers report the representative with ``|b| <= pi/2``."""
    q = free.inverse(home + np.array([0.004, -0.003, 0.002, 0.1, -0.05, 0.03])).q
    idx = kin.stewart.index
    usage = kin.joint_usage(q)
    for k in range(6):
        turned = q.copy()
        turned[idx.ujoint_q[2 * k]] += math.pi
        turned[idx.ujoint_q[2 * k + 1]] = math.pi - turned[idx.ujoint_q[2 * k + 1]]
        assert np.allclose(kin.residual(turned), kin.residual(q), atol=1e-12)
        verdict = kin.check_configuration(turned)
        assert verdict.reachable and verdict.home_mode
        assert np.allclose(verdict.usage["universal"], usage["universal"], atol=1e-12)
        fk = kin.forward(q[idx.servo_q], q_init=turned)
        assert fk.found and np.all(np.abs(fk.q[idx.ujoint_q[1::2]]) <= math.pi / 2)
        assert np.allclose(fk.q[idx.ujoint_q], q[idx.ujoint_q], atol=1e-9)


# ------------------------------------------------------------------ random servo sets


@settings(max_examples=40)
@given(offset=st.tuples(*[st.floats(-b, b) for b in (0.03, 0.03, 0.015, 0.45, 0.45, 0.2)]),
       noise=st.lists(st.floats(-0.05, 0.05), min_size=6, max_size=6))
def test_ik_and_fk_agree_on_random_servo_sets(kin, params, offset, noise):
    # Independent random crank angles rarely assemble; the crank angles of the closed form
    # for a random pose (within, near and beyond every limit), perturbed, mostly do.
    servo = analytic_ik(params, geo.home_pose(params) + np.array(offset)).servo_angles[0]
    assume(np.all(np.isfinite(servo)))
    servo = servo + np.array(noise)
    fk = kin.forward(servo)
    assume(fk.loops_closed)
    verdict = kin.check_configuration(fk.q)
    assert fk.found == verdict.reachable and fk.rule == verdict.rule
    if fk.rule == Rule.LOOP:
        # Another working mode of some leg: IK from home takes the home mode there, so it
        # cannot return these servo angles.
        assert not verdict.home_mode
        ik = kin.inverse(fk.pose)
        assert not (ik.loops_closed and np.allclose(ik.servo_angles, servo, atol=1e-6))
        return
    assert verdict.flags & ~int(RuleFlag.LOOP) == _verdict_is_the_joint_angles(kin, fk.q)
    ik = kin.inverse(fk.pose)
    assert ik.found == fk.found, (ik.reason, fk.reason)
    if ik.loops_closed:
        _assert_same_verdict(kin, ik, fk)
    else:
        # Far beyond a limit, no path of assembled poses from home leads there in pose
        # space (FK's path in servo space did): unreachable both ways.
        assert not fk.found and "along the path from home" in ik.reason


# ------------------------------------------------------------------ near every limit


def _first_failures(free, start, direction, step, length):
    """Per limit flag, a bracket ``(inside, outside)`` of its first failure along the ray.

    Scans ``start + s * direction`` outward with warm-started loop closure (the verdict from
    ``check_configuration``) until the loops stop closing, then bisects each bracket.
    """
    brackets, q_prev, s_prev, s = {}, None, 0.0, 0.0
    while s < length:
        s += step
        ik = free.inverse(start + s * direction, q_init=q_prev)
        if not ik.loops_closed:
            break
        flags = free.check_configuration(ik.q, collisions=True).flags
        if flags & RuleFlag.LOOP:
            break
        for flag in _LIMIT_FLAGS:
            if flag not in brackets and flags & flag:
                brackets[flag] = [s_prev, s, q_prev]
        s_prev, q_prev = s, ik.q
    out = {}
    for flag, (lo, hi, q_lo) in brackets.items():
        while hi - lo > 1e-6 * step:
            mid = 0.5 * (lo + hi)
            ik = free.inverse(start + mid * direction, q_init=q_lo)
            flags = free.check_configuration(ik.q, collisions=True).flags
            if ik.loops_closed and not flags & (flag | RuleFlag.LOOP):
                lo, q_lo = mid, ik.q
            else:
                hi = mid
        out[flag] = (lo, hi)
    return out


def _beyond_a_singularity(kin, q):
    """Whether ``q`` lies beyond a forward-kinematic (type II) singularity seen from home."""
    idx = kin.stewart.index

    def sign(qq):
        return np.sign(np.linalg.det(kin.constraint_jacobian(qq)[:, idx.fk_unknowns_v]))

    return sign(q) != sign(kin.stewart.q_home)


def _check_near(kin, free, pose):
    """IK (cold) and FK of IK's angles agree at ``pose``; returns IK's result.

    Reachability must agree; where both land on the same configuration, so must the
    whole verdict. Far beyond the limits the same crank angles can close the loops at
    another pose too (FK follows its path from home in crank space, IK in pose space): two
    unreachable configurations, whose verdicts need not match.
    """
    ik = kin.inverse(pose)
    if not ik.loops_closed:
        # Cold IK may not reach a far pose: then no warm start reaches a reachable one.
        warm = free.inverse(pose)
        assert not warm.loops_closed or not kin.check_configuration(warm.q).reachable
        return ik
    # FK warm-started at IK's configuration: the same configuration, the same verdict.
    _assert_same_verdict(kin, ik, kin.forward(ik.servo_angles, q_init=ik.q))
    if _beyond_a_singularity(kin, ik.q):
        return ik   # cold FK cannot cross a type II singularity (README); it refuses there
    fk = kin.forward(ik.servo_angles)
    if ik.found:
        assert fk.found, fk.reason
        _assert_same_verdict(kin, ik, fk)
    else:
        assert not fk.found, "FK calls reachable what IK does not"
        if fk.loops_closed and np.allclose(fk.pose, pose, atol=1e-7):
            _assert_same_verdict(kin, ik, fk)
    return ik


@settings(max_examples=30)
@given(kind=st.sampled_from(["tilt", "translation", "z"]), angle=st.floats(0.0, 2 * math.pi),
       offset=st.floats(1e-6, 3e-3), outside=st.booleans(), which=st.integers(0, 3))
def test_ik_and_fk_agree_near_every_limit(kin, free, params, kind, angle, offset, outside,
                                          which):
    home = geo.home_pose(params)
    direction = np.zeros(6)
    if kind == "tilt":
        direction[3:5] = math.cos(angle), math.sin(angle)
        step, length, scale = 0.05, 0.8, 1.0
    elif kind == "translation":
        direction[:2] = math.cos(angle), math.sin(angle)
        step, length, scale = 0.005, 0.08, 0.05
    else:
        direction[2] = 1.0 if math.cos(angle) > 0 else -1.0
        step, length, scale = 0.005, 0.05, 0.05
    found = _first_failures(free, home, direction, step, length)
    assume(found)
    flag = sorted(found)[which % len(found)]      # one limit's boundary per example
    lo, hi = found[flag]
    s = hi + offset * scale if outside else lo - offset * scale
    ik = _check_near(kin, free, home + s * direction)
    if ik.loops_closed:
        flags = kin.check_configuration(ik.q).flags
        assert bool(flags & flag) == outside
        assert flags & ~int(RuleFlag.LOOP) == _verdict_is_the_joint_angles(kin, ik.q)


@pytest.fixture(scope="module")
def relaxed(params):
    """The default platform with joint limits so wide that collisions bind first."""
    wide = params.with_changes(
        name="relaxed", servo=replace(params.servo, angle_min=-3.1, angle_max=3.1),
        universal_joint_max_angle=1.55, spherical_joint_max_angle=1.55)
    sm = build_model(wide)
    return Kinematics(sm), Kinematics(sm, SolverSettings(check_limits=False))


@settings(max_examples=15)
@given(angle=st.floats(math.radians(29), math.radians(35)), offset=st.floats(1e-6, 3e-3),
       outside=st.booleans())
def test_ik_and_fk_agree_near_a_collision(relaxed, params, angle, offset, outside):
    kin, free = relaxed
    home = geo.home_pose(params)
    direction = np.zeros(6)
    direction[3:5] = math.cos(angle), math.sin(angle)
    found = _first_failures(free, home, direction, 0.02, 1.0)
    assume(RuleFlag.COLLISION in found)
    lo, hi = found[RuleFlag.COLLISION]
    assume(all(b[0] > hi + offset for f, b in found.items() if f != RuleFlag.COLLISION))
    ik = _check_near(kin, free, home + (hi + offset if outside else lo - offset) * direction)
    if ik.loops_closed:
        assert (ik.rule == Rule.COLLISION) == outside
        if outside:
            assert "collide" in ik.reason
            assert kin.collision_checker.colliding_pairs(ik.q)


# ------------------------------------------------------------------ the study agrees


def test_workspace_flags_are_fk_verdicts(params, kin):
    """FK of the study's servo angles gets the study's flags (one function for both)."""
    from stewart.validation.workspace import WorkspaceSettings, run_workspace_study

    result = run_workspace_study(params, WorkspaceSettings.quick(
        tilt_points=9, translation_points=7, ray_directions=4, box_edge_points=2))
    reachable, beyond_a_limit = 0, 0
    for grid in (result.tilt, result.translation):
        # Closed poses on home's side of every type II singularity (cold FK cannot cross
        # one, README).
        mask = ((grid.flags & RuleFlag.LOOP) == 0) & (grid.fk_sign == result.home_fk_sign)
        for i, j in zip(*np.nonzero(mask), strict=True):
            fk = kin.forward(grid.servo_angles[i, j])
            assert fk.found == (grid.flags[i, j] == 0), fk.reason
            if fk.loops_closed and kin.check_configuration(fk.q).home_mode:
                # Beyond a limit FK's path may also fail to close (unreachable either way).
                assert kin.check_configuration(fk.q).flags == grid.flags[i, j]
                assert fk.rule == grid.reason[i, j]
                reachable += int(fk.found)
                beyond_a_limit += int(not fk.found)
    assert reachable > 30 and beyond_a_limit > 8   # 42 and 15 when written


# ------------------------------------------------------------------ guard and monitor


def test_command_guard_holds_a_command_beyond_a_passive_limit(params):
    guard = CommandGuard(params, load_servo_map(), FailSafeSettings(verify_all=True))
    target = np.full(6, 1.2)          # within the cranks' 70 degrees, assembles, folds a joint
    for _ in range(400):
        sent, flags = guard(target)
    assert guard.count["unreachable"] > 0 and flags & UNREACHABLE
    assert np.all(np.abs(sent) < 1.2)                 # held short of the target
    fk = guard.kinematics.forward(sent)
    assert fk.found, fk.reason                        # what was sent is reachable
    free = Kinematics(guard.kinematics.stewart, SolverSettings(check_limits=False))
    assert free.forward(target).found                 # the target assembles: a limit held it


def test_safety_monitor_counts_a_passive_limit_as_unsafe(params, stewart):
    smap = load_servo_map()
    monitor = SafetyMonitor(params, smap, Kinematics(stewart), 0.005)
    level = np.zeros(6)
    assert monitor.check(smap.to_firmware(level), level)
    monitor.restart(np.full(6, 1.2))
    assert not monitor.check(smap.to_firmware(np.full(6, 1.2)), np.full(6, 1.2))
    assert monitor.unsafe["unreachable"] == 1 and monitor.unsafe["crank_limit"] == 0
