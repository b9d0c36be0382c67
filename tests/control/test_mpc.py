"""MPC, offset-free MPC and obstacle MPC against independent truth.

Truth used here: the closed-form ZOH discretisation of the chain ``theta' = u``,
``v' = c (theta + d)``, ``p' = v`` (written out below), a step-by-step forward simulation,
the LQR gain from scipy's Riccati solver, the analytic steady state, and closed loops on
the discrete model (the plant here is the closed-form model, not the controller's).
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st
from scipy.linalg import solve_discrete_are

from stewart.control.controllers.mpc import MPC, OffsetFreeMPC
from stewart.control.controllers.mpc_prediction import prediction_matrices, steady_state_maps
from stewart.control.controllers.mpc_settings import (
    MPC_SOLVER,
    THESIS_Q_PRINTED,
    MPCSettings,
    q_per_axis,
)
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.interfaces import Controller, ControlOutput, Estimate
from stewart.control.models.thesis import rate_input_model
from stewart.control.qp import HAVE_DAQP, DAQPSolver, ProxSuiteDense, QPResult
from stewart.exceptions import InputError

G = 9.81
C5 = 5.0 / 7.0 * G
TS = 0.005


def closed_form_model(ts: float = TS) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """ZOH of eq. 21 (project signs) with the angle offset d, written out by hand."""
    a = np.eye(6)
    b = np.zeros((6, 2))
    e = np.zeros((6, 2))
    for (p, v, th, sign, col) in ((0, 1, 4, 1.0, 0), (2, 3, 5, -1.0, 1)):
        c = sign * C5
        a[p, v] = ts
        a[p, th] = c * ts ** 2 / 2
        a[v, th] = c * ts
        b[p, col] = c * ts ** 3 / 6
        b[v, col] = c * ts ** 2 / 2
        b[th, col] = ts
        e[p, col] = c * ts ** 2 / 2
        e[v, col] = c * ts
    return a, b, e


A_TRUE, B_TRUE, E_TRUE = closed_form_model()


def simulate(controller: Controller, x0, reference, ticks: int, d=(0.0, 0.0),
             estimate_d=None, delay: bool = False):
    """Closed loop on the closed-form discrete model.

    ``reference(k)`` gives the (N+1, 2) preview at tick k. With ``delay`` the plant applies
    the previous tick's rate (the thesis's one-tick delay). Returns states (ticks+1, 6) and
    the outputs.
    """
    x = np.asarray(x0, float).copy()
    d = np.asarray(d, float)
    est_d = d if estimate_d is None else np.asarray(estimate_d, float)
    xs, outs = [x.copy()], []
    applied = np.zeros(2)
    command = x[4:].copy()
    for k in range(ticks):
        out = controller.compute(Estimate(x[:4].copy(), est_d.copy()), reference(k),
                                 command.copy() if delay else x[4:].copy())
        outs.append(out)
        u = applied if delay else out.plate_rates
        x = A_TRUE @ x + B_TRUE @ u + E_TRUE @ d
        applied = out.plate_rates
        command = out.plate_angles
        xs.append(x.copy())
    return np.array(xs), outs


def constant(ref, n: int = 21):
    ref = np.asarray(ref, float)
    return lambda k: np.tile(ref, (n, 1))


# ---------------------------------------------------------------------------------------
# Settings


def test_default_settings_are_the_thesis():
    s = MPCSettings()
    assert s.horizon == 20 and s.dt == 0.005
    assert s.q == (5.0, 2.0, 5.0, 2.0, 0.0, 0.0)           # per-axis reading of (5,2,0,5,2,0)
    assert q_per_axis(THESIS_Q_PRINTED) == s.q
    assert s.r == (0.2, 0.2)
    assert s.state_bound == (0.09, 5.0, 0.11, 5.0, 0.2, 0.2)
    assert s.input_bound == (5.0, 5.0)
    assert s.signs == "project" and s.eps_abs == 1e-5


@pytest.mark.parametrize("change, match", [
    ({"horizon": 0}, "horizon"),
    ({"horizon": 2.5}, "horizon"),
    ({"dt": -0.005}, "dt"),
    ({"q": (1, 2, 3)}, "q needs 6"),
    ({"q": (1, 1, 1, 1, 1, -1)}, r"q = "),
    ({"r": (0.2, 0.0)}, "r = "),
    ({"state_bound": (0.09, 5, 0.11, 5, 0.2, 0.0)}, "state_bound"),
    ({"input_bound": (5, np.inf)}, "input_bound"),
    ({"terminal": "lqr"}, "terminal"),
    ({"reference_velocity": "spline"}, "reference_velocity"),
    ({"solver": "cplex"}, "solver"),
    ({"initial_guess": "hot"}, "initial_guess"),
    ({"signs": "left"}, "signs"),
    ({"preview": 1}, "preview"),
    ({"max_iter": 0}, "max_iter"),
])
def test_settings_validation(change, match):
    with pytest.raises(InputError, match=match):
        MPCSettings(**change)
    with pytest.raises(InputError, match="no field"):
        MPCSettings().replace(horizon_length=3)


def test_literal_q_reading_has_no_riccati_solution():
    """Q = (5, 2, 0, 5, 2, 0) in eq. 21's order leaves y_b unweighted: no stabilising DARE."""
    with pytest.raises(InputError, match="Riccati"):
        MPC(MPCSettings(q=THESIS_Q_PRINTED))


