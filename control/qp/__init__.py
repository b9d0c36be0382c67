"""A small QP interface for the controllers: one problem type, one result type, backends.

The problem (:class:`QPProblem`) is::

    min_x  1/2 x^T H x + g^T x
    s.t.   A x = b,   l <= C x <= u,   lb <= x <= ub

with any of the three constraint blocks optional and infinite bounds allowed (``l``, ``u``,
``lb``, ``ub``). Backends (:class:`QPSolver`):

- :class:`ProxSuiteDense` (the default): ProxSuite's dense ProxQP, initialised once and
  *updated* on later calls (only the arrays that changed are passed: an array that is the
  same object as in the previous call counts as unchanged), with the box ``lb <= x <= ub``
  as ProxSuite's native box constraints.
- :class:`OSQPSolver`: OSQP, available when ``import osqp`` works (:data:`HAVE_OSQP`;
  nothing else here needs it). A plain re-setup per call, polished: a second opinion,
  not a real-time backend.
- :class:`DAQPSolver`: DAQP, a dense dual active-set solver (``import daqp``,
  :data:`HAVE_DAQP`), warm started from the previous call's active set.

Failures never raise: a problem with non-finite data, a solver exception or a solver that
stops without a solution all give a :class:`QPResult` whose ``ok`` is False and whose
``status`` says why. Shape errors are programming errors and raise
:class:`~stewart.exceptions.InputError`.

Facts about ProxSuite 0.8 on the condensed MPCs of :mod:`stewart.control.controllers.mpc` and
:mod:`stewart.control.controllers.obstacle` (``scripts/mpc_timing.py``, 12,000-tick closed loops):

- ProxSuite's warm start from the previous result keeps the proximal parameter ``mu_in``
  where the previous solve left it. In the plain MPC the solver never lowers it (it stays
  at 0.1), so the plain warm start does not drift. In the obstacle MPC it falls to about
  1e-6 within 70 ticks and stays there; the solves are then mostly quick, but now and then
  one stalls at the iteration limit (3 fallbacks in 12,000 ticks). Resetting ``mu_in`` to
  its default in every ``update()`` (``initial_guess="warm_reset_mu"``, the default here)
  had none; the equality-constrained initial guess had none either, but is 2-3x slower
  when the obstacle is active.
- The stopping test needs the duality gap (``check_duality_gap``, see
  :class:`ProxSuiteDense`).
- ProxSuite does not always detect an infeasible MPC problem: it runs to ``max_iter``
  (seconds with its default limits), so real-time use needs small iteration limits.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np
import proxsuite

from stewart.exceptions import InputError, plain

try:  # optional second backend, never a dependency
    import osqp as _osqp
    from scipy import sparse as _sparse

    HAVE_OSQP = True
except ImportError:  # pragma: no cover - depends on the environment
    _osqp = None
    _sparse = None
    HAVE_OSQP = False

try:  # optional third backend
    import daqp as _daqp

    HAVE_DAQP = True
except ImportError:  # pragma: no cover - depends on the environment
    _daqp = None
    HAVE_DAQP = False

#: Initial-guess strategies of :class:`ProxSuiteDense`.
INITIAL_GUESSES = ("warm_reset_mu", "warm", "equality", "none")


def _as_matrix(name: str, value: object, cols: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim != 2 or arr.shape[1] != cols:
        raise InputError(f"QPProblem.{name} must have shape (m, {cols}); got {arr.shape}")
    return arr


def _as_vector(name: str, value: object, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise InputError(f"QPProblem.{name} must have shape ({size},); got {arr.shape}")
    return arr


@dataclass(frozen=True)
class QPProblem:
    """``min 1/2 x'Hx + g'x  s.t.  A x = b,  l <= C x <= u,  lb <= x <= ub``.

    Attributes:
        H: (n, n) symmetric positive semidefinite Hessian.
        g: (n,) linear term.
        A, b: equality constraints (n_eq, n), (n_eq,), or None.
        C, l, u: inequality constraints (n_in, n), (n_in,), (n_in,), or None; the bounds
            may be infinite.
        lb, ub: box bounds on x, (n,) each, or None; may be infinite.

    Arrays are stored as given when they already are float numpy arrays (no copy), so that
    a backend can recognise an unchanged matrix by identity and skip it in its update.
    """

    H: np.ndarray
    g: np.ndarray
    A: np.ndarray | None = None
    b: np.ndarray | None = None
    C: np.ndarray | None = None
    l: np.ndarray | None = None  # noqa: E741 - the standard name of the lower bound
    u: np.ndarray | None = None
    lb: np.ndarray | None = None
    ub: np.ndarray | None = None

    def __post_init__(self) -> None:
        h = np.asarray(self.H, dtype=float)
        if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] == 0:
            raise InputError(f"QPProblem.H must be square (n, n), n >= 1; got {h.shape}")
        n = h.shape[0]
        object.__setattr__(self, "H", h)
        object.__setattr__(self, "g", _as_vector("g", self.g, n))
        for mat, vecs in (("A", ("b",)), ("C", ("l", "u"))):
            given = [getattr(self, k) is not None for k in (mat, *vecs)]
            if any(given) and not all(given):
                raise InputError(f"QPProblem: {mat} and {', '.join(vecs)} go together")
            if all(given):
                m = _as_matrix(mat, getattr(self, mat), n)
                object.__setattr__(self, mat, m)
                for k in vecs:
                    object.__setattr__(self, k, _as_vector(k, getattr(self, k), m.shape[0]))
        for k in ("lb", "ub"):
            if getattr(self, k) is not None:
                object.__setattr__(self, k, _as_vector(k, getattr(self, k), n))

    @property
    def n(self) -> int:
        return self.H.shape[0]

    @property
    def n_eq(self) -> int:
        return 0 if self.A is None else self.A.shape[0]

    @property
    def n_in(self) -> int:
        return 0 if self.C is None else self.C.shape[0]

    @property
    def has_box(self) -> bool:
        return self.lb is not None or self.ub is not None

    def box(self) -> tuple[np.ndarray, np.ndarray]:
        """``(lb, ub)`` with missing sides as infinities."""
        lb = np.full(self.n, -np.inf) if self.lb is None else self.lb
        ub = np.full(self.n, np.inf) if self.ub is None else self.ub
        return lb, ub

    def general_rows(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The equality and inequality rows as one ``lo <= M x <= hi``.

        Returns ``M`` (n_eq + n_in, n) (``A`` rows first, then ``C``), ``lo``, ``hi`` and
        ``equality`` (bool per row), for backends that take a single constraint block.
        """
        parts = [(self.A, self.b, self.b, True), (self.C, self.l, self.u, False)]
        parts = [p for p in parts if p[0] is not None]
        if not parts:
            empty = np.zeros(0)
            return np.zeros((0, self.n)), empty, empty, np.zeros(0, bool)
        return (np.vstack([p[0] for p in parts]), np.concatenate([p[1] for p in parts]),
                np.concatenate([p[2] for p in parts]),
                np.concatenate([np.full(len(p[1]), p[3]) for p in parts]))

    def data_error(self, checked: QPProblem | None = None) -> str | None:
        """What is wrong with the numbers (NaN, inf where finite is needed, l > u), or None.

        Backends call this before solving and report it instead of handing bad data to
        the solver. ``checked``: a problem already found sound; its matrices that are the
        very same objects here (the MPC's fixed Hessian and rows) are not scanned again.
        """
        for k in ("H", "g", "A", "b", "C"):
            v = getattr(self, k)
            if checked is not None and v is getattr(checked, k):
                continue
            if v is not None and not np.all(np.isfinite(v)):
                return f"non-finite data in {k}"
        pairs = [("l", "u", self.l, self.u)]
        if self.has_box:
            pairs.append(("lb", "ub", *self.box()))
        for name_lo, name_hi, lo, hi in pairs:
            if lo is None:
                continue
            if np.any(np.isnan(lo)) or np.any(np.isnan(hi)):
                return f"NaN in {name_lo} or {name_hi}"
            if np.any(lo > hi):
                return f"{name_lo} > {name_hi} (empty bounds)"
        return None

    def objective(self, x: np.ndarray) -> float:
        return float(0.5 * x @ self.H @ x + self.g @ x)

    def violation(self, x: np.ndarray) -> float:
        """Largest constraint violation of ``x`` (0 when feasible)."""
        worst = 0.0
        if self.A is not None:
            worst = max(worst, float(np.max(np.abs(self.A @ x - self.b), initial=0.0)))
        if self.C is not None:
            cx = self.C @ x
            worst = max(worst, float(np.max(self.l - cx, initial=0.0)),
                        float(np.max(cx - self.u, initial=0.0)))
        if self.has_box:
            lb, ub = self.box()
            worst = max(worst, float(np.max(lb - x, initial=0.0)),
                        float(np.max(x - ub, initial=0.0)))
        return worst


