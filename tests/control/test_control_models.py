"""Discrete ball models against closed forms, exact integration and rank tests.

Truth: the ZOH of a double (eq. 16) or triple (eq. 21, the angle ramps) integrator in closed
form, scipy's ODE solver on the continuous model, and hand-made (un)detectable pairs.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from stewart.ball import models as bm
from stewart.control.models import discrete
from stewart.control.models import thesis as cm
from stewart.exceptions import InputError

B_GAIN = 5.0 / 7.0 * bm.G


@pytest.mark.parametrize("Ts", [0.005, 0.02, 0.1])
@pytest.mark.parametrize("signs", ["project", "thesis"])
def test_angle_input_model_is_the_zoh_double_integrator(Ts, signs):
    m = cm.angle_input_model(Ts, signs)
    b = B_GAIN if signs == "project" else -B_GAIN
    ad = np.array([[1.0, Ts], [0.0, 1.0]])
    bd = np.array([[Ts**2 / 2], [Ts]])
    for rows, gain, col in (([0, 1], b, 0), ([2, 3], -b, 1)):
        np.testing.assert_allclose(m.A[np.ix_(rows, rows)], ad, atol=1e-15)
        np.testing.assert_allclose(m.B[rows, col], gain * bd[:, 0], rtol=1e-12)
        np.testing.assert_allclose(m.B[rows, 1 - col], 0.0, atol=1e-15)
    np.testing.assert_allclose(m.A[np.ix_([0, 1], [2, 3])], 0.0, atol=1e-15)
    # the disturbance is an angle offset: it enters exactly like the input
    np.testing.assert_allclose(m.Bd, m.B, atol=1e-15)
    np.testing.assert_array_equal(m.Cd, np.zeros((2, 2)))
    np.testing.assert_array_equal(m.C, [[1, 0, 0, 0], [0, 0, 1, 0]])
    assert m.state_names == ("x_b", "x_b_dot", "y_b", "y_b_dot")
    assert m.input_names == ("beta", "alpha") and m.signs == signs


@pytest.mark.parametrize("Ts", [0.005, 0.05])
def test_rate_input_model_is_the_zoh_triple_integrator(Ts):
    m = cm.rate_input_model(Ts)
    b = B_GAIN
    # x axis: [x, x', beta] with input beta'; the angle ramps over the tick
    a3 = np.array([[1, Ts, b * Ts**2 / 2], [0, 1, b * Ts], [0, 0, 1]])
    b3 = np.array([b * Ts**3 / 6, b * Ts**2 / 2, Ts])
    ix = [0, 1, 4]
    np.testing.assert_allclose(m.A[np.ix_(ix, ix)], a3, rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.B[ix, 0], b3, rtol=1e-12)
    iy = [2, 3, 5]
    np.testing.assert_allclose(m.A[np.ix_(iy, iy)], a3 * [[1, 1, -1], [1, 1, -1], [1, 1, 1]],
                               rtol=1e-12, atol=1e-15)
    np.testing.assert_allclose(m.B[iy, 1], b3 * [-1, -1, 1], rtol=1e-12)
    # d enters like the angle states (their columns of A), C_d = 0
    np.testing.assert_allclose(m.Bd[:, 0], m.A[:, 4] - np.eye(6)[:, 4], atol=1e-15)
    np.testing.assert_allclose(m.Bd[:, 1], m.A[:, 5] - np.eye(6)[:, 5], atol=1e-15)
    np.testing.assert_array_equal(m.Bd[4:], 0.0)
    np.testing.assert_array_equal(m.Cd, 0.0)


def test_angle_model_step_matches_the_ode_with_held_input():
    Ts = 0.005
    m = cm.angle_input_model(Ts)
    ss = bm.eq16("project")
    bd_c, _ = bm.disturbance_matrices("project", "eq16")
    x0 = np.array([0.03, -0.2, -0.05, 0.4])
    u, d = np.array([0.07, -0.12]), np.array([0.01, 0.02])
    sol = solve_ivp(lambda t, x: ss.A @ x + ss.B @ u + bd_c @ d, (0, Ts), x0, rtol=1e-12,
                    atol=1e-14)
    np.testing.assert_allclose(m.step(x0, u, d), sol.y[:, -1], atol=1e-12)
    np.testing.assert_allclose(m.output(x0, d), x0[[0, 2]], atol=0)


def test_augmented_model_structure():
    base = cm.angle_input_model()
    aug = cm.augmented(base)
    assert aug.n == 6 and aug.m == 2 and aug.p == 2 and aug.n_d == 0
    np.testing.assert_array_equal(aug.A[:4, :4], base.A)
    np.testing.assert_array_equal(aug.A[:4, 4:], base.Bd)
    np.testing.assert_array_equal(aug.A[4:], np.hstack([np.zeros((2, 4)), np.eye(2)]))
    np.testing.assert_array_equal(aug.B, np.vstack([base.B, np.zeros((2, 2))]))
    np.testing.assert_array_equal(aug.C, np.hstack([base.C, base.Cd]))
    assert aug.state_names[4:] == ("d_beta", "d_alpha") and aug.source == "eq23(eq16)"
    # a constant d drives the ball exactly like an offset of the angles
    xi = np.array([0.01, 0.1, -0.02, 0.0, 0.05, -0.03])
    u = np.array([0.02, 0.04])
    np.testing.assert_allclose(aug.step(xi, u)[:4], base.step(xi[:4], u + xi[4:]), atol=1e-15)
    with pytest.raises(InputError, match="n_d"):
        cm.augmented(aug)


def test_augmented_models_detectability():
    aug16 = cm.augmented(cm.angle_input_model())
    assert cm.is_observable(aug16.A, aug16.C) and cm.is_detectable(aug16.A, aug16.C)
    assert np.linalg.matrix_rank(cm.observability_matrix(aug16.A, aug16.C)) == 6
    cm.check_detectable(aug16)
    # eq. 21 augmented, only the ball measured: beta and d_beta are indistinguishable
    aug21 = cm.augmented(cm.rate_input_model())
    assert not cm.is_detectable(aug21.A, aug21.C)
    np.testing.assert_allclose(cm.unobservable_eigenvalues(aug21.A, aug21.C), [1.0])
    obs = cm.observability_matrix(aug21.A, aug21.C)
    assert np.linalg.matrix_rank(obs) == 6
    null = np.linalg.svd(obs)[2][-2:]             # the two unobservable directions
    for direction in ([0, 0, 0, 0, 1, 0, -1, 0], [0, 0, 0, 0, 0, 1, 0, -1]):
        v = np.array(direction, float) / np.sqrt(2)
        assert np.linalg.norm(null @ v) == pytest.approx(1.0, abs=1e-9)
    with pytest.raises(InputError, match="not detectable"):
        cm.check_detectable(aug21)
    # with the (known) plate angles as outputs it is observable
    aug21m = cm.augmented(cm.rate_input_model(measure_angles=True))
    assert aug21m.p == 4 and cm.is_observable(aug21m.A, aug21m.C)


def test_pbh_test_on_hand_made_pairs():
    c = np.array([[1.0, 0.0]])
    assert not cm.is_detectable(np.diag([0.5, 1.0]), c)       # unstable mode unseen
    assert cm.is_detectable(np.diag([1.0, 0.5]), c)           # stable mode unseen
    assert not cm.is_observable(np.diag([1.0, 0.5]), c)
    jordan = np.array([[1.0, 1.0], [0.0, 1.0]])               # a double integrator
    assert cm.is_observable(jordan, c)
    assert not cm.is_detectable(jordan, np.array([[0.0, 1.0]]))


def test_discrete_model_validation():
    m = cm.angle_input_model()
    with pytest.raises(InputError, match="Ts"):
        cm.angle_input_model(0.0)
    with pytest.raises(InputError, match="Ts"):
        discrete.DiscreteModel(m.A, m.B, m.C, m.Bd, m.Cd, -1.0, m.state_names, m.input_names,
                         m.output_names, m.disturbance_names)
    with pytest.raises(InputError, match=r"B has shape \(4, 3\)"):
        discrete.DiscreteModel(m.A, np.zeros((4, 3)), m.C, m.Bd, m.Cd, 0.005, m.state_names,
                         m.input_names, m.output_names, m.disturbance_names)
    with pytest.raises(InputError, match="signs"):
        cm.angle_input_model(signs="left")
    with pytest.raises(ValueError, match="read-only"):
        m.A[0, 0] = 2.0