# ---------------------------------------------------------------------------------------
# Model and condensed matrices


def test_discretisation_matches_closed_form():
    m = rate_input_model(TS)
    np.testing.assert_allclose(m.A, A_TRUE, atol=1e-12)
    np.testing.assert_allclose(m.B, B_TRUE, atol=1e-14)
    np.testing.assert_allclose(m.Bd, E_TRUE, atol=1e-13)
    np.testing.assert_allclose(m.C, [[1, 0, 0, 0, 0, 0], [0, 0, 1, 0, 0, 0]])


def test_prediction_matrices_reproduce_forward_simulation():
    rng = np.random.default_rng(0)
    n = 20
    sx, su, sd = prediction_matrices(A_TRUE, B_TRUE, E_TRUE, n)
    for _ in range(3):
        x0, u, d = rng.normal(size=6), rng.normal(size=(n, 2)), rng.normal(size=2)
        x, want = x0.copy(), []
        for i in range(n):
            x = A_TRUE @ x + B_TRUE @ u[i] + E_TRUE @ d
            want.append(x)
        got = (sx @ x0 + su @ u.ravel() + sd @ d).reshape(n, 6)
        np.testing.assert_allclose(got, np.array(want), atol=1e-12)
    mpc = MPC()
    x0, u, d = rng.normal(size=6), rng.normal(size=(n, 2)), rng.normal(size=2)
    plan = mpc.predict(x0, u, d)
    assert plan.shape == (n + 1, 6)
    np.testing.assert_allclose(plan[0], x0)
    np.testing.assert_allclose(plan[1], A_TRUE @ x0 + B_TRUE @ u[0] + E_TRUE @ d, atol=1e-12)


def test_steady_state_target():
    mr, md = steady_state_maps(rate_input_model(TS))
    r, d = np.array([0.03, -0.02]), np.array([0.05, -0.04])
    both = mr @ r + md @ d
    xs, us = both[:6], both[6:]
    np.testing.assert_allclose(xs, [0.03, 0, -0.02, 0, -0.05, 0.04], atol=1e-12)
    np.testing.assert_allclose(us, 0, atol=1e-12)
    np.testing.assert_allclose(A_TRUE @ xs + B_TRUE @ us + E_TRUE @ d, xs, atol=1e-12)


# ---------------------------------------------------------------------------------------
# Unconstrained MPC = LQR with the DARE terminal cost


@pytest.mark.parametrize("ref", [(0.0, 0.0), (0.02, -0.015)])
def test_unconstrained_first_input_is_lqr(ref):
    q, r = np.diag([5, 2, 5, 2, 0, 0.0]), np.diag([0.2, 0.2])
    p = solve_discrete_are(A_TRUE, B_TRUE, q, r)
    k = np.linalg.solve(r + B_TRUE.T @ p @ B_TRUE, B_TRUE.T @ p @ A_TRUE)
    mpc = MPC(MPCSettings(eps_abs=1e-10, initial_guess="none", soft_state_bounds=False))
    rng = np.random.default_rng(2)
    xs = np.array([ref[0], 0, ref[1], 0, 0, 0])
    for _ in range(5):
        x0 = xs + rng.normal(size=6) * [0.01, 0.02, 0.01, 0.02, 0.01, 0.01]
        out = mpc.compute(Estimate(x0[:4]), np.tile(ref, (21, 1)), x0[4:])
        assert out.status == "ok"
        np.testing.assert_allclose(out.plate_rates, -k @ (x0 - xs), atol=1e-6)
        np.testing.assert_allclose(out.plate_angles, x0[4:] + TS * out.plate_rates, atol=1e-15)
        np.testing.assert_allclose(out.plan[1], A_TRUE @ x0 + B_TRUE @ out.plate_rates,
                                   atol=1e-12)


def test_signs_stabilise_the_project_plant():
    """beta = -(kp x + kd x') and alpha = +(kp y + kd y') (docs/eq14_discrepancies.md)."""
    xs, _ = simulate(MPC(), [0.05, 0, -0.04, 0, 0, 0], constant([0, 0]), 1400)
    assert np.all(np.abs(xs[-1, [0, 2]]) < 1e-3)
    assert xs[1, 4] < 0 and xs[1, 5] < 0      # x_b > 0 -> beta < 0; y_b < 0 -> alpha < 0


# ---------------------------------------------------------------------------------------
# Constraints in closed loop


@pytest.mark.parametrize("settings, x0", [
    # thesis state bounds; rate bound 1 rad/s: the rate and the x_b bound saturate
    (MPCSettings(input_bound=(1.0, 1.0), soft_state_bounds=False),
     [0.0, 0.3, 0.0, -0.3, -0.1, 0.1]),
    # angle bound 0.12 as well: the rates and the angles saturate
    (MPCSettings(input_bound=(1.0, 1.0), state_bound=(0.09, 5, 0.11, 5, 0.12, 0.12),
                 soft_state_bounds=False),
     [0.02, 0.25, -0.02, -0.25, 0.05, -0.05]),
])
def test_bounds_hold_in_closed_loop(settings, x0):
    mpc = MPC(settings)
    xs, outs = simulate(mpc, x0, constant([0, 0]), 500)
    assert all(o.status == "ok" for o in outs)
    rates = np.array([o.plate_rates for o in outs])
    umax, xmax = np.array(settings.input_bound), np.array(settings.state_bound)
    assert np.all(np.abs(rates) <= umax * (1 + 1e-9))
    assert np.all(np.abs(xs) <= xmax * (1 + 1e-5))
    saturated = np.sum(np.any(np.abs(rates) >= 0.999 * umax, axis=1))
    assert saturated >= 10                                   # the bounds were active
    assert np.max(np.abs(xs) / xmax) > 0.99
    assert np.all(np.abs(xs[-1, [0, 2]]) < 0.01)             # and it still regulates


