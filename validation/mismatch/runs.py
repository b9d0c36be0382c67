"""Settings, cases and full-model runs of the mismatch study (see its ``study`` module).

A :class:`Case` is one full-model run; :func:`run_full_model` runs it through
:meth:`Simulator.command_pose` every 5 ms and records a :class:`FullRun`: the ball state,
the actual plate pose and its rates (from the simulator's ``v``), the commanded pose, and
which samples count (ball on the touch film, in contact). :func:`commanded_motion` and
:func:`actual_motion` turn a run into the plate motions that drive the reduced models.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.dynamics.platform import DynamicsSettings
from stewart.dynamics.simulation_settings import SimulationSettings
from stewart.dynamics.simulator import Simulator
from stewart.exceptions import InputError, UnreachablePoseError, plain
from stewart.model import StewartModel
from stewart.validation.exact_replay import PlateTrack, plate_track
from stewart.validation.mismatch import models as mm

OPEN_LOOP = ("sine", "step", "ramp", "hold")
CLOSED_LOOP = ("square", "disturbance")


@dataclass(frozen=True)
class MismatchSettings:
    """What the mismatch study runs. SI units, radians, Hz.

    Attributes:
        amplitudes: wobble amplitudes A [rad] (rows of the maps).
        frequencies: wobble frequencies f [Hz] (columns of the maps).
        sine_duration: length of each wobble run [s].
        step_amplitudes: steps of both angles (at ``step_time``) [rad].
        ramp_amplitudes, ramp_rates: ramps of both angles to A at rate [rad, rad/s].
        open_loop_duration: length of the step and ramp runs [s].
        step_time: when steps and ramps start [s].
        square_half_side: half side of the square reference [m].
        square_side_time: time per side (fifth-order polynomial) [s].
        square_duration, disturbance_duration: closed-loop run lengths [s].
        disturbance: plate-angle offset added to ``[alpha, beta]`` [rad] ...
        disturbance_time: ... for this long from the start [s].
        pd_gain, pd_damping, pd_rate_limit, command_limit: the closed-loop PD [rad/m],
            [rad s/m], its rate limit [rad/s] and command bound [rad].
        horizons: prediction horizons [s] (the MPC's 20 x 5 ms, and 1 s).
        window_spacing: start-time spacing of the windows, per horizon [s].
        settle_time: no window starts earlier [s].
        tolerance: the verdict's bound on the position error over the first horizon [m].
        cell_percentile: a run's error figure is this percentile of its window errors
            (95: nearly the worst window, robust to a single one; the maximum is kept too).
        base_tilt: base tilt of the base-tilt runs (``DynamicsSettings.base_tilt``) [rad].
        base_tilt_kinds: case kinds that are also run on the tilted base.
        representative: (A, f) points quoted in the summary (nearest grid cells).
        max_plate_tilt: a run ends when the actual plate tilts further [rad]: beyond the
            operating box's corners (0.28 rad), short of the type-II singularity ring
            (0.37 rad); only torque-saturated servos throw the plate there.
        servo_model: the full model's servos (``SimulationSettings.servo_model``):
            ``"servo"`` (the study), ``"locked"`` (the plate held exactly, for tests).
        physics_dt, integrator: the full model's integration (``SimulationSettings``;
            the defaults are the simulator's).
        floor_tolerance: the verdict's bound on the judge's own error [m]: the exact model
            along the full model's plate motion recorded at every physics step
            (:data:`~stewart.validation.mismatch.models.FLOOR_KEY`), over the longest horizon.
    """

    amplitudes: tuple[float, ...] = (0.01, 0.02, 0.05, 0.1, 0.15, 0.2)
    frequencies: tuple[float, ...] = (0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0)
    sine_duration: float = 1.5
    step_amplitudes: tuple[float, ...] = (0.02, 0.05, 0.1, 0.2)
    ramp_amplitudes: tuple[float, ...] = (0.05, 0.2)
    ramp_rates: tuple[float, ...] = (0.5, 2.0, 8.0)
    open_loop_duration: float = 1.3
    step_time: float = 0.1
    square_half_side: float = 0.04
    square_side_time: float = 2.0
    square_duration: float = 8.0
    disturbance_duration: float = 2.5
    disturbance: float = 0.1
    disturbance_time: float = 0.1
    pd_gain: float = 0.5
    pd_damping: float = 0.25
    pd_rate_limit: float = 0.5
    command_limit: float = 0.2
    horizons: tuple[float, float] = (0.1, 1.0)
    window_spacing: tuple[float, float] = (0.025, 0.1)
    settle_time: float = 0.05
    tolerance: float = 1e-3
    cell_percentile: float = 95.0
    base_tilt: tuple[float, float] = (0.01, 0.0)
    base_tilt_kinds: tuple[str, ...] = ("square", "disturbance")
    representative: tuple[tuple[float, float], ...] = (
        (0.02, 0.5), (0.05, 2.0), (0.1, 1.0), (0.2, 0.2), (0.2, 10.0))
    max_plate_tilt: float = 0.35
    servo_model: str = "servo"
    physics_dt: float = SimulationSettings.physics_dt
    integrator: str = SimulationSettings.integrator
    floor_tolerance: float = 2e-5

    def __post_init__(self) -> None:
        def bad(name: str, allowed: str) -> InputError:
            return InputError(f"MismatchSettings.{name} = {plain(getattr(self, name))}: "
                              f"allowed {allowed}")

        for name in ("amplitudes", "step_amplitudes", "ramp_amplitudes"):
            values = getattr(self, name)
            if not all(0.0 < a <= 0.25 for a in values):
                raise bad(name, "angles in (0, 0.25] rad")
        if not self.amplitudes or list(self.amplitudes) != sorted(self.amplitudes):
            raise bad("amplitudes", "a non-empty increasing tuple")
        if not self.frequencies or list(self.frequencies) != sorted(self.frequencies) or \
                not all(0.0 < f <= 25.0 for f in self.frequencies):
            raise bad("frequencies", "an increasing tuple in (0, 25] Hz")
        if len(self.horizons) != 2 or len(self.window_spacing) != 2 or \
                not all(h >= 0.01 for h in self.horizons + self.window_spacing):
            raise bad("horizons", "two horizons and two spacings of at least 0.01 s")
        if max(self.horizons) + self.settle_time > min(
                self.sine_duration, self.open_loop_duration, self.square_duration,
                self.disturbance_duration):
            raise bad("horizons", "horizons shorter than every run minus settle_time")
        unknown = set(self.base_tilt_kinds) - set(OPEN_LOOP + CLOSED_LOOP)
        if unknown:
            raise bad("base_tilt_kinds", f"kinds from {OPEN_LOOP + CLOSED_LOOP}")
        if not 0.0 < self.tolerance < 0.1:
            raise bad("tolerance", "(0, 0.1) m")
        if not 0.0 < self.floor_tolerance < 0.01:
            raise bad("floor_tolerance", "(0, 0.01) m")
        if self.servo_model not in ("servo", "locked"):
            raise bad("servo_model", "'servo' or 'locked'")
        if not 50.0 <= self.cell_percentile <= 100.0:
            raise bad("cell_percentile", "[50, 100]")

    @classmethod
    def quick(cls, **changes: Any) -> MismatchSettings:
        """A coarse preset for tests and ``stewart validate --quick`` (about 15 s)."""
        base: dict[str, Any] = dict(
            amplitudes=(0.02, 0.08, 0.2), frequencies=(0.5, 2.0, 8.0), sine_duration=1.1,
            step_amplitudes=(0.1,), ramp_amplitudes=(0.1,), ramp_rates=(1.0,),
            open_loop_duration=1.1, square_side_time=1.0, square_duration=2.0,
            disturbance_duration=1.1, window_spacing=(0.05, 0.25),
            base_tilt_kinds=("disturbance",),
            representative=((0.02, 0.5), (0.08, 2.0), (0.2, 8.0)))
        base.update(changes)
        return cls(**base)


# ---------------------------------------------------------------------------------------
# Cases


@dataclass(frozen=True)
class Case:
    """One full-model run.

    Attributes:
        kind: ``"sine"`` (circular wobble), ``"step"``, ``"ramp"``, ``"hold"`` (plate held
            at ``alpha = beta = amplitude``), ``"square"`` or ``"disturbance"``.
        amplitude: A [rad] (wobble tilt, step/ramp/hold angle of both axes).
        frequency: wobble frequency [Hz] (0 otherwise).
        rate: ramp rate [rad/s] (0 otherwise).
        duration: planned length [s].
        base_tilt: the base's tilt in the world [rad] (the reduced models assume level).
    """

    kind: str
    amplitude: float = 0.0
    frequency: float = 0.0
    rate: float = 0.0
    duration: float = 1.0
    base_tilt: tuple[float, float] = (0.0, 0.0)

    @property
    def tilted(self) -> bool:
        return any(t != 0.0 for t in self.base_tilt)

    @property
    def closed_loop(self) -> bool:
        return self.kind in CLOSED_LOOP

    @property
    def label(self) -> str:
        text = {"sine": f"wobble A={self.amplitude:g} rad f={self.frequency:g} Hz",
                "step": f"step {self.amplitude:g} rad",
                "ramp": f"ramp to {self.amplitude:g} rad at {self.rate:g} rad/s",
                "hold": f"plate held at {self.amplitude:g} rad",
                "square": "square reference (PD)",
                "disturbance": "disturbance rejection (PD)"}[self.kind]
        return text + (" on a tilted base" if self.tilted else "")

    def angles(self, t: np.ndarray, s: MismatchSettings) -> np.ndarray:
        """Commanded ``(alpha, beta)`` of an open-loop case at times t (M,): (M, 2)."""
        t = np.asarray(t, float)
        a = self.amplitude
        if self.kind == "sine":
            w = 2.0 * math.pi * self.frequency
            return np.stack([a * np.cos(w * t), a * np.sin(w * t)], axis=-1)
        if self.kind == "hold":
            u = np.ones_like(t)
        elif self.kind in ("step", "ramp"):
            rate = self.rate if self.kind == "ramp" else a / SimulationSettings().control_dt
            u = np.clip((t - s.step_time) * rate / a, 0.0, 1.0)
        else:
            raise InputError(f"case {plain(self.kind)} is closed loop: no open-loop angles")
        return a * np.stack([u, u], axis=-1)

    def sine_motion(self, home: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, ...]]:
        """``t (M,) -> (pose, rate, accel)`` (M, 6) of the commanded wobble."""
        w, a = 2.0 * math.pi * self.frequency, self.amplitude

        def fn(t: np.ndarray) -> tuple[np.ndarray, ...]:
            c, sn = np.cos(w * t), np.sin(w * t)
            pose, rate, accel = (np.zeros((t.size, 6)) for _ in range(3))
            pose[:] = home
            pose[:, 3], pose[:, 4] = a * c, a * sn
            rate[:, 3], rate[:, 4] = -a * w * sn, a * w * c
            accel[:, 3], accel[:, 4] = -a * w * w * c, -a * w * w * sn
            return pose, rate, accel

        return fn


def study_cases(s: MismatchSettings) -> list[Case]:
    """Every run of the study, level base first, then the base-tilt runs."""
    cases = [Case("sine", a, f, duration=s.sine_duration)
             for a in s.amplitudes for f in s.frequencies]
    cases += [Case("step", a, duration=s.open_loop_duration) for a in s.step_amplitudes]
    cases += [Case("ramp", a, rate=r, duration=s.open_loop_duration)
              for a in s.ramp_amplitudes for r in s.ramp_rates]
    cases += [Case("square", duration=s.square_duration),
              Case("disturbance", s.disturbance, duration=s.disturbance_duration)]
    tilted = [Case(c.kind, c.amplitude, c.frequency, c.rate, c.duration, s.base_tilt)
              for c in cases if c.kind in s.base_tilt_kinds]
    return cases + tilted


# ---------------------------------------------------------------------------------------
# Full-model runs


@dataclass(frozen=True)
class FullRun:
    """A recorded full-model run, sampled every control period ``h`` (N + 1 samples).

    Attributes:
        case: what ran.
        t: sample times [s], (N + 1,).
        ball: full model's ball state ``[x, x', y, y', omega_n]`` (plate frame), (N + 1, 5).
        pose: actual plate pose [m, rad], (N + 1, 6).
        rate: its derivative (base-frame translation rate, Euler-angle rates), (N + 1, 6).
        command: commanded pose for each sample time (sent one period earlier; sample 0 is
            the start pose), (N + 1, 6).
        good: the ball is on the film and in contact, and no flight touched the interval
            ending at this sample, (N + 1,).
        saturated: some servo was at its torque limit at the end of the period, (N + 1,).
        planned_steps: steps the case asked for (the run stops when the ball leaves the film).
        events: the simulator's events, as text.
        stop: why the run ended ("planned", "ball left the film", "plate beyond ...",
            "unreachable: ...").
        wall_time: wall-clock time of the run [s].
        track: the plate motion and ball at the end of every physics step
            (:class:`~stewart.validation.exact_replay.PlateTrack`, for the floor).
    """

    case: Case
    t: np.ndarray
    ball: np.ndarray
    pose: np.ndarray
    rate: np.ndarray
    command: np.ndarray
    good: np.ndarray
    saturated: np.ndarray
    planned_steps: int
    events: tuple[str, ...]
    stop: str
    wall_time: float
    track: PlateTrack | None = None

    @property
    def steps(self) -> int:
        return int(self.t.size - 1)


def _square_reference(s: MismatchSettings, t: float) -> tuple[np.ndarray, np.ndarray]:
    """Square corners joined by fifth-order polynomials: position and velocity (2,)."""
    c = s.square_half_side
    corners = np.array([[-c, -c], [c, -c], [c, c], [-c, c]])
    k, tau = divmod(t / s.square_side_time, 1.0)
    a, b = corners[int(k) % 4], corners[(int(k) + 1) % 4]
    shape = tau**3 * (10.0 - 15.0 * tau + 6.0 * tau**2)
    speed = 30.0 * tau**2 * (1.0 - tau) ** 2 / s.square_side_time
    return a + (b - a) * shape, (b - a) * speed


def _sample(sim: Simulator, obs: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Ball state (5,), plate pose (6,) and pose rate (6,) from the simulator's (q, v)."""
    idx = sim.idx
    rot = pin.XYZQUATToSE3(sim.q[idx.plate_q]).rotation
    twist = sim.v[idx.plate_v]                      # local: linear, angular
    ball_rot = pin.XYZQUATToSE3(sim.q[idx.ball_q]).rotation
    spin = (rot.T @ (ball_rot @ sim.v[idx.ball_v[3:]]))[2]
    pose = np.asarray(obs.plate_pose, float)
    rate = np.concatenate([rot @ twist[:3],
                           mm.euler_rates(pose[None], twist[None, 3:])[0]])
    state = np.array([obs.ball[0], obs.ball_velocity[0], obs.ball[1], obs.ball_velocity[1],
                      spin])
    return state, pose, rate


def run_full_model(stewart: StewartModel, case: Case, s: MismatchSettings) -> FullRun:
    """Run one case on the full model and record it (see :class:`FullRun`)."""
    p = stewart.params
    sim = Simulator(stewart, SimulationSettings(
        physics_dt=s.physics_dt, integrator=s.integrator, contact_refresh=1,
        servo_model=s.servo_model,
        dynamics=DynamicsSettings(base_tilt=case.base_tilt)))
    h = sim.settings.control_dt
    n = round(case.duration / h)
    home = geo.home_pose(p)
    start = np.zeros(2) if case.closed_loop else case.angles(np.array([0.0]), s)[0]
    ball0 = (-s.square_half_side,) * 2 if case.kind == "square" else (0.0, 0.0)
    t0 = time.perf_counter()
    obs = sim.reset(home + np.array([0, 0, 0, start[0], start[1], 0]), ball=ball0)
    sim.step_log = [(sim.t, sim.q.copy(), sim.v.copy(), sim.accelerations())]
    targets = case.angles(h * np.arange(1, n + 1), s) if not case.closed_loop else None
    half = np.array(p.touch_film_half_size)
    rows, commands, flags, saturated = [], [home + np.r_[0, 0, 0, start, 0]], [], []
    n_events, command, stop = 0, np.zeros(2), "planned"

    def record(obs: Any) -> None:
        nonlocal n_events
        rows.append(_sample(sim, obs))
        flew = any(e.kind in ("lift-off", "off the plate") for e in sim.events[n_events:])
        n_events = len(sim.events)
        flags.append(bool(obs.contact and not flew and np.all(np.abs(obs.ball) <= half)))
        saturated.append(bool(np.any(sim.servos.saturated)))

    record(obs)
    for k in range(n):
        if case.closed_loop:
            ref, ref_v = (_square_reference(s, obs.t) if case.kind == "square"
                          else (np.zeros(2), np.zeros(2)))
            (ex, ey), (evx, evy) = obs.ball - ref, obs.ball_velocity - ref_v
            wanted = np.array([s.pd_gain * ey + s.pd_damping * evy,
                               -(s.pd_gain * ex + s.pd_damping * evx)])
            step = np.clip(wanted - command, -s.pd_rate_limit * h, s.pd_rate_limit * h)
            command = np.clip(command + step, -s.command_limit, s.command_limit)
            angles = command + (case.amplitude if obs.t < s.disturbance_time - 1e-9 else 0.0)
        else:
            angles = targets[k]
        target = home + np.array([0, 0, 0, angles[0], angles[1], 0])
        try:
            obs = sim.command_pose(target)
        except UnreachablePoseError as exc:
            stop = f"unreachable: {exc}"
            break
        commands.append(target)
        record(obs)
        if not flags[-1] and (sim.off_plate or np.any(np.abs(obs.ball) > half)):
            stop = "ball left the film"
            break
        if math.hypot(*obs.plate_pose[3:5]) > s.max_plate_tilt:
            flags[-1] = False
            stop = f"plate beyond {s.max_plate_tilt:g} rad of tilt"
            break
    state, pose, rate = (np.array(a) for a in zip(*rows, strict=True))
    events = tuple(f"{e.t:.3f} s {e.kind}: {e.detail}" for e in sim.events)
    return FullRun(case, h * np.arange(len(rows)), state, pose, rate, np.array(commands),
                   np.array(flags), np.array(saturated), n, events, stop,
                   time.perf_counter() - t0, plate_track(stewart, sim.step_log))


def commanded_motion(run: FullRun, home: np.ndarray) -> mm.StageMotion:
    """What the reduced models assume: the analytic wobble, else the targets joined."""
    h = float(run.t[1] - run.t[0])
    if run.case.kind == "sine":
        return mm.StageMotion.analytic(run.case.sine_motion(home), 0.0, run.steps, h)
    return mm.StageMotion.piecewise_linear(run.command, h)


def actual_motion(run: FullRun) -> mm.StageMotion:
    """The plate motion the full model produced (see ``StageMotion.from_samples``)."""
    return mm.StageMotion.from_samples(run.pose, run.rate, float(run.t[1] - run.t[0]))
