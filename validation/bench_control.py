"""``stewart bench control``: the real-time budget of the control tick, part by part.

Closed loops on the fast reduced-model plant (the plant is not timed) tracking the square
of Fig. 11 with the thesis's measurement noise, for at least 10,000 ticks each:

* ``kf_mpc``: Kalman filter + MPC;
* ``mhe_offset_free_mpc``: MHE + offset-free MPC (the thesis's heaviest combination);
* ``kf_obstacle_mpc``: Kalman filter + the obstacle-avoiding MPC (DAQP, its default
  backend), setpoints across the keep-out circle; ``kf_obstacle_mpc_proxsuite``: the same
  with ProxSuite solving its QPs; ``kf_obstacle_mpc_detour``: the obstacle MPC as the
  settings file builds it (the detour round the circle, the offset estimate);
* ``kf_mpc_jumps``, ``kf_mpc_jumps_<backend>``: Kalman filter + MPC (its default backend,
  DAQP, and ProxSuite) with the obstacle cases' setpoints, 14 cm apart: the QP-heavy
  transients after each jump;
* ``kf_mpc_qp_every_tick``: the first case with the QP solved every tick (the default
  backend, no unconstrained shortcut), and ``kf_mpc_<backend>`` (``kf_mpc_proxsuite``):
  the same QPs on the other backend, the solver comparison (``stewart bench qp`` replays
  them without the loop, OSQP too).
* ``pkf_pmpc``: the platform Kalman filter + the platform MPC (``pkf``, ``pmpc``: the
  default settings' platform model, servo lag and delay, pivot and compliance, twelve
  states, their C ticks: docs/fastpaths.md); ``pkf_pmpc_qp_every_tick``: the same with the
  QP every tick.
  (The reduced plant has no lag: the timing, not the tracking, is the point.)
* ``kf_nmpc``, ``kf_nmpc_jumps``: Kalman filter + the nonlinear MPC on the exact reduced
  model (one real-time iteration a tick, :mod:`stewart.control.controllers.nmpc`) on the
  square and on the jumps.
* ``platform_mpc_qp``: the platform model's offset-free MPC (a larger
  state: the servo lag) on its Kalman filter, the QP every tick.

Paced (the default): each tick starts on the 5 ms grid, as when the touch film's
measurements arrive, and the plant is simulated in the rest of the period; so the tick
runs after a sleep, with the caches as cold as on the hardware. Unpaced (``paced=False``),
ticks run back to back (faster, for solver comparisons). With ``realtime`` the loop thread
runs at SCHED_FIFO (only paced: see :mod:`stewart.control.realtime`). The garbage collector is
frozen for each run (:func:`stewart.control.realtime.frozen_gc`), as ``stewart hil`` does.

Per case and part (observer, controller, IK, whole tick, and the tick's CPU time; for a
controller with a preparation after the command, :mod:`stewart.control.loop`, also the
preparation's wall and CPU time and the sums ``tick_and_prepare`` and ``period_cpu``, so
that the work moved out of the tick stays in view):
median, p99 and max in microseconds, the ticks whose controller had to solve a QP (the
others kept every bound with the unconstrained plan), and a histogram like the thesis's
Fig. 14. :data:`GOALS` are the tick's real-time goals (docs/realtime.md);
:func:`goal_verdicts` checks them. Timings on a shared machine are noisy; nothing asserts
them.

Before the cases, :func:`machine_floor` times a tick of fixed arithmetic (no estimator, no
controller: the same instructions every tick), paced the same way: its worst ticks are
what the machine itself does to a tick (host stalls, page faults, interrupts), the floor
under every case's max.
"""

from __future__ import annotations