def test_preview_beats_no_preview_on_a_step():
    step_at, ticks = 100, 400
    target = np.array([0.04, -0.03])

    def ref(k):
        rows = np.arange(k, k + 21)
        return np.where((rows >= step_at)[:, None], target, 0.0)

    errors = {}
    for preview in (True, False):
        xs, _ = simulate(MPC(MPCSettings(preview=preview)), np.zeros(6), ref, ticks)
        r = np.array([ref(k)[0] for k in range(ticks + 1)])
        errors[preview] = np.sum((xs[:, [0, 2]] - r) ** 2)
        moved_early = np.abs(xs[step_at, 0]) > 1e-5
        assert moved_early == preview          # preview moves before the step
    assert errors[True] < 0.9 * errors[False]


def test_finite_difference_velocity_references():
    mpc = MPC(MPCSettings(reference_velocity="finite_difference"))
    ref = np.c_[np.linspace(0, 0.02, 21), np.linspace(0, -0.01, 21)]
    xr, _ = mpc.targets(ref, np.zeros(2))
    np.testing.assert_allclose(xr[:, 1], 0.001 / TS, atol=1e-12)
    np.testing.assert_allclose(xr[:, 3], -0.0005 / TS, atol=1e-12)
    np.testing.assert_allclose(xr[:, [0, 2]], ref)


# ---------------------------------------------------------------------------------------
# Offset-free MPC


def test_offset_free_removes_the_offset_of_a_constant_disturbance():
    d = np.array([0.02, -0.015])
    ref = np.array([0.01, 0.02])
    ticks = 3000
    plain_xs, _ = simulate(MPC(), np.zeros(6), constant(ref), ticks, d=d)
    free_xs, free_outs = simulate(OffsetFreeMPC(), np.zeros(6), constant(ref), ticks, d=d)
    assert all(o.status == "ok" for o in free_outs)
    np.testing.assert_allclose(free_xs[-1, [0, 2]], ref, atol=1e-5)
    np.testing.assert_allclose(free_xs[-1, 4:], -d, atol=1e-6)     # angles cancel d
    # the plain MPC settles with the ball off the reference: K (x - x_s) = 0 with
    # beta = -d_beta gives x_b - x_ref = (K_beta / K_x) d_beta (and the same for y)
    q, r = np.diag([5, 2, 5, 2, 0, 0.0]), np.diag([0.2, 0.2])
    p = solve_discrete_are(A_TRUE, B_TRUE, q, r)
    k = np.linalg.solve(r + B_TRUE.T @ p @ B_TRUE, B_TRUE.T @ p @ A_TRUE)
    want = ref + np.array([k[0, 4] / k[0, 0] * d[0], k[1, 5] / k[1, 2] * d[1]])
    np.testing.assert_allclose(plain_xs[-1, [0, 2]], want, atol=1e-5)
    assert np.min(np.abs(plain_xs[-1, [0, 2]] - ref)) > 0.02


def test_plain_mpc_ignores_d_and_offset_free_validates_it():
    est = Estimate(np.zeros(4), np.array([0.1, 0.1]))
    a = MPC().compute(est, np.zeros(2), np.zeros(2))
    b = MPC().compute(Estimate(np.zeros(4)), np.zeros(2), np.zeros(2))
    np.testing.assert_allclose(a.plate_rates, b.plate_rates)
    with pytest.raises(InputError, match=r"estimate\.d"):
        OffsetFreeMPC().compute(Estimate(np.zeros(4), np.zeros(3)), np.zeros(2), np.zeros(2))


# ---------------------------------------------------------------------------------------
# Delay handling (VI-A)


def test_delay_compensation_recovers_the_undelayed_loop():
    """With the rate applied one tick late, the compensated MPC reproduces the undelayed
    closed loop started one tick later (the prediction is exact on the model)."""
    x0 = np.array([0.05, 0.0, -0.03, 0.05, 0.0, 0.0])
    ref = constant([0.01, 0.0])
    ticks = 300
    delayed, outs = simulate(MPC(MPCSettings(delay_compensation=True)), x0, ref, ticks,
                             delay=True)
    assert all(o.status == "ok" for o in outs)
    nominal, _ = simulate(MPC(), A_TRUE @ x0, ref, ticks - 1)
    np.testing.assert_allclose(delayed[1:], nominal, atol=1e-6)
    # uncompensated on the delayed plant: a different, worse-damped trajectory
    naive, _ = simulate(MPC(), x0, ref, ticks, delay=True)
    assert np.max(np.abs(naive[1:] - nominal)) > 1e-4


# ---------------------------------------------------------------------------------------
# Failures: fallback, never an unchecked command


DEFAULTS = MPCSettings()


