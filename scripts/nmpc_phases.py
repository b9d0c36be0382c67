"""The NMPC's two phases stage by stage: thread CPU time per call in a closed loop.

Run: ``python scripts/nmpc_phases.py [--ticks 3000] [--reference square|jumps]
[--one-call]``. The loop of ``stewart bench control``'s ``kf_nmpc`` / ``kf_nmpc_jumps``
cases (Kalman filter, the reduced-model plant with the thesis's noise, back to back),
with each stage wrapped in ``time.thread_time`` (about 1 us a reading here, so each
wrapped call reads 2-3 us more than it costs):

* feedback (``NMPC.compute``): the product ``M z`` and its bound test or the QP
  (``_feedback``), DAQP's update of the linear term and bounds and its solve; the rest is
  Python and numpy around it (the reference rows, ``z``, the command, the output);
* preparation (``NMPC.prepare``): the one-step prediction and the condensed
  linearisation (CasADi's generated C), the Hessian's factor and inverse (LAPACK), DAQP's
  load (its factorisation of the Hessian and rows); the rest is numpy and Python.

``--one-call``: the first implementation instead (``tests/control/nmpc_reference.py``:
both phases inside ``compute``, the QP through the generic backend), its stages the same
way (the CasADi calls, the Cholesky factor and solve, the targets, the QP).
"""

from __future__ import annotations

import argparse
import gc
import sys
import time
from pathlib import Path

import numpy as np

from stewart.control.controllers import nmpc as nmpc_module
from stewart.control.controllers.nmpc import NMPC
from stewart.control.controllers.nmpc_qp import PreparedDAQP
from stewart.control.loop import ControlLoop
from stewart.control.observers.kalman import KalmanFilter
from stewart.control.references import Square
from stewart.model import build_model
from stewart.params import load_params
from stewart.validation.bench_control import _Hopping
from stewart.validation.sil.plants import (
    THESIS_MEASUREMENT_NOISE,
    ReducedModelPlant,
    SensorSettings,
)


def _wrap(owner: object, name: str, key: str, stages: dict) -> None:
    """Record the thread CPU time of each call of ``owner.name`` under ``key``."""
    f = getattr(owner, name)

    def timed(*args: object, **kwargs: object) -> object:
        c0 = time.thread_time()
        out = f(*args, **kwargs)
        stages.setdefault(key, []).append(time.thread_time() - c0)
        return out

    setattr(owner, name, timed)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--ticks", type=int, default=3000)
    parser.add_argument("--reference", choices=("square", "jumps"), default="jumps")
    parser.add_argument("--one-call", action="store_true")
    args = parser.parse_args(argv)
    stages: dict[str, list[float]] = {}
    if args.one_call:
        sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests" / "control"))
        import nmpc_reference

        ctrl = nmpc_reference.ReferenceNMPC()
        _wrap(ctrl.generic, "solve", "QP (generic backend)", stages)
        _wrap(nmpc_reference, "cho_factor", "Cholesky factor", stages)
        _wrap(nmpc_reference, "cho_solve", "Cholesky solve", stages)
        _wrap(ctrl, "_old_targets", "targets", stages)
        _wrap(ctrl, "_old_prepare", "preparation (condense .. rows)", stages)
    else:
        ctrl = NMPC()
        _wrap(ctrl, "_feedback", "feedback: M z, test / QP", stages)
        _wrap(PreparedDAQP, "solve", "feedback: DAQP update f, b + solve", stages)
        _wrap(ctrl, "prepare", "preparation (total)", stages)
        _wrap(PreparedDAQP, "load", "preparation: DAQP load (H, rows)", stages)
        _wrap(nmpc_module, "_dpotrf", "preparation: Cholesky", stages)
        _wrap(nmpc_module, "_dtrtri", "preparation: triangular inverse", stages)
    _wrap(ctrl.model, "_step", "CasADi C: one-step prediction", stages)
    _wrap(ctrl.model, "_condense", "CasADi C: condensed linearisation", stages)
    _wrap(ctrl, "compute", "compute (total)", stages)
    params = load_params()
    reference = _Hopping() if args.reference == "jumps" else Square(side=0.1, side_time=1.0)
    plant = ReducedModelPlant(build_model(params),
                              SensorSettings(noise=THESIS_MEASUREMENT_NOISE, seed=0))
    loop = ControlLoop(params, plant, KalmanFilter(), ctrl, reference)
    gc.freeze()
    gc.disable()
    log = loop.run(args.ticks * loop.settings.control_dt, ball=(0.05, -0.05)).arrays()
    gc.enable()
    print(f"{args.ticks} ticks, {'one-call' if args.one_call else 'two-phase'} NMPC, "
          f"{args.reference}; QP ticks {int(np.sum(log['iterations'] > 0))}, fallbacks "
          f"{int(np.sum(log['controller_ok'] < 0.5))}; thread CPU per call [us]")
    print(f"{'stage':42s} {'calls':>6s} {'median':>7s} {'p99':>7s} {'max':>7s} {'mean':>7s}")
    for key, values in stages.items():
        us = 1e6 * np.asarray(values)
        print(f"{key:42s} {len(us):6d} {np.median(us):7.1f} {np.percentile(us, 99):7.1f} "
              f"{us.max():7.1f} {us.mean():7.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