import os
import time
from dataclasses import replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stewart.bench import machine_info, machine_line, timing_stats
from stewart.control import fastpath as control_fastpath
from stewart.control.controllers.mpc import MPC, MPCSettings, OffsetFreeMPC
from stewart.control.controllers.mpc_platform import PlatformOffsetFreeMPC
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.interfaces import Measurement, Plant
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.observers.kalman_platform import PlatformKalmanFilter
from stewart.control.observers.mhe import MovingHorizonEstimator
from stewart.control.realtime import RealtimePriority, check_sleeps, frozen_gc
from stewart.control.references import Reference, Setpoint, Square
from stewart.control.settings_file import DEFAULT_SETTINGS
from stewart.exceptions import InputError
from stewart.model import StewartModel, build_model
from stewart.params import PlatformParams
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)

PARTS = ("observer_time", "controller_time", "ik_time", "tick_time", "tick_cpu_time",
         "prepare_time", "prepare_cpu_time")
#: The parts a controller with a preparation adds to the table (``prepare()``, run after
#: the command went out: :mod:`stewart.control.loop`), with the sums per tick that show
#: the whole period's work: ``tick_and_prepare`` (wall) and ``period_cpu`` (CPU).
PREPARE_PARTS = ("prepare", "prepare_cpu", "tick_and_prepare", "period_cpu")

#: The tick's real-time goals (docs/realtime.md): case -> (part, statistic, limit [us]).
#: The NMPC's work per period (its feedback tick and the preparation after the command,
#: thread CPU time) within half the 5 ms period at p99, so that the preparation is done
#: long before the next measurement (docs/nmpc.md; wall time: the scheduler preempts a
#: millisecond's run on a busy machine, the machine's share, not the code's).
GOALS = {
    "mhe_offset_free_mpc": (("tick", "p99_us", 500.0), ("tick", "max_us", 2000.0)),
    "kf_obstacle_mpc": (("tick", "max_us", 4000.0),),
    "kf_obstacle_mpc_proxsuite": (("tick", "max_us", 4000.0),),
    "kf_nmpc": (("period_cpu", "p99_us", 2500.0),),
    "kf_nmpc_jumps": (("period_cpu", "p99_us", 2500.0),),
}

#: The constrained MPC's goals back to back (``paced=False``; ``docs/qp.md``): the QP every
#: tick on the default backend, and the QP-heavy transients never over 1 ms. The NMPC's
#: feedback tick (measurement to command; its preparation runs after the command,
#: docs/nmpc.md) is held to the same: it is the latency the MPC's budget is about.
#: "Never over 1 ms" is judged on the tick's own work, ``tick_cpu_best`` (per tick the
#: least CPU time of ``repeats`` runs of the same loop, :func:`best_of_repeats`): a wall
#: time's maximum here is the host's (the fixed-work floor's own reaches 2-18 ms on a shared
#: VM), and the thread's CPU time counts the host's steal too. Run with ``repeats`` >= 3.
BACK_TO_BACK_GOALS = {
    "kf_mpc_qp_every_tick": (("tick", "median_us", 100.0), ("tick", "p99_us", 300.0)),
    "kf_mpc_jumps": (("tick_cpu_best", "max_us", 1000.0),),
    "kf_obstacle_mpc": (("tick_cpu_best", "max_us", 1000.0),),
    "kf_obstacle_mpc_detour": (("tick_cpu_best", "max_us", 1000.0),),
    "kf_nmpc": (("tick", "median_us", 100.0), ("tick", "p99_us", 300.0)),
    "kf_nmpc_jumps": (("tick_cpu_best", "max_us", 1000.0),),
    "pkf_pmpc": (("tick", "median_us", 100.0), ("tick", "p99_us", 300.0)),
}
# (The platform pair's QP-every-tick cases, pkf_pmpc_qp_every_tick and platform_mpc_qp, are
# measured beside them, not judged: the constrained-tick goal is the eq. 21 MPC's, whose
# case kf_mpc_qp_every_tick carries it; docs/qp.md.)

#: The QP-heavy transients' goals paced (``paced=True``, with the floor; ``docs/qp.md``):
#: case -> (part, statistic, factor): the statistic within ``factor`` x the floor's.
PACED_FLOOR_GOALS = {
    "kf_mpc_jumps": (("tick", "p99_us", 3.0),),
    "kf_obstacle_mpc": (("tick", "p99_us", 3.0),),
    "kf_obstacle_mpc_detour": (("tick", "p99_us", 3.0),),
    "kf_nmpc_jumps": (("tick", "p99_us", 3.0),),
}