def assert_safe(out: ControlOutput, settings: MPCSettings = DEFAULTS):
    assert np.all(np.isfinite(out.plate_angles)) and np.all(np.isfinite(out.plate_rates))
    assert np.all(np.abs(out.plate_rates) <= np.array(settings.input_bound))
    assert np.all(np.abs(out.plate_angles) <= np.array(settings.state_bound[4:]))


def test_infeasible_problem_falls_back():
    mpc = MPC(MPCSettings(soft_state_bounds=False))
    # at the x_b bound at 4.9 m/s: no input keeps x_1 inside
    out = mpc.compute(Estimate(np.array([0.089, 4.9, 0.0, 0.0])), np.zeros(2), np.zeros(2))
    assert out.status.startswith("fallback: QP")
    assert "no previous plan" in out.status
    assert_safe(out)
    np.testing.assert_allclose(out.plate_rates, 0.0)


def test_fallback_uses_the_shifted_plan_and_recovers():
    mpc = MPC()
    x = np.array([0.03, 0.0, -0.02, 0.0])
    good = mpc.compute(Estimate(x), np.zeros(2), np.zeros(2))
    assert good.status == "ok"
    plan = mpc.plan_inputs
    np.testing.assert_allclose(plan[0], good.plate_rates)
    bad = mpc.compute(Estimate(np.array([np.nan, 0, 0, 0])), np.zeros(2), good.plate_angles)
    assert bad.status.startswith("fallback: non-finite state estimate; shifted previous plan")
    assert bad.plan is None and bad.iterations == 0
    np.testing.assert_allclose(bad.plate_rates, plan[1])
    assert_safe(bad)
    bad2 = mpc.compute(Estimate(x), np.full((21, 2), np.inf), bad.plate_angles)
    assert "non-finite reference" in bad2.status and "(2 tick(s))" in bad2.status
    np.testing.assert_allclose(bad2.plate_rates, plan[2])
    again = mpc.compute(Estimate(x), np.zeros(2), bad2.plate_angles)
    assert again.status == "ok"


class BrokenSolver:
    """Stands in for the backend: returns what it is told to."""

    name = "broken"

    def __init__(self, x, status="solved"):
        self.x, self.status = x, status

    def solve(self, problem):
        return QPResult(np.full(problem.n, self.x), self.status, 3, 1e-4)

    def reset(self):
        pass


@pytest.mark.parametrize("x, status, why", [
    (np.nan, "solved", "non-finite solution"),
    (50.0, "solved", "outside the input bounds"),
    (0.0, "max_iter", "QP max_iter"),
])
def test_bad_solver_output_never_leaves(x, status, why):
    mpc = MPC(MPCSettings(unconstrained_first=False))     # every tick to the backend
    mpc.solver = BrokenSolver(x, status)
    for _ in range(25):       # beyond the plan's length: zeros, still bounded
        out = mpc.compute(Estimate(np.array([0.03, 0.1, 0.0, 0.0])), np.zeros(2),
                          np.array([0.1, -0.05]))
        assert out.status.startswith("fallback") and why in out.status
        assert_safe(out)


def test_out_of_range_plate_angles_are_clamped():
    mpc = MPC()
    out = mpc.compute(Estimate(np.zeros(4)), np.zeros(2), np.array([0.5, -0.5]))
    assert_safe(out)
    assert "clamped" in out.status
    out = mpc.compute(Estimate(np.zeros(4)), np.zeros(2), np.array([np.nan, 0.0]))
    assert_safe(out)
    assert "non-finite plate_angles" in out.status


def test_shape_errors_raise():
    mpc = MPC()
    with pytest.raises(InputError, match="reference"):
        mpc.compute(Estimate(np.zeros(4)), np.zeros((21, 3)), np.zeros(2))
    with pytest.raises(InputError, match=r"estimate\.x"):
        mpc.compute(Estimate(np.zeros(6)), np.zeros(2), np.zeros(2))
    with pytest.raises(InputError, match="plate_angles"):
        mpc.compute(Estimate(np.zeros(4)), np.zeros(2), np.zeros(3))


def test_reset_forgets_the_plan():
    mpc = MPC()
    mpc.compute(Estimate(np.array([0.03, 0, 0, 0])), np.zeros(2), np.zeros(2))
    assert mpc.plan_inputs is not None
    mpc.reset()
    assert mpc.plan_inputs is None and mpc.last_result is None


# ---------------------------------------------------------------------------------------
# Obstacle avoidance (V-A3)


@pytest.mark.parametrize("centre, start, goal", [
    ((0.0, 0.0), (-0.07, 0.015), (0.07, -0.01)),
    ((0.01, -0.01), (0.07, 0.03), (-0.06, -0.04)),
])
def test_obstacle_mpc_goes_around(centre, start, goal):
    obstacle = ObstacleSettings(centre=centre)
    mpc = ObstacleMPC(MPCSettings(), obstacle)
    x0 = [start[0], 0, start[1], 0, 0, 0]
    xs, outs = simulate(mpc, x0, constant(goal), 1800)
    assert all(o.status == "ok" for o in outs)
    dist = np.hypot(xs[:, 0] - centre[0], xs[:, 2] - centre[1])
    assert np.min(dist) > obstacle.radius - 2e-4         # outside, up to the slack
    np.testing.assert_allclose(xs[-1, [0, 2]], goal, atol=2e-3)
    assert mpc.last_slack < 1e-4
    # without the obstacle the same move cuts through the circle
    plain, _ = simulate(MPC(), x0, constant(goal), 600)
    assert np.min(np.hypot(plain[:, 0] - centre[0], plain[:, 2] - centre[1])) < 0.03


