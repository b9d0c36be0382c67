import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from stewart import geometry as geo
from stewart.kinematics.analytic import CorrectedIK, Variant, analytic_ik

tilt = st.floats(-0.2, 0.2)
shift = st.floats(-0.008, 0.008)


@given(dx=shift, dy=shift, dz=shift, a=tilt, b=tilt, g=st.floats(-0.15, 0.15))
def test_corrected_eq6_agrees_with_pinocchio(kin, params, home, dx, dy, dz, a, b, g):
    pose = home + np.array([dx, dy, dz, a, b, g])
    ik = kin.inverse(pose)
    result = analytic_ik(params, pose)
    assert ik.found and result.found[0]
    assert np.max(np.abs(result.servo_angles[0] - ik.servo_angles)) < 1e-9


def test_both_branches_close_the_loop_but_only_the_corrected_one_is_home(params, home):
    """Independent closed-form check: |p_i - m_i(q_i)| = d for both solutions of eq. 36."""
    pose = home + np.array([0, 0, 0, 0.1, -0.05, 0])
    joints = geo.plate_points_in_base(params, pose[None])[0]
    for variant in (Variant.CORRECTED, Variant.LENGTH_FIXED):
        q = analytic_ik(params, pose, variant).servo_angles[0]
        rods = joints - geo.arm_tips(params, q)
        assert np.allclose(np.linalg.norm(rods, axis=1), params.rod_length, atol=1e-12)
    corrected = analytic_ik(params, home, Variant.CORRECTED).servo_angles[0]
    swapped = analytic_ik(params, home, Variant.LENGTH_FIXED).servo_angles[0]
    assert np.allclose(corrected, 0, atol=1e-12)
    assert np.all(np.abs(swapped) > 1.0)  # the arm folded back


def test_printed_eq6_is_wrong_as_the_thesis_prints_it(params, home):
    printed = analytic_ik(params, home, Variant.AS_PRINTED)
    # |l|^4 instead of |l|^2: at home most legs have |c/R| > 1 or a wrong angle.
    q = printed.servo_angles[0]
    assert not printed.found[0] or np.nanmax(np.abs(q)) > 1.0


def test_vectorised_matches_one_by_one(params, home):
    rng = np.random.default_rng(2)
    poses = home + np.c_[rng.uniform(-0.005, 0.005, (20, 3)), rng.uniform(-0.2, 0.2, (20, 3))]
    batch = analytic_ik(params, poses).servo_angles
    single = np.array([analytic_ik(params, p).servo_angles[0] for p in poses])
    assert np.array_equal(batch, single)


def test_unreachable_is_said_clearly(params, home):
    far = home + np.array([0, 0, 0.06, 0, 0, 0])
    result = analytic_ik(params, np.vstack([home, far]))
    assert list(result.found) == [True, False]
    reasons = result.reasons(params)
    assert reasons[0] == "" and "cannot close" in reasons[1] and "> 1" in reasons[1]
    assert np.all(np.isnan(result.servo_angles[1][~result.leg_found[1]]))


@given(dx=st.floats(-0.03, 0.03), dy=st.floats(-0.03, 0.03), dz=st.floats(-0.03, 0.03),
       a=st.floats(-0.5, 0.5), b=st.floats(-0.5, 0.5), g=st.floats(-0.4, 0.4))
def test_single_pose_solver_equals_the_batch_formula(params, dx, dy, dz, a, b, g):
    """CorrectedIK (the loop's fast path) = analytic_ik, reachable or not."""
    pose = geo.home_pose(params) + np.array([dx, dy, dz, a, b, g])
    batch = analytic_ik(params, pose)
    fast = CorrectedIK(params).servo_angles(pose)
    if batch.found[0]:
        np.testing.assert_allclose(fast, batch.servo_angles[0], atol=1e-12)
    else:
        assert fast is None
