"""A/B of the MPC's QP tick: the numpy tick, the C assembly, the C tick, the garbage collector.

The ``kf_mpc_qp_every_tick`` case of ``stewart bench control`` (Kalman filter + MPC on the
square of Fig. 11, the QP solved every tick on the default backend) run in one process in
several variants, taking turns over ``--repeats`` rounds so that each meets the same
load:

- ``numpy``: the tick in numpy around the backend (the linear term and the rows' bounds in
  two products, the problem checked and copied into DAQP's buffers, the result checked,
  the command and the plan in numpy);
- ``c_assembly``: the same with the QP's data assembled in one C call
  (``CondensedQP.tick_problem`` on ``mpc_qp_data``);
- ``c_tick``: the default, C before and after the backend (``MPC._c_qp_compute``: the
  data written straight into DAQP's kept buffers, ``mpc_qp_finish`` after the solve);
- ``c_tick_gc_on`` and ``c_tick_gc_off``: the C tick with the garbage collector running
  as usual, and disabled (the others freeze it, as ``stewart bench control`` does);

for the obstacle MPC (``--case kf_obstacle_mpc`` or ``kf_obstacle_mpc_detour``):

- ``obstacle_built``: its QP assembled in numpy on the general path (the tick's targets,
  ``build_problem``, the needed state rows and the keep-out rows stacked into a checked
  ``QPProblem``), solved by ``ObstacleMPC._solve_qp``;
- ``obstacle_cold``: DAQP set up for each QP from an empty working set at its default
  tolerance (1e-6), the QP's rows as many as needed (before the start below);
- ``obstacle_start``: DAQP set up for each QP from the slacks at zero and the rate bounds
  the unconstrained plan leaves, at ``OBSTACLE_PRIMAL_TOL``;
- ``obstacle_tick``: the default (the base QP from ``tick_problem`` in C, the keep-out rows
  as before, the rows stacked into an unchecked problem, padded to the most needed so
  that DAQP's model is kept, solved from that start);

and the machine floor of ``stewart bench control`` (a tick of fixed arithmetic) in every
round. Ticks back to back (``--paced``: on the 5 ms grid). Prints per variant the
controller's and the whole tick's median, p99 and max over all rounds [us] and their
ratios to the floor's, and the machine with its load; ``--plot FILE.png``: the
controller's time per variant as distributions. ``docs/qp.md`` has the numbers.

Run: ``nice .venv/bin/python scripts/ab_qp_tick.py --ticks 4000 --repeats 3 --plot
docs/qp_tick_ab.png``.
"""

from __future__ import annotations

import argparse
import gc
import os
import time
from contextlib import nullcontext
from pathlib import Path

import numpy as np
from tqdm import tqdm

from stewart.bench import timing_stats
from stewart.control.loop import ControlLoop
from stewart.control.qp import QPProblem
from stewart.control.realtime import frozen_gc
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import PacedPlant, _cases, machine_floor
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)

CASE = "kf_mpc_qp_every_tick"


def _numpy(mpc) -> None:
    mpc._c_qp = mpc._c_assembly = False


def _assembly(mpc) -> None:
    mpc._c_qp = False


def _obstacle_built(mpc) -> None:
    def targets(x0, d, ref, past):
        return x0, d, mpc.targets(ref, d, past)

    def built(base, rows, pad=False):   # (build_obstacle_problem's numpy assembly)
        x0, d, (xr, ur) = base
        base = mpc.build_problem(x0, d, xr, ur)
        rows, lower = rows
        g = np.concatenate([base.g, mpc._g_obstacle])
        keep = mpc.needed_rows(base.l, base.u)
        c = np.vstack([mpc._C_state_ext[keep], rows])
        lo = np.concatenate([base.l[keep], lower])
        hi = np.concatenate([base.u[keep], np.full(mpc.N, np.inf)])
        return QPProblem(mpc._H_ext, g, C=c, l=lo, u=hi, lb=mpc._lb_ext, ub=mpc._ub_ext)

    mpc.tick_problem, mpc._with_rows = targets, built
    mpc._c_obstacle = False          # (the general path: tick_problem, _with_rows)


def _unpadded(mpc) -> None:
    with_rows = mpc._with_rows
    mpc._with_rows = lambda base, rows, pad=False: with_rows(base, rows)


def _obstacle_cold(mpc) -> None:
    from stewart.control.qp import DAQPSolver

    _unpadded(mpc)
    mpc.solver = DAQPSolver()
    mpc._solve_qp = lambda problem, rates: mpc.solver.solve(problem)