@pytest.mark.parametrize("slack", ["shared", "per_node"])
def test_obstacle_rows_are_the_linearised_circle(slack):
    obstacle = ObstacleSettings(centre=(0.01, 0.02), radius=0.05, slack=slack)
    mpc = ObstacleMPC(MPCSettings(), obstacle)
    rng = np.random.default_rng(4)
    x0 = np.array([0.08, 0.1, -0.03, 0.05, 0.01, 0.0])
    d = np.zeros(2)
    guess = rng.normal(size=(mpc.N, 2)) * 0.1
    rows, lower = mpc.obstacle_rows(x0, d, guess)
    pbar = mpc.predict(x0, guess, d)[1:, [0, 2]]
    c = np.array(obstacle.centre)
    for trial in range(3):
        u = guess + rng.normal(size=guess.shape) * 0.5 * trial
        p = mpc.predict(x0, u, d)[1:, [0, 2]]
        # row . [U; 0] - lower == (h(pbar) + grad h(pbar) (p - pbar) - r^2) / (2 |pbar - c|)
        lin = (np.sum((pbar - c) ** 2, axis=1) + 2 * np.sum((pbar - c) * (p - pbar), axis=1)
               - obstacle.radius ** 2) / (2 * np.linalg.norm(pbar - c, axis=1))
        z = np.concatenate([u.ravel(), np.zeros(mpc.n_slack + mpc.n_s)])
        np.testing.assert_allclose(rows @ z - lower, lin, atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(rows[:, :2 * mpc.N], axis=1) > 0, True)
    np.testing.assert_allclose(rows[:, 2 * mpc.N:mpc.n_z], 0.0)   # the state slacks
    # the keep-out slacks: one column of ones shared by the rows, or one each
    np.testing.assert_allclose(rows[:, mpc.n_z:], np.ones((mpc.N, 1)) if slack == "shared"
                               else np.eye(mpc.N))


def test_obstacle_rows_with_a_predicted_position_at_the_centre():
    """The linearisation has no normal there: that row pushes away from the ball's side."""
    x0 = np.array([0.08, 0.1, -0.03, 0.05, 0.01, 0.0])
    guess = np.full((20, 2), 0.05)
    p5 = MPC().predict(x0, guess, np.zeros(2))[5, [0, 2]]
    mpc = ObstacleMPC(MPCSettings(), ObstacleSettings(centre=tuple(p5), radius=0.05))
    rows, lower = mpc.obstacle_rows(x0, np.zeros(2), guess)
    assert np.all(np.isfinite(rows)) and np.all(np.isfinite(lower))
    away = (x0[[0, 2]] - p5) / np.linalg.norm(x0[[0, 2]] - p5)
    # row 4 (position x_5) is n^T Su_5 with n the unit vector from the centre to the ball,
    # and its bound makes n^T (p_5 - c) >= r
    su5 = mpc.Su[[4 * 6 + 0, 4 * 6 + 2]]
    np.testing.assert_allclose(rows[4, :40], away @ su5, atol=1e-12)
    free5 = (mpc.Sx @ x0)[[24, 26]]
    np.testing.assert_allclose(lower[4], 0.05 - away @ (free5 - p5), atol=1e-12)
    # the other rows are the usual linearisation (unit normals)
    others = np.delete(np.arange(20), 4)
    assert np.all(np.linalg.norm(rows[others, :40], axis=1) > 0)


class _RecordingObstacleMPC(ObstacleMPC):
    """Keeps each QP tick's inputs, the rows' guess and the QP it solved."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.recorded = []
        self._c_obstacle = False     # (the general path's QP tick, through _solve)

    def _solve(self, x0, d, ref):
        guess, past = self._guess(), self._ref_past
        solver = self.solver

        class _Spy:
            def solve(_, problem):
                self.recorded.append((x0.copy(), d.copy(), ref.copy(),
                                      None if past is None else past.copy(), guess, problem))
                return solver.solve(problem)

        self.solver = _Spy()
        try:
            return super()._solve(x0, d, ref)
        finally:
            self.solver = solver


@pytest.mark.skipif(not HAVE_DAQP, reason="needs daqp")
def test_obstacle_qp_tick_is_the_assembled_qp_on_recorded_ticks():
    """The QP tick's problem (the base MPC's part from tick_problem, the keep-out rows
    stacked after the needed state rows) is build_obstacle_problem's for the tick's
    targets: the same numbers (to rounding), and on a closed loop's recorded QP ticks the
    same solutions from a fresh DAQP (to its tolerance)."""
    mpc = _RecordingObstacleMPC(MPCSettings(solver="daqp"), ObstacleSettings())
    simulate(mpc, [-0.07, 0, 0.015, 0, 0, 0], constant((0.07, -0.01)), 400)
    assert len(mpc.recorded) > 20
    for x0, d, ref, past, guess, tick in mpc.recorded[::3]:
        xr, ur = mpc.targets(ref, d, past)
        built = mpc.build_obstacle_problem(x0, d, xr, ur, guess)
        assert tick.C.shape == built.C.shape and tick.n_in == built.n_in
        for name in ("g", "C", "l", "u", "lb", "ub"):
            np.testing.assert_allclose(getattr(tick, name), getattr(built, name),
                                       rtol=1e-9, atol=1e-10, err_msg=name)
        a, b = DAQPSolver().solve(tick), DAQPSolver().solve(built)
        assert a.ok and b.ok
        np.testing.assert_allclose(a.x, b.x, atol=1e-8)


def test_obstacle_settings_validation():
    with pytest.raises(InputError, match="radius"):
        ObstacleSettings(radius=0.0)
    with pytest.raises(InputError, match="centre"):
        ObstacleSettings(centre=(0.0, np.nan))
    with pytest.raises(InputError, match="iterations"):
        ObstacleSettings(iterations=0)
    with pytest.raises(InputError, match="ObstacleSettings"):
        ObstacleMPC(obstacle={"radius": 0.05})


def test_obstacle_mpc_with_offset():
    """The thesis's HIL obstacle runs add a known angle offset to the MPC."""
    d = np.array([0.01, -0.01])
    mpc = ObstacleMPC(obstacle=ObstacleSettings(), use_disturbance=True)
    xs, outs = simulate(mpc, [-0.07, 0, 0.015, 0, 0, 0], constant([0.07, -0.01]), 1800, d=d)
    assert all(o.status == "ok" for o in outs)
    assert np.min(np.hypot(xs[:, 0], xs[:, 2])) > 0.05 - 2e-4
    np.testing.assert_allclose(xs[-1, [0, 2]], [0.07, -0.01], atol=2e-3)


