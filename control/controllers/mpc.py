"""Linear MPC (thesis eq. 20) and offset-free MPC (section IV-C) on the rate-input model.

Model: eq. 21 with the project's signs (``stewart.ball.linear.eq21("project")``),
state ``x = [x_b, x_b', y_b, y_b', beta, alpha]``, input ``u = [beta', alpha']``,
discretised with a zero-order hold on the rates
(:func:`stewart.control.models.thesis.rate_input_model`, ``Ts = 5 ms``), together with section
IV-C's disturbance ``d = [d_beta, d_alpha]`` (an offset of the plate angles,
``disturbance_matrices("project")``)::

    x_{k+1} = A x_k + B u_k + E d          (E = model.Bd: the ZOH of B_d, exact for constant d)

Optimal control problem, solved every tick (eq. 20 with a reference)::

    min  sum_{i=0}^{N-1} |x_i - xr_i|_Q^2 + |u_i - ur_i|_R^2 + |x_N - xr_N|_P^2
    s.t. x_{i+1} = A x_i + B u_i + E d,   |x_i| <= x_max (i = 1..N),   |u_i| <= u_max

with ``P`` the discrete Riccati solution for ``(A, B, Q, R)`` (so that without active
constraints the MPC is the LQR), ``x_max = [0.09, 5, 0.11, 5, 0.2, 0.2]`` and
``u_max = [5, 5]`` (section IV-A).

The weights (section V: ``Q = [5, 2, 0, 5, 2, 0]``, ``R = [0.2, 0.2]``). Read literally in
eq. 21's state order, the printed Q would weight ``x_b`` 5, ``x_b'`` 2, ``y_b`` **0**,
``y_b'`` 5, ``beta`` 2 and ``alpha`` 0: no weight on the y position at all (the y position
is then not even detectable in the cost and the Riccati equation has no stabilising
solution), while the thesis tracks both coordinates and calls the axes symmetric and
decoupled (V-A1). The six numbers are the per-axis triple (position 5, velocity 2, angle 0)
printed twice, for ``(x_b, x_b', beta)`` and ``(y_b, y_b', alpha)``. In eq. 21's order that
is ``Q = diag(5, 2, 5, 2, 0, 0)`` (:func:`q_per_axis`), the default here.

Condensed formulation: the decision variable is ``U = [u_0, ..., u_{N-1}]`` (2N); the
states are ``X = Sx x_0 + Su U + Sd d`` (:func:`prediction_matrices`). The input bounds are
box constraints; the state bounds are the rows of ``Su`` with their bounds, every row
divided by its norm (the norms span about 1e-7, the position rows of the first steps, to
1e-2, and unnormalised rows make ProxSuite report false infeasibility). The Hessian is
fixed; each tick updates the linear term and the bounds of the backend's kept workspace.
The default backend (:data:`~stewart.control.controllers.mpc_settings.MPC_SOLVER`) is DAQP
(:class:`stewart.control.qp.DAQPSolver`, a dual active set hot started from the previous
tick's working set: exact to its tolerance, infeasibility detected, 2x faster than
ProxSuite on these QPs, ``docs/qp.md``). On ProxSuite
(:class:`stewart.control.qp.ProxSuiteDense`) the QP is warm started from the previous
solution with the proximal parameter reset, stopped at ``eps_abs = 1e-5`` with the
duality-gap test on (without it a warm start can stop at once with stale multipliers) and
at most 30 outer x 30 inner iterations (ProxSuite does not always detect an infeasible
problem).

Unconstrained first (``MPCSettings.unconstrained_first``, the default): without active
constraints the minimiser ``U = -H^-1 g`` is linear in the tick's data (``x0``, ``d``, the
reference history and preview), so :meth:`MPC.affine_plan` gives the plan and its states as
two matrix products with matrices built at construction. When that plan keeps every bound
with the slacks at zero it is the QP's solution (KKT with zero multipliers), and the
backend is not called (``QPResult.backend == "unconstrained"``); every other tick solves
the QP as above. On the square of Fig. 11 no tick needs the QP.

Limitation (the thesis's design): with hard state bounds and a 0.1 s horizon the MPC is
not recursively feasible near the plate edge. The horizon sees a position bound too late
to brake within the angle bound, so e.g. a ball at the centre moving at 0.4 m/s towards
an edge, or at 15 mm from the y edge moving at 0.22 m/s towards it, makes the QP
infeasible a few ticks later; the controller then runs on its fallback (below) and the
ball crosses the bound by millimetres. Soft position bounds would be the remedy.

Reference: ``reference`` is the ball position preview ``[x_ref, y_ref]`` for this tick
and the next N (N+1 rows; fewer rows are extended with the last one; ``preview=False``
uses row 0 for the whole horizon). Each row becomes a steady-state target ``(x_s, u_s)``
(:func:`steady_state_maps`); the velocity references are zero (a set-point preview), or the
central finite differences of the preview with ``reference_velocity="finite_difference"``
(smooth trajectories), or with ``reference_velocity="feedforward"`` the whole trajectory
that the model needs to follow the preview: velocities, the plate angles whose
acceleration the preview asks for (``beta = x''/(5/7 g)``, ``alpha = -y''/(5/7 g)``) and
their rates as the input reference. Without it the rate penalty ``R`` pulls the plan
towards zero rates, i.e. towards lagging a moving reference.

Offset-free MPC (:class:`OffsetFreeMPC`): the estimate's ``d`` enters the prediction
(``Sd d``) and the target. The target solves the steady-state equations of the augmented
model (23) with the output at the reference::

    [I - A   -B] [x_s]   [E d]
    [  C      0] [u_s] = [ r ]

whose unique solution here is ``x_s = [x_ref, 0, y_ref, 0, -d_beta, -d_alpha]``,
``u_s = 0``: the plate angles that cancel the offset, the ball at rest on the reference.
The plain :class:`MPC` ignores ``d`` (it plans with ``d = 0``), so a constant offset leaves
a steady-state error.

Delay handling (section VI-A, ``delay_compensation=True``): the command computed at tick k
is applied from tick k+1 on (the thesis sends it when the next measurement arrives, a
constant one-tick delay). The rate sent at the previous tick is then already committed for
``[k, k+1)``, so the controller predicts the state one tick ahead with it,
``x_{k+1|k} = A [x_b; theta_k] + B u_sent + E d``, plans from there over the reference
rows 1..N (+ the last repeated) and returns the first input of that plan: the input that
belongs to the predicted next state.

Angles: the controller integrates its rate into the plate angle command,
``theta_new = plate_angles + Ts * rate`` (``plate_angles``: the previous command, which the
plate follows as a ramp over the tick; with delay compensation the plate reaches it at the
next tick, so the current angle is ``plate_angles - Ts * u_sent``).

Safety: a command never leaves the controller unchecked. If the QP fails (not solved,
non-finite numbers, a solution outside the bounds) or the inputs are not finite, the
controller applies the next input of its previous plan (the shifted plan; zeros once it
runs out or when there is none) and says so in ``ControlOutput.status``
("fallback: ..."). Rates are clipped to the input bounds and angles to the angle bounds.

The parts, one concept per module: the settings (:mod:`~stewart.control.controllers.mpc_settings`),
the predictions, targets and LQR (:mod:`~stewart.control.controllers.mpc_prediction`), the
condensed QP (:mod:`~stewart.control.controllers.mpc_qp`) and the unconstrained-first affine
law (:mod:`~stewart.control.controllers.mpc_affine`); this module holds the tick.
"""

