"""The configuration-space chart of the RK4 integrator against Pinocchio's own Lie groups."""

import numpy as np
import pinocchio as pin
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart import fastpath
from stewart.dynamics.integrators import (
    ConfigurationChart,
    quaternion_exp,
    quaternion_matrix,
    quaternion_multiply,
    right_jacobian_inverse_apply,
)

vectors = st.lists(st.floats(-2.0, 2.0), min_size=3, max_size=3).map(np.array)
small = st.lists(st.floats(-1e-3, 1e-3), min_size=3, max_size=3).map(np.array)


@given(vectors, vectors)
def test_quaternion_helpers_match_pinocchio(a, b):
    qa, qb = quaternion_exp(a), quaternion_exp(b)
    assert np.allclose(quaternion_matrix(qa), pin.exp3(a), atol=1e-12)
    product = quaternion_matrix(quaternion_multiply(qa, qb))
    assert np.allclose(product, pin.exp3(a) @ pin.exp3(b), atol=1e-12)


@given(st.one_of(vectors, small), vectors)
def test_right_jacobian_inverse_undoes_the_right_jacobian(theta, omega):
    """``exp(theta + d) = exp(theta) exp(J_r d)``: Pinocchio's Jexp3 is J_r."""
    back = right_jacobian_inverse_apply(theta, pin.Jexp3(theta) @ omega)
    assert np.allclose(back, omega, atol=1e-9 * (1 + np.linalg.norm(omega)))


def test_chart_rate_is_the_derivative_of_the_chart(stewart):
    """d/dt configuration(q0, x + t u) at t = 0 is the velocity v with u = rate(x, v)."""
    chart = ConfigurationChart(stewart)
    model = stewart.model
    rng = np.random.default_rng(1)
    q0 = pin.integrate(model, stewart.q_home, 0.3 * rng.normal(size=model.nv))
    x = 0.4 * rng.normal(size=model.nv)
    v = rng.normal(size=model.nv)
    _, rotations = chart.configuration(q0, x)
    u = chart.rate(x, rotations, v)
    eps = 1e-6
    plus, _ = chart.configuration(q0, x + eps * u)
    minus, _ = chart.configuration(q0, x - eps * u)
    numeric = pin.difference(model, minus, plus) / (2 * eps)   # velocity at q, local
    assert np.allclose(numeric, v, atol=1e-6)
    assert np.allclose(chart.configuration(q0, np.zeros(model.nv))[0], q0)


def test_chart_agrees_with_pinocchio_for_rotations_and_joint_angles(stewart):
    """Without translation Pinocchio's SE(3) exponential and the chart agree."""
    chart = ConfigurationChart(stewart)
    model, idx = stewart.model, stewart.index
    rng = np.random.default_rng(2)
    q0 = pin.integrate(model, stewart.q_home, 0.3 * rng.normal(size=model.nv))
    x = 0.5 * rng.normal(size=model.nv)
    x[idx.plate_v[:3]] = x[idx.ball_v[:3]] = 0.0
    assert np.allclose(chart.configuration(q0, x)[0], pin.integrate(model, q0, x), atol=1e-12)


@pytest.mark.skipif(fastpath.FAST is None, reason=f"C fast path {fastpath.status()}")
@given(st.integers(0, 2**16), st.sampled_from([1e-9, 1e-4, 0.3, 2.0]))
def test_chart_stage_in_c_is_the_numpy_arithmetic(stewart, seed, scale):
    """The C fast path's chart_stage against configuration() and rate() (to rounding),
    small rotations (the series branches) included; and it checks its arguments."""
    chart = ConfigurationChart(stewart)
    model = stewart.model
    rng = np.random.default_rng(seed)
    q0 = pin.integrate(model, stewart.q_home, 0.3 * rng.normal(size=model.nv))
    x, v = scale * rng.normal(size=model.nv), rng.normal(size=model.nv)
    q_fast, u_fast = chart.stage(q0, x, v)
    q, rotations = chart.configuration(q0, x)
    assert np.allclose(q_fast, q, rtol=0, atol=1e-14)
    assert np.allclose(u_fast, chart.rate(x, rotations, v), rtol=1e-13, atol=1e-13)
    with pytest.raises(ValueError, match="nv"):
        fastpath.FAST.chart_stage(q0, x, v[:-1], np.empty_like(q0), np.empty_like(v),
                                  *chart._fast_layout)
    with pytest.raises(ValueError, match="free-flyer outside"):
        fastpath.FAST.chart_stage(q0, x, v, np.empty_like(q0), np.empty_like(v),
                                  *chart._fast_layout[:3], np.array([40.0, 0.0]),
                                  np.array([0.0, 6.0]), 2)