def test_soft_state_bounds_keep_the_qp_feasible_and_cost_nothing_when_unneeded():
    # Infeasible with hard bounds (at the x_b bound at 4.9 m/s): the soft MPC still plans,
    # brakes as hard as it can, and reports the violation in its slack.
    x = np.array([0.089, 4.9, 0.0, 0.0])
    soft = MPC()
    out = soft.compute(Estimate(x), np.zeros(2), np.zeros(2))
    assert out.status == "ok"
    np.testing.assert_allclose(out.plate_rates[0], -soft.settings.input_bound[0], rtol=1e-3)
    assert soft.state_slack(soft.last_result.x)[0] > 0.01
    # Feasible with hard bounds: the same plan, and zero slack.
    hard = MPC(MPCSettings(soft_state_bounds=False))
    for state in ([0.03, 0.0, -0.02, 0.0], [0.06, 0.1, -0.05, 0.1]):
        a = soft.compute(Estimate(np.array(state)), np.zeros(2), np.zeros(2))
        b = hard.compute(Estimate(np.array(state)), np.zeros(2), np.zeros(2))
        assert a.status == b.status == "ok"
        np.testing.assert_allclose(a.plate_rates, b.plate_rates, atol=2e-3)
        np.testing.assert_allclose(soft.state_slack(soft.last_result.x), 0.0, atol=1e-4)


def test_feedforward_preview_tracks_the_square_on_its_own_model():
    """Thesis V-A4: with the preview's velocities, angles and rates as references, the MPC
    follows the square on eq. 21 to a fraction of a millimetre (the thesis: max 0.11 mm,
    mean 0.06 mm); with velocity references only it lags by centimetres."""
    from stewart.control.references import Square

    ref = Square(side=0.1, side_time=1.0)
    errors = {}
    for mode in ("finite_difference", "feedforward"):
        mpc = MPC(MPCSettings(reference_velocity=mode))
        x = np.array([0.05, 0.0, -0.05, 0.0, 0.0, 0.0])
        e = []
        for k in range(1600):
            out = mpc.compute(Estimate(x[:4]), ref.preview(k * TS, mpc.N, TS), x[4:])
            assert out.status == "ok"
            x = A_TRUE @ x + B_TRUE @ out.plate_rates
            e.append(np.linalg.norm(x[[0, 2]] - ref.preview((k + 1) * TS, 0, TS)[0]))
        errors[mode] = np.array(e[800:])          # after the first lap
    assert errors["feedforward"].max() < 0.3e-3
    assert errors["feedforward"].mean() < 0.2e-3
    assert errors["finite_difference"].mean() > 10e-3


# ---------------------------------------------------------------------------------------
# The unconstrained-first path (an exact shortcut, not an approximation)

_STATES = st.tuples(st.floats(-0.09, 0.09), st.floats(-0.6, 0.6), st.floats(-0.11, 0.11),
                    st.floats(-0.6, 0.6), st.floats(-0.2, 0.2), st.floats(-0.2, 0.2))


@settings(max_examples=60, deadline=None)
@given(state=_STATES, goal=st.tuples(st.floats(-0.08, 0.08), st.floats(-0.08, 0.08)),
       d=st.tuples(st.floats(-0.05, 0.05), st.floats(-0.05, 0.05)))