from __future__ import annotations

import math
import time
from dataclasses import replace

import numpy as np

from stewart.ball.linear import eq21
from stewart.control.controllers.mpc_affine import AffineLaw
from stewart.control.controllers.mpc_prediction import (
    lqr_gain,
    prediction_matrices,
    steady_state_maps,
)
from stewart.control.controllers.mpc_qp import CondensedQP
from stewart.control.controllers.mpc_settings import ND, NU, NX, MPCSettings
from stewart.control.fastpath import FAST
from stewart.control.interfaces import Controller, ControlOutput, Estimate
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.thesis import rate_input_model
from stewart.control.qp import DAQPSolver, QPProblem, QPResult
from stewart.control.qp.daqp_backend import ACTIVE_LOWER, ACTIVE_UPPER
from stewart.exceptions import InputError

_NONE = np.zeros(0)                    # (an empty history for the C tick)
_C_MAX_X = 64                          # (the largest state of the C ticks: MAX_X)
_DAQP_NONE = 1e30                      # (DAQP's bound for none: the kept bounds' clip)
_CLAMP_NOTE = "command clamped to the bounds"
_CLAMPED = f"ok ({_CLAMP_NOTE})"           # (the status of an ok tick with that note)


def _non_finite(x0: np.ndarray, d: np.ndarray, ref: np.ndarray) -> str:
    """Which of the tick's inputs is not finite ("" if none is: a sum overflowed)."""
    if not np.all(np.isfinite(x0)):
        return "non-finite state estimate"
    if not np.all(np.isfinite(d)):
        return "non-finite disturbance estimate"
    if not np.all(np.isfinite(ref)):
        return "non-finite reference"
    return ""


def _vector(name: str, value: object, size: int) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,):
        raise InputError(f"{name} must have shape ({size},); got {arr.shape}")
    return arr


#: DAQP's flag per sign of a multiplier + 1 (negative: at the lower bound).
_FLAG_OF_SIGN = np.array([ACTIVE_LOWER, 0, ACTIVE_UPPER], dtype=np.int32)


