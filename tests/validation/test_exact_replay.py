"""The full model's ball against the exact reduced model replayed along its plate motion.

Two independent derivations of the rolling ball (Pinocchio's constrained dynamics with the
rolling contact, and the closed-form Newton-Euler model of ``ball_models``) agree exactly
in continuous time; driven by the plate motion the full model produced, their difference
is the full model's integration error.
"""

import numpy as np
import pytest

from stewart.ball.models import BallParams, PlateMotion, exact_rhs
from stewart.cli.sim import motion_function, parse_plate_motion
from stewart.dynamics.simulator import SimulationSettings, Simulator
from stewart.validation.exact_replay import PlateTrack, Replay, ball_error, plate_track

#: Plate motions of the accuracy requirement: tilts to 0.15 rad at 3 Hz, 10 mm of heave
#: and translation, yaw, and mixes (``stewart sim`` syntax) with the ball's start.
MOTIONS = {
    "tilt circle 0.15 rad at 3 Hz": ("alpha=sin:0.15@3,beta=sin:0.15@3@1.5708", (0.0, 0.0)),
    "heave, translation 10 mm, yaw": ("z=sin:0.01@3,x=sin:0.01@2,y=sin:0.01@2@1.5708,"
                                      "gamma=sin:0.1@1", (0.01, 0.01)),
    "heave and a held tilt": ("z=sin:0.01@3,alpha=0.03", (0.0, 0.05)),
    "five axes": ("alpha=sin:0.08@1.5,beta=sin:0.06@2.5@1,z=sin:0.005@2,x=sin:0.005@1,"
                  "gamma=sin:0.05@1.2", (0.02, -0.01)),
}


def _run(stewart, spec, ball, settings, duration=1.0):
    """Run the full model on the motion; returns (its ball (N, 2) at the ticks, track)."""
    sim = Simulator(stewart, settings)
    motion = motion_function(parse_plate_motion(spec), stewart.plate_pose(stewart.q_home))
    n = round(duration / settings.control_dt)
    poses = motion(np.arange(n + 1) * settings.control_dt)[0]
    sim.reset(poses[0], ball=ball)
    sim.step_log = [(sim.t, sim.q.copy(), sim.v.copy(), sim.accelerations())]
    balls = [sim.observe().ball]
    for pose in poses[1:]:
        balls.append(sim.command_pose(pose).ball)
    assert not sim.events
    return np.array(balls), plate_track(stewart, sim.step_log)


@pytest.mark.parametrize("name", MOTIONS)
def test_full_model_agrees_with_the_exact_model_along_its_own_plate_motion(stewart, name):
    spec, ball = MOTIONS[name]
    balls, track = _run(stewart, spec, ball, SimulationSettings())
    replayed = Replay(track, BallParams.from_platform(stewart.params)).run()
    error = ball_error(track, replayed)
    assert np.allclose(track.ball[track.index(0.005 * np.arange(201)), 0], balls[:, 0])
    assert np.max(np.linalg.norm(balls - balls[0], axis=1)) > 0.003     # the ball rolled
    assert error.max() <= 2e-5, error.max()                   # 0.02 mm over 1 s


def test_semi_implicit_euler_fails_the_same_check(stewart):
    """The check can fail: semi-implicit Euler at 1 ms drifts by 0.3 mm in 1 s."""
    spec, ball = "alpha=sin:0.1@2", (0.0, 0.0)
    _, track = _run(stewart, spec, ball, SimulationSettings(integrator="euler",
                                                            physics_dt=0.001))
    error = ball_error(track, Replay(track, BallParams.from_platform(stewart.params)).run())
    assert error.max() > 1e-4


def test_replay_of_an_analytic_plate_motion_matches_direct_integration(params):
    """A track sampled from an analytic plate motion (every 2 ms) replays the exact model
    as a fine RK4 integration on the analytic motion does."""
    ball = BallParams.from_platform(params)
    w = 2 * np.pi * 2.0

    def motion(t):
        pose = np.array([0.003 * np.sin(w * t), 0, 0.08 + 0.004 * np.cos(w * t),
                         0.1 * np.sin(w * t), 0.08 * np.cos(w * t), 0.05 * t])
        rate = np.array([0.003 * w * np.cos(w * t), 0, -0.004 * w * np.sin(w * t),
                         0.1 * w * np.cos(w * t), -0.08 * w * np.sin(w * t), 0.05])
        accel = np.array([-0.003 * w * w * np.sin(w * t), 0, -0.004 * w * w * np.cos(w * t),
                          -0.1 * w * w * np.sin(w * t), -0.08 * w * w * np.cos(w * t), 0])
        return PlateMotion(pose, rate, accel)

    t = np.arange(0, 0.5 + 1e-9, 0.002)
    state0 = np.array([0.01, 0.02, -0.02, 0.0, 3.0])
    samples = [motion(ti) for ti in t]
    track = PlateTrack(t, *(np.array([getattr(m, a) for m in samples])
                            for a in ("pose", "pose_dot", "pose_ddot")),
                       np.tile(state0, (t.size, 1)))
    replayed = Replay(track, ball, substeps=4).run()
    x, dt = state0.copy(), 1e-4
    for k in range(round(0.5 / dt)):
        s = k * dt
        k1 = exact_rhs(x, motion(s), ball)
        k2 = exact_rhs(x + 0.5 * dt * k1, motion(s + 0.5 * dt), ball)
        k3 = exact_rhs(x + 0.5 * dt * k2, motion(s + 0.5 * dt), ball)
        k4 = exact_rhs(x + dt * k3, motion(s + dt), ball)
        x = x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    assert np.linalg.norm(x - state0) > 0.01
    assert np.allclose(replayed[-1], x, atol=1e-8)
