"""The servo lag the controllers use against a fresh identification on the full model.

Truth: the full Pinocchio model's own plate-angle steps (servo model, linkage, ball), fitted
again; and the fit itself on a synthetic response of known parameters.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.control.models.servo_lag import IDENTIFIED_LAG, IDENTIFIED_LAG_FIRST_ORDER
from stewart.exceptions import InputError
from stewart.validation.identification import LagFit, StepResponse, fit_lag


def _synthetic(order: int, params: np.ndarray) -> list[StepResponse]:
    t = np.arange(0, 0.061, 0.001)
    nan = float("nan")
    fit = LagFit(order, params[0], params[1], params[2] if order == 1 else nan,
                 params[2] if order == 2 else nan, params[3] if order == 2 else nan,
                 0.0, 0.0, 1)
    return [StepResponse("beta", a, t, a * fit.response(t), 0 * t) for a in (0.01, -0.02)]


@pytest.mark.parametrize("order, params", [(1, np.array([0.006, 1.02, 0.013])),
                                           (2, np.array([0.004, 0.98, 130.0, 0.9]))])
def test_fit_recovers_known_lags(order, params):
    fit = fit_lag(_synthetic(order, params), order)
    got = np.array([fit.delay, fit.gain] + ([fit.time_constant] if order == 1 else
                                           [fit.natural_frequency, fit.damping_ratio]))
    np.testing.assert_allclose(got, params, rtol=2e-3)
    assert fit.rms_percent < 0.05


def test_fit_refuses_bad_input():
    with pytest.raises(InputError):
        fit_lag([], 2)
    with pytest.raises(InputError):
        fit_lag(_synthetic(1, np.array([0.006, 1.0, 0.01])), 3)


def test_identified_defaults_match_a_fresh_identification():
    from stewart.model import build_model
    from stewart.params import load_params
    from stewart.validation.identification import identify_servo_lag

    ident = identify_servo_lag(build_model(load_params()))
    second, first = ident.second, ident.first
    assert second.delay == pytest.approx(IDENTIFIED_LAG.delay, abs=0.5e-3)
    assert second.natural_frequency == pytest.approx(IDENTIFIED_LAG.natural_frequency,
                                                     rel=0.1)
    assert second.damping_ratio == pytest.approx(IDENTIFIED_LAG.damping_ratio, rel=0.1)
    assert first.delay == pytest.approx(IDENTIFIED_LAG_FIRST_ORDER.delay, abs=0.5e-3)
    assert first.time_constant == pytest.approx(IDENTIFIED_LAG_FIRST_ORDER.time_constant,
                                                rel=0.1)
    assert second.rms_percent < 8.0 and ident.best is second
    assert 4.0 < ident.plate_rate_limit < 8.0