#: name -> (how the controller is changed, the garbage collector: "frozen", "on", "off")
VARIANTS = {
    "numpy": (_numpy, "frozen"),
    "c_assembly": (_assembly, "frozen"),
    "c_tick": (None, "frozen"),
    "c_tick_gc_on": (None, "on"),
    "c_tick_gc_off": (None, "off"),
    "obstacle_built": (_obstacle_built, "frozen"),
    "obstacle_cold": (_obstacle_cold, "frozen"),
    "obstacle_start": (_unpadded, "frozen"),
    "obstacle_tick": (None, "frozen"),
}


class _GcOff:
    def __enter__(self) -> None:
        gc.collect()
        gc.disable()

    def __exit__(self, *exc: object) -> None:
        gc.enable()


def run_variant(name: str, ticks: int, paced: bool, case: str = CASE) -> dict:
    """One closed-loop run of ``case`` in the variant ``name``; its per-tick times [s]."""
    change, collector = VARIANTS[name]
    observer_cls, make_controller, reference = _cases()[case]
    params = load_params()
    controller = make_controller()
    if change is not None:
        change(controller)
    plant = ReducedModelPlant(build_model(params), SensorSettings(
        noise=THESIS_MEASUREMENT_NOISE, seed=0))
    if paced:
        plant = PacedPlant(plant, plant.control_dt)
    loop = ControlLoop(params, plant, observer_cls(), controller, reference)
    guard = {"frozen": frozen_gc(), "on": nullcontext(), "off": _GcOff()}[collector]
    with guard:
        log = loop.run(ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
    return {"controller": log["controller_time"], "tick": log["tick_time"],
            "cpu": log["tick_cpu_time"], "qp": int(np.sum(log["iterations"] > 0))}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--paced", action="store_true")
    parser.add_argument("--case", default=CASE)
    parser.add_argument("--variants", nargs="+", default=[
        name for name in VARIANTS if not name.startswith("obstacle")])
    parser.add_argument("--plot", type=Path, help="the distributions as a PNG")
    args = parser.parse_args()
    runs: dict[str, list[dict]] = {name: [] for name in ["floor", *args.variants]}
    load = [os.getloadavg()[0]]
    for _ in tqdm(range(args.repeats), desc="rounds"):
        runs["floor"].append(machine_floor(args.ticks, args.paced))
        for name in args.variants:
            runs[name].append(run_variant(name, args.ticks, args.paced, args.case))
        load.append(os.getloadavg()[0])
    how = "paced on the 5 ms grid" if args.paced else "back to back"
    print(f"{args.case}: {args.ticks} ticks x {args.repeats} rounds, {how}; microseconds")
    print(f"{'variant':15s} {'controller median/p99/max':>27s} {'tick median/p99/max':>22s}"
          f" {'tick / floor':>18s} {'tick CPU median/p99/max':>24s} {'QP ticks':>9s}")
    fl = _floor_stats(runs["floor"])
    print(f"{'floor':15s} {'':>27s} {_fmt(fl):>22s}")
    for name in args.variants:
        ctl = timing_stats(np.concatenate([r["controller"] for r in runs[name]]))
        tick = timing_stats(np.concatenate([r["tick"] for r in runs[name]]))
        cpu = timing_stats(np.concatenate([r["cpu"] for r in runs[name]]))
        ratio = " / ".join(f"{tick[s] / fl[s]:.2f}" for s in ("median_us", "p99_us", "max_us"))
        qp = sum(r["qp"] for r in runs[name])
        print(f"{name:15s} {_fmt(ctl):>27s} {_fmt(tick):>22s} {ratio:>18s} {_fmt(cpu):>24s}"
              f" {qp:9d}")
    print(f"load average (1 min) over the rounds: {min(load):.1f} to {max(load):.1f}; "
          f"{os.cpu_count()} CPUs; {time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")
    if args.plot:
        plot(runs, args.variants, args.plot, f"{args.case}, {how}, load "
             f"{min(load):.0f}-{max(load):.0f}")
        print(f"plot: {args.plot}")


def plot(runs: dict, names: list[str], path: Path, title: str) -> None:
    """The controller's time per variant: a histogram each, log-spaced bins."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5))
    bins = np.geomspace(10, 2e4, 80)
    for name in names:
        us = np.concatenate([r["controller"] for r in runs[name]]) * 1e6
        ax.hist(us, bins=bins, histtype="step", linewidth=1.4,
                label=f"{name} (median {np.median(us):.0f} us)")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("controller time per tick [us]")
    ax.set_ylabel("ticks")
    ax.set_title(title)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def _floor_stats(rounds: list[dict]) -> dict:
    """The floor's median, p99 and max, each the median of the rounds' values."""
    return {s: float(np.median([r["tick"][s] for r in rounds]))
            for s in ("median_us", "p99_us", "max_us")}


def _fmt(stats: dict) -> str:
    return " / ".join(f"{stats[s]:.0f}" for s in ("median_us", "p99_us", "max_us"))


if __name__ == "__main__":
    main()