def shift_map(n_u: int, n_z: int, rows: np.ndarray, groups: tuple[np.ndarray, ...],
              nx: int) -> np.ndarray:
    """Per constraint ``[box (n_z); rows by group]``, the one a tick later, (n_z + rows,).

    The shift of a receding-horizon QP's working set by one tick (:func:`guess_working_set`):
    a rate takes the next step's rate (the last step's its own), the slacks themselves, a
    row the row of the same group whose state (``rows``: the state index of each row, one
    step = ``nx``) is at the next step, or itself where there is none.
    """
    src = [np.concatenate([np.arange(NU, n_u), np.arange(n_u - NU, n_u),
                           np.arange(n_u, n_z)])]
    at = n_z
    for group in groups:
        states = rows[group]
        where = {int(r): i for i, r in enumerate(states)}
        src.append(at + np.array([where.get(int(r) + nx, i) for i, r in enumerate(states)],
                                 dtype=np.intp))
        at += len(group)
    return np.concatenate(src)


def guess_working_set(start: np.ndarray, lam: np.ndarray | None, shift: np.ndarray,
                      rates: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                      n_z: int) -> None:
    """A guess of a receding-horizon QP's working set, written into ``start``.

    ``start`` (n_z + rows,), int32, DAQP's ``sense`` per constraint ``[box; rows]``;
    ``lam`` the last QP's multipliers (the same layout; None: unknown or seconds old);
    ``shift`` (n_z + rows,) per constraint the one of the last QP at the next step;
    ``rates`` (2N,) this tick's unconstrained minimiser; ``lower``, ``upper`` (2N,) the
    rates' box; the variables after the rates (to ``n_z``) are slacks with the lower
    bound zero. Two guesses:

    - the last working set shifted by one tick (``lam[shift]``): a receding horizon's
      active set moves one step per tick, which a hot start from the unshifted set pays
      with an active-set iteration per bound (13 per tick while the rates are saturated
      after a jump);
    - the unconstrained minimiser's: the rate bounds it reaches or leaves, every slack
      at zero (the unconstrained minimiser has each negative), the rows inactive.

    The minimiser's without ``lam`` and when it drives a rate past the bound opposite to
    the one the shifted set holds (the plan turned: the ticks right after a set-point
    jump, where the shifted set needs 100 iterations and the minimiser's 40-60); the
    shifted set otherwise. (Few numpy calls: each costs microseconds here.)
    """
    n_u = rates.size
    if lam is not None:
        held = lam[NU:n_u]
        if not plan_turned(rates, lower, upper, held < 0, held > 0):
            signs = lam[shift]
            np.sign(signs, out=signs)
            signs += 1.0
            np.take(_FLAG_OF_SIGN, signs.astype(np.intp), out=start)
            return
    plan_working_set(start, rates, lower, upper, n_z)


def plan_turned(rates: np.ndarray, lower: np.ndarray, upper: np.ndarray,
                held_lower: np.ndarray, held_upper: np.ndarray) -> bool:
    """Whether the unconstrained plan turned against the last working set shifted a tick.

    ``rates`` (2N,) the plan's, ``lower``, ``upper`` (2N,) the rates' box; ``held_lower``,
    ``held_upper`` (2N - 2,) bool: the shifted set's rate bounds (the last set's rates
    from the second node on). True when a rate reaches the bound opposite to the one the
    shifted set holds (the ticks right after a set-point jump).
    """
    n = held_lower.size
    r = rates[:n]
    return bool(((r >= upper[:n]) & held_lower).any() or ((r <= lower[:n]) & held_upper).any())


def plan_working_set(start: np.ndarray, rates: np.ndarray, lower: np.ndarray,
                     upper: np.ndarray, n_z: int) -> None:
    """The unconstrained plan's guess of the working set, written into ``start``.

    The rate bounds that ``rates`` (2N,) reaches or leaves (``lower``, ``upper`` (2N,) the
    box), every slack (the variables after the rates, to ``n_z``) at its lower bound zero
    (the unconstrained minimiser has each negative), every row inactive.
    """
    n_u = rates.size
    start[:] = 0
    start[:n_u][rates >= upper] = ACTIVE_UPPER
    start[:n_u][rates <= lower] = ACTIVE_LOWER
    start[n_u:n_z] = ACTIVE_LOWER