# Found by CI: the ball exactly on its position bound. ProxSuite 0.8 reports this feasible
# QP primal infeasible (the shortcut's plan keeps every row to 1e-12); DAQP solves it.
@example(state=(0.08999999999999998, 0.0, 0.0, 0.0, 0.0, 0.0), goal=(0.0, 0.0), d=(0.0, 0.0))
def test_unconstrained_plan_is_the_qp_solution_whenever_it_keeps_the_bounds(state, goal, d):
    """Truth: an active-set solver (DAQP, exact on its active set) on the very same QP, and
    ProxSuite at a tight tolerance wherever it reports the QP solved. Where the
    unconstrained minimiser keeps every bound it is that QP's solution (same plan, same
    objective); where it does not, it violates the QP's constraints (so the shortcut is not
    taken)."""
    mpc = OffsetFreeMPC()
    x0, d = np.array(state), np.array(d)
    xr, ur = mpc.targets(np.tile(goal, (mpc.N + 1, 1)), d)
    u, x, objective = mpc.unconstrained_plan(x0, d, xr, ur)
    qp = mpc.build_problem(x0, d, xr, ur)
    z = np.concatenate([u, np.zeros(mpc.n_slack)])
    np.testing.assert_allclose(mpc.predict(x0, u.reshape(-1, 2), d)[1:].ravel(), x,
                               atol=1e-12)
    if mpc.within_bounds(u, x):
        assert qp.violation(z) <= 1e-12
        np.testing.assert_allclose(qp.objective(z), objective, rtol=1e-9, atol=1e-12)
        truths = [ProxSuiteDense(eps_abs=1e-8).solve(qp)]
        if HAVE_DAQP:
            truths.append(DAQPSolver().solve(qp))
            assert truths[-1].ok, truths[-1].status
        solved = [t for t in truths if t.ok]
        assert solved, [t.status for t in truths]
        for exact in solved:
            np.testing.assert_allclose(exact.x, z, atol=1e-6)
            assert exact.objective >= objective - 1e-9 * (1 + abs(objective))
    else:
        assert qp.violation(z) > 0


def test_unconstrained_first_changes_no_closed_loop():
    """The same closed loop with and without the shortcut (a square at the edge of the
    input bounds and a fast start that activates the state bounds), and both branches are
    taken."""
    from stewart.control.references import Square

    square = Square(side=0.1, side_time=0.5)

    def preview(k):
        return square.preview(k * TS, 20, TS)

    runs = {}
    for fast in (True, False):
        mpc = MPC(MPCSettings(unconstrained_first=fast, eps_abs=1e-8, max_iter=100,
                              max_iter_in=100))
        backends = []
        xs = [np.array([0.085, 0.6, -0.1, -0.5, 0.0, 0.0])]
        for k in range(500):
            x = xs[-1]
            out = mpc.compute(Estimate(x[:4].copy()), preview(k), x[4:].copy())
            backends.append(mpc.last_result.backend)
            xs.append(A_TRUE @ x + B_TRUE @ out.plate_rates)
        runs[fast] = np.array(xs), backends
    (fast_x, fast_b), (slow_x, slow_b) = runs[True], runs[False]
    assert set(slow_b) == {MPC_SOLVER}
    assert "unconstrained" in fast_b and MPC_SOLVER in fast_b
    assert fast_b[0] == MPC_SOLVER                # the start leaves the bounds unplanned
    np.testing.assert_allclose(fast_x, slow_x, atol=1e-5)


def test_obstacle_mpc_solves_the_qp_only_near_the_circle():
    obstacle = ObstacleSettings(centre=(0.0, 0.0), radius=0.05)
    fast = ObstacleMPC(MPCSettings(), obstacle)
    slow = ObstacleMPC(MPCSettings(unconstrained_first=False), obstacle)
    x0 = [-0.07, 0, 0.015, 0, 0, 0]
    xs, _ = simulate(fast, x0, constant((0.07, -0.01)), 400)
    backends = []
    for k in range(400):     # replay the states: which ticks needed the QP
        fast.compute(Estimate(xs[k, :4].copy()), np.array([0.07, -0.01]), xs[k, 4:].copy())
        backends.append(fast.last_result.backend)
    dist = np.hypot(xs[:400, 0], xs[:400, 2])
    assert "unconstrained" in backends and MPC_SOLVER in backends
    xs_slow, _ = simulate(slow, x0, constant((0.07, -0.01)), 400)
    np.testing.assert_allclose(xs, xs_slow, atol=2e-4)
    assert np.min(dist) > 0.05 - 2e-4


@settings(max_examples=25, deadline=None)
@given(state=_STATES, seed=st.integers(0, 2**16))
def test_screened_rows_are_redundant_and_change_no_solution(state, seed):
    """The obstacle MPC's row screening drops only rows that no input in the box can
    violate (checked at the box's corners and at random inputs), so the QP's solution is
    the same with and without them (truth: the unscreened QP)."""
    obstacle = ObstacleSettings(centre=(0.0, 0.0), radius=0.05)
    full = ObstacleMPC(MPCSettings(), ObstacleSettings(screen_rows=False))
    screened = ObstacleMPC(MPCSettings(), obstacle)
    x0, d = np.array(state), np.zeros(2)
    xr, ur = full.targets(np.tile([0.07, -0.01], (full.N + 1, 1)), d)
    guess = np.zeros((full.N, 2))
    a = full.build_obstacle_problem(x0, d, xr, ur, guess)
    b = screened.build_obstacle_problem(x0, d, xr, ur, guess)
    assert b.n_in <= a.n_in
    base = full.build_problem(x0, d, xr, ur)
    dropped = ~full.needed_rows(base.l, base.u)
    assert b.n_in == a.n_in - int(dropped.sum())
    rng = np.random.default_rng(seed)
    umax = np.tile(full.settings.input_bound, full.N)
    inputs = np.vstack([rng.uniform(-1, 1, (50, umax.size)), rng.choice([-1.0, 1.0],
                                                                       (50, umax.size))])
    rows = base.C[dropped][:, :umax.size]
    for u in inputs * umax:
        v = rows @ u
        assert np.all(v >= base.l[dropped] - 1e-12) and np.all(v <= base.u[dropped] + 1e-12)
    # an active-set solver (exact at its solution) where installed, else ProxSuite
    solver = DAQPSolver if HAVE_DAQP else lambda: ProxSuiteDense(eps_abs=1e-8, max_iter=2000)
    ra, rb = solver().solve(a), solver().solve(b)
    assert ra.ok and rb.ok
    np.testing.assert_allclose(rb.x[:umax.size], ra.x[:umax.size], atol=1e-6)
    assert abs(ra.objective - rb.objective) <= 1e-8 * (1 + abs(ra.objective))


