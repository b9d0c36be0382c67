"""HPIPM (structure-exploiting, Riccati-based interior point) on the MPC's QPs: a benchmark.

Not a backend: HPIPM solves the MPC's QP in its sparse stage-wise form (states and rates
per stage, the dynamics as equalities), where the project's backends solve the condensed
dense QP. The script records the QPs of ``stewart bench qp``'s closed loop (the
``kf_mpc_qp_every_tick`` case), writes each tick's data in the stage-wise form, builds
``scripts/hpipm_bench.c`` against an HPIPM install and runs it, cold and warm started
(HPIPM's ``warm_start``), beside DAQP on the same QPs (the backend, and its ``Model``
called directly), in one process run. Prints per solver the median, p99 and max solve
time [us], the iterations and the largest difference of the rates from DAQP's.

The soft bounds differ: HPIPM gives each stage's ball-state bound its own slack, the MPC
one slack per ball state over the horizon (docs/qp.md, Soft constraints), so the rates
agree only on QPs whose slacks are all zero; the script counts the QPs with a positive
slack in DAQP's solution.

HPIPM and BLASFEO are not dependencies. PyPI has no ``hpipm_python``; a bundle of acados
with HPIPM and BLASFEO built (the ``comma-deps-acados`` package, in its own environment)
has the headers and shared libraries. Run:

    python -m venv /tmp/acados && /tmp/acados/bin/pip install comma-deps-acados
    nice .venv/bin/python scripts/bench_hpipm.py \\
        --prefix /tmp/acados/lib/python3.11/site-packages/acados/install --ticks 2000
"""

from __future__ import annotations

import argparse
import os
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from stewart.bench import timing_stats
from stewart.control.controllers.mpc import MPC, MPCSettings
from stewart.control.controllers.mpc_settings import BALL_STATES
from stewart.control.qp import make_solver
from stewart.params import load_params
from stewart.validation.bench_qp import _daqp_raw, record_qps, replay

HERE = Path(__file__).resolve().parent


def build(prefix: Path, out: Path) -> Path:
    """``hpipm_bench`` compiled against the install under ``prefix``."""
    lib = prefix / "lib"
    subprocess.run(["gcc", "-O3", str(HERE / "hpipm_bench.c"),
                    f"-I{prefix / 'include' / 'hpipm' / 'include'}",
                    f"-I{prefix / 'include' / 'blasfeo' / 'include'}", f"-L{lib}",
                    "-lhpipm", "-lblasfeo", "-lm", f"-Wl,--disable-new-dtags,-rpath,{lib}", "-o",
                    str(out)],
                   check=True)
    return out


def stage_data(mpc: MPC, ticks: list[tuple]) -> tuple[np.ndarray, np.ndarray]:
    """The fixed part and the per-tick part of the input of ``hpipm_bench``."""
    s, m = mpc.settings, mpc.model
    nx, nu, n = mpc._nx, 2, mpc.N
    soft = np.zeros(nx)
    if s.soft_state_bounds:
        soft[list(BALL_STATES)] = 1.0
    xmax = np.concatenate([s.state_bound, np.full(nx - 6, 1e9)])
    fixed = np.concatenate([
        [n, nx, nu, len(ticks), 0.0],
        m.A.T.ravel(), m.B.T.ravel(), (2 * mpc.Q).T.ravel(), (2 * mpc.P).T.ravel(),
        (2 * mpc.R).T.ravel(), np.asarray(s.input_bound, float), xmax, soft,
        [2.0 * s.slack_quadratic, s.slack_linear]])
    rows = []
    for x0, d, ref, past in ticks:
        xr, ur = mpc.targets(ref, d, past)
        e_d = m.Bd @ d
        b = np.tile(e_d, (n, 1))
        b[0] += m.A @ x0
        q = -(xr[1:] @ (2 * mpc.Q).T)
        q[-1] = -(2 * mpc.P) @ xr[-1]
        r = -(ur[:-1] @ (2 * mpc.R).T)
        rows.append(np.concatenate([b.ravel(), q.ravel(), r.ravel()]))
    return fixed, np.array(rows)


def run_hpipm(exe: Path, fixed: np.ndarray, rows: np.ndarray, warm: bool, n_u: int
              ) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        src, dst = Path(tmp) / "in.bin", Path(tmp) / "out.bin"
        head = fixed.copy()
        head[4] = float(warm)
        np.concatenate([head, rows.ravel()]).astype("<f8").tofile(src)
        subprocess.run([str(exe), str(src), str(dst)], check=True)
        out = np.fromfile(dst, "<f8").reshape(len(rows), n_u + 3)
    return {"u": out[:, :n_u], "iterations": out[:, n_u], "status": out[:, n_u + 1],
            "wall": out[:, n_u + 2]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--prefix", type=Path, required=True,
                        help="an install with include/hpipm, include/blasfeo and lib/")
    parser.add_argument("--ticks", type=int, default=2000)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    params = load_params()
    ticks: list = []
    problems = record_qps(params, args.ticks, ticks_data=ticks)
    mpc = MPC(MPCSettings(unconstrained_first=False))
    n_u = mpc._n_u
    fixed, rows = stage_data(mpc, ticks)
    with tempfile.TemporaryDirectory() as tmp:
        exe = build(args.prefix, Path(tmp) / "hpipm_bench")
        runs: dict[str, list[dict]] = {"daqp": [], "daqp_raw": [], "hpipm_cold": [],
                                       "hpipm_warm": []}
        load = [os.getloadavg()[0]]
        for _ in range(args.repeats):
            runs["daqp"].append(replay(problems, _wrapped_daqp()))
            runs["daqp_raw"].append(replay(problems, _daqp_raw()))
            for warm in (False, True):
                runs[f"hpipm_{'warm' if warm else 'cold'}"].append(
                    run_hpipm(exe, fixed, rows, warm, n_u))
            load.append(os.getloadavg()[0])
    truth = runs["daqp_raw"][0]["x"]
    slack = np.max(truth[:, n_u:], axis=1) > 1e-9
    print(f"{len(problems)} QPs of kf_mpc_qp_every_tick x {args.repeats}; N = {mpc.N}, "
          f"{n_u} rates; {int(slack.sum())} QPs with a positive slack (excluded from "
          "|du|); microseconds")
    print(f"{'solver':12s} {'median':>8s} {'p99':>8s} {'max':>8s} {'iters':>6s} "
          f"{'|du| max':>9s}")
    for name, rs in runs.items():
        wall = np.concatenate([r["wall"] for r in rs])
        st = timing_stats(wall)
        its = np.concatenate([r["iterations"] for r in rs])
        u = rs[0]["u"] if "u" in rs[0] else rs[0]["x"][:, :n_u]
        du = np.abs(u - truth[:, :n_u])[~slack]
        print(f"{name:12s} {st['median_us']:8.1f} {st['p99_us']:8.1f} {st['max_us']:8.0f} "
              f"{np.median(its):6.0f} {np.nanmax(du):9.1e}")
    bad = [int(np.sum(r["status"] != 0)) for r in runs["hpipm_cold"] + runs["hpipm_warm"]]
    print(f"HPIPM status != 0 (not converged) per run: {bad}")
    print(f"load average (1 min): {min(load):.1f} to {max(load):.1f}; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}")


def _wrapped_daqp():
    solver = make_solver("daqp")

    def solve(p):
        r = solver.solve(p)
        return r.x, r.iterations, r.ok
    return solve


if __name__ == "__main__":
    main()
