"""DAQP as a backend: a dense dual active-set solver, its workspace kept across calls.

DAQP's ``Model`` is set up once (the Hessian's Cholesky factor and the rows scaled by it)
and each later call passes only what changed through ``update()``: the linear term and
the bounds, and ``H`` or the rows when they are not the very same objects as last time.
The model keeps its working set between solves, so each call starts from the previous
active set (a hot start: one or two active-set iterations per MPC tick). A call with other
dimensions, or after a failure, sets the model up afresh. Only when ``import daqp`` works
(:data:`HAVE_DAQP`). A caller that computes the linear term and the rows' bounds itself
(the MPC's C tick) writes the bounds into the kept buffers (:meth:`DAQPSolver.kept_rows`)
and calls :meth:`DAQPSolver.solve_kept`: no problem object, no copies, no data scan.

A caller that knows a better start than the previous QP's working set (the obstacle MPC:
its slacks at zero, the rate bounds its unconstrained plan leaves) passes it to
:meth:`DAQPSolver.solve_from` as DAQP's ``sense`` (which bounds start active, on which side):
the model is set up afresh with that working set. The solution is the same from any start
(an active-set method ends at the QP's optimum); only the iterations change.

The box ``lb <= x <= ub`` is DAQP's simple bounds, ``l <= C x <= u`` its general rows
and ``A x = b`` equality rows (``sense = 5``). DAQP needs a positive definite Hessian (it
regularises a semidefinite one itself, ``eps_prox``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from stewart.control.qp.problem import QPProblem, QPResult, QPSolver, failed_result
from stewart.exceptions import InputError, plain

try:  # an optional backend
    import daqp as _daqp

    HAVE_DAQP = True
except ImportError:  # pragma: no cover - depends on the environment
    _daqp = None
    HAVE_DAQP = False

#: DAQP's bound for "none" (its ``DAQP_INF``); infinite bounds are clipped to it.
_BIG = 1e30
_EMPTY = np.zeros(0)
_EMPTY.setflags(write=False)
#: DAQP's ``sense`` flags: a constraint active at its upper bound, at its lower bound.
ACTIVE_UPPER, ACTIVE_LOWER = 1, 3
_EQUALITY = 5
_EXITFLAGS = {-1: "primal_infeasible", -2: "cycling", -3: "unbounded", -4: "max_iter",
              -5: "nonconvex", -6: "overdetermined"}


class DAQPSolver(QPSolver):
    """DAQP (only when ``import daqp`` works): dense dual active set, hot started.

    Args:
        primal_tol: DAQP's primal feasibility tolerance.
        iter_limit: active-set iteration limit.
    """

    name = "daqp"

    def __init__(self, primal_tol: float = 1e-6, iter_limit: int = 1000) -> None:
        if not HAVE_DAQP:
            raise InputError("DAQP is not installed (`import daqp` failed)")
        if not (math.isfinite(primal_tol) and primal_tol > 0):
            raise InputError(f"primal_tol = {plain(primal_tol)}: must be finite and > 0")
        if not (isinstance(iter_limit, int) and iter_limit >= 1):
            raise InputError(f"iter_limit = {plain(iter_limit)}: must be an int >= 1")
        self.primal_tol = primal_tol
        self.iter_limit = iter_limit
        self.reset()

    def reset(self) -> None:
        self._lam: np.ndarray | None = None   # the last solve_from's multipliers
        # solve_from's other models by dimensions, each with its buffers (_switch)
        self._kept_models: dict[tuple[int, int, int], tuple] = {}
        self._model = None
        self._last: QPProblem | None = None   # the last problem set up or updated
        self._dims: tuple[int, int, int] | None = None

    def _bounds(self, p: QPProblem, last: QPProblem | None) -> None:
        """Write the problem's bounds into the kept ``[box; A rows; C rows]`` buffers.

        The box only when it is not ``last``'s (the same objects: already there).
        """
        n, n_eq = p.n, p.n_eq
        upper, lower = self._upper, self._lower
        if last is None or p.lb is not last.lb or p.ub is not last.ub:
            lb, ub = p.box() if p.has_box else (None, None)
            upper[:n] = _BIG if ub is None else ub
            lower[:n] = -_BIG if lb is None else lb
            np.clip(upper[:n], -_BIG, _BIG, out=upper[:n])
            np.clip(lower[:n], -_BIG, _BIG, out=lower[:n])
        if n_eq:
            upper[n:n + n_eq] = p.b
            lower[n:n + n_eq] = p.b
        if p.n_in:       # (clipped to +-_BIG by two ufuncs: np.clip costs more here)
            up, low = upper[n + n_eq:], lower[n + n_eq:]
            np.minimum(np.maximum(p.u, -_BIG, out=up), _BIG, out=up)
            np.minimum(np.maximum(p.l, -_BIG, out=low), _BIG, out=low)

    def _setup(self, p: QPProblem, sense: np.ndarray | None = None) -> None:
        n, n_eq, n_in = p.n, p.n_eq, p.n_in
        m = n + n_eq + n_in
        self._upper, self._lower = np.empty(m), np.empty(m)
        self._bounds(p, None)
        if sense is None:
            sense = np.zeros(m, dtype=np.int32)
        sense[n:n + n_eq] = _EQUALITY
        model = _daqp.Model()
        model.settings = {"primal_tol": self.primal_tol, "iter_limit": self.iter_limit}
        exitflag, _ = model.setup(np.ascontiguousarray(p.H), np.ascontiguousarray(p.g),
                                  self._rows(p), self._upper, self._lower, sense)
        if exitflag < 0:
            raise RuntimeError(f"DAQP setup failed (exitflag {exitflag})")
        self._model, self._dims, self._sense = model, (n, n_eq, n_in), sense
        self._rows_upper, self._rows_lower = self._upper[n + n_eq:], self._lower[n + n_eq:]

    @staticmethod
    def _rows(p: QPProblem) -> np.ndarray:
        parts = [m for m in (p.A, p.C) if m is not None]
        if not parts:
            return np.zeros((0, p.n))
        return np.ascontiguousarray(parts[0] if len(parts) == 1 else np.vstack(parts))

    def solve(self, problem: QPProblem) -> QPResult:  # pragma: no cover - needs daqp
        t0 = time.perf_counter()
        self._lam = None
        last = self._last
        bad = problem.data_error(last)     # (the same Hessian and rows: not rescanned)
        if bad is not None:
            return failed_result(problem.n, f"invalid: {bad}", self.name, t0)
        n = problem.n
        try:
            if self._model is None or (n, problem.n_eq, problem.n_in) != self._dims:
                self._setup(problem)
            else:
                self._bounds(problem, last)
                args = {"f": problem.g, "bupper": self._upper, "blower": self._lower}
                if problem.H is not last.H:
                    args["H"] = np.ascontiguousarray(problem.H)
                if problem.A is not last.A or problem.C is not last.C:
                    args["A"] = self._rows(problem)
                exitflag = self._model.update(**args)
                if exitflag is not None and exitflag < 0:
                    raise RuntimeError(f"DAQP update failed (exitflag {exitflag})")
            self._last = problem
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:
            return self._error(n, exc, t0)
        x = np.array(x, dtype=float)
        if exitflag >= 1:
            return self.result(x, fval, int(info["iterations"]), time.perf_counter() - t0)
        return self._failure(x, exitflag, int(info["iterations"]), t0)

    def solve_from(self, problem: QPProblem, start: np.ndarray) -> QPResult:
        """Solve ``problem`` from the working set ``start``.

        ``start`` (n + n_eq + n_in,), int32: per constraint ``[box; A rows; C rows]``
        0 (inactive), :data:`ACTIVE_UPPER` or :data:`ACTIVE_LOWER` (the equality rows'
        entries are overwritten: always active); written to by the call. A model of
        these dimensions is kept (``update`` with the new data and the working set: the
        Hessian's factor stays, the rows are rescaled), else set up afresh. The
        solution is the QP's optimum whatever the start (only the iterations change);
        the model's later :meth:`solve` calls hot start from where this one ended. The
        arrays that are the very same objects as the last problem's (a fixed Hessian and
        box) are not checked again.
        """
        t0 = time.perf_counter()
        self._lam = None
        m = problem.n + problem.n_eq + problem.n_in
        if not (isinstance(start, np.ndarray) and start.dtype == np.int32
                and start.shape == (m,)):
            got = (f"{start.dtype} array of shape {start.shape}"
                   if isinstance(start, np.ndarray) else type(start).__name__)
            raise InputError(f"start: an int32 array of shape ({m},) (box, equality and "
                             f"inequality rows); got a {got}")
        dims = (problem.n, problem.n_eq, problem.n_in)
        if dims != self._dims:
            self._switch(dims)
        bad = problem.data_error(self._last)
        if bad is not None:
            return failed_result(problem.n, f"invalid: {bad}", self.name, t0)
        last = self._last
        try:
            if self._model is None or dims != self._dims:
                self._setup(problem, start)
            else:
                self._bounds(problem, last)
                start[problem.n:problem.n + problem.n_eq] = _EQUALITY
                args = {"f": problem.g, "A": self._rows(problem), "bupper": self._upper,
                        "blower": self._lower, "sense": start}
                if problem.H is not last.H:
                    args["H"] = np.ascontiguousarray(problem.H)
                exitflag = self._model.update(**args)
                if exitflag is not None and exitflag < 0:
                    raise RuntimeError(f"DAQP update failed (exitflag {exitflag})")
            # (DAQP works on the arrays it was given: keep them alive with the model)
            self._last, self._sense = problem, start
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:
            return self._error(problem.n, exc, t0)
        x = np.array(x, dtype=float)
        if exitflag >= 1:
            self._lam = info["lam"]
            return self.result(x, fval, int(info["iterations"]), time.perf_counter() - t0)
        return self._failure(x, exitflag, int(info["iterations"]), t0)

    def solve_from_bounds(self, problem: QPProblem, start: np.ndarray, upper: np.ndarray,
                          lower: np.ndarray) -> QPResult:
        """:meth:`solve_from` for a caller that has checked the numbers and made DAQP's bounds.

        ``upper``, ``lower`` (n + n_in,): DAQP's bounds ``[box; C rows]`` clipped to
        +-1e30 (its bound for none), the problem's numbers finite (the linear term, the
        rows) and its bounds ordered, all checked by the caller (the obstacle MPC's C
        kernel ``obstacle_qp``); ``start`` as in :meth:`solve_from`, int32 (n + n_in,);
        ``problem.C`` C-contiguous float64, no equality rows. Only while a kept model of
        these dimensions was last given the very same ``H`` and box (else
        :meth:`solve_from`, which checks and sets up): then DAQP's update with the new
        rows, bounds and working set and its solve, with no scan of the data and no
        copies. The arrays are DAQP's until the model's next call.
        """
        t0 = time.perf_counter()
        n, n_in = problem.n, problem.n_in
        dims = (n, 0, n_in)
        if dims != self._dims:
            self._switch(dims)
        last = self._last
        if (self._model is None or last is None or last.H is not problem.H
                or last.lb is not problem.lb or last.ub is not problem.ub
                or problem.n_eq or start.shape != (n + n_in,)):
            return self.solve_from(problem, start)
        self._lam = None
        try:
            exitflag = self._model.update(f=problem.g, A=problem.C, bupper=upper,
                                          blower=lower, sense=start)
            if exitflag is not None and exitflag < 0:
                raise RuntimeError(f"DAQP update failed (exitflag {exitflag})")
            # (DAQP works on the arrays it was given: keep them alive with the model)
            self._last, self._sense, self._upper, self._lower = problem, start, upper, lower
            self._rows_upper, self._rows_lower = upper[n:], lower[n:]
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:
            return self._error(n, exc, t0)
        if exitflag >= 1:
            self._lam = info["lam"]
            return QPResult(x, "solved", info["iterations"], time.perf_counter() - t0,
                            fval if math.isfinite(fval) else math.nan, _EMPTY, _EMPTY,
                            self.name)
        return self._failure(x, exitflag, int(info["iterations"]), t0)

    def multipliers(self) -> np.ndarray | None:
        """The last :meth:`solve_from`'s multipliers (n + n_eq + n_in,), DAQP's sign.

        Positive at an upper bound, negative at a lower one (:meth:`working_set`'s
        flags); None after a failure or any other call.
        """
        return self._lam

    #: How many models of other dimensions :meth:`solve_from` keeps (the oldest dropped).
    KEPT_MODELS = 32

    def _switch(self, dims: tuple[int, int, int]) -> None:
        """Make the kept model of these dimensions the current one (if there is one).

        The current model, with its buffers and its last problem, is kept for its own
        dimensions: a caller whose QPs come in a few sizes (the obstacle MPC's padded
        rows) sets each size up once and then only updates it.
        """
        kept = self._kept_models
        if self._model is not None:
            kept[self._dims] = (self._model, self._last, self._upper, self._lower,
                                self._rows_upper, self._rows_lower, self._sense)
            while len(kept) > self.KEPT_MODELS:
                del kept[next(iter(kept))]
        state = kept.pop(dims, None)
        if state is None:
            self._model, self._last, self._dims = None, None, None
            return
        (self._model, self._last, self._upper, self._lower, self._rows_upper,
         self._rows_lower, self._sense) = state
        self._dims = dims

    def working_set(self) -> np.ndarray | None:
        """The last solve's active constraints, as :meth:`solve_from`'s ``start`` (int32).

        (After :meth:`solve_from`, :meth:`solve_kept` or :meth:`solve_kept_from`.)

        Per constraint ``[box; A rows; C rows]``: :data:`ACTIVE_UPPER`,
        :data:`ACTIVE_LOWER` or 0, from the solution's multipliers (DAQP's sign: negative
        at a lower bound); None after a failure or any other call.
        """
        lam = self._lam
        if lam is None:
            return None
        ws = np.zeros(len(lam), dtype=np.int32)
        ws[lam > 0] = ACTIVE_UPPER
        ws[lam < 0] = ACTIVE_LOWER
        return ws

    def _failure(self, x: np.ndarray, exitflag: int, iterations: int, t0: float) -> QPResult:
        """The result of a solve that stopped without a solution; the model is reset."""
        self.reset()                      # (the working set is no start for the next call)
        return QPResult(x, _EXITFLAGS.get(int(exitflag), f"exitflag {exitflag}"), iterations,
                        time.perf_counter() - t0, math.nan, _EMPTY, _EMPTY, self.name)

    @staticmethod
    def result(x: np.ndarray, fval: float, iterations: int, elapsed: float) -> QPResult:
        """The result of a solved QP (``elapsed``: the call's wall time [s])."""
        # (DAQP's own value of 1/2 x'Hx + g'x: the same to 1e-12 relative, no products)
        finite = math.isfinite(x.sum()) or bool(np.isfinite(x).all())
        return QPResult(x, "solved", iterations, elapsed, float(fval) if finite else math.nan,
                        _EMPTY, _EMPTY, DAQPSolver.name)

    def kept_rows(self, H: np.ndarray, C: np.ndarray, lb: np.ndarray, ub: np.ndarray
                  ) -> tuple[np.ndarray, np.ndarray] | None:
        """Views ``(upper, lower)`` of the kept bounds of the general rows, or None.

        For a caller that writes the rows' bounds itself (clipped to +-1e30, DAQP's bound
        for none) and then calls :meth:`solve_kept`: only while the model is set up for
        these very ``H``, rows ``C`` and box (the same objects as in the last problem,
        no equality rows); None otherwise (then :meth:`solve` sets it up).
        """
        last = self._last
        if (self._model is None or last is None or last.H is not H or last.C is not C
                or last.A is not None or last.lb is not lb or last.ub is not ub):
            return None
        return self._rows_upper, self._rows_lower

    def solve_kept(self, g: np.ndarray, t0: float
                   ) -> tuple[np.ndarray, float, int, QPResult | None]:
        """DAQP's update with the linear term ``g`` and the kept bounds, then its solve.

        The bounds as written into :meth:`kept_rows`' views (the box unchanged); ``g`` a
        float64 array (DAQP keeps a view of it until the next update), its numbers and the
        bounds' already checked by the caller. Returns ``(x, fval, iterations, failure)``:
        ``failure`` None when solved, else the failed call's result (the model reset;
        ``t0``: the call's start for its time). The working set it ends with:
        :meth:`working_set`.
        """
        self._lam = None
        try:
            self._model.update(f=g, bupper=self._upper, blower=self._lower)
            x, fval, exitflag, info = self._model.solve()
        except Exception as exc:
            return self._kept_error(len(g), exc, t0)
        return self._kept_result(x, fval, exitflag, info, info["iterations"], t0)

    def _error(self, n: int, exc: Exception, t0: float) -> QPResult:
        """A solve that raised: the model reset, the failed result (``n`` variables)."""
        self.reset()
        return failed_result(n, f"error: {type(exc).__name__}: {exc}", self.name, t0)

    def _kept_error(self, n: int, exc: Exception, t0: float
                    ) -> tuple[np.ndarray, float, int, QPResult]:
        """A kept solve that raised: :meth:`_error` as a kept solve's return value."""
        failed = self._error(n, exc, t0)
        return failed.x, math.nan, 0, failed

    def _kept_result(self, x: np.ndarray, fval: float, exitflag: int, info: dict,
                     iterations: int, t0: float
                     ) -> tuple[np.ndarray, float, int, QPResult | None]:
        """A kept solve's return value: solved (its multipliers kept) or its failure."""
        if exitflag >= 1:
            self._lam = info["lam"]
            return x, fval, iterations, None
        return x, fval, 0, self._failure(x, exitflag, int(iterations), t0)

    def solve_kept_from(self, g: np.ndarray, start: np.ndarray, t0: float
                        ) -> tuple[np.ndarray, float, int, QPResult | None]:
        """:meth:`solve_kept` from the working set ``start`` instead of the last one.

        ``start`` (n + n_rows,), int32, per constraint ``[box; rows]``: 0,
        :data:`ACTIVE_UPPER` or :data:`ACTIVE_LOWER` (a guess of the optimum's working
        set: DAQP's ``update`` with ``sense``; the Hessian's factor and the scaled rows
        stay, the guessed constraints are added to the factorisation); kept with the
        model (DAQP may work on it). A solve that fails from the guess is repeated from
        the empty working set. The solution is the QP's optimum from any start (only
        the iterations change). Returns as :meth:`solve_kept`, the iterations of both
        solves counted.
        """
        self._lam = None
        self._guess = start
        try:
            model = self._model
            model.update(f=g, bupper=self._upper, blower=self._lower, sense=start)
            x, fval, exitflag, info = model.solve()
            iterations = info["iterations"]
            if exitflag < 1:
                start[:] = 0
                model.update(sense=start)
                x, fval, exitflag, info = model.solve()
                iterations += info["iterations"]
        except Exception as exc:
            return self._kept_error(len(g), exc, t0)
        return self._kept_result(x, fval, exitflag, info, iterations, t0)
