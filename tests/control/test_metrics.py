import numpy as np
import pytest

from stewart.control.metrics import normalised_mse, step_metrics
from stewart.exceptions import InputError


def test_first_order_step_has_the_textbook_figures():
    tau = 0.1
    t = np.linspace(0, 2, 20001)
    y = 1 - np.exp(-t / tau)
    m = step_metrics(t, y, final=1.0)
    assert m.rise_time == pytest.approx(tau * np.log(9), rel=1e-3)       # 2.197 tau
    assert m.settling_time == pytest.approx(tau * np.log(50), rel=1e-3)  # 3.912 tau
    assert m.overshoot == 0.0


def test_second_order_overshoot_matches_the_closed_form():
    zeta, wn = 0.5, 10.0
    t = np.linspace(0, 3, 30001)
    wd = wn * np.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / np.sqrt(1 - zeta**2)
                                      * np.sin(wd * t))
    m = step_metrics(t, y, final=1.0)
    assert m.overshoot == pytest.approx(100 * np.exp(-np.pi * zeta / np.sqrt(1 - zeta**2)),
                                        rel=1e-3)


def test_stabilisation_towards_zero_and_normalisation():
    t = np.linspace(0, 2, 2001)
    y = 0.05 * np.exp(-t / 0.2)
    m = step_metrics(t, y, final=0.0)
    assert m.rise_time == pytest.approx(0.2 * np.log(9), rel=1e-2)
    assert normalised_mse({"a": 2.0, "b": 1.0}) == {"a": 1.0, "b": 0.5}
    with pytest.raises(InputError):
        step_metrics(t, np.zeros_like(t), final=0.0)
