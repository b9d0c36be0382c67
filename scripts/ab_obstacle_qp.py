"""The obstacle MPC's QPs replayed through DAQP six ways: where its solve's time goes.

The ``kf_obstacle_mpc`` case of ``stewart bench control`` runs its closed loop once and
keeps every QP it solves (the screened QP: the needed state rows and the N keep-out rows,
its size changing from tick to tick). The QPs are then solved in turns, QP by QP, so that
each way meets the same load:

- ``screened, set up``: a new DAQP ``Model`` per QP (what the controller did before, its
  dimensions changing);
- ``screened, set up, warm``: the same, the setup given the previous QP's active set
  (DAQP's ``sense``, matched by row: the box, the state row, the keep-out row);
- ``fixed 220, kept``: every state row (the idle ones with infinite bounds) and the
  keep-out rows: one ``Model``, each QP through ``update(f, A, bounds)``, hot started;
- ``padded, kept``: the needed state rows padded with idle ones to the most any QP needs,
  kept the same way;
- ``screened, set up, 1e-12``: the first way at the controller's ``OBSTACLE_PRIMAL_TOL``
  (the truth for the rate differences of the next);
- ``screened, guess, 1e-12``: set up per QP from the controller's first guess (the slacks
  at zero, the rate bounds the unconstrained minimiser leaves), at that tolerance.

Prints the CPU time per solve (median, p99, max [us]), DAQP's iterations and the largest
difference of the rates from the first way's (from the 1e-12 way's for the guess), and the
setup's and ``update(A)``'s own times. ``docs/qp.md`` has the numbers.

Run: ``nice .venv/bin/python scripts/ab_obstacle_qp.py --ticks 4000``.
"""

from __future__ import annotations

import argparse
import os
import time

import daqp
import numpy as np

from stewart.control.controllers.obstacle import OBSTACLE_PRIMAL_TOL
from stewart.control.loop import ControlLoop
from stewart.control.realtime import frozen_gc
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import _cases
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)

BIG = 1e30          # DAQP's bound for none
SETTINGS = {"primal_tol": 1e-6, "iter_limit": 1000}


def record(case: str, ticks: int) -> tuple[object, list[dict]]:
    """The controller and its QP ticks: each QP's arrays and its needed state rows."""
    params = load_params()
    observer_cls, make, reference = _cases()[case]
    mpc = make()
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    kept: list[dict] = []
    with_rows, compute, tick = mpc._with_rows, mpc.compute, [0]

    def counted(*args, **kwargs):
        tick[0] += 1
        return compute(*args, **kwargs)

    def spy(base, rows, pad=False):     # (recorded unpadded: the needed rows only)
        problem = with_rows(base, rows)
        keep = mpc.needed_rows(base.l, base.u)
        lb, ub = problem.box()
        n, n_k = problem.n, int(keep.sum())
        lo, up = np.clip(problem.l, -BIG, BIG), np.clip(problem.u, -BIG, BIG)
        lo_s, up_s = np.full(len(keep), -BIG), np.full(len(keep), BIG)
        lo_s[keep], up_s[keep] = lo[:n_k], up[:n_k]
        kept.append({"H": np.ascontiguousarray(problem.H), "g": problem.g.copy(),
                     "C": problem.C.copy(), "box_l": np.clip(lb, -BIG, BIG),
                     "box_u": np.clip(ub, -BIG, BIG), "l": lo, "u": up, "n": n,
                     "need": np.flatnonzero(keep), "lo_s": lo_s, "up_s": up_s,
                     "rows": rows[0].copy(), "lo_k": lo[n_k:], "up_k": up[n_k:],
                     "tick": tick[0]})
        return problem

    mpc._with_rows, mpc.compute = spy, counted
    ControlLoop(params, plant, observer_cls(), mpc, reference).run(
        ticks * 0.005, ball=(0.05, -0.05))
    return mpc, kept


class SetUp:
    """A new ``Model`` per QP, optionally given the previous active set."""

    def __init__(self, n_state: int, n_keep_out: int, warm: bool,
                 settings: dict | None = None) -> None:
        self.n_state, self.n_keep_out, self.warm, self.prev = n_state, n_keep_out, warm, None
        self.settings = SETTINGS if settings is None else settings

    def __call__(self, q: dict) -> tuple[np.ndarray, int]:
        n = q["n"]
        ids = np.concatenate([np.arange(n), n + q["need"],
                              n + self.n_state + np.arange(self.n_keep_out)])
        up, lo = np.concatenate([q["box_u"], q["u"]]), np.concatenate([q["box_l"], q["l"]])
        sense = np.zeros(len(up), dtype=np.int32)
        if self.warm and self.prev is not None:
            prev_ids, lam = self.prev
            state = np.zeros(n + self.n_state + self.n_keep_out, dtype=np.int32)
            active = lam != 0
            state[prev_ids[active]] = np.where(lam[active] < 0, 3, 1)   # 1 active, 2 lower
            sense = state[ids]
        model = daqp.Model()
        model.settings = self.settings
        model.setup(q["H"], q["g"], q["C"], up, lo, sense)
        x, _, _, info = model.solve()
        self.prev = (ids, info["lam"])
        return np.array(x), info["iterations"]


