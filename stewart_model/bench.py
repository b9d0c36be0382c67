"""``stewart bench kinematics``: timing of the kinematics solvers (median, p99, max).

Timings on a shared machine are noisy: the benchmark reports percentiles of many solves
and the machine it ran on, and no test asserts a time.
"""

from __future__ import annotations

import os
import platform
import time

import numpy as np

from stewart import fastpath
from stewart import geometry as geo
from stewart.kinematics.analytic import analytic_ik
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import PlatformParams


def operating_box_poses(params: PlatformParams, count: int, seed: int = 0,
                        tilt: float = 0.2, shift: float = 0.005) -> np.ndarray:
    """Random poses around home, shape (count, 6).

    ``|alpha|, |beta| <= tilt`` [rad], ``|gamma| <= tilt / 2``, translations within
    ``shift`` [m].
    """
    rng = np.random.default_rng(seed)
    offsets = np.column_stack([
        rng.uniform(-shift, shift, (count, 3)),
        rng.uniform(-tilt, tilt, (count, 2)),
        rng.uniform(-tilt / 2, tilt / 2, count),
    ])
    return geo.home_pose(params) + offsets


def trajectory_poses(params: PlatformParams, count: int, rate: float = 200.0) -> np.ndarray:
    """A smooth tilt trajectory sampled at ``rate`` [Hz]: a 1 Hz circle of 0.15 rad tilt."""
    t = np.arange(count) / rate
    poses = np.tile(geo.home_pose(params), (count, 1))
    poses[:, 3] = 0.15 * np.sin(2 * np.pi * t)
    poses[:, 4] = 0.15 * np.cos(2 * np.pi * t)
    return poses


def machine_info() -> dict:
    """The machine a benchmark ran on (reported with every figure)."""
    return {"platform": platform.platform(), "processor": platform.machine(),
            "cpus": os.cpu_count(), "python": platform.python_version(),
            "c_fast_paths": fastpath.status()}


def machine_line(machine: dict) -> str:
    """One line naming the machine, for the benchmark tables."""
    fast = machine.get("c_fast_paths")
    return (f"machine: {machine['platform']}, {machine['cpus']} CPUs, Python "
            f"{machine['python']} (shared machine: timings are noisy)"
            + (f"; C fast paths {fast}" if fast else ""))


def timing_stats(times_s: list[float] | np.ndarray, iterations: list[int] | None = None
                 ) -> dict:
    """Median, p99 and max [us] and the sample count of times in seconds (+ iterations)."""
    us = np.asarray(times_s) * 1e6
    out = {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)),
           "max_us": float(np.max(us)), "samples": int(us.size)}
    if iterations is not None:
        out["median_iterations"] = float(np.median(iterations))
        out["max_iterations"] = int(np.max(iterations))
    return out


def run_kinematics_benchmark(params: PlatformParams, samples: int = 2000) -> dict:
    """Time FK and IK, cold (from home) and warm (from the previous 5 ms sample).

    Every solve includes the reachability check (``Kinematics.check_configuration``, timed
    alone as ``reachability_check``, with and without the collision test).

    Returns:
        ``{case: {median_us, p99_us, max_us, samples, ...}, "machine": {...}}``.
    """
    sm = build_model(params)
    kin = Kinematics(sm)
    box = operating_box_poses(params, samples)
    path = trajectory_poses(params, samples)
    figures: dict = {}

    ik_cold = [kin.inverse(pose) for pose in box]
    figures["ik_cold"] = timing_stats([r.solve_time for r in ik_cold],
                                      [r.iterations for r in ik_cold])
    servo_box = [r.servo_angles for r in ik_cold if r.found]
    fk_cold = [kin.forward(q) for q in servo_box]
    figures["fk_cold"] = timing_stats([r.solve_time for r in fk_cold],
                                      [r.iterations for r in fk_cold])

    q_prev = None
    ik_warm = []
    for pose in path:
        r = kin.inverse(pose, q_init=q_prev)
        q_prev = r.q
        ik_warm.append(r)
    figures["ik_warm"] = timing_stats([r.solve_time for r in ik_warm][1:],
                                      [r.iterations for r in ik_warm][1:])
    q_prev = ik_warm[0].q
    fk_warm = []
    for r_ik in ik_warm[1:]:
        r = kin.forward(r_ik.servo_angles, q_init=q_prev)
        q_prev = r.q
        fk_warm.append(r)
    figures["fk_warm"] = timing_stats([r.solve_time for r in fk_warm],
                                      [r.iterations for r in fk_warm])

    single = []
    for pose in box[: min(samples, 2000)]:
        t0 = time.perf_counter()
        analytic_ik(params, pose)
        single.append(time.perf_counter() - t0)
    figures["analytic_ik_single"] = timing_stats(single)
    t0 = time.perf_counter()
    analytic_ik(params, box)
    figures["analytic_ik_batch_per_pose"] = {
        "median_us": (time.perf_counter() - t0) / len(box) * 1e6, "samples": len(box)}

    jac_times = []
    for r in fk_warm[: min(len(fk_warm), 2000)]:
        t0 = time.perf_counter()
        kin.platform_jacobian(r.q)
        jac_times.append(time.perf_counter() - t0)
    figures["platform_jacobian"] = timing_stats(jac_times)
    # The reachability rule alone (part of every FK and IK solve above), on the warm path.
    for case, collisions in (("reachability_check", True),
                             ("reachability_check_no_collision", False)):
        check_times = []
        for r in fk_warm[: min(len(fk_warm), 2000)]:
            t0 = time.perf_counter()
            kin.check_configuration(r.q, collisions=collisions)
            check_times.append(time.perf_counter() - t0)
        figures[case] = timing_stats(check_times)
    figures["accuracy"] = {
        "fk_warm_max_pose_error": float(max(np.max(np.abs(f.pose - p))
                                            for f, p in zip(fk_warm, path[1:], strict=True))),
        "all_found": bool(all(r.found for r in ik_warm + fk_warm + fk_cold)),
    }
    figures["machine"] = machine_info()
    return figures


