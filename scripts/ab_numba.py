"""A/B of the control fast paths: C (control/_fastpath.c) against numba and numpy.

Two kernels of the 200 Hz tick, each in three versions run in one process:

- the MPC's unconstrained tick (``mpc_tick``: the initial state, the affine law's plan,
  its bound test and the bounded command), on the thesis's MPC (N = 20);
- the Kalman update (``kf_step`` with the outlier gate off: predict and the Joseph-form
  correction) on the thesis's filter.

The numpy and the numba versions are the same Python function (:func:`mpc_tick_impl`,
:func:`kalman_impl`), once plain and once under ``numba.njit``; the C version is the
project's extension. Ticks are paced like ``stewart bench control`` (one call every 5 ms
after a sleep, the versions taking turns tick by tick, so that each meets the same load
and a cache that the sleep has cooled) and timed with ``time.perf_counter``; the script
prints the median and p99 per version, the first call of each numba function (its JIT
compilation), the import times of numba and of the C extension (fresh interpreters), the
agreement of the three versions, and the machine with its load.

numba is not a dependency of the project: ``pip install numba`` into the environment to
run this (``python scripts/ab_numba.py --ticks 1500``). docs/fastpaths.md has the numbers
and the decision.
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import subprocess
import sys
import time
from collections.abc import Callable

import numpy as np

from stewart.control.controllers.mpc import MPC
from stewart.control.fastpath import FAST
from stewart.control.interfaces import Measurement
from stewart.control.observers.kalman import KalmanFilter

PERIOD = 0.005


def mpc_tick_impl(Mt, limit, A, B, E, x, d, theta, u_sent, past, ref, consts,
                  plan, u, cmd):
    """``mpc_tick`` of control/_fastpath.c in numpy (1 kept, 0 a bound left, -1 not finite)."""
    if not (np.isfinite(x).all() and np.isfinite(d).all() and np.isfinite(theta).all()
            and np.isfinite(past).all() and np.isfinite(ref).all()):
        return -1
    dt = consts[0]
    x0 = np.empty(6)
    if consts[1] != 0.0:
        now = np.empty(6)
        now[:4] = x
        now[4:] = theta - dt * u_sent
        x0[:] = A @ now + B @ u_sent + E @ d
        if not np.isfinite(x0).all():
            return -1
    else:
        x0[:4] = x
        x0[4:] = theta
    v = np.concatenate((x0, d, past, ref.ravel()))
    ux = v @ Mt                                   # (Mt = M^T: rows of the data)
    if not (np.abs(ux) <= limit).all():           # (False for NaN too)
        return 0
    nu = u.size
    u[:] = ux[:nu]
    plan[0, :] = x0
    plan[1:, :] = ux[nu:].reshape(plan.shape[0] - 1, 6)
    clamped = False
    for i in range(2):                            # as MPC._safe_command
        umax, amax, r, th = consts[2 + i], consts[4 + i], ux[i], theta[i]
        nxt = min(max(th + dt * min(max(r, -umax), umax), -amax), amax)
        out = min(max((nxt - th) / dt, -umax), umax)
        clamped = clamped or abs(out - r) > 1e-3 * umax
        cmd[i] = out
        cmd[2 + i] = nxt
    cmd[4] = 1.0 if clamped else 0.0
    return 1


def kalman_impl(A, B, C, Q, R, xi, P, u, y, xi_out, P_out, gain_out):
    """Predict and correct (Joseph form), the numpy lines of ``KalmanFilter``; 0 corrected."""
    xp = A @ xi + B @ u
    pp = A @ P @ A.T + Q
    S = C @ pp @ C.T + R
    gain = np.linalg.solve(S, C @ pp).T
    ikc = np.eye(6) - gain @ C
    xi_out[:] = xp + gain @ (y - C @ xp)
    P_out[:] = ikc @ pp @ ikc.T + gain @ R @ gain.T
    gain_out[:] = gain
    return 0


def paced(calls: dict[str, Callable[[], object]], ticks: int) -> dict[str, list[float]]:
    """Each call timed once per 5 ms tick after a sleep, the versions taking turns [s]."""
    names = list(calls)
    times: dict[str, list[float]] = {n: [] for n in names}
    next_tick = time.perf_counter() + PERIOD
    for k in range(ticks * len(names)):
        delay = next_tick - time.perf_counter()
        if delay > 0:
            time.sleep(delay)
        next_tick += PERIOD
        name = names[k % len(names)]
        t0 = time.perf_counter()
        calls[name]()
        times[name].append(time.perf_counter() - t0)
    return times


def back_to_back(call: Callable[[], object], calls: int = 2000, repeats: int = 5) -> float:
    """The median over ``repeats`` of the mean time of ``calls`` calls in a row [s]."""
    means = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for _ in range(calls):
            call()
        means.append((time.perf_counter() - t0) / calls)
    return statistics.median(means)


def import_time(statement: str, setup: str = "pass", repeats: int = 3) -> float:
    """The median wall time of ``statement`` after ``setup`` in a fresh interpreter [s]."""
    code = (f"{setup}; import time; t = time.perf_counter(); {statement}; "
            "print(time.perf_counter() - t)")
    runs = [float(subprocess.run([sys.executable, "-c", code], check=True, text=True,
                                 capture_output=True).stdout) for _ in range(repeats)]
    return statistics.median(runs)


def _mpc_case() -> tuple[tuple, tuple]:
    """The arguments of an MPC tick near the centre (the plan keeps every bound)."""
    mpc = MPC()
    ref = np.tile([0.02, -0.01], (mpc.N + 1, 1))
    args = (mpc._affine[0][3], mpc._ux_limit, *mpc._model_c, np.array([0.01, 0.0, -0.005, 0.0]),
            np.zeros(2), np.array([0.01, -0.02]), np.zeros(2), np.zeros(0), ref,
            mpc._tick_consts)
    outs = (np.empty((mpc.N + 1, 6)), np.empty(2 * mpc.N), np.empty(5))
    return args, outs


def _kalman_case() -> tuple:
    """The arguments of a Kalman update: the thesis's filter, a random covariance."""
    kf = KalmanFilter()
    kf.reset(Measurement(t=0.0, ball=np.array([0.01, -0.02]), valid=True))
    rng = np.random.default_rng(0)
    a = rng.normal(size=(6, 6))
    P = 1e-4 * (a @ a.T + 0.1 * np.eye(6))
    args = (kf._A, kf._B, kf._C, kf._Q, kf._R, kf._xi.copy(), P, np.array([0.01, -0.02]),
            np.array([0.012, -0.018]))
    return args


