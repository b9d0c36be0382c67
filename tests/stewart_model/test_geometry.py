import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart import geometry as geo
from stewart.exceptions import InputError

angles = st.floats(-1.4, 1.4)


@given(a=angles, b=angles, g=angles)
def test_rotation_matches_pinocchio_rpy_and_round_trips(a, b, g):
    rot = geo.rotation_matrix(a, b, g)
    assert np.allclose(rot, pin.rpy.rpyToMatrix(a, b, g), atol=1e-14)
    assert np.allclose(rot @ rot.T, np.eye(3), atol=1e-14)
    assert np.allclose(geo.angles_from_rotation(rot), [a, b, g], atol=1e-10)


def test_rotation_is_eq3_entry_by_entry():
    a, b, g = 0.1, -0.2, 0.3
    ca, sa, cb, sb, cg, sg = (np.cos(a), np.sin(a), np.cos(b), np.sin(b), np.cos(g),
                              np.sin(g))
    eq3 = np.array([[cg * cb, cg * sb * sa - sg * ca, cg * sb * ca + sg * sa],
                    [sg * cb, sg * sb * sa + cg * ca, sg * sb * ca - cg * sa],
                    [-sb, cb * sa, cb * ca]])
    assert np.allclose(geo.rotation_matrix(a, b, g), eq3, atol=1e-15)


def test_points_lie_on_their_circles(params):
    assert np.allclose(np.linalg.norm(geo.base_points(params), axis=1), params.base_radius)
    assert np.allclose(np.linalg.norm(geo.plate_points(params), axis=1),
                       params.plate_joint_radius)


@given(q=st.lists(st.floats(-1.5, 1.5), min_size=6, max_size=6))
def test_arm_tips_move_on_circles_normal_to_the_axes(params, q):
    tips = geo.arm_tips(params, np.array(q))
    arm = tips - geo.base_points(params)
    assert np.allclose(np.linalg.norm(arm, axis=1), params.arm_length)
    assert np.allclose(np.sum(arm * geo.servo_axes(params), axis=1), 0, atol=1e-15)
    # Positive q lifts the tip.
    assert np.allclose(arm[:, 2], params.arm_length * np.sin(q))


def test_arms_point_away_from_their_pair_partner(params):
    b = geo.base_points(params)
    u = geo.arm_directions(params)
    for i, j in ((0, 1), (2, 3), (4, 5)):
        assert u[i] @ (b[j] - b[i]) < 0
        assert u[j] @ (b[i] - b[j]) < 0


def test_home_pose_closes_every_rod(params):
    home = geo.home_pose(params)
    rods = geo.plate_points_in_base(params, home[None])[0] - geo.arm_tips(params, np.zeros(6))
    assert np.allclose(np.linalg.norm(rods, axis=1), params.rod_length, atol=1e-12)


def test_layout_has_120_degree_symmetry(params):
    rot = geo.rotation_matrix(0, 0, 2 * np.pi / 3)
    b = geo.base_points(params)
    p = geo.plate_points(params)
    u = geo.arm_directions(params)
    # Leg i rotated by +120 deg is leg (i + 4) mod 6.
    perm = (np.arange(6) + 4) % 6
    assert np.allclose((rot @ b.T).T, b[perm], atol=1e-15)
    assert np.allclose((rot @ p.T).T, p[perm], atol=1e-15)
    assert np.allclose((rot @ u.T).T, u[perm], atol=1e-15)


@pytest.mark.parametrize("bad", [[0, 0, 0.1, 0, 0], [0, 0, 0.1, np.nan, 0, 0],
                                 [0, 0, 0.1, 0, 1.6, 0], "abc"])
def test_bad_poses_raise_input_error(bad):
    with pytest.raises((InputError, ValueError)):
        geo.check_poses(bad)


def test_bad_servo_angles_raise_input_error():
    with pytest.raises(InputError, match="servo 2"):
        geo.check_servo_angles([0, np.inf, 0, 0, 0, 0])
    with pytest.raises(InputError, match="6 entries"):
        geo.check_servo_angles([0, 0, 0])


def _per_leg(params):
    return params.with_changes(
        name="per_leg", arm_lengths=(0.041, 0.039, 0.0405, 0.04, 0.0395, 0.0402),
        rod_lengths=(0.0905, 0.0898, 0.09, 0.0903, 0.0896, 0.0901),
        base_radii=(0.0805, 0.0797, 0.08, 0.0802, 0.0799, 0.0801),
        plate_joint_radii=(0.0703, 0.0698, 0.07, 0.0701, 0.0697, 0.0702),
        servo_zero_offsets=(0.02, -0.03, 0.01, 0.0, 0.04, -0.01))


def test_per_leg_lengths_are_used_everywhere(params):
    p = _per_leg(params)
    assert np.allclose(np.linalg.norm(geo.base_points(p), axis=1), p.base_radii)
    assert np.allclose(np.linalg.norm(geo.plate_points(p), axis=1), p.plate_joint_radii)
    q = np.linspace(-0.5, 0.5, 6)
    arm = geo.arm_tips(p, q) - geo.base_points(p)
    assert np.allclose(np.linalg.norm(arm, axis=1), p.arm_lengths)
    # Each leg's own level-plate height closes its own rod.
    for leg, height in enumerate(geo.home_leg_heights(p)):
        pose = np.array([0, 0, height, 0, 0, 0.0])
        rod = (geo.plate_points_in_base(p, pose[None])[0, leg]
               - geo.arm_tips(p, np.zeros(6))[leg])
        assert np.linalg.norm(rod) == pytest.approx(p.rod_lengths[leg], abs=1e-12)


def test_servo_zero_offsets_map_commands_to_crank_angles(params):
    p = _per_leg(params)
    commanded = np.array([0.1, -0.2, 0.3, 0.0, -0.1, 0.2])
    physical = geo.physical_servo_angles(p, commanded)
    assert np.allclose(physical - commanded, p.servo_zero_offsets)
    assert np.allclose(geo.commanded_servo_angles(p, physical), commanded)


def test_analytic_ik_and_the_closed_loop_model_agree_on_per_leg_geometry(params):
    from stewart.kinematics.analytic import analytic_ik
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import build_model

    p = _per_leg(params)
    kin = Kinematics(build_model(p))
    pose = geo.home_pose(p) + np.array([0.004, -0.003, 0.002, 0.05, -0.04, 0.03])
    q = analytic_ik(p, pose).servo_angles[0]
    fk = kin.forward(q)          # Pinocchio, on the URDF generated with per-leg values
    assert fk.found and np.allclose(fk.pose, pose, atol=1e-9)
    rods = geo.plate_points_in_base(p, pose[None])[0] - geo.arm_tips(p, q)
    assert np.allclose(np.linalg.norm(rods, axis=1), p.rod_lengths, atol=1e-12)
