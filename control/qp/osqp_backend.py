"""OSQP as a backend: the ADMM workspace kept across calls, warm started, polished.

OSQP is a first-order (ADMM) method: without polishing its solutions sit off active
bounds by about its tolerance, which on the sparse MPC formulation puts u0 0.1 rad/s off
at OSQP's default 1e-3 (``scripts/mpc_timing.py``). Polishing guesses the active set from
the ADMM iterate and solves the equality-constrained QP on it: exact when the guess is
right. So the backend runs ADMM to a loose tolerance (``eps_abs``, default 1e-3, checked
every ``check_termination`` iterations), polishes, and only when the polish fails goes on
from there to the tight tolerance (``eps_refine``, default 1e-7): the answer is always
either the polished exact one or a tight ADMM one.

The problem is set up once (``P`` the upper triangle of ``H``, ``A`` the rows stacked over
the identity of the box) and later calls pass ``update(q=, l=, u=)``, with new matrix
values (same sparsity) when ``H`` or the rows are not the very same objects as last time;
OSQP warm starts from its previous iterate. Only when ``import osqp`` works
(:data:`HAVE_OSQP`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from stewart.control.qp.problem import QPProblem, QPResult, QPSolver, failed_result
from stewart.exceptions import InputError, plain

try:  # an optional backend, never a dependency
    import osqp as _osqp
    from scipy import sparse as _sparse

    HAVE_OSQP = True
except ImportError:  # pragma: no cover - depends on the environment
    _osqp = None
    _sparse = None
    HAVE_OSQP = False


class OSQPSolver(QPSolver):
    """OSQP (only when ``import osqp`` works): kept workspace, loose ADMM, then polished.

    Args:
        eps_abs, eps_rel: the ADMM tolerances before polishing.
        max_iter: ADMM iteration limit.
        eps_refine: the tolerance ADMM goes on to when the polish fails.
        check_termination: test the stopping criterion every this many iterations.
    """

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-3, eps_rel: float = 1e-3, max_iter: int = 100000,
                 eps_refine: float = 1e-7, check_termination: int = 5) -> None:
        if not HAVE_OSQP:
            raise InputError("OSQP is not installed (`import osqp` failed); use ProxSuiteDense")
        for name, value in (("eps_abs", eps_abs), ("eps_rel", eps_rel),
                            ("eps_refine", eps_refine)):
            if not (math.isfinite(value) and value > 0):
                raise InputError(f"{name} = {plain(value)}: must be finite and > 0")
        major = int(str(getattr(_osqp, "__version__", "1")).split(".")[0] or 1)
        self._polish_key = "polishing" if major >= 1 else "polish"
        self.settings = {"eps_abs": eps_abs, "eps_rel": eps_rel, "max_iter": max_iter,
                         "verbose": False, self._polish_key: True,
                         "check_termination": int(check_termination)}
        self.eps_refine = eps_refine
        self.reset()

    def reset(self) -> None:
        self._solver = None
        self._last: QPProblem | None = None
        self._dims: tuple[int, int, int] | None = None

    def _stacked(self, p: QPProblem) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        a, lo, hi, _ = p.general_rows()
        if p.has_box:
            lb, ub = p.box()
            a = np.vstack([a, np.eye(p.n)])
            lo, hi = np.concatenate([lo, lb]), np.concatenate([hi, ub])
        return a, lo, hi

    def _bounds(self, p: QPProblem) -> tuple[np.ndarray, np.ndarray]:
        parts_lo = [v for v in (p.b, p.l) if v is not None]
        parts_hi = [v for v in (p.b, p.u) if v is not None]
        if p.has_box:
            lb, ub = p.box()
            parts_lo.append(lb)
            parts_hi.append(ub)
        return np.concatenate(parts_lo), np.concatenate(parts_hi)

    def _run(self, solver: object) -> object:
        try:
            return solver.solve(raise_error=False)
        except TypeError:      # OSQP < 1
            return solver.solve()

    def solve(self, problem: QPProblem) -> QPResult:  # pragma: no cover - needs osqp
        t0 = time.perf_counter()
        last = self._last
        bad = problem.data_error(last)
        if bad is not None:
            return failed_result(problem.n, f"invalid: {bad}", self.name, t0)
        n = problem.n
        dims = (n, problem.n_eq, problem.n_in)
        try:
            if self._solver is None or dims != self._dims:
                a, lo, hi = self._stacked(problem)
                solver = _osqp.OSQP()
                solver.setup(P=_sparse.csc_matrix(np.triu(problem.H)), q=problem.g,
                             A=_sparse.csc_matrix(a), l=lo if len(lo) else None,
                             u=hi if len(hi) else None, **self.settings)
                self._solver, self._dims = solver, dims
            else:
                args = {"q": problem.g}
                if problem.n_eq or problem.n_in or problem.has_box:
                    args["l"], args["u"] = self._bounds(problem)
                if problem.H is not last.H:
                    args["Px"] = _sparse.csc_matrix(np.triu(problem.H)).data
                if problem.A is not last.A or problem.C is not last.C:
                    args["Ax"] = _sparse.csc_matrix(self._stacked(problem)[0]).data
                self._solver.update(**args)
            self._last = problem
            res = self._run(self._solver)
            iterations = int(res.info.iter)
            if str(res.info.status).lower() == "solved" and getattr(
                    res.info, "status_polish", 1) != 1:
                # polish failed: ADMM on from its iterate to the tight tolerance
                self._solver.update_settings(eps_abs=self.eps_refine, eps_rel=self.eps_refine)
                try:
                    res = self._run(self._solver)
                finally:
                    self._solver.update_settings(eps_abs=self.settings["eps_abs"],
                                                 eps_rel=self.settings["eps_rel"])
                iterations += int(res.info.iter)
        except Exception as exc:
            self.reset()
            return failed_result(n, f"error: {type(exc).__name__}: {exc}", self.name, t0)
        raw = str(res.info.status).lower()
        status = "solved" if raw == "solved" else raw.replace(" ", "_")
        if status != "solved":
            self.reset()
        x = np.array(res.x, dtype=float) if res.x is not None else np.full(n, np.nan)
        objective = problem.objective(x) if np.all(np.isfinite(x)) else math.nan
        return QPResult(x, status, iterations, time.perf_counter() - t0, objective,
                        backend=self.name)