def stats_us(times: list[float]) -> str:
    us = np.asarray(times) * 1e6
    return f"{np.median(us):7.2f} | {np.percentile(us, 99):7.2f}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=1500, help="paced ticks per version")
    args = parser.parse_args()
    if FAST is None:
        raise SystemExit("the control C fast path is off (not built or STEWART_PURE_PYTHON)")
    t0 = time.perf_counter()
    import numba
    numba_import_here = time.perf_counter() - t0

    mpc_args, mpc_outs = _mpc_case()
    kf_args = _kalman_case()
    gate_off = np.array([0.0, 3.0, 5.0, 5.0])
    gate, counters = np.zeros((15, 2)), np.zeros(3, dtype=np.int64)
    kf_outs = (np.empty(6), np.empty((6, 6)), np.empty((6, 2)))

    mpc_numba, kalman_numba = numba.njit(mpc_tick_impl), numba.njit(kalman_impl)
    jit = {}
    t0 = time.perf_counter()
    mpc_numba(*mpc_args, *(o.copy() for o in mpc_outs))
    jit["mpc_tick"] = time.perf_counter() - t0
    t0 = time.perf_counter()
    kalman_numba(*kf_args, *(o.copy() for o in kf_outs))
    jit["kalman"] = time.perf_counter() - t0

    # agreement: the three versions' outputs
    results = {}
    for name, fn in (("numpy", mpc_tick_impl), ("numba", mpc_numba), ("C", FAST.mpc_tick)):
        outs = tuple(np.empty_like(o) for o in mpc_outs)
        status = fn(*mpc_args, *outs)
        results[name] = (status, outs)
    mpc_diff = max(float(np.max(np.abs(results[n][1][i] - results["C"][1][i])))
                   for n in ("numpy", "numba") for i in range(3))
    kres = {}
    for name in ("numpy", "numba", "C"):
        outs = tuple(np.empty_like(o) for o in kf_outs)
        if name == "C":
            FAST.kf_step(*kf_args[:8], kf_args[8], True, np.zeros(0), gate, counters.copy(),
                         gate_off, *outs, np.zeros(0), np.empty((6, 6)))
        else:
            (kalman_impl if name == "numpy" else kalman_numba)(*kf_args, *outs)
        kres[name] = outs
    kf_diff = max(float(np.max(np.abs(kres[n][i] - kres["C"][i])
                               / max(np.max(np.abs(kres["C"][i])), 1e-300)))
                  for n in ("numpy", "numba") for i in range(3))

    def c_kalman() -> None:
        FAST.kf_step(*kf_args[:8], kf_args[8], True, np.zeros(0), gate, counters, gate_off,
                     *kf_outs, np.zeros(0), np.empty((6, 6)))

    mpc_calls = {"C": lambda: FAST.mpc_tick(*mpc_args, *mpc_outs),
                 "numba": lambda: mpc_numba(*mpc_args, *mpc_outs),
                 "numpy": lambda: mpc_tick_impl(*mpc_args, *mpc_outs)}
    kf_calls = {"C": c_kalman,
                "numba": lambda: kalman_numba(*kf_args, *kf_outs),
                "numpy": lambda: kalman_impl(*kf_args, *kf_outs)}
    load_before = os.getloadavg()
    mpc_times = paced(mpc_calls, args.ticks)
    kf_times = paced(kf_calls, args.ticks)
    load_after = os.getloadavg()
    back = {f"{kernel} {name}": back_to_back(fn)
            for kernel, calls in (("MPC tick", mpc_calls), ("Kalman update", kf_calls))
            for name, fn in calls.items()}

    print(f"machine: {platform.platform()}, {os.cpu_count()} CPUs, Python "
          f"{platform.python_version()}, numpy {np.__version__}, numba {numba.__version__}")
    print(f"load average (1, 5, 15 min): before {load_before}, after {load_after}")
    print(f"paced ticks per version: {args.ticks} (one call per {PERIOD * 1e3:.0f} ms)")
    print()
    print("| kernel | version | median [us] | p99 [us] |")
    print("| --- | --- | ---: | ---: |")
    for kernel, times in (("MPC tick", mpc_times), ("Kalman update", kf_times)):
        for name in ("C", "numba", "numpy"):
            print(f"| {kernel} | {name} | " + stats_us(times[name]).replace(" | ", " | ")
                  + " |")
    print()
    print("back to back (median of 5 x 2000 calls) [us]: "
          + ", ".join(f"{k} {v * 1e6:.2f}" for k, v in back.items()))
    print(f"numba first call (JIT compile): mpc_tick {jit['mpc_tick']:.2f} s, "
          f"kalman {jit['kalman']:.2f} s")
    print(f"import numba here: {numba_import_here:.3f} s; fresh interpreter: import numba "
          f"{import_time('import numba', 'import numpy'):.3f} s (after numpy), "
          "import stewart.control._fastpath "
          f"{import_time('import stewart.control._fastpath', 'import stewart.control'):.4f} s "
          "(after stewart.control)")
    print(f"agreement with C: MPC tick max |diff| {mpc_diff:.1e} (status "
          f"{[results[n][0] for n in ('numpy', 'numba', 'C')]}), Kalman max relative diff "
          f"{kf_diff:.1e}")


if __name__ == "__main__":
    main()