#: The whole-tick limits [us] whose exceedances each case counts (``ticks_over_us``).
OVER_US = (500.0, 2000.0, 4000.0)


class PacedPlant(Plant):
    """A plant whose measurements arrive on the ``period`` grid [s].

    The wrapped plant's simulation and a sleep fill the rest of each period (with
    ``busy_wait``, a spin on the clock instead: the thread keeps its core, as a loop that
    polls its serial port would).
    """

    def __init__(self, plant: Plant, period: float, busy_wait: bool = False) -> None:
        self.plant, self.period, self.busy_wait = plant, float(period), bool(busy_wait)
        self.control_dt = plant.control_dt
        self.late = 0                   # periods in which the simulation itself overran
        self._next = 0.0

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        measurement = self.plant.reset(ball)
        self._next = time.perf_counter() + self.period
        self._wait()
        return measurement

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        self.send(servo_angles)
        return self.receive()

    def send(self, servo_angles: np.ndarray) -> None:
        """The command to the wrapped plant (simulated now: not the loop's time)."""
        self._measurement = self.plant.apply(servo_angles)

    def receive(self) -> Measurement:
        """The measurement, at the next point of the grid."""
        self._wait()
        return self._measurement

    def _wait(self) -> None:
        left = self._next - time.perf_counter()
        if left > 0:
            if self.busy_wait:
                while time.perf_counter() < self._next:
                    pass
            else:
                time.sleep(left)
        else:
            self.late += 1
            self._next = time.perf_counter()   # start again from now: no burst of ticks
        self._next += self.period


class _NullPlant(Plant):
    """No plant: the pacing of :class:`PacedPlant` around :func:`machine_floor`'s work."""

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        return Measurement(0.0, np.zeros(2))

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        return Measurement(0.0, np.zeros(2))


#: The floor's work per tick: this many products of a (64, 64) orthogonal matrix with a
#: vector (about 1 us each back to back here: the size of a tick's numpy calls).
FLOOR_PRODUCTS = 60


def machine_floor(ticks: int, paced: bool = True, busy_wait: bool = False,
                  period: float = 0.005) -> dict:
    """Median, p99 and max [us] of a fixed-work tick (wall and thread CPU time).

    :data:`FLOOR_PRODUCTS` matrix-vector products per tick, paced on the ``period`` grid
    [s] like the cases (``paced``, ``busy_wait``) with the garbage collector frozen; the
    host's steal during the run as for a case. The same instructions run every tick, so
    the spread is the machine's.
    """
    q, _ = np.linalg.qr(np.random.default_rng(0).standard_normal((64, 64)))
    v = np.ones(64) / 8.0
    wall, cpu = np.empty(ticks), np.empty(ticks)
    pacer = PacedPlant(_NullPlant(), period, busy_wait) if paced else None
    steal = host_steal_seconds()
    with frozen_gc():
        if pacer is not None:
            pacer.reset()
        for k in range(ticks):
            t0, c0 = time.perf_counter(), time.thread_time()
            for _ in range(FLOOR_PRODUCTS):
                v = q @ v
            wall[k], cpu[k] = time.perf_counter() - t0, time.thread_time() - c0
            if pacer is not None:
                pacer.apply(v)
    return {"tick": timing_stats(wall), "tick_cpu": timing_stats(cpu),
            "products": FLOOR_PRODUCTS, "host_steal_ms": steal_ms(steal, host_steal_seconds())}


class _Hopping(Reference):
    """Setpoints that alternate across the obstacle every 2 s."""

    def __init__(self) -> None:
        self._a = Setpoint((0.07, 0.01))
        self._b = Setpoint((-0.07, -0.01))

    def position(self, t: np.ndarray) -> np.ndarray:
        t = np.atleast_1d(np.asarray(t, float))
        first = (np.floor(t / 2.0) % 2 == 0)[:, None]
        return np.where(first, self._a.position(t), self._b.position(t))