class Guess:
    """A new ``Model`` per QP from the controller's first guess (``ObstacleMPC._solve_qp``
    without a last working set): every slack at zero, the rate bounds that the
    unconstrained minimiser ``-H^-1 g`` reaches or leaves active; at ``primal_tol``."""

    def __init__(self, n_u: int, n_qp: int, primal_tol: float) -> None:
        self.n_u, self.n_qp, self.h_inv = n_u, n_qp, None
        self.settings = {"primal_tol": primal_tol, "iter_limit": 1000}

    def __call__(self, q: dict) -> tuple[np.ndarray, int]:
        if self.h_inv is None:
            self.h_inv = np.linalg.inv(q["H"])
        up, lo = np.concatenate([q["box_u"], q["u"]]), np.concatenate([q["box_l"], q["l"]])
        sense = np.zeros(len(up), dtype=np.int32)
        sense[self.n_u:self.n_qp] = 3                                   # 3: active, lower
        rates = -(self.h_inv @ q["g"])[:self.n_u]
        sense[:self.n_u][rates >= q["box_u"][:self.n_u]] = 1
        sense[:self.n_u][rates <= q["box_l"][:self.n_u]] = 3
        model = daqp.Model()
        model.settings = self.settings
        model.setup(q["H"], q["g"], q["C"], up, lo, sense)
        x, _, _, info = model.solve()
        return np.array(x), info["iterations"]


class Kept:
    """One ``Model``, updated per QP; ``slots``: the state rows kept (None: all)."""

    def __init__(self, c_state: np.ndarray, slots: int | None) -> None:
        self.c_state, self.slots, self.model = c_state, slots, None

    def __call__(self, q: dict) -> tuple[np.ndarray, int]:
        n_state = len(self.c_state)
        if self.slots is None:
            rows = np.arange(n_state)
        else:
            idle = np.setdiff1d(np.arange(n_state), q["need"])
            rows = np.concatenate([q["need"], idle[:self.slots - len(q["need"])]])
        c = np.ascontiguousarray(np.vstack([self.c_state[rows], q["rows"]]))
        up = np.concatenate([q["box_u"], q["up_s"][rows], q["up_k"]])
        lo = np.concatenate([q["box_l"], q["lo_s"][rows], q["lo_k"]])
        if self.model is None:
            self.model = daqp.Model()
            self.model.settings = SETTINGS
            self.model.setup(q["H"], q["g"], c, up, lo, np.zeros(len(up), dtype=np.int32))
        else:
            self.model.update(f=q["g"], A=c, bupper=up, blower=lo)
        x, _, _, info = self.model.solve()
        return np.array(x), info["iterations"]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--case", default="kf_obstacle_mpc")
    args = parser.parse_args()
    load = [os.getloadavg()[0]]
    mpc, qps = record(args.case, args.ticks)
    c_state, n_k = mpc._C_state_ext, mpc.N
    slots = max(len(q["need"]) for q in qps)
    tight = {"primal_tol": OBSTACLE_PRIMAL_TOL, "iter_limit": 1000}
    ways = {"screened, set up": SetUp(len(c_state), n_k, False),
            "screened, set up, 1e-12": SetUp(len(c_state), n_k, False, tight),
            "screened, guess, 1e-12": Guess(mpc._n_u, mpc.n_qp, OBSTACLE_PRIMAL_TOL),
            "screened, set up, warm": SetUp(len(c_state), n_k, True),
            f"fixed {len(c_state) + n_k}, kept": Kept(c_state, None),
            f"padded {slots + n_k}, kept": Kept(c_state, slots)}
    times = {k: [] for k in ways}
    iters = {k: [] for k in ways}
    plans = {k: [] for k in ways}
    with frozen_gc():
        for q in qps:
            for name, way in ways.items():
                t = time.thread_time()
                x, it = way(q)
                times[name].append(time.thread_time() - t)
                iters[name].append(it)
                plans[name].append(x[:2 * mpc.N])
        setup, update = [], []
        for q in qps[::3]:
            up = np.concatenate([q["box_u"], q["u"]])
            lo = np.concatenate([q["box_l"], q["l"]])
            model = daqp.Model()
            t = time.thread_time()
            model.setup(q["H"], q["g"], q["C"], up, lo, np.zeros(len(up), dtype=np.int32))
            setup.append(time.thread_time() - t)
            t = time.thread_time()
            model.update(A=q["C"])
            update.append(time.thread_time() - t)
    load.append(os.getloadavg()[0])
    first = plans["screened, set up"]
    print(f"{args.case}: {len(qps)} QPs of {args.ticks} ticks; state rows needed median "
          f"{np.median([len(q['need']) for q in qps]):.0f}, max {slots} of {len(c_state)}")
    print(f"{'way':26s} {'CPU median/p99/max [us]':>24s} {'iterations med/p99/max':>23s}"
          f" {'max |dU|':>9s}")
    for name in ways:
        us = np.array(times[name]) * 1e6
        it = np.array(iters[name])
        truth = plans["screened, set up, 1e-12"] if "guess" in name else first
        du = max(float(np.abs(a - b).max()) for a, b in zip(plans[name], truth, strict=True))
        print(f"{name:26s} {np.median(us):8.0f} / {np.percentile(us, 99):5.0f} / "
              f"{us.max():5.0f} {np.median(it):9.0f} / {np.percentile(it, 99):3.0f} / "
              f"{it.max():3d} {du:9.1e}")
    print(f"screened QP: setup {np.median(setup) * 1e6:.0f} us, update(A) "
          f"{np.median(update) * 1e6:.0f} us (medians)")
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; {os.cpu_count()} CPUs; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


if __name__ == "__main__":
    main()
