"""DAQP for a real-time iteration: the Hessian and rows loaded before the bounds arrive.

The NMPC's QP changes its Hessian and its rows with every linearisation, and DAQP's update
with a new Hessian and new rows refactors them (about 0.1 ms here for 44 variables and 200
rows, more than the solve). :class:`PreparedDAQP` splits that from the solve: the
preparation phase calls :meth:`PreparedDAQP.load` with the tick's Hessian, rows and box;
the feedback writes the linear term and the rows' bounds into the kept buffers
(:attr:`PreparedDAQP.g`, :attr:`PreparedDAQP.upper_rows`, :attr:`PreparedDAQP.lower_rows`)
and calls :meth:`PreparedDAQP.solve`, which passes only those (DAQP then updates its
linear term and bounds, not its factors). The model keeps its working set between solves
(a hot start, as :class:`stewart.control.qp.daqp_backend.DAQPSolver` does), and loading
new data keeps it too; after a failed solve the next load sets the model up afresh. A
caller with a better guess of the working set passes it to :meth:`PreparedDAQP.solve`
(the NMPC's, on the set-point jumps).

The arithmetic is DAQP's own in both orders (a load then a solve is what the backend's
update with every argument does in one call); the bounds are DAQP's ``+-1e30`` for none
(:data:`NONE`).
"""

from __future__ import annotations

import math
import time

import numpy as np

from stewart.control.qp import QPResult
from stewart.control.qp.daqp_backend import HAVE_DAQP, DAQPSolver
from stewart.exceptions import InputError

#: DAQP's bound for "none" (its ``DAQP_INF``): the callers write it for an absent bound.
NONE = 1e30
_EXITFLAGS = {-1: "primal_infeasible", -2: "cycling", -3: "unbounded", -4: "max_iter",
              -5: "nonconvex", -6: "overdetermined"}


class PreparedDAQP:
    """DAQP with the Hessian, rows and box loaded apart from the linear term and bounds.

    Args:
        n: variables (the box's size).
        n_rows: general rows ``lower_rows <= C x <= upper_rows``.
        primal_tol, iter_limit: DAQP's settings (the backend's defaults).

    Attributes:
        loaded: the model holds the last :meth:`load`'s data (set up or updated).
        g: the linear term (n,), written by the caller before :meth:`solve`.
        upper_rows, lower_rows: the rows' bounds (n_rows,) (views of DAQP's bound
            vectors), written by the caller before :meth:`solve` (``+-NONE``: none).
    """

    name = "daqp"

    def __init__(self, n: int, n_rows: int, primal_tol: float = 1e-6,
                 iter_limit: int = 1000) -> None:
        if not HAVE_DAQP:
            raise InputError("DAQP is not installed (`import daqp` failed)")
        import daqp

        self._daqp = daqp
        self.n, self.n_rows = n, n_rows
        self.primal_tol, self.iter_limit = primal_tol, iter_limit
        self.g = np.zeros(n)
        self._upper, self._lower = np.full(n + n_rows, NONE), np.full(n + n_rows, -NONE)
        self.upper_rows, self.lower_rows = self._upper[n:], self._lower[n:]
        self._sense = np.zeros(n + n_rows, dtype=np.int32)
        self._start: np.ndarray | None = None     # (the last solve's start, kept alive)
        self._kept: tuple = ()
        self.reset()

    def reset(self) -> None:
        """Forget the model (the next :meth:`load` sets it up afresh)."""
        self._model = None
        self.loaded = False
        #: The last solve's multipliers (n + n_rows,) (DAQP's sign: positive at an upper
        #: bound, negative at a lower one), None after a failure or before a solve.
        self.lam: np.ndarray | None = None

    def load(self, H: np.ndarray, C: np.ndarray, lb: np.ndarray, ub: np.ndarray) -> None:
        """The preparation's data: Hessian (n, n), rows (n_rows, n), box ``lb``, ``ub`` (n,).

        C-contiguous float arrays that the caller does not change until the next load
        (DAQP keeps views of them); the box's infinite entries become ``+-NONE``.
        """
        n, upper, lower = self.n, self._upper, self._lower
        np.minimum(ub, NONE, out=upper[:n])
        np.maximum(lb, -NONE, out=lower[:n])
        self._kept = (H, C)
        self.loaded = False
        try:
            if self._model is None:
                model = self._daqp.Model()
                model.settings = {"primal_tol": self.primal_tol, "iter_limit": self.iter_limit}
                exitflag, _ = model.setup(H, self.g, C, upper, lower, self._sense)
                if exitflag < 0:
                    return
                self._model = model
            else:
                exitflag = self._model.update(H=H, A=C, bupper=upper, blower=lower)
                if exitflag is not None and exitflag < 0:
                    self.reset()
                    return
        except Exception:        # (DAQP's own error: the feedback reports the QP failed)
            self.reset()
            return
        self.loaded = True

    def solve(self, start: np.ndarray | None = None) -> QPResult:
        """DAQP's update with :attr:`g` and the bounds, then its solve (after a load).

        ``start`` (n + n_rows,), int32, or None: a guess of the optimum's working set per
        constraint ``[box; rows]`` (0, ``ACTIVE_UPPER`` or ``ACTIVE_LOWER`` of
        :mod:`stewart.control.qp.daqp_backend`) instead of the last solve's (DAQP's
        ``update`` with ``sense``; kept with the model); a solve that fails from it is
        repeated from the empty working set (the iterations of both counted). The
        solution is the QP's optimum from any start.
        """
        t0 = time.perf_counter()
        self.lam = None
        if not self.loaded:
            return QPResult(np.full(self.n, np.nan), "error: DAQP could not load the QP", 0,
                            time.perf_counter() - t0, math.nan, backend=self.name)
        try:
            model = self._model
            if start is None:
                model.update(f=self.g, bupper=self._upper, blower=self._lower)
            else:
                self._start = start          # (DAQP may work on it: kept with the model)
                model.update(f=self.g, bupper=self._upper, blower=self._lower, sense=start)
            x, fval, exitflag, info = model.solve()
            iterations = int(info["iterations"])
            if exitflag < 1 and start is not None:
                start[:] = 0
                model.update(sense=start)
                x, fval, exitflag, info = model.solve()
                iterations += int(info["iterations"])
        except Exception as exc:
            self.reset()
            return QPResult(np.full(self.n, np.nan), f"error: {type(exc).__name__}: {exc}", 0,
                            time.perf_counter() - t0, math.nan, backend=self.name)
        x = np.array(x, dtype=float)
        if exitflag >= 1:
            self.lam = info["lam"]
            return DAQPSolver.result(x, fval, iterations, time.perf_counter() - t0)
        self.reset()                      # (the working set is no start for the next call)
        return QPResult(x, _EXITFLAGS.get(int(exitflag), f"exitflag {exitflag}"),
                        iterations, time.perf_counter() - t0, math.nan, backend=self.name)