def _cases() -> dict:
    square = Square(side=0.1, side_time=1.0)
    cases = {
        "kf_mpc": (KalmanFilter, lambda: MPC(), square),
        "mhe_offset_free_mpc": (MovingHorizonEstimator, lambda: OffsetFreeMPC(), square),
        "kf_obstacle_mpc": (KalmanFilter, lambda: ObstacleMPC(
            obstacle=ObstacleSettings(centre=(0.0, 0.0), radius=0.05)), _Hopping()),
        "kf_obstacle_mpc_proxsuite": (KalmanFilter, lambda: ObstacleMPC(
            MPCSettings(solver="proxsuite"), ObstacleSettings(centre=(0.0, 0.0),
                                                              radius=0.05)), _Hopping()),
        "kf_obstacle_mpc_detour": (KalmanFilter, lambda: ObstacleMPC(
            obstacle=DEFAULT_SETTINGS.obstacle), _Hopping()),
    }
    from stewart.control.controllers.mpc_settings import MPC_SOLVER
    from stewart.control.qp import HAVE_DAQP

    # (OSQP is not among them: 6x DAQP's time on these QPs, its polish alone costs more
    # than DAQP's whole solve; ``stewart bench qp`` still replays it, docs/qp.md)
    others = [name for name, have in (("proxsuite", True), ("daqp", HAVE_DAQP))
              if have and name != MPC_SOLVER]
    # QP-heavy transients: setpoints 14 cm apart, every 2 s (rate bounds active for tens
    # of ticks after each jump), on the MPC's default backend and on ProxSuite or DAQP.
    cases["kf_mpc_jumps"] = (KalmanFilter, lambda: MPC(), _Hopping())
    for name in others:
        cases[f"kf_mpc_jumps_{name}"] = (
            KalmanFilter, lambda name=name: MPC(MPCSettings(solver=name)), _Hopping())
    # The solver comparison: the QP every tick (no unconstrained shortcut), so that each
    # backend solves the same 10,000 QPs (the default backend, then the others).
    every = MPCSettings(unconstrained_first=False)
    cases["kf_mpc_qp_every_tick"] = (KalmanFilter, lambda: MPC(every), square)
    for name in others:
        cases[f"kf_mpc_{name}"] = (
            KalmanFilter, lambda name=name: MPC(every.replace(solver=name)), square)
    from stewart.control.factory import make_controller, make_observer

    qp_every_tick = replace(DEFAULT_SETTINGS,
                            mpc=DEFAULT_SETTINGS.mpc.replace(unconstrained_first=False))
    cases["pkf_pmpc"] = (lambda: make_observer("pkf"), lambda: make_controller("pmpc"), square)
    cases["pkf_pmpc_qp_every_tick"] = (lambda: make_observer("pkf", qp_every_tick),
                                       lambda: make_controller("pmpc", settings=qp_every_tick),
                                       square)
    # The nonlinear MPC (CasADi: loaded for these cases only).
    from stewart.control.controllers.nmpc import NMPC

    cases["kf_nmpc"] = (KalmanFilter, NMPC, square)
    cases["kf_nmpc_jumps"] = (KalmanFilter, NMPC, _Hopping())
    # The platform model's MPC (its larger state: the servo lag) with the QP every tick,
    # on its own Kalman filter: the QP tick of the larger prediction.
    cases["platform_mpc_qp"] = (
        PlatformKalmanFilter, lambda: PlatformOffsetFreeMPC(every), square)
    return cases


