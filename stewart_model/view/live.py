"""``stewart view``: the live meshcat viewer (a server and its URL), or an HTML file.

:func:`run` shows one configuration (a pose through inverse kinematics, six servo angles
through forward kinematics, or home) or the tilt sweep, in a live viewer held open for
``--hold`` seconds (Ctrl-C ends it), or with ``--html FILE`` writes the page
(:func:`stewart.view.recording.write_html`).
"""

from __future__ import annotations

import itertools
import math
import subprocess
import sys
import time
from typing import TYPE_CHECKING, Any

import numpy as np

from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.view.recording import write_html
from stewart.view.scene import (
    SWEEP_FPS,
    configuration_with_ball,
    create_visualizer,
    sweep_configurations,
)

if TYPE_CHECKING:  # pragma: no cover
    import argparse

    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import StewartModel


def _configuration(args: argparse.Namespace, sm: StewartModel, kin: Kinematics) -> np.ndarray:
    """The configuration ``stewart view`` shows, ball on the plate; raises if unreachable."""
    from stewart import geometry as geo

    if args.servos is not None:
        servos = np.array(args.servos, dtype=float)
        if args.deg:
            servos = np.radians(servos)
        fk = kin.forward(servos)   # the same reachability rule as inverse kinematics
        if not fk.found:
            raise UnreachablePoseError(f"servo angles {np.round(servos, 6).tolist()} rad: "
                                       f"{fk.reason}")
        return configuration_with_ball(sm, fk.q)
    if args.pose is not None:
        pose = np.array(args.pose, dtype=float)
        if args.deg:
            pose[3:] = np.radians(pose[3:])
    else:
        pose = geo.home_pose(sm.params)
    ik = kin.inverse(pose)
    if not ik.found:
        raise UnreachablePoseError(f"pose {np.round(pose, 6).tolist()} (m, rad): {ik.reason}")
    return configuration_with_ball(sm, ik.q)


def _hold(seconds: float | None, step: Any = None, period: float = 1.0 / SWEEP_FPS) -> None:
    """Wait ``seconds`` (forever when ``None``), calling ``step()`` every ``period``."""
    deadline = None if seconds is None else time.monotonic() + seconds
    while deadline is None or time.monotonic() < deadline:
        if step is not None:
            step()
        wait = period if step is not None else 0.5
        if deadline is not None:
            wait = min(wait, deadline - time.monotonic())
        if wait > 0:
            time.sleep(wait)


def run(args: argparse.Namespace) -> int:
    """Run ``stewart view``; returns the exit code (0).

    Raises:
        UnreachablePoseError: the pose, the servo angles or a sweep frame is unreachable.
        InputError: malformed numbers or ``--hold`` negative.
    """
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import build_model
    from stewart.params import load_params

    hold = args.hold
    if hold is not None and not (math.isfinite(hold) and hold >= 0):
        raise InputError(f"--hold = {plain(hold)} s: allowed a finite number >= 0")
    sm = build_model(load_params(args.params))
    kin = Kinematics(sm)
    if args.sweep:
        if args.pose is not None or args.servos is not None:
            print("stewart view: --sweep shows the tilt sweep around home; --pose/--servos "
                  "ignored", file=sys.stderr)
        configurations = sweep_configurations(sm, kin)
        q = configurations[0]
    else:
        configurations = None
        q = _configuration(args, sm, kin)

    if args.html:
        path = write_html(sm, args.html, q=q, sweep=configurations or False,
                          place_ball=False)
        print(path)
        return 0

    viz = create_visualizer(sm)
    try:
        viz.display(q)
        print(f"meshcat viewer: {viz.viewer.url()}")
        print("press Ctrl-C to quit" if hold is None else f"holding for {hold:g} s")
        sys.stdout.flush()
        step = None
        if configurations:
            frames = itertools.cycle(configurations)

            def step() -> None:
                viz.display(next(frames))

        try:
            _hold(hold, step)
        except KeyboardInterrupt:
            print()
    finally:
        proc = getattr(viz.viewer.window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return 0
