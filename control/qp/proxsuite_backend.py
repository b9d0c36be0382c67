"""ProxSuite's dense ProxQP as a backend: initialised once, updated on later calls.

Only the arrays that changed are passed to ``update()`` (an array that is the same object
as in the previous call counts as unchanged: the MPC's Hessian, rows and box), the box
``lb <= x <= ub`` is ProxSuite's native box constraints, and the preconditioner is kept.

Facts about ProxSuite 0.8 on the condensed MPCs of :mod:`stewart.control.controllers.mpc` and
:mod:`stewart.control.controllers.obstacle` (``scripts/mpc_timing.py``, 12,000-tick closed loops):

- ProxSuite's warm start from the previous result keeps the proximal parameter ``mu_in``
  where the previous solve left it. In the plain MPC the solver never lowers it (it stays
  at 0.1), so the plain warm start does not drift. In the obstacle MPC it falls to about
  1e-6 within 70 ticks and stays there; the solves are then mostly quick, but now and then
  one stalls at the iteration limit (3 fallbacks in 12,000 ticks). Resetting ``mu_in`` to
  its default before every solve (``initial_guess="warm_reset_mu"``, the default here)
  had none; the equality-constrained initial guess had none either, but is 2-3x slower
  when the obstacle is active.
- Passing ``mu_in``/``mu_eq`` to ``update()`` refactorises the KKT system even when the
  values equal the current ones (``stewart bench qp``: 50 -> 75 us a solve), so the reset
  passes them only when the previous solve moved them off their defaults.
- The stopping test needs the duality gap (``check_duality_gap``, see
  :class:`ProxSuiteDense`).
- ProxSuite does not always detect an infeasible MPC problem: it runs to ``max_iter``
  (seconds with its default limits), so real-time use needs small iteration limits.
"""

from __future__ import annotations

import math
import time

import numpy as np
import proxsuite

from stewart.control.qp.problem import QPProblem, QPResult, QPSolver, failed_result
from stewart.exceptions import InputError, plain

#: Initial-guess strategies of :class:`ProxSuiteDense`.
INITIAL_GUESSES = ("warm_reset_mu", "warm", "equality", "none")

_PROX_STATUS = {
    proxsuite.proxqp.PROXQP_SOLVED: "solved",
    proxsuite.proxqp.PROXQP_MAX_ITER_REACHED: "max_iter",
    proxsuite.proxqp.PROXQP_PRIMAL_INFEASIBLE: "primal_infeasible",
    proxsuite.proxqp.PROXQP_DUAL_INFEASIBLE: "dual_infeasible",
    proxsuite.proxqp.PROXQP_SOLVED_CLOSEST_PRIMAL_FEASIBLE: "closest_primal_feasible",
    proxsuite.proxqp.PROXQP_NOT_RUN: "not_run",
}
_PROX_GUESS = {
    "warm_reset_mu": proxsuite.proxqp.WARM_START_WITH_PREVIOUS_RESULT,
    "warm": proxsuite.proxqp.WARM_START_WITH_PREVIOUS_RESULT,
    "equality": proxsuite.proxqp.EQUALITY_CONSTRAINED_INITIAL_GUESS,
    "none": proxsuite.proxqp.NO_INITIAL_GUESS,
}


