"""Solve times of the MPC and the obstacle MPC in closed loop on the discrete model.

Closed loops on the controllers' own ZOH model (no noise), >= 10,000 ticks each:

- MPC, set-point steps every 1 s in |x| <= 0.07, |y| <= 0.09 (with preview), plus a
  0.4 m/s velocity kick half-way between steps (the rates stay far from 5 rad/s with the
  thesis's weights; constraints are hardly active here);
- MPC, a 0.06 m circle at 1 Hz with finite-difference velocity references, which the ball
  cannot follow within the angle bound: the angle constraints are active ~20 % of the
  time (the hard case for the QP);
- obstacle MPC, set points every 4 s outside the circle, mostly across it.

For each ProxSuite initial guess (and with/without the duality-gap test on the circle) it
prints the QP time (update + solve; wall clock and thread CPU time, the latter insensitive
to other processes) median / p99 / p99.9 / max, the p99 of every 1000-tick window (to see a
drift), iterations and fallbacks. Then the facts of the issue: unnormalised constraint
rows (false infeasibility), the accuracy of u0 at eps_abs = 1e-5 / 1e-4 / 1e-3, and (if
OSQP is installed) the sparse formulation with a first-order solver.

Run: ``python scripts/mpc_timing.py [--ticks 12000] [--seed 0] [--quick]`` (a few minutes).
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from stewart.control.controllers.mpc import MPC, MPCSettings
from stewart.control.controllers.obstacle import ObstacleMPC, ObstacleSettings
from stewart.control.interfaces import Estimate
from stewart.control.qp import HAVE_OSQP, ProxSuiteDense


def setpoints(rng: np.random.Generator, ticks: int, every: int, obstacle: bool
              ) -> np.ndarray:
    """A (ticks + N + 2, 2) piecewise-constant reference."""
    out = np.zeros((ticks + 64, 2))
    for start in range(0, len(out), every):
        while True:
            p = rng.uniform([-0.07, -0.09], [0.07, 0.09])
            if not obstacle or np.hypot(*p) > 0.065:
                break
        out[start:start + every] = p
    return out


def closed_loop(controller: MPC, ref: np.ndarray, ticks: int, x0: np.ndarray,
                kicks: dict[int, np.ndarray] | None = None) -> dict:
    """Run ``ticks`` ticks; ``kicks``: ball velocity jumps ``{tick: [dvx, dvy]}``."""
    n = controller.N
    kicks = kicks or {}
    a, b = controller.model.A, controller.model.B
    x = x0.copy()
    qp, total, iters = np.zeros(ticks), np.zeros(ticks), np.zeros(ticks, int)
    qp_cpu = np.zeros(ticks)
    fallbacks, min_dist, worst_bound, active = 0, np.inf, 0.0, 0
    bound = np.asarray(controller.settings.state_bound)
    umax = np.asarray(controller.settings.input_bound)
    for k in range(ticks):
        if k in kicks:
            x[[1, 3]] += kicks[k]
        t0 = time.perf_counter()
        out = controller.compute(Estimate(x[:4].copy()), ref[k:k + n + 1], x[4:].copy())
        total[k] = time.perf_counter() - t0
        qp[k], iters[k] = out.solve_time, out.iterations
        if controller.last_result is not None:
            qp_cpu[k] = controller.last_result.cpu_time
        fallbacks += out.status != "ok"
        x = a @ x + b @ out.plate_rates
        active += bool(np.any(np.abs(out.plate_rates) >= 0.999 * umax)
                       or np.any(np.abs(x) >= 0.999 * bound))
        min_dist = min(min_dist, float(np.hypot(x[0], x[2])))
        worst_bound = max(worst_bound, float(np.max(np.abs(x) / bound)))
    return {"qp": qp, "qp_cpu": qp_cpu, "total": total, "iters": iters, "fallbacks": fallbacks,
            "min_dist": min_dist, "worst_bound": worst_bound, "active": active}


def summary(name: str, r: dict) -> None:
    us = r["qp"] * 1e6
    windows = [np.percentile(us[i:i + 1000], 99) for i in range(0, len(us) - 999, 1000)]
    print(f"{name:34s} QP median {np.median(us):7.1f} us  p99 {np.percentile(us, 99):7.1f}"
          f"  max {us.max():8.1f}  | compute() median {np.median(r['total']) * 1e6:6.1f}"
          f" p99 {np.percentile(r['total'], 99) * 1e6:7.1f}  | iters {r['iters'].mean():5.2f}"
          f" (max {r['iters'].max()})  fallbacks {r['fallbacks']}"
          f"  max |x|/bound {r['worst_bound']:.3f}  ticks with a bound active {r['active']}")
    cpu = r["qp_cpu"] * 1e6
    print(f"{'':34s} QP CPU time median {np.median(cpu):.1f} us  p99 {np.percentile(cpu, 99):.1f}"
          f"  p99.9 {np.percentile(cpu, 99.9):.1f}  max {cpu.max():.1f}; wall p99.9 "
          f"{np.percentile(us, 99.9):.0f} us")
    print(f"{'':34s} wall p99 per 1000 ticks [us]: " + " ".join(f"{w:.0f}" for w in windows))
    cw = [np.percentile(cpu[i:i + 1000], 99) for i in range(0, len(cpu) - 999, 1000)]
    print(f"{'':34s} CPU  p99 per 1000 ticks [us]: " + " ".join(f"{w:.0f}" for w in cw))


def circle(ticks: int, radius: float = 0.06, period: float = 1.0) -> np.ndarray:
    """A circle the ball cannot follow within the angle bound (0.06 m at 1 Hz needs
    2.4 m/s^2, the bound allows 1.4): the angle constraints are active much of the time."""
    t = np.arange(ticks + 64) * 0.005
    w = 2 * np.pi / period
    return radius * np.c_[np.cos(w * t), np.sin(w * t)]


def accuracy(settings: MPCSettings, ref: np.ndarray, x0: np.ndarray, ticks: int,
             gap_check: bool = True) -> str:
    """u0 of the warm-started eps_abs = 1e-5 MPC against a cold eps_abs = 1e-9 solve."""
    loose = MPC(settings)
    loose.solver.check_duality_gap = gap_check
    tight = MPC(settings.replace(eps_abs=1e-9, initial_guess="none", max_iter=1000,
                                 max_iter_in=1500))
    x, err, active = x0.copy(), [], 0
    umax = np.asarray(settings.input_bound)
    amax = np.asarray(settings.state_bound)[4:]
    for k in range(ticks):
        window = ref[k:k + loose.N + 1]
        out = loose.compute(Estimate(x[:4].copy()), window, x[4:].copy())
        want = tight.compute(Estimate(x[:4].copy()), window, x[4:].copy())
        err.append(np.max(np.abs(out.plate_rates - want.plate_rates)))
        active += bool(np.any(np.abs(want.plate_rates) > 0.999 * umax)
                       or np.any(np.abs(want.plate_angles) > 0.999 * amax))
        x = loose.model.A @ x + loose.model.B @ out.plate_rates
    err = np.array(err)
    return (f"median {np.median(err):.1e}, p99 {np.percentile(err, 99):.1e}, max "
            f"{err.max():.1e} rad/s ({active} of {ticks} ticks with u0 or theta_1 on a bound)")


def false_infeasibility(trials: int = 400, seed: int = 1) -> str:
    """Random states (positions and angles up to 95 % of their bounds): how often do the
    normalised and the unnormalised condensed rows disagree on feasibility?"""
    rng = np.random.default_rng(seed)
    bound = np.asarray(MPCSettings().state_bound)
    controllers = {True: MPC(MPCSettings()), False: MPC(MPCSettings(normalise_rows=False))}
    counts: dict[tuple[str, str], int] = {}
    false_inf = 0
    for _ in range(trials):
        x0 = rng.uniform(-1, 1, 6) * bound * np.array([0.95, 0.1, 0.95, 0.1, 0.95, 0.95])
        ref = np.tile(rng.uniform(-0.08, 0.08, 2), (21, 1))
        status, feasible = {}, False
        for norm, mpc in controllers.items():
            xr, ur = mpc.targets(ref, np.zeros(2))
            res = ProxSuiteDense(max_iter=100, max_iter_in=100).solve(
                mpc.build_problem(x0, np.zeros(2), xr, ur))
            status[norm] = res.status
            if norm and res.ok:   # verified: the plan keeps the physical bounds
                xs = mpc.predict(x0, mpc.inputs_of(res.x), np.zeros(2))[1:]
                feasible = bool(np.max(np.abs(xs) / bound) <= 1 + 1e-6)
        key = (status[True], status[False])
        counts[key] = counts.get(key, 0) + 1
        false_inf += feasible and status[False] != "solved"
    table = ", ".join(f"{a} / {b}: {n}" for (a, b), n in sorted(counts.items()))
    return (f"(normalised / unnormalised) {table}; feasible (verified) but the unnormalised "
            f"QP failed: {false_inf}")


def osqp_sparse_check(ticks: int = 3000) -> str:
    """u0 of the sparse formulation (states and inputs as variables) solved by OSQP,
    against the condensed ProxSuite solve at eps_abs = 1e-10, along the circle."""
    import warnings

    import osqp
    from scipy import sparse

    settings = MPCSettings(reference_velocity="finite_difference")
    loop = MPC(settings)
    tight = MPC(settings.replace(eps_abs=1e-10, initial_guess="none", max_iter=1000,
                                 max_iter_in=1500))
    a, b, n = loop.model.A, loop.model.B, loop.N
    xmax, umax = np.asarray(settings.state_bound), np.asarray(settings.input_bound)
    hx = sparse.block_diag([sparse.csc_matrix(loop.Q)] * (n - 1) + [sparse.csc_matrix(loop.P)])
    hess = sparse.triu(2 * sparse.block_diag([hx, sparse.kron(sparse.eye(n), loop.R)])).tocsc()
    dyn = sparse.hstack([sparse.kron(sparse.eye(n), -sparse.eye(6))
                         + sparse.kron(sparse.eye(n, k=-1), a), sparse.kron(sparse.eye(n), b)])
    cons = sparse.vstack([dyn, sparse.eye(8 * n)]).tocsc()
    box = np.concatenate([np.tile(xmax, n), np.tile(umax, n)])
    ref = circle(ticks)
    x = np.array([0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    variants = {"default": {}, "eps 1e-5": {"eps_abs": 1e-5, "eps_rel": 1e-5},
                "eps 1e-5 + polishing": {"eps_abs": 1e-5, "eps_rel": 1e-5, "polishing": True}}
    errors: dict[str, list[tuple[float, bool]]] = {k: [] for k in variants}
    for k in range(ticks):
        window = ref[k:k + n + 1]
        out = loop.compute(Estimate(x[:4].copy()), window, x[4:].copy())
        if k % 10 == 0:
            want = tight.compute(Estimate(x[:4].copy()), window, x[4:].copy()).plate_rates
            on_bound = bool(np.any(np.abs(want) >= 0.999 * umax)
                            or np.any(np.abs(x[4:] + settings.dt * want) >= 0.999 * xmax[4:]))
            xr, _ = loop.targets(window, np.zeros(2))
            q = np.concatenate([*(-2 * loop.Q @ xr[i] for i in range(1, n)), -2 * loop.P @ xr[n],
                                np.zeros(2 * n)])
            beq = np.zeros(6 * n)
            beq[:6] = -a @ x
            lo, hi = np.concatenate([beq, -box]), np.concatenate([beq, box])
            for name, kw in variants.items():
                solver = osqp.OSQP()
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore")
                    solver.setup(P=hess, q=q, A=cons, l=lo, u=hi, verbose=False, **kw)
                    res = solver.solve()
                u0 = res.x[6 * n:6 * n + 2]
                errors[name].append((float(np.max(np.abs(u0 - want))), on_bound))
        x = a @ x + b @ out.plate_rates
    lines = []
    for name, e in errors.items():
        arr = np.array(e)
        on, off = arr[arr[:, 1] == 1, 0], arr[arr[:, 1] == 0, 0]
        lines.append(f"   OSQP {name:22s} u0 error on a bound: median {np.median(on):.1e} max "
                     f"{on.max():.1e} ({len(on)} samples); off: median {np.median(off):.1e} "
                     f"max {off.max():.1e} rad/s")
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=12000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="only the default settings")
    args = parser.parse_args()
    ticks = args.ticks
    rng = np.random.default_rng(args.seed)
    ref_steps = setpoints(rng, ticks, 200, obstacle=False)
    ref_obs = setpoints(rng, ticks, 800, obstacle=True)
    ref_circle = circle(ticks)
    # A velocity kick (0.4 m/s) half-way between set-point changes.
    kicks = {}
    for k in range(100, ticks, 200):      # towards the plate centre, +-45 degrees
        centre = -ref_steps[k] / max(np.linalg.norm(ref_steps[k]), 1e-9)
        turn = rng.uniform(-np.pi / 4, np.pi / 4)
        rot = np.array([[np.cos(turn), -np.sin(turn)], [np.sin(turn), np.cos(turn)]])
        kicks[k] = 0.4 * rot @ centre
    x0 = np.zeros(6)
    x0_circle = np.array([0.06, 0.0, 0.0, 0.0, 0.0, 0.0])
    x0_obs = np.array([-0.07, 0.0, 0.015, 0.0, 0.0, 0.0])
    guesses = ("warm_reset_mu",) if args.quick else ("warm_reset_mu", "warm", "equality",
                                                      "none")
    obstacle = ObstacleSettings()
    circle_settings = MPCSettings(reference_velocity="finite_difference")
    print(f"load average at start: {os.getloadavg()[0]:.2f} ({os.cpu_count()} CPUs)")
    print(f"{ticks} closed-loop ticks per run, N = 20, Ts = 5 ms, eps_abs = 1e-5, "
          "ProxSuite max_iter = 30 (outer), max_iter_in = 30")
    print("-- set-point steps every 1 s with 0.4 m/s kicks (zero velocity references)")
    for guess in guesses:
        s = MPCSettings(initial_guess=guess)
        summary(f"MPC steps, {guess}", closed_loop(MPC(s), ref_steps, ticks, x0, kicks))
    print("-- a 1 Hz circle of 0.06 m (angle bounds active; finite-difference velocities)")
    for guess in guesses:
        for gap in (True,) if args.quick else (True, False):
            mpc = MPC(circle_settings.replace(initial_guess=guess))
            mpc.solver.check_duality_gap = gap
            name = f"MPC circle, {guess}" + ("" if gap else ", no gap check")
            summary(name, closed_loop(mpc, ref_circle, ticks, x0_circle))
    print("-- obstacle MPC: set points every 4 s, mostly across the circle")
    for guess in guesses:
        s = MPCSettings(initial_guess=guess)
        r = closed_loop(ObstacleMPC(s, obstacle), ref_obs, ticks, x0_obs)
        summary(f"obstacle MPC, {guess}", r)
        print(f"{'':34s} closest approach to the centre {r['min_dist'] * 1e3:.2f} mm "
              f"(radius {obstacle.radius * 1e3:.0f} mm)")
    if args.quick:
        return
    print("-- unnormalised state-constraint rows (circle, 4000 ticks)")
    summary("MPC circle, rows NOT normalised",
            closed_loop(MPC(circle_settings.replace(normalise_rows=False)), ref_circle,
                        min(ticks, 4000), x0_circle))
    print("-- accuracy of u0 (circle, 4000 ticks)")
    print("   eps_abs = 1e-5, warm_reset_mu:                  "
          + accuracy(circle_settings, ref_circle, x0_circle, 4000))
    print("   eps_abs = 1e-5, warm_reset_mu, no gap check:    "
          + accuracy(circle_settings, ref_circle, x0_circle, 4000, gap_check=False))
    print("   eps_abs = 1e-4, warm_reset_mu:                  "
          + accuracy(circle_settings.replace(eps_abs=1e-4), ref_circle, x0_circle, 4000))
    print("   eps_abs = 1e-3, warm_reset_mu:                  "
          + accuracy(circle_settings.replace(eps_abs=1e-3), ref_circle, x0_circle, 4000))
    print("-- false infeasibility of unnormalised rows (400 random states)")
    print("   " + false_infeasibility())
    if HAVE_OSQP:
        print("-- sparse formulation + OSQP (first-order) vs condensed ProxSuite (circle)")
        print(osqp_sparse_check())


if __name__ == "__main__":
    main()
    print(f"load average at the end: {os.getloadavg()[0]:.2f}")
