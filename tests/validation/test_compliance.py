"""The compliance identification against independent truth.

Truth: the servo lag's ODE integrated by scipy (not the closed-form step response the
module convolves), synthetic records with a known compliance, and the full Pinocchio
model's own closed loop through ``stewart study servo-lag`` for the controllers' default.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from stewart.control.models.servo_lag import IDENTIFIED_LAG, ServoLag
from stewart.exceptions import InputError
from stewart.validation.compliance import (
    ComplianceRecord,
    closed_loop_record,
    compliance_regression,
    lag_prediction,
    static_sag,
)

DT = 0.005


def _integrated(lag: ServoLag, commanded: np.ndarray, dt: float) -> np.ndarray:
    """The lag's ODE under the held, delayed commands, integrated tick by tick (n, 2)."""
    n = len(commanded)
    out = np.empty((n, 2))

    def u_at(t: float, axis: int) -> float:
        k = int(np.floor((t - lag.delay) / dt + 1e-9))
        return 0.0 if k < 0 else commanded[min(k, n - 1), axis]

    for axis in range(2):
        def f(t, y, axis=axis):
            u = u_at(t, axis)
            if lag.order == 1:
                return [(u - y[0]) / lag.time_constant]
            wn, z = lag.natural_frequency, lag.damping_ratio
            return [y[1], wn * wn * (u - y[0]) - 2 * z * wn * y[1]]

        # breakpoints at every command's arrival: integrate piece by piece
        y = np.zeros(lag.order)
        t = 0.0
        edges = sorted({k * dt + lag.delay for k in range(n + 1)} | {k * dt for k in
                                                                    range(1, n + 1)})
        for edge in edges:
            if edge <= t:
                continue
            if edge > n * dt + 1e-12:
                break
            sol = solve_ivp(f, (t, edge), y, rtol=1e-11, atol=1e-13,
                            first_step=min(1e-4, edge - t))
            y, t = sol.y[:, -1], edge
            k = round(t / dt)
            if abs(t - k * dt) < 1e-12 and 1 <= k <= n:
                out[k - 1, axis] = y[0]
    return out


@pytest.mark.parametrize("lag", [IDENTIFIED_LAG,
                                 ServoLag(order=1, delay=0.0073, time_constant=0.012),
                                 ServoLag(order=2, delay=0.002, natural_frequency=90.0,
                                          damping_ratio=1.4)])
def test_lag_prediction_equals_the_integrated_ode(lag):
    rng = np.random.default_rng(3)
    commanded = np.cumsum(rng.normal(0, 0.01, (40, 2)), axis=0)
    np.testing.assert_allclose(lag_prediction(commanded, DT, lag),
                               _integrated(lag, commanded, DT), atol=1e-8)


@settings(max_examples=25, deadline=None)
@given(kappa=st.floats(-0.3, 0.3), offset=st.floats(-0.01, 0.01),
       seed=st.integers(0, 1000))
def test_regression_recovers_a_known_compliance(kappa, offset, seed):
    rng = np.random.default_rng(seed)
    n = 600
    commanded = np.cumsum(rng.normal(0, 0.004, (n, 2)), axis=0)
    ball = 0.05 * np.sin(np.linspace(0, 12, n))[:, None] * np.array([1.0, -0.7]) \
        + rng.normal(0, 0.002, (n, 2))
    actual = lag_prediction(commanded, DT) + np.column_stack(
        [kappa * ball[:, 0] + offset, -kappa * ball[:, 1] - offset])
    fit = compliance_regression(ComplianceRecord(DT, commanded, actual, ball))
    assert fit.kappa_beta == pytest.approx(kappa, abs=1e-9)
    assert fit.kappa_alpha == pytest.approx(kappa, abs=1e-9)
    np.testing.assert_allclose(fit.offset, [offset, -offset], atol=1e-10)
    np.testing.assert_allclose(fit.rms_after, 0.0, atol=1e-10)
    assert fit.samples == n - round(1.0 / DT)


def test_regression_ignores_what_the_ball_does_not_explain():
    rng = np.random.default_rng(0)
    n = 4000
    commanded = np.zeros((n, 2))
    ball = rng.normal(0, 0.03, (n, 2))
    actual = rng.normal(0, 0.002, (n, 2))        # plate noise independent of the ball
    fit = compliance_regression(ComplianceRecord(DT, commanded, actual, ball))
    assert abs(fit.kappa) < 0.005 and (fit.r_squared < 0.01).all()


def test_bad_records_are_refused():
    good = np.zeros((400, 2))
    with pytest.raises(InputError, match="commanded"):
        compliance_regression(ComplianceRecord(DT, np.zeros((400, 3)), good, good))
    with pytest.raises(InputError, match="actual"):
        bad = good.copy()
        bad[3, 1] = np.nan
        compliance_regression(ComplianceRecord(DT, good, bad, good))
    with pytest.raises(InputError, match="warmup"):
        compliance_regression(ComplianceRecord(DT, good, good, good), warmup=2.0)
    with pytest.raises(InputError, match="dt"):
        lag_prediction(good, 0.0)
    with pytest.raises(InputError, match="duration"):
        closed_loop_record(None, duration=0.5)          # type: ignore[arg-type]
    with pytest.raises(InputError, match="distances"):
        static_sag(None, distances=(0.2,))              # type: ignore[arg-type]


def test_servo_lag_study_finds_the_controllers_compliance(tmp_path, capsys):
    """``stewart study servo-lag`` on the full model: the default kappa within 15 %."""
    from stewart.cli import main
    from stewart.control.settings_file import PLATFORM_MODEL

    assert main(["study", "servo-lag", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "identification.json").read_text())
    assert summary["compliance_rad_m"] == pytest.approx(PLATFORM_MODEL.compliance, rel=0.15)
    for axis in ("beta", "alpha"):
        assert summary[f"compliance_{axis}_rad_m"] > 0       # towards the ball, both axes
    assert min(summary["compliance_r_squared"]) > 0.5
    # the sag grows faster than the load (the deadband): rad/m at 50 mm above 20 mm's
    (near, far) = summary["static_sag"]
    assert far["tilt_rad"] / far["distance_m"] > near["tilt_rad"] / near["distance_m"] > 0
    assert summary["lag_order_2"]["delay_s"] == pytest.approx(IDENTIFIED_LAG.delay, abs=5e-4)
    assert (tmp_path / "identification.png").stat().st_size > 10_000
    assert "compliance kappa" in capsys.readouterr().out
