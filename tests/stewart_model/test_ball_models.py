"""Ball-on-plate models against independent truth.

Truth used here: gravity resolved by hand, closed-form motions (plate spinning about its
x axis, the classic ball on a turntable), energy conservation, symmetry, the CasADi
symbolic solve of the Newton-Euler system, and a brute-force 6-DOF ball in the base frame
whose rolling-constraint force is solved at every step (written in this file).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stewart.ball import models as bm
from stewart.ball.derivation import eq14_coefficients, exact_function
from stewart.exceptions import InputError
from stewart.geometry import rotation_matrix

G = bm.G
R_BALL, H_BALL, M_BALL = 0.02, 0.035, 0.263
BALL = bm.BallParams(R_BALL, H_BALL, M_BALL)
K = 0.4


def still(alpha=0.0, beta=0.0, gamma=0.0, xyz=(0.0, 0.0, 0.1)):
    return bm.PlateMotion.still([*xyz, alpha, beta, gamma])


# ---------------------------------------------------------------------------------------
# Fixed tilt, at rest


@pytest.mark.parametrize("tilt", [0.03, -0.1, 0.2])
def test_fixed_tilt_at_rest_every_model(tilt):
    ball_xy = np.array([0.03, 0.0, -0.02, 0.0, 0.0])
    models = bm.standard_models(BALL)
    for axis in ("beta", "alpha"):
        motion = still(beta=tilt) if axis == "beta" else still(alpha=tilt)
        # Project convention: x_b'' = +5/7 g sin(beta), y_b'' = -5/7 g sin(alpha).
        row, sign = (1, 1.0) if axis == "beta" else (3, -1.0)
        other = 3 if row == 1 else 1
        want = sign * 5 / 7 * G * math.sin(tilt)
        for name in ("exact", "eq14_corrected"):
            d = models[name].rhs(0.0, ball_xy, motion)
            assert d[row] == pytest.approx(want, abs=1e-12), name
            assert d[other] == pytest.approx(0.0, abs=1e-12), name
            assert d[4] == 0.0
        lin = models["eq16"].rhs(0.0, ball_xy, motion)
        assert lin[row] == pytest.approx(sign * 5 / 7 * G * tilt, abs=1e-12)
        thesis_lin = bm.LinearBallModel("thesis").rhs(0.0, ball_xy, motion)
        assert thesis_lin[row] == pytest.approx(-lin[row], abs=1e-12)
        printed = models["eq14_printed"].rhs(0.0, ball_xy, motion)
        assert printed[row] == pytest.approx(-want, abs=1e-12)


def test_gravity_in_plate_frame_and_yaw_independence():
    # g_p = R^T [0, 0, -g] = [g sin b, -g sin a cos b, -g cos a cos b], whatever gamma.
    a, b = 0.12, -0.07
    for gamma in (0.0, 0.5, -1.2):
        d = bm.exact_rhs(np.zeros(5), still(a, b, gamma), BALL)
        assert d[1] == pytest.approx(5 / 7 * G * math.sin(b), abs=1e-12)
        assert d[3] == pytest.approx(-5 / 7 * G * math.sin(a) * math.cos(b), abs=1e-12)
        f = bm.contact_forces(np.zeros(5), still(a, b, gamma), BALL)
        assert f.normal == pytest.approx(M_BALL * G * math.cos(a) * math.cos(b), abs=1e-12)
        # Static rolling needs friction 2/7 of the tangential gravity.
        assert f.friction[0] == pytest.approx(-2 / 7 * M_BALL * G * math.sin(b), abs=1e-12)


# ---------------------------------------------------------------------------------------
# Closed-form motions


def test_plate_spinning_about_its_x_axis_closed_form():
    """alpha = w t, ball on the axis (y_b = 0): centripetal y, spin-driven oscillation in x.

    By hand: y_b'' = 5/7 (w^2 y_b - g sin(w t)) (solved with cosh/sinh and a particular
    sin); x_b'' = 2/7 r w omega_n with omega_n' = -w x_b' / r, an oscillation at
    w sqrt(2/7) (the rolling ball's angular momentum about the plate y axis is turned by
    the plate into spin about the normal).
    """
    w, x0, v0, wn0 = 1.5, 0.02, 0.05, 3.0
    t = np.linspace(0.0, 0.6, 61)

    def motion(tt):
        return bm.PlateMotion([0, 0, 0.1, w * tt, 0, 0], [0, 0, 0, w, 0, 0], np.zeros(6))

    lam_y, c = math.sqrt(5 / 7) * w, 5 / 7 * G
    amp = c / (w**2 + lam_y**2)
    y_closed = amp * np.sin(w * t) - amp * w / lam_y * np.sinh(lam_y * t)
    lam_x, a0 = math.sqrt(2 / 7) * w, 2 / 7 * R_BALL * w * wn0
    x_closed = x0 + v0 * np.sin(lam_x * t) / lam_x + a0 * (1 - np.cos(lam_x * t)) / lam_x**2
    state0 = np.array([x0, v0, 0.0, 0.0, wn0])
    for model in (bm.ExactBallModel(BALL), bm.Eq14CorrectedModel(BALL)):
        res = bm.simulate(model, motion, state0, t)
        assert res.success
        np.testing.assert_allclose(res.states[:, 2], y_closed, atol=1e-9)
        np.testing.assert_allclose(res.states[:, 0], x_closed, atol=1e-9)
        np.testing.assert_allclose(res.states[:, 4], wn0 - w * (res.states[:, 0] - x0) / R_BALL,
                                   atol=1e-8)
    # Eq. 14 as printed has no spin: its x_b moves uniformly.
    printed = bm.simulate(bm.Eq14PrintedModel(R_BALL), motion, state0, t)
    np.testing.assert_allclose(printed.states[:, 0], x0 + v0 * t, atol=1e-9)


def test_ball_on_turntable_circles_at_two_sevenths():
    """Classic result: on a level turntable spinning at W the ball centre's inertial
    velocity turns at 2/7 W (k W / (1 + k))."""
    big_w = 2.0
    t = np.linspace(0.0, 2.0, 41)

    def motion(tt):
        return bm.PlateMotion([0, 0, 0.1, 0, 0, big_w * tt], [0, 0, 0, 0, 0, big_w],
                              np.zeros(6))

    x0, y0, vx0, vy0 = 0.05, -0.02, 0.03, 0.01
    res = bm.simulate(bm.ExactBallModel(BALL), motion, np.array([x0, vx0, y0, vy0, 7.0]), t)
    lam = K / (1 + K) * big_w
    v_in = np.array([vx0 - big_w * y0, vy0 + big_w * x0])      # inertial velocity at 0
    s, c1 = np.sin(lam * t), 1 - np.cos(lam * t)
    c_in = np.array([x0, y0])[:, None] + np.array([s * v_in[0] - c1 * v_in[1],
                                                   c1 * v_in[0] + s * v_in[1]]) / lam
    g = big_w * t
    x_closed = np.cos(g) * c_in[0] + np.sin(g) * c_in[1]
    y_closed = -np.sin(g) * c_in[0] + np.cos(g) * c_in[1]
    np.testing.assert_allclose(res.states[:, 0], x_closed, atol=1e-9)
    np.testing.assert_allclose(res.states[:, 2], y_closed, atol=1e-9)
    np.testing.assert_allclose(res.states[:, 4], 7.0, atol=1e-12)   # spin about the normal


def test_translating_plate_fictitious_force():
    a = np.array([0.8, -1.3, 2.0])
    motion = bm.PlateMotion([0, 0, 0.1, 0, 0, 0], np.zeros(6), [*a, 0, 0, 0])
    state = np.array([0.04, 0.1, -0.03, -0.2, 5.0])
    d = bm.exact_rhs(state, motion, BALL)
    assert d[1] == pytest.approx(-5 / 7 * a[0], abs=1e-12)
    assert d[3] == pytest.approx(-5 / 7 * a[1], abs=1e-12)
    f = bm.contact_forces(state, motion, BALL)
    assert f.normal == pytest.approx(M_BALL * (G + a[2]), abs=1e-12)
    np.testing.assert_allclose(f.friction, 2 / 7 * M_BALL * a[:2], atol=1e-12)
    # On a tilted plate the acceleration is resolved in the plate frame.
    tilted = bm.PlateMotion([0, 0, 0.1, 0.1, -0.2, 0.3], np.zeros(6), [*a, 0, 0, 0])
    a_p = rotation_matrix(0.1, -0.2, 0.3).T @ a
    g_p = rotation_matrix(0.1, -0.2, 0.3).T @ [0, 0, -G]
    d = bm.exact_rhs(state, tilted, BALL)
    np.testing.assert_allclose(d[[1, 3]], 5 / 7 * (g_p[:2] - a_p[:2]), atol=1e-12)
    # Eq. 14 (printed and corrected) has no translation term at all.
    for model in (bm.Eq14PrintedModel(R_BALL), bm.Eq14CorrectedModel(BALL)):
        assert model.rhs(0.0, state, motion)[[1, 3]] == pytest.approx([0.0, 0.0], abs=1e-15)


def test_lift_off_detected():
    falling = bm.PlateMotion([0, 0, 0.1, 0, 0, 0], np.zeros(6), [0, 0, -1.2 * G, 0, 0, 0])
    f = bm.contact_forces(np.zeros(5), falling, BALL)
    assert f.normal < 0 and not f.in_contact
    assert f.required_friction_coefficient == math.inf


# ---------------------------------------------------------------------------------------
# Invariants


def test_energy_conserved_on_fixed_tilt():
    alpha, beta, gamma = 0.05, -0.08, 0.4
    motion = still(alpha, beta, gamma, xyz=(0.01, -0.02, 0.12))
    t = np.linspace(0.0, 1.5, 151)
    res = bm.simulate(bm.ExactBallModel(BALL), lambda _t: motion,
                      np.array([0.02, -0.15, 0.01, 0.25, 4.0]), t)
    s = res.states
    rot = rotation_matrix(alpha, beta, gamma)
    centre = np.array([0.01, -0.02, 0.12]) + (rot @ np.stack(
        [s[:, 0], s[:, 2], np.full(len(t), H_BALL)])).T
    v2 = s[:, 1] ** 2 + s[:, 3] ** 2
    spin2 = v2 / R_BALL**2 + s[:, 4] ** 2              # |Omega|^2, Omega = v / r + spin
    energy = 0.5 * M_BALL * v2 + 0.5 * K * M_BALL * R_BALL**2 * spin2 + M_BALL * G * centre[:, 2]
    assert np.ptp(energy) < 1e-10 * np.abs(energy).max()
    assert np.ptp(v2) > 0.01                             # it really moved


def random_kinematics(rng):
    rot = rotation_matrix(*rng.uniform(-0.4, 0.4, 3))
    return bm.PlateKinematics(rot, rng.normal(size=3) * 2, rng.normal(size=3) * 20,
                              rng.normal(size=3) * 3)


def test_mass_independence():
    rng = np.random.default_rng(1)
    heavy = bm.BallParams(R_BALL, H_BALL, 10 * M_BALL)
    f = exact_function()
    for _ in range(20):
        kin, state = random_kinematics(rng), rng.normal(size=5)
        np.testing.assert_array_equal(bm.exact_rhs(state, kin, BALL),
                                      bm.exact_rhs(state, kin, heavy))
        assert bm.contact_forces(state, kin, heavy).normal == pytest.approx(
            10 * bm.contact_forces(state, kin, BALL).normal, rel=1e-12)
        pose, pd, pdd = rng.normal(size=6) * 0.2, rng.normal(size=6), rng.normal(size=6) * 5
        light = f(state, pose, pd, pdd, [R_BALL, H_BALL, 0.01, K, G])[0]
        heavy_sym = f(state, pose, pd, pdd, [R_BALL, H_BALL, 7.0, K, G])[0]
        np.testing.assert_allclose(light.full(), heavy_sym.full(), rtol=1e-10, atol=1e-10)


def test_in_plane_symmetry_quarter_turn():
    """The same physics seen from a plate frame turned 90 deg about the normal."""
    rng = np.random.default_rng(2)
    quarter = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])   # Rz(90)
    for _ in range(20):
        kin, s = random_kinematics(rng), rng.normal(size=5)
        turned = bm.PlateKinematics(kin.rotation @ quarter, quarter.T @ kin.omega,
                                    quarter.T @ kin.omega_dot, quarter.T @ kin.accel)
        s_turned = np.array([s[2], s[3], -s[0], -s[1], s[4]])   # (x', y') = (y, -x)
        d, dt = bm.exact_rhs(s, kin, BALL), bm.exact_rhs(s_turned, turned, BALL)
        np.testing.assert_allclose(dt, [d[2], d[3], -d[0], -d[1], d[4]], atol=1e-12)


def test_spin_couples_when_the_normal_turns():
    motion = bm.PlateMotion([0, 0, 0.1, 0.05, 0.02, 0], [0, 0, 0, 1.0, -0.5, 0], np.zeros(6))
    base = np.array([0.01, 0.2, -0.02, 0.1, 0.0])
    spun = base + np.array([0, 0, 0, 0, 10.0])
    d0, d1 = bm.exact_rhs(base, motion, BALL), bm.exact_rhs(spun, motion, BALL)
    assert abs(d1[1] - d0[1]) > 1e-3 and abs(d1[3] - d0[3]) > 1e-3
    assert d0[4] != 0.0                       # spin is generated from no spin
    # ...and decouples when the plate only yaws.
    yaw = bm.PlateMotion([0, 0, 0.1, 0, 0, 0], [0, 0, 0, 0, 0, 2.0], np.zeros(6))
    assert bm.exact_rhs(spun, yaw, BALL)[[1, 3]] == pytest.approx(
        bm.exact_rhs(base, yaw, BALL)[[1, 3]], abs=1e-15)


# ---------------------------------------------------------------------------------------
# Cross-checks of the derivation


def test_closed_form_matches_casadi_newton_euler_solve():
    rng = np.random.default_rng(3)
    f = exact_function()
    ball_vec = [R_BALL, H_BALL, M_BALL, K, G]
    for _ in range(50):
        state = rng.normal(size=5) * [0.1, 0.5, 0.1, 0.5, 20]
        pose = rng.normal(size=6) * [0.01, 0.01, 0.1, 0.3, 0.3, 0.3]
        pd, pdd = rng.normal(size=6) * 3, rng.normal(size=6) * 30
        motion = bm.PlateMotion(pose, pd, pdd)
        sd, force = f(state, pose, pd, pdd, ball_vec)
        np.testing.assert_allclose(bm.exact_rhs(state, motion, BALL), sd.full().ravel(),
                                   rtol=1e-11, atol=1e-10)
        cf = bm.contact_forces(state, motion, BALL)
        np.testing.assert_allclose([*cf.friction, cf.normal], force.full().ravel(),
                                   rtol=1e-11, atol=1e-11)
        kin = bm.plate_kinematics(motion)
        np.testing.assert_array_equal(bm.exact_rhs(state, kin, BALL),
                                      bm.exact_rhs(state, motion, BALL))


def test_eq14_corrected_is_exact_under_assumptions_3_and_4():
    rng = np.random.default_rng(4)
    for _ in range(50):
        state = rng.normal(size=5) * [0.1, 0.5, 0.1, 0.5, 20]
        a, b, ad, bd, add, bdd = rng.normal(size=6) * [0.3, 0.3, 3, 3, 30, 30]
        motion = bm.PlateMotion([0, 0, 0.1, a, b, 0], [0, 0, 0, ad, bd, 0],
                                [0, 0, 0, add, bdd, 0])
        exact = bm.exact_rhs(state, motion, BALL)
        corrected = bm.eq14_corrected(state, a, b, ad, bd, add, bdd, R_BALL, H_BALL)
        np.testing.assert_allclose(corrected, exact[[1, 3, 4]], atol=1e-12)


def test_eq14_leading_order_coefficients():
    """The terms of docs/eq14_discrepancies.md, from the symbolic model."""
    c = 5 / 7
    for h in (H_BALL, R_BALL, 0.0):
        coeff = eq14_coefficients(R_BALL, h)
        want_x = {"beta": c * G, "beta_ddot": -c * (h + K * R_BALL), "beta_dot^2 x_b": c,
                  "alpha_dot beta_dot y_b": -2 * c, "alpha_dot^2 x_b": 0, "alpha_ddot": 0,
                  "x_b": 0}
        want_y = {"alpha": -c * G, "alpha_ddot": c * (h + K * R_BALL), "alpha_dot^2 y_b": c,
                  "alpha_dot beta_dot x_b": 0, "beta_dot^2 y_b": 0, "beta_ddot": 0, "y_b": 0}
        for term, value in want_x.items():
            assert coeff["x_b''"][term] == pytest.approx(value, abs=1e-9), term
        for term, value in want_y.items():
            assert coeff["y_b''"][term] == pytest.approx(value, abs=1e-9), term
    # With the thesis's own pivot (h = r) the beta'' coefficient is -r, not +2/7 r.
    assert eq14_coefficients(R_BALL, R_BALL)["x_b''"]["beta_ddot"] == pytest.approx(-R_BALL)


def test_eq14_printed_formula():
    state = np.array([0.03, 0.0, -0.04, 0.0])
    a, b, ad, bd, add, bdd = 0.1, -0.05, 0.7, -0.4, 3.0, -2.0
    got = bm.eq14_printed(state, a, b, ad, bd, add, bdd, R_BALL)
    x, y = 0.03, -0.04
    want_x = 5 / 7 * (2 / 5 * bdd * R_BALL + bd**2 * x - ad * bd * y - G * math.sin(b))
    want_y = 5 / 7 * (2 / 5 * add * R_BALL + ad**2 * y - ad * bd * x
                      + G * math.cos(b) * math.sin(a))
    np.testing.assert_allclose(got, [want_x, want_y], rtol=1e-15)


# ---------------------------------------------------------------------------------------
# Linear models


def test_eq16_printed_vs_corrected():
    printed, fixed = bm.eq16_as_printed(), bm.eq16("thesis")
    diff = np.argwhere(printed.A != fixed.A)
    assert sorted(map(tuple, diff)) == [(2, 2), (2, 3)]
    assert printed.A[2, 2] == 1 and printed.A[2, 3] == 0 and fixed.A[2, 3] == 1
    np.testing.assert_array_equal(printed.B[:, ::-1], fixed.B)   # columns swapped
    np.testing.assert_array_equal(printed.C, fixed.C)
    np.testing.assert_array_equal(printed.D, fixed.D)
    b = 5 / 7 * G
    np.testing.assert_allclose(fixed.B, [[0, 0], [-b, 0], [0, 0], [0, b]])
    np.testing.assert_allclose(bm.eq16("project").B, -fixed.B)
    assert fixed.A.shape == (4, 4) and fixed.C.shape == (2, 4) and fixed.D.shape == (2, 2)


def test_eq21_and_disturbance_matrices():
    for signs in bm.SIGNS:
        ss16, ss21 = bm.eq16(signs), bm.eq21(signs)
        assert ss21.A.shape == (6, 6) and ss21.B.shape == (6, 2) and ss21.C.shape == (2, 6)
        x = np.array([0.01, 0.2, -0.03, 0.1, 0.05, -0.02])
        u = np.array([0.3, -0.7])
        dx = ss21.A @ x + ss21.B @ u
        np.testing.assert_allclose(dx[:4], ss16.A @ x[:4] + ss16.B @ x[4:])
        np.testing.assert_allclose(dx[4:], u)
        np.testing.assert_array_equal(ss21.C[:, :4], ss16.C)
        bd21, cd21 = bm.disturbance_matrices(signs, "eq21")
        bd16, cd16 = bm.disturbance_matrices(signs, "eq16")
        assert bd21.shape == (6, 2) and cd21.shape == (2, 2) and not cd21.any()
        np.testing.assert_array_equal(bd21[:4], bd16)
        np.testing.assert_array_equal(bd16, ss16.B)        # d enters like the angles
        assert not bd21[4:].any() and not cd16.any()
    printed_bd, printed_cd = bm.disturbance_matrices_as_printed()
    np.testing.assert_array_equal(printed_bd, bm.eq16("thesis").B)
    assert printed_cd.shape == (2, 4)
    # Project signs: the ball accelerates toward +x for beta > 0.
    assert bm.eq16("project").B[1, 0] > 0 and bm.eq16("project").B[3, 1] < 0


def test_linear_model_is_the_linearisation_of_the_exact_one():
    eps = 1e-6
    d = bm.exact_rhs(np.zeros(5), still(alpha=eps, beta=-2 * eps), BALL)
    lin = bm.LinearBallModel("project").rhs(0.0, np.zeros(5), still(alpha=eps, beta=-2 * eps))
    np.testing.assert_allclose(d[[1, 3]], lin[[1, 3]], rtol=1e-9)


def test_bad_arguments():
    with pytest.raises(InputError):
        bm.eq16("left-handed")
    with pytest.raises(InputError):
        bm.disturbance_matrices("project", "eq99")
    with pytest.raises(InputError):
        bm.PlateMotion(np.zeros(5), np.zeros(6), np.zeros(6))
    with pytest.raises(InputError):
        bm.BallParams(radius=-1.0, height=0.0, mass=1.0)
    with pytest.raises(InputError):
        bm.simulate(bm.ExactBallModel(BALL), lambda t: still(), np.zeros(4), [0.0, 1.0])


def test_platform_params_and_rk4(params):
    ball = bm.BallParams.from_platform(params)
    assert ball.height == pytest.approx(params.plate_surface_height + params.ball_radius)
    motion = smooth_motion(np.random.default_rng(5))
    t = np.linspace(0.0, 0.5, 101)
    state0 = np.array([0.01, 0.0, 0.02, -0.1, 0.0])
    model = bm.standard_models(params)["exact"]
    ref = bm.simulate(model, motion, state0, t)
    rk4 = bm.simulate(model, motion, state0, t, method="rk4", rk4_substeps=4)
    np.testing.assert_allclose(rk4.states, ref.states, atol=1e-7)


# ---------------------------------------------------------------------------------------
# Brute force: a free 6-DOF ball in the base frame with the rolling constraint force
# solved at every step, against the reduced model.


def smooth_motion(rng):
    """A random smooth plate motion: sums of sines on all six pose coordinates."""
    amp = rng.uniform(0.3, 1.0, (6, 3)) * np.array([0.004, 0.004, 0.004, 0.06, 0.06, 0.1])[:, None]
    freq = rng.uniform(0.5, 2.5, (6, 3)) * 2 * np.pi
    phase = rng.uniform(0, 2 * np.pi, (6, 3))
    offset = np.array([0.002, -0.003, 0.12, 0.02, -0.03, 0.1])

    def motion(t):
        arg = freq * t + phase
        return bm.PlateMotion(offset + (amp * np.sin(arg)).sum(1),
                              (amp * freq * np.cos(arg)).sum(1),
                              (-amp * freq**2 * np.sin(arg)).sum(1))
    return motion


def skew(v):
    return np.array([[0, -v[2], v[1]], [v[2], 0, -v[0]], [-v[1], v[0], 0]])


def base_frame_kinematics(m):
    """R, omega, omega' in the base frame, from the factors of R = Rz Ry Rx."""
    a, b, c = m.pose[3:]
    ad, bd, cd = m.pose_dot[3:]
    add, bdd, cdd = m.pose_ddot[3:]
    rz, rzy = rotation_matrix(0, 0, c), rotation_matrix(0, b, c)
    e_x, e_y, e_z = np.eye(3)
    u_b, u_a = rz @ e_y, rzy @ e_x                 # axes of beta and alpha in the base
    w_zy = cd * e_z + bd * u_b                     # angular velocity of Rz Ry
    w = w_zy + ad * u_a
    w_dot = (cdd * e_z + bdd * u_b + bd * np.cross(cd * e_z, u_b) + add * u_a
             + ad * np.cross(w_zy, u_a))
    return rotation_matrix(a, b, c), w, w_dot


