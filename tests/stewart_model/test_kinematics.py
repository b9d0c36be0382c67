from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart import geometry as geo
from stewart.exceptions import InputError, UnreachablePoseError
from stewart.kinematics.closed_loop import Kinematics
from stewart.kinematics.inverse import leg_reach
from stewart.kinematics.loops import condition_number
from stewart.kinematics.results import SolverSettings

tilt = st.floats(-0.2, 0.2)
shift = st.floats(-0.008, 0.008)


@given(dx=shift, dy=shift, dz=shift, a=tilt, b=tilt, g=st.floats(-0.1, 0.1))
def test_ik_then_fk_returns_the_pose(kin, home, dx, dy, dz, a, b, g):
    pose = home + np.array([dx, dy, dz, a, b, g])
    ik = kin.inverse(pose)
    # The kinematic round trip; at the box's corners with 8 mm of translation a universal
    # joint may exceed its 45-degree limit (then found is False but the loops close).
    assert ik.loops_closed, ik.reason
    assert ik.found or "universal joint" in ik.reason or "spherical joint" in ik.reason
    assert ik.residual <= 1e-10
    fk = kin.forward(ik.servo_angles)
    assert fk.found, fk.reason
    assert fk.residual <= 1e-10
    assert np.max(np.abs(fk.pose - pose)) <= 1e-9


@given(a=tilt, b=tilt, dq=st.lists(st.floats(-0.03, 0.03), min_size=6, max_size=6))
def test_fk_then_ik_returns_the_servo_angles(kin, home, a, b, dq):
    servo = kin.inverse(home + np.array([0, 0, 0, a, b, 0])).servo_angles + np.array(dq)
    fk = kin.forward(servo)
    assert fk.found, fk.reason
    ik = kin.inverse(fk.pose)
    assert ik.loops_closed
    assert np.max(np.abs(ik.servo_angles - servo)) <= 1e-9


def test_servo_angles_that_cannot_assemble_are_not_found(kin, params, home):
    """One servo raised alone by 0.25 rad: no plate pose closes the six loops."""
    from scipy.optimize import least_squares

    servo = np.array([0, 0, 0, 0, 0, 0.25])
    fk = kin.forward(servo)
    assert not fk.found and fk.reason
    assert np.all(np.isfinite(fk.pose))

    def rod_errors(pose):
        joints = geo.plate_points_in_base(params, pose[None])[0]
        return np.linalg.norm(joints - geo.arm_tips(params, servo), axis=1) - params.rod_length

    best = least_squares(rod_errors, home, xtol=1e-15, ftol=1e-15)  # independent solver
    assert np.max(np.abs(best.fun)) > 1e-5


def test_warm_start_gives_the_cold_result(kin, home):
    pose = home + np.array([0.002, -0.003, 0.001, 0.15, -0.12, 0.05])
    cold = kin.inverse(pose)
    near = kin.inverse(pose + np.array([0, 0, 0, 0.01, 0, 0]))
    warm = kin.inverse(pose, q_init=near.q)
    assert np.allclose(warm.servo_angles, cold.servo_angles, atol=1e-10)
    fk_cold = kin.forward(cold.servo_angles)
    fk_warm = kin.forward(cold.servo_angles, q_init=kin.forward(near.servo_angles).q)
    assert np.allclose(fk_cold.pose, fk_warm.pose, atol=1e-10)
    assert fk_warm.iterations <= fk_cold.iterations


def test_cold_fk_stays_in_the_home_assembly_mode(kin, params):
    """Cold starts from home over the whole operating box land on the generating pose."""
    rng = np.random.default_rng(7)
    for _ in range(150):
        pose = geo.home_pose(params) + np.r_[rng.uniform(-0.01, 0.01, 3),
                                             rng.uniform(-0.2, 0.2, 2), rng.uniform(-0.1, 0.1)]
        ik = kin.inverse(pose)
        fk = kin.forward(ik.servo_angles)
        assert fk.found and np.max(np.abs(fk.pose - pose)) < 1e-9