@dataclass(frozen=True)
class QPResult:
    """A backend's answer.

    Attributes:
        x: primal solution (n,) (NaN when there is none).
        status: "solved", or what happened ("max_iter", "primal_infeasible",
            "dual_infeasible", "invalid: ...", "error: ...", ...).
        iterations: solver iterations.
        solve_time: wall-clock time of the call (update + solve) [s].
        cpu_time: CPU time of the calling thread during the call [s] (insensitive to
            preemption by other processes; for timing studies).
        objective: ``1/2 x'Hx + g'x`` at x (NaN when there is no x).
        y, z: dual variables of the equalities and of the inequalities (ProxSuite: the
            box multipliers follow the ``C`` rows in ``z``), possibly empty.
        backend: the backend's name.
    """

    x: np.ndarray
    status: str
    iterations: int = 0
    solve_time: float = 0.0
    objective: float = math.nan
    y: np.ndarray = field(default_factory=lambda: np.zeros(0))
    z: np.ndarray = field(default_factory=lambda: np.zeros(0))
    backend: str = ""
    cpu_time: float = 0.0

    @property
    def ok(self) -> bool:
        """Solved, with a finite primal solution."""
        return self.status == "solved" and bool(np.all(np.isfinite(self.x)))


def _failed(n: int, status: str, backend: str, t0: float, iterations: int = 0) -> QPResult:
    return QPResult(np.full(n, np.nan), status, iterations, time.perf_counter() - t0,
                    backend=backend)


