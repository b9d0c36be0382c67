"""The hardware figures from a control-loop log, on synthetic logs with known answers."""

import itertools

import numpy as np
import pytest

from stewart.control.log_metrics import (
    hop_times,
    obstacle_row,
    offset_free_row,
    square_row,
    stabilisation_row,
)
from stewart.control.metrics import step_metrics
from stewart.control.setpoint_hops import FIG19_HOPS, SetpointHops
from stewart.exceptions import InputError


def _log(t, ball, ref, d=None):
    est = np.zeros((len(t), 4))
    est[:, 0], est[:, 2] = ball[:, 0], ball[:, 1]
    log = {"t": t, "estimate": est, "reference": ref}
    if d is not None:
        log["disturbance"] = d
    return log


def test_stabilisation_is_step_metrics_of_each_axis():
    t = np.arange(0, 4, 0.005)
    ball = np.column_stack([0.04 * np.exp(-t / 0.2), -0.03 * np.exp(-t / 0.3)])
    row = stabilisation_row(_log(t, ball, np.zeros_like(ball)))
    mx = step_metrics(t, ball[:, 0], 0.0)
    assert row["RT x s"] == mx.rise_time and row["ST x s"] == mx.settling_time
    assert row["MSE x mm^2"] == pytest.approx(1e6 * mx.mse)
    assert row["RT y s"] == pytest.approx(0.3 * np.log(9), abs=0.01)
    assert row["released at mm"] == [40.0, -30.0] and row["note"] == ""


def test_a_ball_released_at_the_centre_has_no_step():
    t = np.arange(0, 1, 0.005)
    ball = np.zeros((len(t), 2))
    row = stabilisation_row(_log(t, ball, ball))
    assert np.isnan(row["RT x s"]) and "no step" in row["note"]


def test_square_and_offset_free_rows():
    t = np.arange(0, 8, 0.005)
    ref = np.zeros((len(t), 2))
    ball = np.column_stack([0.001 + 0.02 * np.exp(-t), np.zeros_like(t)])
    sq = square_row(_log(t, ball, ref), lap=4.0)
    assert sq["max |e| mm"] == pytest.approx(1.0 + 20 * np.exp(-4.0), rel=1e-3)
    d = np.column_stack([0.01 * (1 - np.exp(-t / 0.5)), np.full_like(t, -0.007)])
    of = offset_free_row(_log(t, ball, ref, d))
    assert of["d final rad"] == pytest.approx([0.01, -0.007], abs=1e-4)
    assert 0.5 < of["d settled s"] < 2.0
    assert of["|e| < 2 mm from s"] == pytest.approx(np.log(20), abs=0.01)
    assert of["final rms |e| mm"] == pytest.approx(1.0 + 20 * np.exp(-7.5), abs=0.01)


def test_obstacle_row_counts_the_hops_from_the_reference():
    hops = SetpointHops(dwell=1.0)
    t = np.arange(0, 3, 0.005)
    ref = hops.position(t)
    assert list(hop_times(_log(t, ref, ref))) == pytest.approx([0.0, 1.0, 2.0])
    ball = ref.copy()
    ball[250] = (0.0, 0.03)                      # one sample 20 mm inside the circle
    row = obstacle_row(_log(t, ball, ref), (0.0, 0.0), 0.05)
    assert row["hops"] == 3 and row["hops reached"] == 3
    assert row["closest to centre mm"] == pytest.approx(30.0)
    assert row["deepest intrusion mm"] == pytest.approx(20.0)
    assert row["time inside s"] == pytest.approx(0.005)


def test_setpoint_hops_hold_each_point_and_repeat():
    hops = SetpointHops(dwell=2.0)
    p = hops.position(np.array([0.0, 1.99, 2.0, 2.0 * len(FIG19_HOPS)]))
    assert np.allclose(p[:2], FIG19_HOPS[0]) and np.allclose(p[2], FIG19_HOPS[1])
    assert np.allclose(p[3], FIG19_HOPS[0])
    for a, b in itertools.pairwise(FIG19_HOPS):   # all but the return cross
        a, b = np.array(a), np.array(b)
        assert abs(a[0] * b[1] - a[1] * b[0]) / np.linalg.norm(b - a) < 0.05
    with pytest.raises(InputError):
        SetpointHops(points=((0.5, 0.0),))
    with pytest.raises(InputError):
        SetpointHops(dwell=0.0)
    with pytest.raises(InputError):
        stabilisation_row({"t": np.zeros(3)})
