"""The QP every backend solves, the answer it gives, and the backend interface.

The problem (:class:`QPProblem`) is::

    min_x  1/2 x^T H x + g^T x
    s.t.   A x = b,   l <= C x <= u,   lb <= x <= ub

with any of the three constraint blocks optional and infinite bounds allowed (``l``, ``u``,
``lb``, ``ub``). A backend (:class:`QPSolver`) answers with a :class:`QPResult`; failures
never raise: a problem with non-finite data, a solver exception or a solver that stops
without a solution all give a result whose ``ok`` is False and whose ``status`` says why.
Shape errors are programming errors and raise :class:`~stewart.exceptions.InputError`.

Backends keep their workspace between calls and recognise the arrays that did not change
by identity: a controller that passes the very same ``H`` (and ``C``, ``lb``, ``ub``)
objects every tick gets an update of the linear term and the bounds only.
"""

from __future__ import annotations

import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field

import numpy as np

from stewart.exceptions import InputError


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


_F8 = np.dtype(float)


def _finite(v: np.ndarray) -> bool:
    """Whether every entry is finite (one sum first: a float; the full test if it is not)."""
    return math.isfinite(v.sum()) or bool(np.isfinite(v).all())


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
        h = self.H
        if type(h) is not np.ndarray or h.dtype != _F8:
            h = np.asarray(h, dtype=float)
            object.__setattr__(self, "H", h)
        if h.ndim != 2 or h.shape[0] != h.shape[1] or h.shape[0] == 0:
            raise InputError(f"QPProblem.H must be square (n, n), n >= 1; got {h.shape}")
        n = h.shape[0]
        self._vector("g", n)
        for mat, vecs in (("A", ("b",)), ("C", ("l", "u"))):
            given = [getattr(self, k) is not None for k in (mat, *vecs)]
            if any(given) and not all(given):
                raise InputError(f"QPProblem: {mat} and {', '.join(vecs)} go together")
            if given[0]:
                m = getattr(self, mat)
                if type(m) is not np.ndarray or m.dtype != _F8 or m.ndim != 2:
                    m = _as_matrix(mat, m, n)
                    object.__setattr__(self, mat, m)
                elif m.shape[1] != n:
                    raise InputError(f"QPProblem.{mat} must have shape (m, {n}); "
                                     f"got {m.shape}")
                for k in vecs:
                    self._vector(k, m.shape[0])
        for k in ("lb", "ub"):
            if getattr(self, k) is not None:
                self._vector(k, n)

    @classmethod
    def unchecked(cls, H: np.ndarray, g: np.ndarray, C: np.ndarray | None = None,
                  l: np.ndarray | None = None, u: np.ndarray | None = None,  # noqa: E741
                  lb: np.ndarray | None = None, ub: np.ndarray | None = None) -> QPProblem:
        """A problem without the shape checks and conversions of the constructor.

        For a caller whose arrays are float arrays of consistent shapes by construction
        (the MPC's tick: its own fixed matrices and the vectors it has just computed);
        the backends still check the numbers (:meth:`data_error`).
        """
        problem = object.__new__(cls)
        for name, value in (("H", H), ("g", g), ("A", None), ("b", None), ("C", C),
                            ("l", l), ("u", u), ("lb", lb), ("ub", ub)):
            object.__setattr__(problem, name, value)
        return problem

    def _vector(self, name: str, size: int) -> None:
        """Check (and convert, only if it is not a float array) the vector ``name``."""
        v = getattr(self, name)
        if type(v) is not np.ndarray or v.dtype != _F8:
            object.__setattr__(self, name, _as_vector(name, v, size))
        elif v.shape != (size,):
            raise InputError(f"QPProblem.{name} must have shape ({size},); got {v.shape}")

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
        the solver. ``checked``: a problem already found sound; its arrays that are the
        very same objects here (the MPC's fixed Hessian, rows and box) are not scanned
        again.
        """
        for k in ("H", "g", "A", "b", "C"):
            v = getattr(self, k)
            if v is None or (checked is not None and v is getattr(checked, k)):
                continue
            if not _finite(v):
                return f"non-finite data in {k}"
        if self.l is not None and not (self.l <= self.u).all():   # (False for NaN too)
            if np.any(np.isnan(self.l)) or np.any(np.isnan(self.u)):
                return "NaN in l or u"
            return "l > u (empty bounds)"
        if self.has_box and not (checked is not None and self.lb is checked.lb
                                 and self.ub is checked.ub):
            lb, ub = self.box()
            if not (lb <= ub).all():
                if np.any(np.isnan(lb)) or np.any(np.isnan(ub)):
                    return "NaN in lb or ub"
                return "lb > ub (empty bounds)"
        return None

    def objective(self, x: np.ndarray) -> float:
        """``1/2 x'Hx + g'x`` (one product with ``H``)."""
        return float(x @ (0.5 * (self.H @ x) + self.g))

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
            preemption by other processes; for timing studies). ProxSuite's calls only
            (0 for the others: reading the thread's clock is a system call, 2 us here,
            a tenth of a DAQP solve).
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
        return self.status == "solved" and _finite(self.x)


def failed_result(n: int, status: str, backend: str, t0: float, iterations: int = 0
                  ) -> QPResult:
    """The result of a call that found no solution (x all NaN), timed from ``t0``."""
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