class ProxSuiteDense(QPSolver):
    """ProxSuite's dense ProxQP, initialised once and updated on later calls.

    Args:
        eps_abs: absolute accuracy (primal and dual residuals, ProxSuite's ``eps_abs``).
        eps_rel: relative accuracy.
        max_iter: limit on ProxSuite's outer (proximal) iterations per call;
            max_iter_in: limit on the inner iterations of each. Together they bound the
            time of a call: ProxSuite does not always detect an infeasible MPC problem
            and can otherwise iterate for seconds ("max_iter" when reached).
        initial_guess: "warm_reset_mu" (warm start from the previous result with the
            proximal parameters ``mu_in``/``mu_eq`` back at ProxSuite's defaults before
            every solve: the default), "warm" (ProxSuite's plain warm start from the
            previous result, ``mu_in`` carried over: see the module docstring),
            "equality" (ProxSuite's equality-constrained initial guess, no warm start) or
            "none".
        check_duality_gap: also require the duality gap below ``eps_abs`` to stop (on by
            default). ProxSuite's default stopping test (primal and dual residuals only)
            does not test complementarity: started from multipliers of a previous problem,
            it can stop at once at a point whose "active" bound is not touched, off the
            optimum by far more than ``eps_abs`` (3e-5 at ``eps_abs = 1e-9`` on a 3-variable
            problem in ``tests/control/test_qp.py``).

    A call with the same dimensions as the previous successful one is an ``update()``
    that passes only the arrays that are not the very same objects as last time (the
    preconditioner is kept). Other dimensions, or a previous failure, re-initialise.
    """

    name = "proxsuite"

    def __init__(self, eps_abs: float = 1e-5, eps_rel: float = 0.0, max_iter: int = 1000,
                 initial_guess: str = "warm_reset_mu", max_iter_in: int = 1500,
                 check_duality_gap: bool = True) -> None:
        if not (math.isfinite(eps_abs) and eps_abs > 0):
            raise InputError(f"eps_abs = {plain(eps_abs)}: must be finite and > 0")
        if not (math.isfinite(eps_rel) and eps_rel >= 0):
            raise InputError(f"eps_rel = {plain(eps_rel)}: must be finite and >= 0")
        for name, value in (("max_iter", max_iter), ("max_iter_in", max_iter_in)):
            if not (isinstance(value, int) and value >= 1):
                raise InputError(f"{name} = {plain(value)}: must be an int >= 1")
        if initial_guess not in INITIAL_GUESSES:
            raise InputError(f"initial_guess must be one of {INITIAL_GUESSES}; "
                             f"got {plain(initial_guess)}")
        self.eps_abs = eps_abs
        self.eps_rel = eps_rel
        self.max_iter = max_iter
        self.max_iter_in = max_iter_in
        self.initial_guess = initial_guess
        self.check_duality_gap = bool(check_duality_gap)
        self.reset()

    def reset(self) -> None:
        self._qp = None
        self._last: QPProblem | None = None
        self._dims: tuple[int, int, int, bool] | None = None

    def _new_qp(self, p: QPProblem) -> object:
        qp = proxsuite.proxqp.dense.QP(p.n, p.n_eq, p.n_in, p.has_box)
        s = qp.settings
        s.eps_abs = self.eps_abs
        s.eps_rel = self.eps_rel
        s.max_iter = self.max_iter
        s.max_iter_in = self.max_iter_in
        s.initial_guess = _PROX_GUESS[self.initial_guess]
        s.check_duality_gap = self.check_duality_gap
        s.eps_duality_gap_abs = self.eps_abs
        s.eps_duality_gap_rel = self.eps_rel
        s.verbose = False
        self._default_mu = (s.default_mu_in, s.default_mu_eq)
        return qp

    @staticmethod
    def _args(p: QPProblem, last: QPProblem | None) -> dict:
        """The keyword arguments of init/update: only the arrays that changed (not ``last``'s).

        On ``init`` (``last`` None) every array, the box as ProxSuite's ``l_box``/``u_box``.
        """
        args = {}
        for name in ("H", "g", "A", "b", "C", "l", "u"):
            value = getattr(p, name)
            if last is None or value is not getattr(last, name):
                args[name] = value
        if p.has_box and (last is None or p.lb is not last.lb or p.ub is not last.ub):
            args["l_box"], args["u_box"] = p.box()
        return args

    def solve(self, problem: QPProblem) -> QPResult:
        t0, c0 = time.perf_counter(), time.thread_time()
        bad = problem.data_error(self._last)
        if bad is not None:
            return failed_result(problem.n, f"invalid: {bad}", self.name, t0)
        dims = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        try:
            if self._qp is None or dims != self._dims:
                self._qp = self._new_qp(problem)
                self._qp.init(**self._args(problem, None))
                self._dims = dims
            else:
                args = self._args(problem, self._last)
                if self.initial_guess == "warm_reset_mu":
                    info = self._qp.results.info
                    if (info.mu_in, info.mu_eq) != self._default_mu:
                        args["mu_in"], args["mu_eq"] = self._default_mu
                if args:
                    self._qp.update(**args)
            self._qp.solve()
        except Exception as exc:
            self.reset()
            return failed_result(problem.n, f"error: {type(exc).__name__}: {exc}", self.name,
                                 t0)
        res = self._qp.results
        status = _PROX_STATUS.get(res.info.status, f"unknown status {res.info.status}")
        x = np.array(res.x, dtype=float)
        elapsed, cpu = time.perf_counter() - t0, time.thread_time() - c0
        if status != "solved":
            self.reset()      # the iterate is no warm start for the next problem
        else:
            self._last = problem
        objective = problem.objective(x) if np.all(np.isfinite(x)) else math.nan
        return QPResult(x, status, int(res.info.iter), elapsed, objective,
                        np.array(res.y, dtype=float), np.array(res.z, dtype=float), self.name,
                        cpu)