def test_constraint_jacobian_matches_finite_differences(stewart, kin):
    rng = np.random.default_rng(0)
    model = stewart.model
    for _ in range(3):
        q = pin.integrate(model, stewart.q_home, 0.05 * rng.standard_normal(model.nv))
        jac = kin.constraint_jacobian(q).copy()
        fd = np.zeros_like(jac)
        eps = 1e-7
        for k in range(model.nv):
            dv = np.zeros(model.nv)
            dv[k] = eps
            fd[:, k] = (kin.residual(pin.integrate(model, q, dv)).copy()
                        - kin.residual(pin.integrate(model, q, -dv)).copy()) / (2 * eps)
        assert np.max(np.abs(jac - fd)) < 1e-7


def test_platform_jacobian_matches_finite_differences_of_fk(kin, home):
    pose = home + np.array([0.003, 0.0, -0.002, 0.12, -0.08, 0.04])
    ik = kin.inverse(pose)
    jac = kin.platform_jacobian(ik.q)
    eps = 1e-6
    fd = np.zeros((6, 6))
    for i in range(6):
        e = np.zeros(6)
        e[i] = eps
        plus = kin.forward(ik.servo_angles + e, q_init=ik.q).pose
        minus = kin.forward(ik.servo_angles - e, q_init=ik.q).pose
        rot_plus = geo.rotation_matrix(*plus[3:])
        rot_minus = geo.rotation_matrix(*minus[3:])
        fd[:3, i] = (plus[:3] - minus[:3]) / (2 * eps)
        fd[3:, i] = pin.log3(rot_plus @ rot_minus.T) / (2 * eps)
    assert np.max(np.abs(jac - fd)) < 1e-7


def test_platform_jacobian_inverse_is_the_closed_form_leg_map(kin, params, home):
    """Independent check: servo rate = n . (v + w x r) / (n . dm/dq) per leg."""
    pose = home + np.array([0.0, 0.002, 0.0, -0.1, 0.05, 0.02])
    ik = kin.inverse(pose)
    jac = kin.platform_jacobian(ik.q)
    joints = geo.plate_points_in_base(params, pose[None])[0]
    q = ik.servo_angles
    tips = geo.arm_tips(params, q)
    u = geo.arm_directions(params)
    n = (joints - tips) / params.rod_length
    dm = params.arm_length * (-np.sin(q)[:, None] * u + np.cos(q)[:, None] * [0, 0, 1.0])
    r = joints - pose[:3]
    inverse = np.hstack([n, np.cross(r, n)]) / np.sum(n * dm, axis=1)[:, None]
    assert np.allclose(inverse @ jac, np.eye(6), atol=1e-9)


def test_condition_number_at_home_is_moderate(kin, stewart, params):
    cond = condition_number(kin.platform_jacobian(stewart.q_home), params.plate_joint_radius)
    assert 1 < cond < 30


def test_rotating_a_pose_by_120_degrees_permutes_the_servos(kin, home):
    pose = home + np.array([0.004, -0.002, 0.001, 0.12, -0.07, 0.03])
    rot = geo.rotation_matrix(0, 0, 2 * np.pi / 3)
    rotated = np.empty(6)
    rotated[:3] = rot @ pose[:3]
    rotated[3:] = geo.angles_from_rotation(rot @ geo.rotation_matrix(*pose[3:]) @ rot.T)
    q = kin.inverse(pose).servo_angles
    q_rot = kin.inverse(rotated).servo_angles
    assert np.allclose(q_rot, np.roll(q, 4), atol=1e-10)


def test_unreachable_pose_names_the_leg_and_the_gap(kin, params, home):
    high = home + np.array([0, 0, 0.05, 0, 0, 0])
    result = kin.inverse(high)
    assert not result.found and not result.loops_closed
    assert result.leg is not None and f"leg {result.leg}" in result.reason
    assert "mm" in result.reason
    assert np.all(np.isfinite(result.servo_angles))
    assert leg_reach(params, high)[result.leg - 1] > 0
    with pytest.raises(UnreachablePoseError):
        result.raise_if_not_found()


def test_servo_limit_is_reported(stewart, home):
    strict = Kinematics(stewart, SolverSettings())
    pose = home + np.array([0, 0, 0.0, 0.0, 0.0, 0.0])
    tight = stewart.params.with_changes(
        servo=replace(stewart.params.servo, angle_min=-0.05, angle_max=0.05))
    from stewart.model import build_model
    kin_tight = Kinematics(build_model(tight))
    tilted = pose + np.array([0, 0, 0, 0.2, 0, 0])
    result = kin_tight.inverse(tilted)
    assert not result.found and result.loops_closed and "outside its limits" in result.reason
    assert strict.inverse(tilted).found