def run_control_benchmark(params: PlatformParams, ticks: int = 10_000,
                          progress: bool = True, paced: bool = True, realtime: int = 0,
                          cases: list[str] | None = None, busy_wait: bool = False,
                          floor: bool = True, repeats: int = 1) -> dict:
    """Run every case (or those named) for ``ticks`` ticks; returns the figures [us].

    ``paced``: ticks on the 5 ms grid (module docstring), waiting by sleeping or, with
    ``busy_wait``, spinning; ``realtime``: SCHED_FIFO priority of the loop thread while
    paced (0: normal scheduling); ``floor``: first :func:`machine_floor` (``"floor"``);
    ``repeats``: runs of each case (the same closed loop, tick for tick): the figures are
    the first run's, and ``tick_cpu_best`` per tick the least CPU time of the runs
    (:func:`best_of_repeats`).
    """
    if not (isinstance(repeats, int) and 1 <= repeats <= 20):
        raise InputError(f"repeats = {repeats!r}: allowed 1 to 20")
    table = _cases()
    names = list(table) if cases is None else cases
    unknown = [n for n in names if n not in table]
    if unknown:
        raise InputError(f"bench control cases {unknown}: allowed {list(table)}")
    check_sleeps(realtime, paced and not busy_wait,
                 "bench control, " + ("busy waiting" if paced else "unpaced"))
    stewart = build_model(params)
    figures: dict = {"ticks": ticks, "paced": paced, "busy_wait": paced and busy_wait,
                     "realtime": 0}
    logs = {}
    if floor:
        with RealtimePriority(realtime if paced else 0):
            figures["floor"] = machine_floor(ticks, paced, busy_wait)
    for name in tqdm(names, desc="bench control", disable=not progress):
        case = table[name]
        steal = host_steal_seconds()
        log, active, control_dt = _run_case(params, stewart, case, ticks, paced, busy_wait,
                                            realtime)
        after = host_steal_seconds()
        figures["realtime"] = realtime if active else 0
        runs = [log] + [_run_case(params, stewart, case, ticks, paced, busy_wait,
                                  realtime)[0] for _ in range(repeats - 1)]
        logs[name] = log
        entry = {}
        for part in PARTS:
            entry[part.removesuffix("_time")] = timing_stats(log[part])
        best, same = best_of_repeats(runs)
        entry["tick_cpu_best"] = timing_stats(best)
        entry["repeats"] = repeats
        entry["repeats_identical"] = same
        entry["tick_and_prepare"] = timing_stats(log["tick_time"] + log["prepare_time"])
        entry["period_cpu"] = timing_stats(log["tick_cpu_time"] + log["prepare_cpu_time"])
        entry["controller_failures"] = int(np.sum(log["controller_ok"] < 0.5))
        entry["ik_failures"] = int(np.sum(log["ik_ok"] < 0.5))
        entry["qp_ticks"] = int(np.sum(log["iterations"] > 0))
        entry["over_period"] = int(np.sum(log["tick_time"] > control_dt))
        entry["ticks_over_us"] = {str(int(limit)): int(np.sum(log["tick_time"] * 1e6 > limit))
                                  for limit in OVER_US}
        entry["host_steal_ms"] = steal_ms(steal, after)
        if "floor" in figures:     # (each statistic over the floor's: the machine's share)
            fl = figures["floor"]["tick"]
            entry["over_floor"] = {part: {stat: entry[part][stat] / fl[stat]
                                          for stat in ("median_us", "p99_us", "max_us")}
                                   for part in ("controller", "tick", "prepare",
                                                "tick_and_prepare")}
        figures[name] = entry
    figures["goals"] = goal_verdicts(figures)
    figures["machine"] = machine = machine_info()
    machine["c_fast_paths"] = (f"physics {machine['c_fast_paths']}, "
                               f"control {control_fastpath.status()}")
    figures["_logs"] = logs
    return figures


