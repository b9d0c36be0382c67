"""A meshcat replay of a control-loop log (``stewart replay LOG``): one HTML file, no server.

The plate follows the servo angles the log recorded (those sent on the wire for a ``stewart
hil`` log, ``link_command``; the loop's ``servo_angles`` otherwise), through the closed-loop
forward kinematics; the ball sits where the film measured it (invalid readings keep the
last valid position).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import StewartModel


def ball_configuration(sm: StewartModel, q: np.ndarray, ball: np.ndarray,
                       data=None) -> np.ndarray:
    """``q`` (nq,) with the ball resting on the plate at plate coordinates ``ball`` [m], (2,).

    ``data``: a ``sm.model.createData()`` to compute in (a caller that calls this every
    frame keeps one: creating it costs about 1 ms); None: a new one.
    """
    import pinocchio as pin

    model = sm.model
    out = np.array(q, dtype=float)
    data = model.createData() if data is None else data
    pin.framesForwardKinematics(model, data, out)
    plate = data.oMf[sm.frame_ids["plate"]]
    p = sm.params
    centre = plate.act(np.array([ball[0], ball[1], p.plate_surface_height + p.ball_radius]))
    jid = model.getJointId("ball_free")
    parent_side = data.oMi[model.parents[jid]] * model.jointPlacements[jid]
    out[sm.index.ball_q] = pin.SE3ToXYZQUAT(parent_side.inverse()
                                            * pin.SE3(plate.rotation, centre))
    return out


def replay_configurations(sm: StewartModel, log: dict[str, np.ndarray], fps: int = 25,
                          control_dt: float = 0.005) -> list[np.ndarray]:
    """Configurations (nq,) at ``fps`` frames per second of the logged run."""
    servo = log.get("link_command", log.get("servo_angles"))
    ball = log.get("link_ball", log.get("measurement"))
    if servo is None or ball is None or len(servo) == 0:
        raise InputError("the log has no servo angles or ball positions to replay")
    step = max(1, round(1.0 / (fps * control_dt)))
    kin = Kinematics(sm)
    q_prev, last_ball = sm.q_home, np.zeros(2)
    frames = []
    for k in range(0, len(servo), step):
        if np.all(np.isfinite(ball[k])):
            last_ball = ball[k]
        if not np.all(np.isfinite(servo[k])):
            continue
        # Drawn wherever the mechanism assembles: a frame beyond a joint limit is shown
        # (the guard and the emulator's monitor judge reachability; a replay that dropped
        # such frames would hide them).
        fk = kin.forward(servo[k], q_init=q_prev, check_limits=False)
        if not fk.found:
            continue
        q_prev = fk.q
        frames.append(ball_configuration(sm, fk.q, last_ball))
    if not frames:
        raise InputError("no frame of the log assembles")
    return frames


def write_replay(sm: StewartModel, log: dict[str, np.ndarray], path: str | Path,
                 fps: int = 25) -> Path:
    """Write the replay as a self-contained meshcat HTML file; returns its path."""
    from stewart.view import write_html

    if not 1 <= fps <= 200:
        raise InputError(f"fps = {plain(fps)}: allowed 1 .. 200")
    frames = replay_configurations(sm, log, fps)
    return write_html(sm, path, sweep=frames, place_ball=False, fps=fps)