class QPSolver(ABC):
    """A QP backend. Keeps whatever warm-start state it likes between calls."""

    name = "abstract"

    @abstractmethod
    def solve(self, problem: QPProblem) -> QPResult:
        """Solve ``problem`` (never raises on numerical trouble: see :class:`QPResult`)."""

    def reset(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Forget the warm start; the next call starts from scratch."""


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
            proximal parameters ``mu_in``/``mu_eq`` reset to ProxSuite's defaults in every
            update: the default), "warm" (ProxSuite's plain warm start from the previous
            result, ``mu_in`` carried over: see the module docstring),
            "equality" (ProxSuite's equality-constrained initial guess, no warm start) or
            "none".
        check_duality_gap: also require the duality gap below ``eps_abs`` to stop (on by
            default). ProxSuite's default stopping test (primal and dual residuals only)
            does not test complementarity: started from multipliers of a previous problem,
            it can stop at once at a point whose "active" bound is not touched, off the
            optimum by far more than ``eps_abs`` (3e-5 at ``eps_abs = 1e-9`` on a 3-variable
            problem in ``tests/test_qp.py``).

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
        self._qp = None
        self._last: QPProblem | None = None
        self._dims: tuple[int, int, int, bool] | None = None

    def reset(self) -> None:
        self._qp = None
        self._last = None
        self._dims = None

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
        return qp

    @staticmethod
    def _args(p: QPProblem, last: QPProblem | None) -> dict:
        """The keyword arguments of init/update: unchanged arrays (same object) as None."""
        def pick(name: str) -> np.ndarray | None:
            value = getattr(p, name)
            if last is not None and value is getattr(last, name):
                return None
            return value
        args = {k: pick(k) for k in ("H", "g", "A", "b", "C", "l", "u")}
        if p.has_box:
            lb, ub = p.box()
            args["l_box"], args["u_box"] = lb, ub
        return args

    def solve(self, problem: QPProblem) -> QPResult:
        t0, c0 = time.perf_counter(), time.thread_time()
        bad = problem.data_error(self._last)
        if bad is not None:
            return _failed(problem.n, f"invalid: {bad}", self.name, t0)
        dims = (problem.n, problem.n_eq, problem.n_in, problem.has_box)
        try:
            if self._qp is None or dims != self._dims:
                self._qp = self._new_qp(problem)
                self._qp.init(**self._args(problem, None))
                self._dims = dims
            else:
                args = self._args(problem, self._last)
                if self.initial_guess == "warm_reset_mu":
                    s = self._qp.settings
                    args["mu_in"] = s.default_mu_in
                    args["mu_eq"] = s.default_mu_eq
                self._qp.update(**args)
            self._qp.solve()
        except Exception as exc:
            self.reset()
            return _failed(problem.n, f"error: {type(exc).__name__}: {exc}", self.name, t0)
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


class OSQPSolver(QPSolver):
    """OSQP (only when ``import osqp`` works): a fresh setup per call, polished.

    A second opinion, not a real-time backend. OSQP is a first-order (ADMM) method: without
    polishing its solutions sit off active bounds by about its tolerance, which on the
    sparse MPC formulation puts u0 0.1 rad/s off at OSQP's default 1e-3
    (``scripts/mpc_timing.py``); polishing (on here) recovers the exact active set.

    Args:
        eps_abs, eps_rel: OSQP's tolerances.
        max_iter: ADMM iteration limit.
    """

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-7, eps_rel: float = 1e-7, max_iter: int = 100000
                 ) -> None:
        if not HAVE_OSQP:
            raise InputError("OSQP is not installed (`import osqp` failed); use ProxSuiteDense")
        major = int(str(getattr(_osqp, "__version__", "1")).split(".")[0] or 1)
        self.settings = {"eps_abs": eps_abs, "eps_rel": eps_rel, "max_iter": max_iter,
                         "verbose": False, "polishing" if major >= 1 else "polish": True}

    def solve(self, problem: QPProblem) -> QPResult:  # pragma: no cover - needs osqp
        t0 = time.perf_counter()
        bad = problem.data_error()
        if bad is not None:
            return _failed(problem.n, f"invalid: {bad}", self.name, t0)
        n = problem.n
        a, lo, hi, _ = problem.general_rows()
        if problem.has_box:
            lb, ub = problem.box()
            a = np.vstack([a, np.eye(n)])
            lo, hi = np.concatenate([lo, lb]), np.concatenate([hi, ub])
        try:
            solver = _osqp.OSQP()
            solver.setup(P=_sparse.csc_matrix(np.triu(problem.H)), q=problem.g,
                         A=_sparse.csc_matrix(a), l=lo if len(lo) else None,
                         u=hi if len(hi) else None, **self.settings)
            try:
                res = solver.solve(raise_error=False)
            except TypeError:      # OSQP < 1
                res = solver.solve()
        except Exception as exc:
            return _failed(n, f"error: {type(exc).__name__}: {exc}", self.name, t0)
        raw = str(res.info.status).lower()
        status = "solved" if raw == "solved" else raw.replace(" ", "_")
        x = np.array(res.x, dtype=float) if res.x is not None else np.full(n, np.nan)
        objective = problem.objective(x) if np.all(np.isfinite(x)) else math.nan
        return QPResult(x, status, int(res.info.iter), time.perf_counter() - t0, objective,
                        backend=self.name)


class DAQPSolver(QPSolver):
    """DAQP (only when ``import daqp`` works): dense dual active set, warm started.

    The box ``lb <= x <= ub`` is DAQP's simple bounds, ``l <= C x <= u`` its general rows
    and ``A x = b`` equality rows. Each call starts from the previous call's active set
    (DAQP's ``dual_start``: the previous multipliers) when the dimensions are unchanged.
    DAQP needs a positive definite Hessian (it regularises a semidefinite one itself,
    ``eps_prox``).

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
        self.primal_tol = primal_tol
        self.iter_limit = int(iter_limit)
        self.reset()

    def reset(self) -> None:
        self._lam: np.ndarray | None = None
        self._last: QPProblem | None = None   # the last problem found sound

    def solve(self, problem: QPProblem) -> QPResult:  # pragma: no cover - needs daqp
        t0 = time.perf_counter()
        bad = problem.data_error(self._last)     # (the same Hessian object: not rescanned)
        if bad is not None:
            return _failed(problem.n, f"invalid: {bad}", self.name, t0)
        self._last = problem
        n = problem.n
        big = 1e30                                  # DAQP's "no bound"
        lb, ub = problem.box() if problem.has_box else (np.full(n, -big), np.full(n, big))
        rows, lo, hi, equality = problem.general_rows()
        a = np.ascontiguousarray(rows)
        upper = np.clip(np.concatenate([ub, hi]), -big, big)
        lower = np.clip(np.concatenate([lb, lo]), -big, big)
        sense = np.concatenate([np.zeros(n, dtype=np.int32),
                                np.where(equality, 5, 0).astype(np.int32)])   # 5: equality
        warm = {}
        if self._lam is not None and len(self._lam) == len(sense):
            warm["dual_start"] = self._lam       # the active set by the multipliers' signs
        try:
            x, _, exitflag, info = _daqp.solve(
                np.ascontiguousarray(problem.H), np.ascontiguousarray(problem.g), a,
                upper, lower, sense, primal_tol=self.primal_tol,
                iter_limit=self.iter_limit, **warm)
        except Exception as exc:
            self.reset()
            return _failed(n, f"error: {type(exc).__name__}: {exc}", self.name, t0)
        x = np.array(x, dtype=float)
        if exitflag >= 1:
            status = "solved"
            self._lam = np.array(info.get("lam", np.zeros(len(sense))), dtype=float)
        else:
            status = {-1: "primal_infeasible", -2: "cycling", -3: "unbounded",
                      -4: "max_iter", -5: "nonconvex", -6: "overdetermined"}.get(
                          int(exitflag), f"exitflag {exitflag}")
            self.reset()
        objective = problem.objective(x) if np.all(np.isfinite(x)) else math.nan
        return QPResult(x, status, int(info.get("iterations", 0)),
                        time.perf_counter() - t0, objective, backend=self.name)


def make_solver(name: str = "proxsuite", **kwargs: object) -> QPSolver:
    """A backend by name: "proxsuite" (default), "osqp" or "daqp" (if installed)."""
    if name == "proxsuite":
        return ProxSuiteDense(**kwargs)
    skip = ("initial_guess", "max_iter", "max_iter_in", "check_duality_gap")
    if name == "osqp":
        # ProxSuite's iteration limits mean nothing to ADMM: OSQP keeps its own.
        return OSQPSolver(**{k: v for k, v in kwargs.items() if k not in skip})
    if name == "daqp":
        return DAQPSolver()
    raise InputError(f"solver must be 'proxsuite', 'osqp' or 'daqp'; got {plain(name)}")