def brute_force_rhs(t, s, motion_fn):
    c, v, spin = s[0:3], s[3:6], s[6:9]
    m = motion_fn(t)
    rot, w, wd = base_frame_kinematics(m)
    o, od, odd = m.pose[:3], m.pose_dot[:3], m.pose_ddot[:3]
    n = rot[:, 2]
    nd = np.cross(w, n)
    inertia = K * M_BALL * R_BALL**2
    # Contact point of the ball moves with the plate: v - r spin x n = o' + w x (c - r n - o).
    # Its time derivative, linear in (v', spin'), gives the constraint on the accelerations.
    rhs = (R_BALL * np.cross(spin, nd) + odd + np.cross(wd, c - R_BALL * n - o)
           + np.cross(w, v - R_BALL * nd - od))
    gravity = np.array([0.0, 0.0, -G])
    lhs = np.eye(3) / M_BALL + R_BALL**2 / inertia * (np.eye(3) - np.outer(n, n))
    force = np.linalg.solve(lhs, rhs - gravity)
    return np.concatenate([v, gravity + force / M_BALL, -R_BALL / inertia * np.cross(n, force)])


def test_reduced_model_against_brute_force_newton_euler():
    rng = np.random.default_rng(7)
    motion_fn = smooth_motion(rng)
    state0 = np.array([0.02, -0.05, -0.01, 0.08, 6.0])
    t = np.linspace(0.0, 1.5, 31)
    reduced = bm.simulate(bm.ExactBallModel(BALL), motion_fn, state0, t, rtol=1e-11,
                          atol=1e-13)

    m0 = motion_fn(0.0)
    rot, w, _ = base_frame_kinematics(m0)
    rho = np.array([state0[0], state0[2], H_BALL])
    w_p = rot.T @ w
    c0 = m0.pose[:3] + rot @ rho
    v0 = m0.pose_dot[:3] + np.cross(w, rot @ rho) + rot @ [state0[1], state0[3], 0]
    spin0 = rot @ [w_p[0] - state0[3] / R_BALL, w_p[1] + state0[1] / R_BALL, state0[4]]
    sol = solve_ivp(brute_force_rhs, (0, t[-1]), np.concatenate([c0, v0, spin0]),
                    method="DOP853", t_eval=t, rtol=1e-11, atol=1e-13, args=(motion_fn,))
    assert sol.success
    moved = 0.0
    for i, ti in enumerate(t):
        m = motion_fn(ti)
        rot, w, _ = base_frame_kinematics(m)
        c, v, spin = sol.y[0:3, i], sol.y[3:6, i], sol.y[6:9, i]
        rho = rot.T @ (c - m.pose[:3])
        rho_dot = rot.T @ (v - m.pose_dot[:3] - np.cross(w, c - m.pose[:3]))
        got = np.array([rho[0], rho_dot[0], rho[1], rho_dot[1], rot[:, 2] @ spin])
        np.testing.assert_allclose(reduced.states[i], got, atol=1e-8, err_msg=f"t={ti}")
        assert rho[2] == pytest.approx(H_BALL, abs=1e-9)
        moved = max(moved, np.abs(got[[0, 2]] - state0[[0, 2]]).max())
        # Contact force: the brute force's constraint force, in plate components.
        bf_force = M_BALL * (brute_force_rhs(ti, sol.y[:, i], motion_fn)[3:6] - [0, 0, -G])
        cf = bm.contact_forces(reduced.states[i], m, BALL)
        np.testing.assert_allclose([*cf.friction, cf.normal], rot.T @ bf_force, atol=1e-6)
    assert moved > 0.01