@pytest.mark.parametrize("bad", [[0, 0, 0.08], [0, 0, np.nan, 0, 0, 0], [0, 0, 0.08, 0, 2, 0]])
def test_bad_pose_input(kin, bad):
    with pytest.raises(InputError):
        kin.inverse(bad)


def test_bad_warm_start(kin):
    with pytest.raises(InputError, match="q_init"):
        kin.forward(np.zeros(6), q_init=np.zeros(3))


def test_leg_reach_is_zero_inside_and_grows_outside(params, home):
    assert np.all(leg_reach(params, home) == 0)
    heights = [leg_reach(params, home + np.array([0, 0, dz, 0, 0, 0])).max()
               for dz in (0.05, 0.06, 0.07)]
    assert 0 < heights[0] < heights[1] < heights[2]


def test_servo_torques_balance_the_plate_weight_as_pinocchio_statics_says(params, home):
    """Independent truth: Pinocchio's generalized gravity of the open tree, with the loop
    constraint forces eliminated through the passive rows, gives the servo torques."""
    from dataclasses import replace as dc_replace

    from stewart.model import build_model

    light = dc_replace(params.crank, mass=1e-12)
    sm = build_model(params.with_changes(crank=light, rod=dc_replace(params.rod, mass=1e-12),
                                         cross=dc_replace(params.cross, mass=1e-12)))
    kin = Kinematics(sm)
    pose = home + np.array([0.004, -0.002, 0.003, 0.1, -0.15, 0.05])
    q = kin.inverse(pose).q
    model, data = sm.model, sm.model.createData()
    gravity = pin.computeGeneralizedGravity(model, data, q)
    jac = kin.constraint_jacobian(q)
    idx = sm.index
    # Static balance g = S^T tau + J^T lambda: passive and plate rows carry no actuator.
    passive = idx.fk_unknowns_v
    lam = np.linalg.solve(jac[:, passive].T, gravity[passive])
    tau_pinocchio = gravity[idx.servo_v] - jac[:, idx.servo_v].T @ lam
    # The plate's weight as a wrench about the plate origin, in the base frame.
    rot = geo.rotation_matrix(*pose[3:])
    com = rot @ np.array([0, 0, params.plate_surface_height - params.plate_thickness / 2])
    weight = np.array([0, 0, model.gravity.linear[2] * params.plate_mass])
    tau = kin.servo_torques(q, np.concatenate([weight, np.cross(com, weight)]))
    assert np.allclose(tau, tau_pinocchio, atol=1e-8 * np.max(np.abs(tau_pinocchio)) + 1e-12)


def test_cold_fk_at_the_box_corners_never_answers_from_another_mode(stewart, params, home):
    """At the extreme corners (tilt 0.16-0.2 rad on both axes, yaw, 6-8 mm on every axis),
    cold FK either returns the generating pose or refuses; it refuses only where that pose
    lies beyond a singularity from home (the FK Jacobian's determinant has the other sign)."""
    kin = Kinematics(stewart, SolverSettings(check_limits=False))
    idx = stewart.index

    def fk_sign(q):
        return np.sign(np.linalg.det(kin.constraint_jacobian(q)[:, idx.fk_unknowns_v]))

    home_sign = fk_sign(stewart.q_home)
    rng = np.random.default_rng(11)
    outcomes = {"found": 0, "refused": 0}
    for _ in range(60):
        offset = rng.choice([-1, 1], 6) * np.r_[0.008, 0.008, 0.008, 0.2, 0.2, 0.1]
        pose = home + offset * rng.uniform(0.8, 1.0, 6)
        ik = kin.inverse(pose)
        if not ik.loops_closed:
            continue
        fk = kin.forward(ik.servo_angles)
        if fk.found:
            assert np.max(np.abs(fk.pose - pose)) < 1e-7  # ill-conditioned corners: 1e-7
            outcomes["found"] += 1
        else:
            assert fk_sign(ik.q) != home_sign, fk.reason
            outcomes["refused"] += 1
    assert outcomes["found"] > 40