class MPC(AffineLaw, CondensedQP, Controller):
    """Linear MPC on eq. 21 (condensed, a dense QP per tick), see the module docstring.

    Args:
        settings: :class:`MPCSettings` (the thesis's defaults).

    Attributes (read-only after construction): ``model`` (:class:`DiscreteModel`), ``Q``,
    ``R``, ``P`` (terminal weight), ``K`` (the LQR gain for ``(Q, R)``), ``Sx``, ``Su``,
    ``Sd`` (:func:`prediction_matrices`), ``solver`` (the QP backend).
    """

    #: Whether the estimate's disturbance enters the prediction and the target.
    uses_disturbance = False

    def __init__(self, settings: MPCSettings | None = None) -> None:
        s = settings if settings is not None else MPCSettings()
        if not isinstance(s, MPCSettings):
            raise InputError(f"settings must be MPCSettings; got {type(s).__name__}")
        self.settings = s
        self.N = s.horizon
        self.model = self._prediction_model(s)
        #: The prediction model's state size (6: eq. 21; a subclass's model may add states
        #: after the first six, which then carry no weight and no bound).
        self._nx = nx = self.model.A.shape[0]
        self._x0_tail = np.zeros(nx - NX)        # (those states' values this tick)
        a_cont = eq21(s.signs, s.gravity).A
        #: x_b'' per beta and y_b'' per alpha [m/s^2/rad] (+5/7 g, -5/7 g, project signs)
        self._accel_gain = np.array([a_cont[1, 4], a_cont[3, 5]])
        self.Q = np.diag(np.concatenate([s.q, np.zeros(nx - NX)]))
        self.R = np.diag(s.r)
        try:
            self.K, p_dare = lqr_gain(self.model, self.Q, self.R)
        except (np.linalg.LinAlgError, ValueError) as exc:
            raise InputError(f"no stabilising Riccati solution for q = {s.q} "
                             f"(an undetectable state?): {exc}") from exc
        self.P = p_dare if s.terminal == "dare" else self.Q.copy()
        self.Sx, self.Su, self.Sd = prediction_matrices(self.model.A, self.model.B,
                                                        self.model.Bd, self.N)
        self._S_all = np.hstack([self.Sx, self.Su, self.Sd])   # (predict)
        self._mr, self._md = steady_state_maps(self.model)
        self._assemble_qp(s, nx)
        self._diff_ops: dict[int, np.ndarray] = {}
        self._affine: dict[int, tuple[np.ndarray, ...]] = {}
        if s.unconstrained_first:   # the affine laws of every reference history, built now
            for k in range(4):        # so that no tick pays for them (2 ms each here)
                self._affine[k] = self._affine_maps(k, (self.N + 1, 2))
        cls = type(self)
        if cls._solve is MPC._solve:  # the QP's linear term per history (tick_problem), too
            for k in range(4):
                self._gradient_maps[k] = self._gradient_map(k, (self.N + 1, 2))
        # The whole unconstrained tick in one C call (compute, _c_compute): for this
        # class's own _solve, or a subclass that tests its own rows on the plan there
        # (_fast_plan_keeps: the obstacle MPC).
        self._c_rows = cls._fast_plan_keeps is not MPC._fast_plan_keeps
        # (A state beyond eq. 21's six: its values this tick, _x0_tail, go in as the tail.)
        self._c_tick = (FAST is not None and s.unconstrained_first and nx <= _C_MAX_X
                        and (cls._solve is MPC._solve or self._c_rows))
        self._model_c = tuple(np.ascontiguousarray(m, dtype=float)
                              for m in (self.model.A, self.model.B, self.model.Bd))
        self._tick_consts = np.array([s.dt, float(s.delay_compensation), *self._umax_list,
                                      *self._amax_list])
        # The QP's tick in C around the backend (_c_qp_compute): this class's own _solve,
        # state rows to bound, a state the C code takes.
        self._c_qp = (FAST is not None and cls._solve is MPC._solve and len(self._rows) > 0
                      and nx <= _C_MAX_X)
        if self._c_qp:
            for k in range(4):
                self._gradient_map_t(k, (self.N + 1, 2))
        # DAQP's start for a QP of the unconstrained-first tick (_guess_start), per
        # constraint [box (n_z); rows (hard, soft upper, soft lower)].
        hard = np.flatnonzero(~self._soft)
        self._start = np.zeros(self.n_z + len(self._C), dtype=np.int32)
        self._plan_ux = np.empty(self._ux_limit.size)
        # The shift by one tick: per constraint, the one whose state is at the next step
        # (the same rate, the same row of the same group; the last step's itself).
        soft = np.flatnonzero(self._soft)
        self._shift_src = shift_map(self._n_u, self.n_z, self._rows, (hard, soft, soft), nx)
        self._S_all_t = np.ascontiguousarray(self._S_all.T)
        self._qp_consts = {clip: np.array([s.dt, float(s.delay_compensation), clip])
                           for clip in (_DAQP_NONE, np.inf)}
        self._x0_c, self._g_kept = np.empty(nx), np.empty(self.n_z)
        self._zero_d = np.zeros(ND)
        self._zero_d.setflags(write=False)
        # (_reference_rows: a preview of N + 1 rows is the MPC's reference as it stands)
        self._ref_direct = s.preview and not s.delay_compensation
        self._ref_shape = (self.N + 1, NU)
        self.reset()

    # ---------------------------------------------------------------------------------
    # Building blocks (public for tests and for the obstacle MPC)

    def _prediction_model(self, s: MPCSettings) -> DiscreteModel:
        """The model the MPC predicts with: eq. 21 (6 states); a subclass may extend it.

        A subclass's model keeps eq. 21's first six states ``[x_b, x_b', y_b, y_b',
        beta, alpha]`` (beta, alpha: the commanded angles, integrated from the input) and
        may add states after them; their values at the tick are ``_x0_tail``.
        """
        return rate_input_model(s.dt, s.signs, s.gravity)

    def targets(self, reference: np.ndarray, d: np.ndarray, past: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Steady-state targets per node: ``(xr (N+1, 6), ur (N+1, 2))``.

        For the rows of ``reference`` (N+1, 2) and the disturbance ``d`` (2,). ``past``:
        the reference of the ticks before (k, 2), oldest first, so that the feed-forward's
        differences at node 0 are central ones.
        """
        both = reference @ self._mr.T + self._md @ d
        xr, ur = both[:, :self._nx].copy(), both[:, self._nx:].copy()
        mode = self.settings.reference_velocity
        dt = self.settings.dt
        if mode == "feedforward" and len(reference) > 3:
            # The ticks before make node 0's differences central (the first input is the
            # one applied); the far end takes second-order one-sided ones.
            k = 0 if past is None else len(past)
            full = reference if not k else np.vstack([past, reference])
            diff = self._gradient_operator(len(full))
            vel = diff @ full
            angles = (diff @ vel) / self._accel_gain
            rates = diff @ angles
            xr[:, 1], xr[:, 3] = vel[k:, 0], vel[k:, 1]
            xr[:, 4:6] += angles[k:]                                      # (N+1, 2)
            ur += rates[k:]
        elif mode != "zero" and len(reference) > 1:
            vel = np.gradient(reference, dt, axis=0)
            xr[:, 1], xr[:, 3] = vel[:, 0], vel[:, 1]
        return xr, ur

    def _gradient_operator(self, rows: int) -> np.ndarray:
        """``np.gradient(·, dt, axis=0, edge_order=2)`` on ``rows`` rows as a matrix (cached)."""
        op = self._diff_ops.get(rows)
        if op is None:
            op = np.gradient(np.eye(rows), self.settings.dt, axis=0, edge_order=2)
            self._diff_ops[rows] = op
        return op

    def predict(self, x0: np.ndarray, u: np.ndarray, d: np.ndarray) -> np.ndarray:
        """States ``x_0..x_N`` (N+1, nx) for the plan ``u`` (N, 2) (nx = 6 for eq. 21)."""
        xs = self._S_all @ np.concatenate([x0, u.ravel(), d])    # (one product)
        return np.concatenate([x0, xs]).reshape(self.N + 1, self._nx)

    @property
    def n_qp(self) -> int:
        """The QP's variables: the ``2N`` rates and the state slacks (a subclass: more)."""
        return self.n_z

    def _fast_plan_keeps(self, x0: np.ndarray, d: np.ndarray, u: np.ndarray) -> bool:
        """A subclass's own rows on the C tick's unconstrained plan (True: it solves the QP).

        ``x0`` (6,) the initial state, ``d`` (2,), ``u`` the rates (2N,). The base MPC
        has no rows of its own; a subclass that overrides this gets the C tick for its
        unconstrained ticks (and its ``_solve`` for the others).
        """
        return True

    # ---------------------------------------------------------------------------------
    # Controller

    def reset(self) -> None:
        self.solver.reset()
        if self._c_qp and type(self.solver) is DAQPSolver:
            # DAQP's model set up now for the QP's fixed Hessian, rows and box (its
            # factorisation, the rows' scaling), every row's bounds none: the first QP
            # tick then only updates it (as every later one) instead of a setup within
            # the tick.
            m = len(self._C)
            self.solver.solve(QPProblem.unchecked(
                self._H, np.concatenate([np.zeros(self._n_u), self._g_slack]), self._C,
                np.full(m, -np.inf), np.full(m, np.inf), self._lb, self._ub))
        self._plan_u: np.ndarray | None = None     # last accepted (or shifted) plan (N, 2)
        self._u_sent = np.zeros(NU)
        self._theta_last = np.zeros(NU)
        self._fallbacks = 0
        self.last_result = None
        self._ref_past: np.ndarray | None = None     # reference rows of the last ticks
        self._free_last = False      # the last tick's plan the unconstrained one (C tick)

    @property
    def last_result(self) -> QPResult | None:
        """The last tick's QP result, None before the first and after a non-finite input.

        (When the unconstrained plan kept every bound: its result, built on first read.)
        """
        if self._last_fast is not None:           # (built when asked for: _c_compute)
            u, elapsed, cpu = self._last_fast
            self._last_fast = None
            self._last_result = self._unconstrained_result(u, self.n_qp, elapsed, cpu)
        elif self._last_kept is not None:         # (and _c_qp_compute on DAQP's buffers)
            self._last_result = DAQPSolver.result(*self._last_kept)
            self._last_kept = None
        return self._last_result

    @last_result.setter
    def last_result(self, result: QPResult | None) -> None:
        self._last_result, self._last_fast, self._last_kept = result, None, None

    @property
    def plan_inputs(self) -> np.ndarray | None:
        """The current plan's rates ``u_0..u_{N-1}`` (N, 2), None before the first tick.

        After a fallback, the shifted plan.
        """
        return None if self._plan_u is None else self._plan_u.copy()

    def _disturbance(self, estimate: Estimate) -> np.ndarray:
        if not self.uses_disturbance:
            return np.zeros(ND)
        return _vector("estimate.d", estimate.d, ND)

    def _reference_rows(self, reference: np.ndarray) -> np.ndarray:
        ref = np.asarray(reference, dtype=float)
        if self._ref_direct and ref.shape == self._ref_shape:
            return ref                     # (a preview of N + 1 rows is the MPC's rows)
        if ref.shape == (2,):
            ref = ref[None, :]
        if ref.ndim != 2 or ref.shape[1] != 2 or ref.shape[0] < 1:
            raise InputError(f"reference must have shape (N+1, 2) (or (2,)); got {ref.shape}")
        if not self.settings.preview:
            ref = ref[:1]
        start = 1 if self.settings.delay_compensation else 0
        need = self.N + 1 + start
        if len(ref) < need:
            ref = np.concatenate([ref, np.repeat(ref[-1:], need - len(ref), axis=0)])
        return ref[start:start + self.N + 1]

    def _safe_command(self, rate: np.ndarray, theta: np.ndarray) -> tuple[np.ndarray,
                                                                          np.ndarray, bool]:
        """Bounded rate and angle command; True if anything had to be clamped."""
        # (per axis in Python floats: two numbers, where numpy's calls cost more than the
        # arithmetic)
        dt = self.settings.dt
        rate_out, new, clamped = np.empty(NU), np.empty(NU), False
        for i, (r, th, umax, amax) in enumerate(zip(rate.tolist(), theta.tolist(),
                                                    self._umax_list, self._amax_list,
                                                    strict=True)):
            if not math.isfinite(r):
                r = 0.0
            nxt = min(max(th + dt * min(max(r, -umax), umax), -amax), amax)
            out = min(max((nxt - th) / dt, -umax), umax)
            clamped = clamped or abs(out - r) > 1e-3 * umax
            rate_out[i], new[i] = out, nxt
        return rate_out, new, clamped

    def _solve(self, x0: np.ndarray, d: np.ndarray, ref: np.ndarray
               ) -> tuple[np.ndarray | None, str, QPResult]:
        """One tick's QP(s): the plan (N, 2) or None with the reason."""
        t0 = time.perf_counter()
        solver, first = self.solver, self.settings.unconstrained_first
        if first:   # (the thread's clock: a system call)
            fast = self._unconstrained_tick(x0, d, ref, self.n_z, t0, time.thread_time())
            if fast is not None:
                self._free_last = True
                return fast
        problem = self.tick_problem(x0, d, ref, self._ref_past)
        if (first and type(solver) is DAQPSolver
                and solver.kept_rows(self._H, self._C, self._lb, self._ub) is not None):
            # (the C QP tick's start, _c_qp_compute: the same solve)
            maps, v = self._affine_data(x0, d, ref, self._ref_past)
            self._guess_start((maps[2] @ v)[:self._n_u])
            result = solver.solve_from(problem, self._start)
            if result.status != "solved" and not result.status.startswith("error"):
                self._start[:] = 0       # (a failure from the guess: again from none)
                again = solver.solve_from(problem, self._start)
                result = replace(again, iterations=result.iterations + again.iterations)
        else:
            result = solver.solve(problem)
        self._free_last = False
        u, why = self._check(result)
        return u, why, result

    def _remember_reference(self, ref: np.ndarray) -> None:
        """Keep this tick's reference row with the last ones (at most 3, oldest first)."""
        past = self._ref_past
        self._ref_past = (ref[:1].copy() if past is None
                          else np.concatenate([past, ref[:1]])[-3:])

    def _c_compute(self, estimate: Estimate, reference: np.ndarray,
                   plate_angles: np.ndarray, t0: float) -> ControlOutput | None:
        """:meth:`compute` in one C call when the affine plan keeps every bound.

        The same arithmetic as the general path of :meth:`compute` (the initial state,
        :meth:`_unconstrained_tick`, :meth:`_safe_command`; tests/test_fastpath.py). None
        for any other tick (a bound reached, a non-finite input, an argument that is not a
        float64 array): the general path then acts and says why.
        """
        c0 = time.thread_time()
        ref = self._reference_rows(reference)
        past = self._ref_past
        maps = self._affine.get(0 if past is None else len(past))
        if maps is None:
            return None
        plan, u, cmd = np.empty((self.N + 1, self._nx)), np.empty(self._n_u), np.empty(5)
        d = estimate.d if self.uses_disturbance else self._zero_d
        try:
            status = FAST.mpc_tick(
                maps[3], self._ux_limit, *self._model_c, estimate.x, d, plate_angles,
                self._u_sent, _NONE if past is None else past, ref, self._tick_consts,
                plan, u, cmd, self._x0_tail)
        except (TypeError, ValueError):
            return None
        if status != 1 or (self._c_rows and not self._fast_plan_keeps(plan[0], d, u)):
            if status == 0 and self._c_qp:     # a bound reached: the QP's tick, also in C
                return self._c_qp_compute(estimate, ref, plate_angles, t0, maps)
            return None
        self._remember_reference(ref)
        self._plan_u = u.reshape(self.N, NU)
        self._fallbacks = 0
        self._free_last = True
        self._u_sent, self._theta_last = cmd[:2], cmd[2:4]
        elapsed = time.perf_counter() - t0
        self._last_result, self._last_fast = None, (u, elapsed, time.thread_time() - c0)
        return ControlOutput(plate_angles=cmd[2:4], plate_rates=cmd[:2],
                             status=_CLAMPED if cmd[4] else "ok", iterations=0,
                             solve_time=elapsed, plan=plan)

    def _c_qp_compute(self, estimate: Estimate, ref: np.ndarray, plate_angles: np.ndarray,
                      t0: float, maps: tuple | None = None) -> ControlOutput | None:
        """:meth:`compute` when the tick solves the QP: C before and after the backend.

        One C call assembles the QP (the initial state, the linear term, the rows' bounds:
        :meth:`tick_problem`), written straight into DAQP's kept buffers when DAQP is the
        backend and set up for this QP (:meth:`DAQPSolver.kept_rows`; any other backend
        gets a :class:`QPProblem`); one C call after the solve checks the solution, clips
        it and gives the command and the plan (:meth:`_check`, :meth:`_safe_command`,
        :meth:`predict`). The same arithmetic as the general path (tests/test_fastpath.py);
        None (the general path acts) for an argument that is not a float64 array or a
        number that is not finite. A failed solve ends as the general path's fallback.
        On DAQP, a QP tick of the unconstrained-first tick (``maps``: the affine law of
        this reference history, from :meth:`_c_compute`) starts from
        :meth:`_guess_start` (the last QP's working set shifted by one tick, or a guess
        from the unconstrained plan) instead of the last working set as it was; with
        ``unconstrained_first=False`` the hot start stays (there one iteration per tick).
        """
        solver = self.solver
        kept = (solver.kept_rows(self._H, self._C, self._lb, self._ub)
                if type(solver) is DAQPSolver else None)
        past = self._ref_past
        k = 0 if past is None else len(past)
        gmap = self._gradient_maps_t.get(k)
        if gmap is None:
            return None
        m = len(self._C)
        if kept is None:
            g, lo, hi = np.empty(self.n_z), np.empty(m), np.empty(m)
            consts = self._qp_consts[np.inf]
        else:
            g, (hi, lo) = self._g_kept, kept
            consts = self._qp_consts[_DAQP_NONE]
        x0 = self._x0_c
        d = estimate.d if self.uses_disturbance else self._zero_d
        lo_c, hi_c, _ = self._row_bounds
        try:
            status = FAST.mpc_qp_data(gmap, self._g0, self._row_map_t, lo_c, hi_c,
                                      *self._model_c, estimate.x, self._x0_tail, d,
                                      plate_angles, self._u_sent,
                                      _NONE if past is None else past, ref, consts, x0, g,
                                      lo, hi)
        except (TypeError, ValueError):
            return None
        if status != 1:
            return None
        if kept is None:
            result = solver.solve(QPProblem.unchecked(self._H, g, self._C, lo, hi, self._lb,
                                                      self._ub))
            z, failed = result.x, (None if result.status == "solved" else result)
        elif maps is not None and self._guess_start(self._c_plan_rates(maps, x0, d, past,
                                                                        ref)):
            z, fval, iterations, failed = solver.solve_kept_from(g, self._start, t0)
        else:
            z, fval, iterations, failed = solver.solve_kept(g, t0)
        self._free_last = False
        self._remember_reference(ref)
        theta = plate_angles
        if failed is None:
            plan, u, cmd = np.empty((self.N + 1, self._nx)), np.empty(self._n_u), np.empty(5)
            status = FAST.mpc_qp_finish(z, self._u_accept, self._umax_all, self._S_all_t, x0,
                                        d, theta, self._tick_consts, plan, u, cmd)
            if status == 1:
                self._plan_u = u.reshape(self.N, NU)
                self._fallbacks = 0
                self._u_sent, self._theta_last = cmd[:2], cmd[2:4]
                elapsed = time.perf_counter() - t0
                if kept is None:
                    self.last_result = result
                else:
                    self._last_result, self._last_fast = None, None
                    self._last_kept = (z, fval, iterations, elapsed)
                return ControlOutput(plate_angles=cmd[2:4], plate_rates=cmd[:2],
                                     status=_CLAMPED if cmd[4] else "ok",
                                     iterations=iterations if kept is not None
                                     else result.iterations, solve_time=elapsed, plan=plan)
            why = ("QP solution outside the input bounds" if status == 0
                   else "QP returned a non-finite solution")
            failed = (result if kept is None   # (the solved QP's result, as _check's)
                      else DAQPSolver.result(z, fval, iterations, time.perf_counter() - t0))
        else:
            why = f"QP {failed.status}"
        return self._conclude(x0.copy(), d, np.array(theta, dtype=float), None, why, failed,
                              [], True, t0)

    def _c_plan_rates(self, maps: tuple, x0: np.ndarray, d: np.ndarray,
                      past: np.ndarray | None, ref: np.ndarray) -> np.ndarray | None:
        """The unconstrained plan's rates (2N,) of this tick (the affine law ``maps`` in C).

        ``x0`` (nx,) the initial state, ``d`` (2,), ``past`` (k, 2) or None, ``ref``
        (N + 1, 2). None when the C call refuses its arguments.
        """
        ux = self._plan_ux
        parts = (x0, d, ref) if past is None else (x0, d, past, ref)
        try:
            FAST.affine_check(maps[3], self._ux_limit, ux, *parts)
        except (TypeError, ValueError):
            return None
        return ux[:self._n_u]

    def _guess_start(self, rates: np.ndarray | None) -> bool:
        """DAQP's start (``_start``) for this tick's QP (:func:`guess_working_set`).

        ``rates`` (2N,): the unconstrained plan's (None: no guess, False). The last QP's
        working set when the last tick solved one (on DAQP), else none.
        """
        if rates is None:
            return False
        lam = None if self._free_last else self.solver._lam
        if lam is not None and len(lam) != len(self._start):
            lam = None
        guess_working_set(self._start, lam, self._shift_src, rates, -self._umax_all,
                          self._umax_all, self.n_z)
        return True

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        t0 = time.perf_counter()
        if self._c_tick:
            out = self._c_compute(estimate, reference, plate_angles, t0)
            if out is not None:
                return out
        elif self._c_qp and not self.settings.unconstrained_first:
            out = self._c_qp_compute(estimate, self._reference_rows(reference), plate_angles,
                                     t0)
            if out is not None:
                return out
        ref = self._reference_rows(reference)
        theta = _vector("plate_angles", plate_angles, NU)
        xb = _vector("estimate.x", estimate.x, 4)
        d = self._disturbance(estimate)
        notes = []
        if not math.isfinite(theta[0] + theta[1]):
            theta = self._theta_last.copy()
            notes.append("non-finite plate_angles replaced by the last command")
        dt = self.settings.dt
        if self.settings.delay_compensation:
            now = np.concatenate([xb, theta - dt * self._u_sent, self._x0_tail])
            x0 = self.model.A @ now + self.model.B @ self._u_sent + self.model.Bd @ d
        else:
            x0 = np.concatenate([xb, theta, self._x0_tail])
        u, result = None, None
        finite = math.isfinite(x0.sum()) or bool(np.isfinite(x0).all())
        why = "" if finite and math.isfinite(d.sum() + ref.sum()) else _non_finite(x0, d, ref)
        if not why:
            u, why, result = self._solve(x0, d, ref)
            self._remember_reference(ref)
        return self._conclude(x0, d, theta, u, why, result, notes, finite, t0)

    def _conclude(self, x0: np.ndarray, d: np.ndarray, theta: np.ndarray,
                  u: np.ndarray | None, why: str, result: QPResult | None, notes: list[str],
                  finite: bool, t0: float) -> ControlOutput:
        """The tick after its plan ``u`` (None: the fallback, for the reason ``why``)."""
        self.last_result = result
        if u is not None:
            self._plan_u = u
            self._fallbacks = 0
            status = "ok"
        else:
            self._fallbacks += 1
            if self._plan_u is None:
                self._plan_u = np.zeros((self.N, NU))
                how = "no previous plan, holding the angles"
            else:
                self._plan_u = np.vstack([self._plan_u[1:], np.zeros((1, NU))])
                how = f"shifted previous plan ({self._fallbacks} tick(s))"
            status = f"fallback: {why}; {how}"
        rate, new_theta, clamped = self._safe_command(self._plan_u[0], theta)
        if clamped:
            notes.append(_CLAMP_NOTE)
        if notes:
            status += " (" + "; ".join(notes) + ")"
        if result is not None and result.backend == "unconstrained":
            plan = np.concatenate([x0, self._fast_states]).reshape(self.N + 1, self._nx)
        else:
            plan = self.predict(x0, self._plan_u, d) if finite else None
        self._u_sent = rate
        self._theta_last = new_theta
        return ControlOutput(
            plate_angles=new_theta, plate_rates=rate, status=status,
            iterations=result.iterations if result is not None else 0,
            solve_time=result.solve_time if result is not None else time.perf_counter() - t0,
            plan=plan)


class OffsetFreeMPC(MPC):
    """Offset-free MPC (section IV-C): the estimate's ``d`` shifts prediction and target.

    ``compute`` uses ``estimate.d`` (from a disturbance observer, e.g. a Kalman filter on
    the augmented model (23)); the target is ``x_s = [x_ref, 0, y_ref, 0, -d_beta,
    -d_alpha]``, ``u_s = 0`` (:func:`steady_state_maps`).
    """

    uses_disturbance = True