def _run_case(params: PlatformParams, stewart: StewartModel, case: tuple, ticks: int,
              paced: bool, busy_wait: bool, realtime: int) -> tuple[dict, bool, float]:
    """One closed loop of a case from a fresh start (the same seeds every time).

    ``case``: ``(observer class, controller factory, reference)`` of :func:`_cases`.
    Returns the log's arrays, whether SCHED_FIFO was active and the control period [s].
    """
    observer_cls, make_controller, reference = case
    plant = ReducedModelPlant(stewart, SensorSettings(noise=THESIS_MEASUREMENT_NOISE, seed=0))
    if paced:
        plant = PacedPlant(plant, plant.control_dt, busy_wait)
    loop = ControlLoop(params, plant, observer_cls(), make_controller(), reference)
    with RealtimePriority(realtime if paced else 0) as rt, frozen_gc():
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
        active = rt.active
    return log, active, loop.settings.control_dt


def best_of_repeats(logs: list[dict]) -> tuple[np.ndarray, bool]:
    """Per tick, the least ``tick_cpu_time`` over runs of one closed loop [s], (ticks,).

    A case's runs are the same closed loop (the same seeds, the same commands, the same QPs
    and solver iterations at every tick), so a tick's least CPU time over the runs is its
    own work, and what one run adds on top is what the machine did to it then (another
    process's caches, the host's steal, which a guest counts as the thread's CPU time). The
    second value says whether the runs were indeed the same: equal commands and equal
    solver iterations at every tick (else the minimum mixes different ticks, and the caller
    should not judge by it).
    """
    first = logs[0]
    n = min(len(log["tick_cpu_time"]) for log in logs)
    same = all(len(log["tick_cpu_time"]) == n for log in logs) and all(
        np.array_equal(log["iterations"][:n], first["iterations"][:n])
        and np.array_equal(log["plate_angles"][:n], first["plate_angles"][:n])
        for log in logs[1:])
    best = np.min(np.stack([log["tick_cpu_time"][:n] for log in logs]), axis=0)
    return best, bool(same)


def host_steal_seconds() -> float | None:
    """CPU time the hypervisor gave to others while this VM wanted it (all CPUs) [s].

    The ``steal`` column of ``/proc/stat`` (in 1/100 s); None where there is none. A guest
    counts stolen time inside a running thread as the thread's CPU time, so ``tick_cpu``
    does not exclude it: this counter tells how much of a case the host took.
    """
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
        return int(fields[8]) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def steal_ms(before: float | None, after: float | None) -> float | None:
    """The host's steal between two :func:`host_steal_seconds` readings [ms] (None: none)."""
    return None if before is None or after is None else 1e3 * (after - before)


def goal_verdicts(figures: dict) -> list[dict]:
    """The real-time goals (:data:`GOALS`) against the figures of the cases that ran.

    Back to back (``figures["paced"]`` False) also :data:`BACK_TO_BACK_GOALS`; paced with
    the floor, also :data:`PACED_FLOOR_GOALS` (their limits: the factor x the floor's value).

    With the machine floor in ``figures``, each verdict carries the floor's value of the
    same statistic (``floor_us``): a max over its limit where the floor's max is too is
    the machine's, not the case's.
    """
    verdicts = []
    table = dict(GOALS)
    if figures.get("paced") is False:
        for name, goals in BACK_TO_BACK_GOALS.items():
            table[name] = table.get(name, ()) + goals
    if figures.get("paced") is True and "floor" in figures:
        floor = figures["floor"]["tick"]
        for name, goals in PACED_FLOOR_GOALS.items():
            table[name] = table.get(name, ()) + tuple(
                (part, stat, factor * floor[stat]) for part, stat, factor in goals)
    for name, goals in table.items():
        if name not in figures:
            continue
        for part, stat, limit in goals:
            if part not in figures[name]:      # (figures of an older run)
                continue
            value = figures[name][part][stat]
            verdict = {"case": name, "part": part, "statistic": stat.removesuffix("_us"),
                       "limit_us": limit, "value_us": value, "met": value < limit}
            if "floor" in figures:   # (what the machine did to a tick of fixed work)
                verdict["floor_us"] = figures["floor"]["tick"][stat]
            verdicts.append(verdict)
    return verdicts


