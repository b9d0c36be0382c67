"""The obstacle MPC with its detour on the study's plants (V-A3, Fig. 10's move).

From (70, 20) mm to (-70, -20) mm, a line through the keep-out circle's centre: with the
settings file's defaults (the detour, the offset estimate) the ball keeps out of the
circle (2 mm at most, the goal of the design) and is within 2 mm of the set point within
4 s, on the reduced plant (fast) and on the full model (slow); the MPC that only brakes at
the circle does neither.
"""

from __future__ import annotations

import numpy as np
import pytest

from stewart.validation.thesis.analysis import analyse_obstacle
from stewart.validation.thesis.study import (
    OBSTACLE_GOAL,
    OBSTACLE_START,
    RunSpec,
    run_one,
)


def _row(params, plant, controller):
    observer = "kf" if plant == "full" else "truth"
    spec = RunSpec("obstacle", controller, plant, controller, observer, "setpoint",
                   OBSTACLE_START, OBSTACLE_GOAL, 5.0)
    result = run_one(params, spec)
    assert not result.failure, result.failure
    row = analyse_obstacle([result])[0]
    # counter-clockwise round the centre on this symmetric line (the documented choice)
    p = result.true_state[:, [0, 2]]
    angle = np.unwrap(np.arctan2(p[:, 1], p[:, 0]))
    return row, angle[-1] - angle[0]


def _check(row, turn):
    assert row["deepest intrusion mm"] <= 2.0
    assert row["within 2 mm of goal s"] <= 4.0
    assert turn > 0


def test_the_detour_keeps_out_and_arrives_on_the_reduced_plant(params):
    row, turn = _row(params, "reduced", "obstacle-mpc")
    _check(row, turn)
    assert row["closest to centre mm"] > 55.0
    braking, _ = _row(params, "reduced", "obstacle-mpc-direct")
    assert braking["deepest intrusion mm"] > 2.0 and np.isnan(braking["within 2 mm of goal s"])


@pytest.mark.slow
def test_the_detour_keeps_out_and_arrives_on_the_full_model(params):
    row, turn = _row(params, "full", "obstacle-mpc")
    _check(row, turn)
    braking, _ = _row(params, "full", "obstacle-mpc-direct")
    assert braking["deepest intrusion mm"] > 2.0
