"""``stewart sim``: run the full model on a prescribed plate motion; CSV, plots, 3-D replay.

Plate-motion syntax (``--plate-motion``): comma-separated ``KEY=TERM`` items, KEY one of
``x, y, z`` (offsets from the home pose [m]) or ``alpha, beta, gamma`` (plate angles
[rad], or degrees with ``--deg``), TERM one of

* ``A`` or ``const:A``: a constant;
* ``step:A@T``: 0 before ``T`` seconds, ``A`` after;
* ``ramp:R@T``: ``R * (t - T)`` after ``T`` (a rate ``R`` per second), 0 before;
* ``sin:A@F`` or ``sin:A@F@P``: ``A sin(2 pi F t + P)`` (``F`` in Hz, phase ``P`` [rad]).

Several terms for one key add up: ``beta=sin:0.05@1,beta=step:0.02@0.5``. Example:
``stewart sim --plate-motion "alpha=sin:0.05@1,beta=step:0.03@0.2" --duration 2``.

The command runs the full Pinocchio model (servo model, loops, rolling ball) at the
control rate, commanding each pose through the Pinocchio IK, and writes the run as CSV
(``--out``), a plot of the ball under each model (the full model, and the reduced models
of :mod:`stewart.ball.models` driven by the commanded plate motion), and a meshcat
animation (``--html``).

``--view`` shows the run live in the browser as it is computed (:mod:`stewart.cli.live_view`):
the plate and the ball, plots of the ball and the plate angles, and each control tick's
compute time. The simulation is not real-time by nature: with ``--view`` it is paced to real
time (each tick waits until its simulated time is due on the wall clock), so that the page
shows the motion at its true speed; a model slower than real time runs as fast as it can and
the page shows the newest state it reached (its plots' time axis is simulated time). A lag
up to :data:`PACE_SLACK` is made up (an oversleep, a slow tick); a longer one moves the
schedule, so that a stall is not followed by a burst faster than real time.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart.cli.options import add_vector_option
from stewart.dynamics.simulation_settings import INTEGRATORS, SimulationSettings
from stewart.exceptions import InputError

KEYS = ("x", "y", "z", "alpha", "beta", "gamma")
#: Pacing with ``--view``: the run makes up a lag up to this long [s]; a longer one (a stall)
#: moves the schedule instead, so the page never shows a burst faster than real time.
PACE_SLACK = 0.1


@dataclass(frozen=True)
class Term:
    """One term of a plate-motion channel (see the module docstring)."""

    kind: str
    value: float
    at: float = 0.0
    phase: float = 0.0

    def __call__(self, t: np.ndarray) -> np.ndarray:
        t = np.asarray(t, float)
        if self.kind == "const":
            return np.full_like(t, self.value)
        if self.kind == "step":
            return np.where(t >= self.at, self.value, 0.0)
        if self.kind == "ramp":
            return np.where(t >= self.at, self.value * (t - self.at), 0.0)
        return self.value * np.sin(2 * np.pi * self.at * t + self.phase)

    def derivatives(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """First and second time derivatives (steps: 0 away from the jump)."""
        t = np.asarray(t, float)
        zero = np.zeros_like(t)
        if self.kind in ("const", "step"):
            return zero, zero
        if self.kind == "ramp":
            return np.where(t >= self.at, self.value, 0.0), zero
        w = 2 * np.pi * self.at
        return (self.value * w * np.cos(w * t + self.phase),
                -self.value * w * w * np.sin(w * t + self.phase))


def parse_plate_motion(spec: str, deg: bool = False) -> dict[str, list[Term]]:
    """Parse ``--plate-motion``; angles converted to radians when ``deg``."""
    channels: dict[str, list[Term]] = {}
    if not spec.strip():
        raise InputError("--plate-motion is empty: give e.g. 'beta=sin:0.05@1'")
    for item in spec.split(","):
        key, sep, term = item.strip().partition("=")
        key = key.strip()
        if not sep or key not in KEYS:
            raise InputError(f"--plate-motion item {item!r}: expected KEY=TERM with KEY one "
                             f"of {', '.join(KEYS)}")
        parts = term.strip().split(":")
        kind, args = (parts[0], parts[1]) if len(parts) == 2 else ("const", parts[0])
        try:
            numbers = [float(a) for a in args.split("@")]
        except ValueError:
            raise InputError(f"--plate-motion item {item!r}: {args!r} is not numbers "
                             "separated by @") from None
        expected = {"const": (1,), "step": (2,), "ramp": (2,), "sin": (2, 3)}
        if kind not in expected or len(numbers) not in expected[kind]:
            raise InputError(f"--plate-motion item {item!r}: allowed terms A, const:A, "
                             "step:A@T, ramp:R@T, sin:A@F[@P]")
        if not all(math.isfinite(n) for n in numbers):
            raise InputError(f"--plate-motion item {item!r}: numbers must be finite")
        value = numbers[0]
        if deg and key in ("alpha", "beta", "gamma"):
            value = math.radians(value)
        at = numbers[1] if len(numbers) > 1 else 0.0
        if kind == "sin" and not 0.0 <= at <= 100.0:
            raise InputError(f"--plate-motion item {item!r}: frequency {at} Hz outside "
                             "[0, 100]")
        phase = numbers[2] if len(numbers) > 2 else 0.0
        channels.setdefault(key, []).append(Term(kind, value, at, phase))
    return channels


def motion_function(channels: dict[str, list[Term]], home: np.ndarray
                    ) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``t (N,) -> (poses, rates, accelerations)``, each (N, 6), from parsed channels."""

    def evaluate(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        t = np.atleast_1d(np.asarray(t, float))
        pose = np.tile(home, (t.size, 1))
        rate = np.zeros((t.size, 6))
        acc = np.zeros((t.size, 6))
        for key, terms in channels.items():
            j = KEYS.index(key)
            for term in terms:
                pose[:, j] += term(t)
                d1, d2 = term.derivatives(t)
                rate[:, j] += d1
                acc[:, j] += d2
        return pose, rate, acc

    return evaluate


@dataclass(frozen=True)
class SimRun:
    """A run of ``stewart sim`` at the control rate (N samples).

    Attributes:
        t: times [s], (N,).
        commanded: commanded plate poses, (N, 6).
        plate_pose: simulated plate poses, (N, 6).
        ball: ball centre in the plate frame, (N, 2).
        servo_angles: (N, 6).
        contact: (N,) bool; normal_force: (N,) [N].
        configurations: full configurations (N, nq) for the replay.
        events: the simulator's events as text.
        integration: the method and step (``SimulationSettings.describe``).
        tick_time: compute time of each control tick [s], (N,) (the first, the reset: 0).
    """

    t: np.ndarray
    commanded: np.ndarray
    plate_pose: np.ndarray
    ball: np.ndarray
    servo_angles: np.ndarray
    contact: np.ndarray
    normal_force: np.ndarray
    configurations: np.ndarray
    events: list[str]
    integration: str = ""
    tick_time: np.ndarray | None = None


def run_simulation(stewart, channels: dict[str, list[Term]], duration: float,
                   ball: tuple[float, float] = (0.0, 0.0),
                   settings=None, progress: bool = False, feed=None) -> SimRun:
    """Run the full model on the plate motion for ``duration`` seconds.

    ``feed`` (a live view, :func:`stewart.cli.live_view.open_live_view`) gets every tick's
    row, and paces the run to real time; None: as fast as it goes.
    """
    import time

    from tqdm import tqdm

    from stewart import geometry as geo
    from stewart.dynamics.simulation_settings import SimulationSettings
    from stewart.dynamics.simulator import Simulator

    s = settings or SimulationSettings()
    sim = Simulator(stewart, s)
    home = geo.home_pose(stewart.params)
    motion = motion_function(channels, home)
    n = round(duration / s.control_dt)
    times = np.arange(n + 1) * s.control_dt
    commanded = motion(times)[0]
    obs = sim.reset(commanded[0], ball=ball)
    rows = [(obs, commanded[0], sim.q.copy())]
    ticks = np.zeros(n + 1)
    start = time.perf_counter()
    if feed is not None:
        _feed_row(feed, obs, 0.0)
    for k in tqdm(range(1, n + 1), desc="stewart sim", unit="tick", disable=not progress):
        began = time.perf_counter()
        obs = sim.command_pose(commanded[k])
        ticks[k] = time.perf_counter() - began
        rows.append((obs, commanded[k], sim.q.copy()))
        if feed is not None:  # paced: the state at t is shown once t is due
            left = start + times[k] - time.perf_counter()
            if left > 0:
                time.sleep(left)
            elif left < -PACE_SLACK:  # far behind: the next ticks do not hurry to catch up
                start -= left + PACE_SLACK
            _feed_row(feed, obs, ticks[k])
    return SimRun(
        t=np.array([r[0].t for r in rows]), commanded=np.array([r[1] for r in rows]),
        plate_pose=np.array([r[0].plate_pose for r in rows]),
        ball=np.array([r[0].ball for r in rows]),
        servo_angles=np.array([r[0].servo_angles for r in rows]),
        contact=np.array([r[0].contact for r in rows]),
        normal_force=np.array([r[0].normal_force for r in rows]),
        configurations=np.array([r[2] for r in rows]),
        events=[f"{e.t:.3f} s {e.kind}: {e.detail}" for e in sim.events],
        integration=s.describe(), tick_time=ticks)


def _feed_row(feed, obs, tick_time: float) -> None:
    """The live view's row of a simulated tick: the ball (while in contact), the plate."""
    feed.record(t=obs.t, measurement=obs.ball if obs.contact else np.nan,
                plate_angles=np.asarray(obs.plate_pose)[3:5],
                servo_angles=obs.servo_angles, tick_time=tick_time)


def write_csv(run: SimRun, path: str | Path) -> Path:
    """The run at the control rate: t, plate pose as simulated, ball, servos, contact.

    The first line is a comment (``#``) naming the integration method and step; the
    column names follow.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    with path.open("w", newline="", encoding="utf-8") as f:
        if run.integration:
            f.write(f"# stewart sim: {run.integration}\n")
        writer = csv.writer(f)
        writer.writerow(["t", *KEYS, "ball_x", "ball_y",
                         *[f"servo_{i}" for i in range(1, 7)], "contact", "normal_force"])
        for k in range(run.t.size):
            writer.writerow([f"{run.t[k]:.6f}", *[repr(float(v)) for v in run.plate_pose[k]],
                             *[repr(float(v)) for v in run.ball[k]],
                             *[repr(float(v)) for v in run.servo_angles[k]],
                             int(run.contact[k]), repr(float(run.normal_force[k]))])
    return path


def reduced_model_trajectories(params, channels: dict[str, list[Term]], run: SimRun
                               ) -> dict[str, np.ndarray]:
    """Each reduced ball model driven by the commanded plate motion: ball (N, 2) per name."""
    from stewart import geometry as geo
    from stewart.ball.base import PlateMotion
    from stewart.ball.models import simulate, standard_models

    motion = motion_function(channels, geo.home_pose(params))

    def plate_motion(t: float) -> PlateMotion:
        pose, rate, acc = motion(np.array([t]))
        return PlateMotion(pose[0], rate[0], acc[0])

    state0 = np.array([run.ball[0, 0], 0.0, run.ball[0, 1], 0.0, 0.0])
    out = {}
    for name, model in standard_models(params).items():
        result = simulate(model, plate_motion, state0, run.t, method="rk4", rk4_substeps=5)
        out[name] = result.states[:, [0, 2]]
    return out


def plot_run(run: SimRun, reduced: dict[str, np.ndarray], path: str | Path,
             film_half_size: tuple[float, float]) -> Path:
    """Ball x, y over time under each model, and the plate angles, as a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True, constrained_layout=True)
    for j, label in enumerate(("x_b", "y_b")):
        ax = axes[j]
        ax.plot(run.t, run.ball[:, j] * 1e3, "k", lw=2.5, label="full Pinocchio model")
        for name, traj in reduced.items():
            ax.plot(run.t, traj[:, j] * 1e3, lw=1.2, label=name)
        half = film_half_size[j] * 1e3
        ax.axhspan(-half, half, color="0.95", zorder=-1)
        ax.set_ylim(-1.5 * half, 1.5 * half)
        ax.set_ylabel(f"{label} [mm]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, ncol=3)
    for j, name in ((3, "alpha"), (4, "beta")):
        axes[2].plot(run.t, np.degrees(run.plate_pose[:, j]), label=f"{name} simulated")
        axes[2].plot(run.t, np.degrees(run.commanded[:, j]), "--", label=f"{name} commanded")
    axes[2].set_ylabel("plate angle [deg]")
    axes[2].set_xlabel("t [s]")
    axes[2].legend(fontsize=8, ncol=2)
    axes[2].grid(alpha=0.3)
    fig.suptitle("stewart sim: the ball under each model (reduced models driven by the "
                 "commanded plate motion)" + (f"\nfull model: {run.integration}"
                                              if run.integration else ""), fontsize=10)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def configure_parser(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--plate-motion", required=True, metavar="SPEC",
                        help="e.g. 'alpha=sin:0.05@1,beta=step:0.03@0.2' (see README)")
    parser.add_argument("--duration", type=float, default=2.0, help="seconds (default 2)")
    parser.add_argument("--deg", action="store_true", help="angles in SPEC are in degrees")
    add_vector_option(parser, "--ball", count=2, default=(0.0, 0.0), metavar="X,Y",
                      help="initial ball position on the plate [m] (default 0,0)")
    add_vector_option(parser, "--base-tilt", count=2, default=(0.0, 0.0), metavar="TX,TY",
                      help="base tilt about x and y [rad] (default level)")
    parser.add_argument("--integrator", choices=INTEGRATORS, default=INTEGRATORS[0],
                        help="rk4 (fourth order, the default) or euler (semi-implicit, "
                             "first order)")
    parser.add_argument("--dt", type=float, default=None, metavar="SECONDS",
                        help="longest integration step [s] (default "
                             f"{SimulationSettings.physics_dt:g}); steps also end at every "
                             "servo command's takeover")
    parser.add_argument("--out", metavar="FILE.csv", help="write the run as CSV")
    parser.add_argument("--plot", metavar="FILE.png", default="reports/sim/ball.png",
                        help="plot of the ball under each model (default reports/sim/)")
    parser.add_argument("--html", metavar="FILE.html", default="reports/sim/replay.html",
                        help="meshcat animation of the run (default reports/sim/)")
    parser.add_argument("--view", nargs="?", type=int, const=0, default=None, metavar="PORT",
                        help="show the run live in the browser on PORT (default: any free "
                             "port), paced to real time; docs/live_view.md")
    parser.add_argument("--view-wait", type=float, default=0.0, metavar="SECONDS",
                        help="with --view: wait up to this long for a page to open before "
                             "the run starts (default 0)")


def run(args: argparse.Namespace) -> int:
    from stewart.dynamics.platform import DynamicsSettings
    from stewart.model import build_model
    from stewart.params import load_params
    from stewart.view import write_html

    if not 0.005 <= args.duration <= 600:
        raise InputError(f"--duration = {args.duration!r} s: allowed [0.005, 600]")
    params = load_params(args.params)
    ball, tilt = tuple(args.ball), tuple(args.base_tilt)
    channels = parse_plate_motion(args.plate_motion, deg=args.deg)
    sm = build_model(params)
    physics_dt = SimulationSettings.physics_dt if args.dt is None else args.dt
    if not 1e-5 <= physics_dt <= 0.005:
        raise InputError(f"--dt = {physics_dt!r} s: allowed [1e-05, 0.005]")
    settings = SimulationSettings(integrator=args.integrator, physics_dt=physics_dt,
                                  dynamics=DynamicsSettings(base_tilt=tilt))
    print(f"integration: {settings.describe()}")
    if not 0.0 <= args.view_wait <= 3600.0:
        raise InputError(f"--view-wait = {args.view_wait!r} s: allowed [0, 3600]")
    feed = None
    if args.view is not None:
        from stewart.cli.live_view import open_live_view

        feed = open_live_view(params, port=args.view, title="stewart sim", labels={
            "measurement": "simulated ball", "estimate": None, "reference": None,
            "tick": "compute time per control tick"})
        print(f"live view: {feed.url} (paced to real time)", flush=True)
    try:
        if feed is not None and args.view_wait > 0 and not feed.wait_for_page(args.view_wait):
            print(f"live view: no page opened within {args.view_wait:g} s; running",
                  flush=True)
        result = run_simulation(sm, channels, args.duration, ball, settings, progress=True,
                                feed=feed)
    finally:
        if feed is not None:
            feed.close()
    if args.out:
        print(f"csv: {write_csv(result, args.out)}")
    reduced = reduced_model_trajectories(params, channels, result)
    print(f"plot: {plot_run(result, reduced, args.plot, params.touch_film_half_size)}")
    step = 8                                   # 5 ms ticks -> 25 frames per second
    frames = list(result.configurations[::step])
    print(f"html: {write_html(sm, args.html, sweep=frames, place_ball=False, fps=25)}")
    for event in result.events:
        print(f"event: {event}")
    final = result.ball[-1]
    print(f"ball at t = {result.t[-1]:.3f} s: ({final[0]:+.4f}, {final[1]:+.4f}) m, "
          f"in contact: {bool(result.contact[-1])}")
    return 0