def format_table(figures: dict) -> str:
    """A human-readable table of :func:`run_kinematics_benchmark`'s figures."""
    lines = [f"{'case':32s} {'median [us]':>12s} {'p99 [us]':>10s} {'max [us]':>10s} "
             f"{'iters (med/max)':>16s}"]
    for case, f in figures.items():
        if "median_us" not in f:
            continue
        iters = (f"{f['median_iterations']:.0f}/{f['max_iterations']}"
                 if "median_iterations" in f else "")
        p99 = f"{f['p99_us']:10.1f}" if "p99_us" in f else " " * 10
        mx = f"{f['max_us']:10.1f}" if "max_us" in f else " " * 10
        lines.append(f"{case:32s} {f['median_us']:12.1f} {p99} {mx} {iters:>16s}")
    acc = figures["accuracy"]
    lines.append(f"warm FK max pose error {acc['fk_warm_max_pose_error']:.2e}; "
                 f"all solves found: {acc['all_found']}")
    lines.append(machine_line(figures["machine"]))
    return "\n".join(lines)


def run_simulation_benchmark(params: PlatformParams, seconds: float = 10.0,
                             physics_dt: float | None = None, integrator: str | None = None
                             ) -> dict:
    """Real-time factor of the full model over ``seconds`` of simulated time.

    Two cases on a 1 Hz, 0.1 rad tilt circle with the ball rolling: ``plant`` steps the
    simulator with precomputed servo commands (the plant alone, as a controller or the
    HIL emulator uses it); ``with_ik`` also runs the Pinocchio IK every tick
    (``Simulator.command_pose``). ``physics_dt`` [s] and ``integrator``: the simulator's
    defaults when None. Besides the times, the cost in evaluations of the dynamics per
    simulated second (which does not depend on the machine's load).

    Returns:
        ``{case: {real_time_factor, tick_median_us, tick_p99_us, ticks, events,
        evaluations_per_second}, "settings": ..., "machine": ...}``.
    """
    from stewart.dynamics.simulation_settings import SimulationSettings
    from stewart.dynamics.simulator import Simulator

    sm = build_model(params)
    defaults = SimulationSettings()
    settings = SimulationSettings(
        physics_dt=defaults.physics_dt if physics_dt is None else physics_dt,
        integrator=defaults.integrator if integrator is None else integrator)
    ticks = round(seconds / settings.control_dt)
    home = geo.home_pose(params)
    t = np.arange(1, ticks + 1) * settings.control_dt
    poses = np.tile(home, (ticks, 1))
    poses[:, 3] = 0.1 * np.sin(2 * np.pi * t)
    poses[:, 4] = 0.1 * np.cos(2 * np.pi * t) - 0.1
    kin = Kinematics(sm)
    commands, q_prev = [], None
    for pose in poses:
        r = kin.inverse(pose, q_init=q_prev)
        q_prev = r.q
        commands.append(r.servo_angles)
    figures: dict = {}
    for case in ("plant", "with_ik"):
        sim = Simulator(sm, settings)
        sim.reset(home, ball=(0.0, 0.0))
        times = []
        t_start = time.perf_counter()
        for k in range(ticks):
            t0 = time.perf_counter()
            if case == "plant":
                sim.step(commands[k])
            else:
                sim.command_pose(poses[k])
            times.append(time.perf_counter() - t0)
        wall = time.perf_counter() - t_start
        us = np.array(times) * 1e6
        figures[case] = {"real_time_factor": seconds / wall,
                         "tick_median_us": float(np.median(us)),
                         "tick_p99_us": float(np.percentile(us, 99)), "ticks": ticks,
                         "events": len(sim.events),
                         "evaluations_per_second": sim.evaluations / seconds}
    figures["settings"] = {"seconds": seconds, "physics_dt_s": settings.physics_dt,
                           "control_dt_s": settings.control_dt,
                           "integrator": settings.integrator,
                           "integration": settings.describe()}
    figures["machine"] = machine_info()
    return figures


def format_simulation_table(figures: dict) -> str:
    """A human-readable table of :func:`run_simulation_benchmark`'s figures."""
    s = figures["settings"]
    lines = [f"{s['seconds']:g} s simulated; {s['integration']}",
             f"{'case':10s} {'real-time factor':>17s} {'tick median [us]':>17s} "
             f"{'tick p99 [us]':>14s} {'evaluations/s':>14s}"]
    for case in ("plant", "with_ik"):
        f = figures[case]
        lines.append(f"{case:10s} {f['real_time_factor']:17.2f} {f['tick_median_us']:17.0f} "
                     f"{f['tick_p99_us']:14.0f} {f['evaluations_per_second']:14.0f}")
    lines.append(machine_line(figures["machine"]))
    return "\n".join(lines)