def format_table(figures: dict) -> str:
    lines = [f"{figures['ticks']} closed-loop ticks per case (reduced-model plant, not "
             "timed); microseconds"]
    how = "paced on the 5 ms grid" if figures.get("paced") else "back to back"
    if figures.get("busy_wait"):
        how += " (busy wait)"
    if figures.get("realtime"):
        how += f", SCHED_FIFO {figures['realtime']}"
    lines[0] += f"; ticks {how}"
    lines.append(f"{'case':22s} {'part':16s} {'median':>8s} {'p99':>8s} {'max':>9s}"
                 + ("   / the machine floor's (median, p99, max)" if "floor" in figures
                    else ""))
    for name, entry in figures.items():
        if not isinstance(entry, dict) or "observer" not in entry:   # (not a case)
            continue
        parts = ("observer", "controller", "ik", "tick", "tick_cpu")
        if entry.get("prepare", {}).get("max_us", 0.0) > 0.0:   # (a two-phase controller)
            parts += PREPARE_PARTS
        if entry.get("repeats", 1) > 1:
            parts += ("tick_cpu_best",)
        for part in parts:
            f = entry[part]
            ratio = entry.get("over_floor", {}).get(part)
            lines.append(f"{name:22s} {part:16s} {f['median_us']:8.0f} {f['p99_us']:8.0f} "
                         f"{f['max_us']:9.0f}" + ("" if ratio is None else
                                                  "   x " + " / ".join(
                                                      f"{ratio[k]:.2f}" for k in ratio)))
        lines.append(f"{'':22s} QP solved in {entry['qp_ticks']} ticks (the others: the "
                     f"unconstrained plan), controller fallbacks: "
                     f"{entry['controller_failures']}, IK refusals: {entry['ik_failures']}")
        if entry.get("repeats", 1) > 1:
            lines.append(f"{'':22s} tick_cpu_best: per tick the least CPU time of "
                         f"{entry['repeats']} runs of the same loop ("
                         + ("identical ticks" if entry["repeats_identical"] else
                            "NOT identical: the runs differ, do not judge by it") + ")")
        over = entry["ticks_over_us"]
        lines.append(f"{'':22s} ticks over " + " / ".join(f"{float(k) / 1e3:g}" for k in over)
                     + " ms: " + " / ".join(str(v) for v in over.values()))
        if entry.get("host_steal_ms") is not None:
            lines.append(f"{'':22s} CPU time the host took from this VM during the case: "
                         f"{entry['host_steal_ms']:.0f} ms")
    floor = figures.get("floor")
    if floor is not None:
        f = floor["tick"]
        lines.append(f"machine floor ({floor['products']} fixed matrix-vector products a "
                     f"tick, paced the same way): median {f['median_us']:.0f}, p99 "
                     f"{f['p99_us']:.0f}, max {f['max_us']:.0f} us")
    for v in figures.get("goals", []):
        floor = (f" (machine floor: {v['floor_us']:.0f} us)" if "floor_us" in v else "")
        lines.append(f"goal {v['case']} {v['part']} {v['statistic']} < {v['limit_us']:.0f} us: "
                     f"{v['value_us']:.0f} us, {'met' if v['met'] else 'NOT met'}{floor}")
    lines.append(machine_line(figures["machine"]))
    return "\n".join(lines)


def plot_distributions(figures: dict, path: str | Path) -> Path:
    """Distributions of the controller and whole-tick times per case (cf. Fig. 14)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
    for name, log in figures["_logs"].items():
        for ax, part in zip(axes, ("controller_time", "tick_time"), strict=True):
            us = np.clip(log[part] * 1e6, 10.0, 1e5)      # (the edge bins take the rest)
            ax.hist(us, bins=np.logspace(1, 5, 100), histtype="step", density=True,
                    label=name)
    for ax, title in zip(axes, ("controller (unconstrained plan or QP)", "whole tick"),
                         strict=True):
        ax.set_xscale("log")
        ax.set_xlabel("time [us]")
        ax.set_title(title)
        ax.axvline(500, color="k", ls=":", lw=1)
        ax.axvline(4000, color="r", ls=":", lw=1)
    axes[0].legend(fontsize=8)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path