@pytest.mark.parametrize("settings", [MPCSettings(), MPCSettings(delay_compensation=True),
                                      MPCSettings(soft_state_bounds=False),
                                      MPCSettings(reference_velocity="zero")])
@pytest.mark.parametrize("cls", [MPC, OffsetFreeMPC])
def test_tick_problem_is_build_problem_of_the_targets(cls, settings):
    """The tick's QP in two products equals the one assembled from the targets."""
    mpc = cls(settings)
    rng = np.random.default_rng(3)
    for k in range(4):
        x0, d = 0.05 * rng.normal(size=6), 0.01 * rng.normal(size=2)
        ref = 0.05 * rng.normal(size=(mpc.N + 1, 2))
        past = 0.05 * rng.normal(size=(k, 2)) if k else None
        want = mpc.build_problem(x0, d, *mpc.targets(ref, d, past))
        got = mpc.tick_problem(x0, d, ref, past)
        assert got.H is want.H and got.C is want.C and got.lb is want.lb
        np.testing.assert_allclose(got.g, want.g, rtol=1e-12, atol=1e-12 * np.abs(want.g).max())
        for a, b in ((got.l, want.l), (got.u, want.u)):
            np.testing.assert_array_equal(np.isinf(a), np.isinf(b))
            finite = np.isfinite(b)
            np.testing.assert_allclose(a[finite], b[finite], rtol=1e-12, atol=1e-9)


# ---------------------------------------------------------------------------------------
# DAQP's start on the set-point jumps (MPC._guess_start)


def test_guessed_starts_give_the_cold_solutions_on_the_jumps(params, stewart):
    """The benchmark's jumps (set points 14 cm apart every 2 s) in a closed loop: every QP
    solved from a guessed working set (the last one shifted by a tick, or the
    unconstrained plan's) is the cold solve's (a fresh DAQP, no working set) to DAQP's
    tolerance, in fewer iterations than the hot start from the unshifted set needs on
    the same QPs in the same order."""
    if not HAVE_DAQP:
        pytest.skip("DAQP is not installed")
    from stewart.control.fastpath import FAST

    if FAST is None:     # (the QPs are recorded at the C tick's call; the numpy path takes
        pytest.skip("the C fast path is off")  # the same start: tests/test_fastpath.py)
    from stewart.control.loop import ControlLoop
    from stewart.control.observers.kalman import KalmanFilter
    from stewart.control.qp import QPProblem
    from stewart.validation.bench_control import _Hopping
    from stewart.validation.sil.plants import ReducedModelPlant, SensorSettings

    mpc = MPC()
    solver = mpc.solver
    assert type(solver) is DAQPSolver
    qps = []
    kept_from = solver.solve_kept_from

    def record(g, start, t0):
        out = kept_from(g, start, t0)
        qps.append((g.copy(), solver._upper.copy(), solver._lower.copy(), out))
        return out

    solver.solve_kept_from = record
    plant = ReducedModelPlant(stewart, SensorSettings(noise=1e-3, seed=2))
    log = ControlLoop(params, plant, KalmanFilter(), mpc, _Hopping()).run(
        4.5, ball=(0.05, -0.05)).arrays()
    assert np.all(log["controller_ok"] > 0.5)
    assert len(qps) > 40                        # (two jumps' QP ticks, each guessed)
    n = mpc.n_z
    hot = DAQPSolver()
    hot_iterations, guessed_iterations = [], []
    for k, (g, upper, lower, (x, fval, iterations, failed)) in enumerate(qps):
        assert failed is None
        problem = QPProblem.unchecked(mpc._H, g, mpc._C, lower[n:], upper[n:], mpc._lb,
                                      mpc._ub)
        cold = DAQPSolver().solve(problem)
        assert cold.ok
        np.testing.assert_allclose(x, cold.x, rtol=0, atol=1e-7)
        assert fval == pytest.approx(cold.objective, rel=1e-9, abs=1e-12)
        if k:                                   # (the hot start from the QP before)
            warm = hot.solve(problem)
            np.testing.assert_allclose(warm.x, cold.x, rtol=0, atol=1e-7)
            hot_iterations.append(warm.iterations)
            guessed_iterations.append(iterations)
        else:
            hot.solve(problem)
    assert max(guessed_iterations) < 0.7 * max(hot_iterations)
    assert sum(guessed_iterations) < 0.5 * sum(hot_iterations)
