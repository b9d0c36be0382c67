"""Obstacle-avoiding MPC (thesis section V-A3): a circular keep-out zone as a soft constraint.

The keep-out zone is the disc ``|p - c| < r`` (``r = 0.05 m``, centre ``c`` configurable) for
the ball position ``p = [x_b, y_b]``. The thesis imposes ``x_b^2 + y_b^2 + s >= r^2`` with a
slack ``s >= 0`` (a soft, nonlinear constraint; Acados). Here it is handled by sequential
linearisation, one QP per tick (a real-time iteration): at every predicted position
``p_i`` (``i = 1..N``) the constraint ``h(p) = |p - c|^2 >= r^2`` is linearised around the
position ``pbar_i`` predicted by the previous plan shifted by one tick (from the current
state), and divided by ``2 |pbar_i - c|``::

    n_i^T (p_i - c) + s_i >= (r^2 + |pbar_i - c|^2) / (2 |pbar_i - c|),
    n_i = (pbar_i - c) / |pbar_i - c|,   s_i >= 0,

so that ``s_i`` is in metres and the row has unit norm. Because ``h`` is convex, its
linearisation lies below it: a plan that satisfies the linearised constraint with
``s_i = 0`` satisfies the true one (the linearisation is conservative, and exact at
``pbar_i`` on the circle). The slacks enter the cost with a linear and a quadratic
penalty, ``slack_linear * s_i + slack_quadratic * s_i^2``: the linear term, larger than the
constraint's multiplier, makes the relaxation exact when the hard problem is feasible;
the quadratic one keeps the QP strictly convex. The state and input bounds stay hard, as
in :mod:`stewart.control.controllers.mpc`.

Decision variable ``z = [U (2N); slacks]``: the base MPC's rates and state slacks, and
the keep-out slacks, one per row (``ObstacleSettings.slack = "per_node"``, the default:
the sum of the rows' violations penalised, as acados's per-stage slacks) or one shared by
the N rows (``"shared"``: the plan's largest violation penalised, as the MPC's soft state
bounds share one per state; 45 variables instead of 64, DAQP about twice as fast, but
once the plan must enter the circle every node may go as deep for free, and braking on
Fig. 10's line goes twice as deep: docs/obstacle.md). Both are exact penalties: the same
plan whenever the plan can keep out (tests/control/test_obstacle_qp.py). The Hessian is
fixed, the obstacle rows change every tick. A QP tick runs in three C calls around the backend
(:meth:`ObstacleMPC._c_qp_tick`: ``mpc_qp_data`` for the initial state and the base MPC's
part; ``obstacle_qp`` for the keep-out rows, the needed state rows and the keep-out rows
stacked, DAQP's bounds and its start (:meth:`ObstacleMPC._c_keepout_qp`); ``mpc_qp_finish``
for the command and the plan); the general path (:meth:`ObstacleMPC._solve`, numpy)
solves the same QP and is the reference. The needed state rows are padded with idle
ones to a multiple of :data:`PAD_ROWS`, so that DAQP keeps a model per QP size (a setup
factorises the Hessian, an update only rescales the rows), and DAQP starts from a guess of
the optimum's working set (:meth:`ObstacleMPC._obstacle_start`: the last tick's with its
rate bounds and state rows shifted by one tick, or the slacks at zero and the rate bounds
the unconstrained plan leaves; 2 iterations at the median instead of 27) at the tolerance
:data:`OBSTACLE_PRIMAL_TOL` (docs/qp.md). As in
:class:`~stewart.control.controllers.mpc.MPC`, the unconstrained plan is tried first and kept when
it satisfies every row with zero slacks (away from the circle); only the other ticks solve the QP.

Planning round the circle (``ObstacleSettings.planner``). The horizon (0.1 s) sees the
circle only a few centimetres ahead, so the keep-out rows alone (``"direct"``) can only
brake at the circle's edge: the ball stops in front of it, or intrudes and swings wide, and
with the start, the centre and the set point on one line the linearisation is symmetric
and the ball stops there (a saddle of the nonconvex problem). ``"detour"`` gives the MPC a
reference round the circle instead (:mod:`stewart.control.controllers.obstacle_path`:
tangent, arc of radius ``radius + margin``, tangent, timed and smoothed, the shorter way
round, a tie counter-clockwise): the keep-out rows stay, as the guard they are, and are
rarely active. ``offset_free`` plans with the estimate's ``d`` (as the offset-free MPC),
which the full model's servos need to reach a set point off the centre.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from stewart.control.controllers.mpc import (
    _CLAMPED,
    _DAQP_NONE,
    _NONE,
    MPC,
    plan_turned,
    plan_working_set,
)
from stewart.control.controllers.mpc_settings import NU, NX, POSITIONS, MPCSettings
from stewart.control.controllers.obstacle_path import DetourPlanner, DetourSettings
from stewart.control.fastpath import FAST
from stewart.control.interfaces import ControlOutput, Estimate
from stewart.control.qp import HAVE_DAQP, DAQPSolver, QPProblem, QPResult
from stewart.control.qp.daqp_backend import ACTIVE_LOWER, ACTIVE_UPPER
from stewart.exceptions import InputError, plain

#: The obstacle MPC's QP backend by default: DAQP (a project dependency; ProxSuite if it is
#: missing). On these QPs (64 variables, up to 220 rows, slack penalties 1e4 / 1e6)
#: ProxSuite 0.8 takes 0.5-1.8 ms at the median and reports a soft-constrained (always
#: feasible) QP primal infeasible 8-24 times in 10,000 ticks; DAQP solves them in about
#: 0.25 ms with none (``stewart bench control``).
OBSTACLE_SOLVER = "daqp" if HAVE_DAQP else "proxsuite"
#: DAQP's primal feasibility tolerance on the obstacle MPC's QPs. At DAQP's default (1e-6)
#: a solve may stop at a point that violates a row by a few 1e-7 (a keep-out row in metres)
#: while the optimum has that row active: on these QPs' flat directions (the Hessian's
#: condition number is 5e6) the rates then differ from the optimum's by up to 0.01 rad/s,
#: and which such point is found depends on the start. At 1e-9 that still happened on 2 of
#: 453 QPs of a closed loop (3e-3 rad/s); at 1e-12 the solves from every start tried (cold,
#: the slacks at zero, the last working set) agree to 1e-12, in the same iterations from the
#: controller's start (docs/qp.md).
OBSTACLE_PRIMAL_TOL = 1e-12
#: The QP's needed state rows are padded to a multiple of this (``_with_rows``).
PAD_ROWS = 8
#: The ways to meet the circle (``ObstacleSettings.planner``, module docstring).
PLANNERS = ("direct", "detour")
#: The keep-out rows' slacks (``ObstacleSettings.slack``, module docstring): one per node,
#: or one over the horizon (its largest violation).
SLACKS = ("per_node", "shared")
_NO_INDEX = np.zeros(0, dtype=np.int32)     # (no last working set: obstacle_qp)
_NO_INDEX.setflags(write=False)


def _flags(ws: np.ndarray) -> np.ndarray:
    """A working set as DAQP's flags (int32): kept flags, or multipliers by their sign."""
    if ws.dtype == np.int32:
        return ws
    return np.where(ws > 0, ACTIVE_UPPER, np.where(ws < 0, ACTIVE_LOWER, 0)).astype(np.int32)


@dataclass(frozen=True)
class ObstacleSettings:
    """The keep-out circle and its slack penalty.

    Attributes:
        centre: circle centre ``[x, y]`` in the plate frame [m].
        radius: keep-out radius [m] (thesis: 0.05).
        slack_linear: linear slack penalty [1/m] (cost units per metre of violation).
        slack_quadratic: quadratic slack penalty [1/m^2].
        slack: "per_node" (a slack per keep-out row, their sum penalised: acados's
            per-stage slacks) or "shared" (one slack for the N keep-out rows: the plan's
            largest violation over the horizon penalised, as the MPC's soft state bounds
            share one per state). The same plan whenever the plan can keep out; the
            shared slack's QP has N - 1 fewer variables (DAQP about twice as fast), but a
            plan that must enter the circle then goes as deep at every node (module
            docstring).
        iterations: linearise-and-solve passes per tick (1: one QP per tick).
        screen_rows: leave out the state-bound rows that no input within the input bounds
            can violate this tick (``|row| . u_max`` inside the row's bounds): they are
            redundant, so the QP's solution is the same, and the QP is smaller (38 of 200
            rows at the median of the benchmark's QP ticks; DAQP 1.5x faster, ProxSuite
            1.7x).
        planner: "direct" (the keep-out rows alone: the MPC brakes at the circle) or
            "detour" (a reference round the circle, module docstring).
        margin: the detour circle's radius beyond ``radius`` [m].
        path_speed: the detour's highest speed [m/s].
        path_acceleration: the detour's acceleration [m/s^2] (its arc's speed is at most
            ``sqrt(path_acceleration * (radius + margin))``).
        path_smoothing: the width of the moving average over the timed detour [s].
        offset_free: plan with the estimate's ``d`` (an ``ObstacleMPC`` given
            ``use_disturbance`` uses that instead).
    """

    centre: tuple[float, float] = (0.0, 0.0)
    radius: float = 0.05
    slack_linear: float = 1e4
    slack_quadratic: float = 1e6
    slack: str = "per_node"
    iterations: int = 1
    screen_rows: bool = True
    planner: str = "direct"
    margin: float = 0.015
    path_speed: float = 0.15
    path_acceleration: float = 0.4
    path_smoothing: float = 0.1
    offset_free: bool = False

    def __post_init__(self) -> None:
        try:
            centre = tuple(float(v) for v in self.centre)
        except TypeError as exc:
            raise InputError("ObstacleSettings.centre must be two numbers") from exc
        if len(centre) != 2 or not all(math.isfinite(v) for v in centre):
            raise InputError(f"ObstacleSettings.centre = {plain(self.centre)}: two finite numbers")
        object.__setattr__(self, "centre", centre)
        for name in ("radius", "slack_linear", "slack_quadratic", "path_speed",
                     "path_acceleration"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"ObstacleSettings.{name} = {plain(value)}: must be finite, > 0")
        if not (isinstance(self.iterations, int) and self.iterations >= 1):
            raise InputError(f"ObstacleSettings.iterations = {plain(self.iterations)}: "
                             "must be an int >= 1")
        if self.slack not in SLACKS:
            raise InputError(f"ObstacleSettings.slack = {plain(self.slack)}: allowed {SLACKS}")
        if self.planner not in PLANNERS:
            raise InputError(f"ObstacleSettings.planner = {plain(self.planner)}: allowed "
                             f"{PLANNERS}")
        for name in ("margin", "path_smoothing"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise InputError(f"ObstacleSettings.{name} = {plain(value)}: must be finite, "
                                 ">= 0")
        for name in ("screen_rows", "offset_free"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"ObstacleSettings.{name} must be a bool")


class ObstacleMPC(MPC):
    """MPC with a soft circular keep-out zone (see the module docstring).

    Args:
        settings: :class:`stewart.control.controllers.mpc.MPCSettings` (default: the thesis's,
        solved by
            :data:`OBSTACLE_SOLVER`).
        obstacle: :class:`ObstacleSettings`.
        use_disturbance: plan with the estimate's ``d`` as the offset-free MPC does (the
            thesis's HIL obstacle runs add a previously estimated offset); None:
            ``obstacle.offset_free``.

    Attributes:
        last_slack: the largest slack of the last accepted plan [m] (0: the plan keeps out).
        planner: the :class:`~stewart.control.controllers.obstacle_path.DetourPlanner`
            (``planner="detour"``), else None.
    """

    def __init__(self, settings: MPCSettings | None = None,
                 obstacle: ObstacleSettings | None = None,
                 use_disturbance: bool | None = None) -> None:
        self.obstacle = obstacle if obstacle is not None else ObstacleSettings()
        if not isinstance(self.obstacle, ObstacleSettings):
            raise InputError("obstacle must be ObstacleSettings")
        self.uses_disturbance = bool(self.obstacle.offset_free if use_disturbance is None
                                     else use_disturbance)
        settings = settings if settings is not None else MPCSettings(solver=OBSTACLE_SOLVER)
        o = self.obstacle
        self.planner = DetourPlanner(DetourSettings(
            o.centre, o.radius, o.margin, o.path_speed, o.path_acceleration,
            o.path_smoothing, dt=settings.dt)) if o.planner == "detour" else None
        super().__init__(settings)
        n_z = self.n_z                      # the base MPC's variables: U and state slacks
        # The keep-out slacks: one for every row, or one per row (ObstacleSettings.slack).
        n_s = self.n_s = 1 if self.obstacle.slack == "shared" else self.N
        h = np.zeros((n_z + n_s, n_z + n_s))
        h[:n_z, :n_z] = self._H
        h[n_z:, n_z:] = 2.0 * self.obstacle.slack_quadratic * np.eye(n_s)
        self._H_ext = h
        self._g_obstacle = np.full(n_s, self.obstacle.slack_linear)
        self._lb_ext = np.concatenate([self._lb, np.zeros(n_s)])
        self._ub_ext = np.concatenate([self._ub, np.full(n_s, np.inf)])
        self._C_state_ext = np.hstack([self._C, np.zeros((len(self._C), n_s))])
        # Position rows of x_1..x_N in the prediction maps, x and y interleaved: (2N, .).
        pos = np.array([[i * NX + j for j in POSITIONS] for i in range(self.N)]).ravel()
        self._su_pos = self.Su[pos]
        self._sx_pos = self.Sx[pos]
        self._sd_pos = self.Sd[pos]
        # The x and y rows apart (N, 2N), for the rows' rate part n_x Su_x + n_y Su_y.
        self._su_x = np.ascontiguousarray(self._su_pos[0::2])
        self._su_y = np.ascontiguousarray(self._su_pos[1::2])
        # The keep-out rows with their fixed part (their slack's column) filled in.
        self._rows_template = np.zeros((self.N, n_z + n_s))
        self._rows_template[:, n_z:] = 1.0 if n_s == 1 else np.eye(self.N)
        self._centre = np.asarray(self.obstacle.centre)
        self._upper_obstacle = np.full(self.N, np.inf)
        for k in range(4):     # tick_problem's maps, built now so that no QP tick pays
            self._gradient_maps[k] = self._gradient_map(k, (self.N + 1, 2))
        # The QP tick in two C calls around the backend (_c_qp_tick): one pass per tick.
        self._c_obstacle = self._c_tick and self.obstacle.iterations == 1 and len(self._C) > 0
        if self._c_obstacle:
            for k in range(4):
                self._gradient_map_t(k, (self.N + 1, 2))
        if type(self.solver) is DAQPSolver:     # (see OBSTACLE_PRIMAL_TOL)
            self.solver = DAQPSolver(primal_tol=OBSTACLE_PRIMAL_TOL,
                                     iter_limit=self.solver.iter_limit)
        # The keep-out rows, the stacked rows and DAQP's start in one C call
        # (obstacle_qp, _c_keepout_qp): the position maps [Sx | Sd | Su] transposed.
        self._c_keepout = (self._c_obstacle and self.obstacle.screen_rows
                           and type(self.solver) is DAQPSolver
                           and hasattr(FAST, "obstacle_qp"))
        self._pos_maps_t = np.ascontiguousarray(
            np.hstack([self._sx_pos, self._sd_pos, self._su_pos]).T)
        self._su_pos_c = np.ascontiguousarray(self._su_pos)
        self._circle = np.array([*self.obstacle.centre, self.obstacle.radius, _DAQP_NONE])
        self._C_state_c = np.ascontiguousarray(self._C_state_ext)
        # Per state row, the row of the state one step later (the working set's shift by
        # one tick, _obstacle_start; the base MPC's shift map's rows).
        self._row_src = (self._shift_src[n_z:] - n_z).astype(np.int32)
        # This tick's reference rows and keep-out rows, made once (compute, _solve).
        self._tick_ref: tuple[np.ndarray, np.ndarray] | None = None
        self._tick_rows: tuple[np.ndarray, tuple[np.ndarray, np.ndarray]] | None = None

    def reset(self) -> None:
        super().reset()
        self.last_slack = 0.0
        # The working set of this tick's and the last tick's QP, with the rows' layout
        # (the needed state rows, how many, padded to how many), and this QP's layout.
        self._this_qp = self._last_qp = self._layout = None
        if self.planner is not None:
            self.planner.reset()

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        # The reference rows once per tick (the C tick and the general path both ask).
        rows = MPC._reference_rows(self, reference)
        if self.planner is not None:     # (the set point and the ball, once per tick)
            x = np.asarray(estimate.x, dtype=float)
            if x.shape == (4,):
                plans = self.planner.plans
                self.planner.update(rows[0], x[[0, 2]], x[[1, 3]])
                if self.planner.plans != plans:
                    # A new detour starts at the ball, not where the reference was: the
                    # feed-forward's differences start afresh (one-sided), without a jump.
                    self._ref_past = None
            rows = self.planner.rows(rows)
        self._tick_ref, self._tick_rows = (reference, rows), None
        # (the last tick's QP working set, if it solved one: _solve_qp's start)
        self._last_qp, self._this_qp, self._layout = self._this_qp, None, None
        try:
            return super().compute(estimate, reference, plate_angles)
        finally:
            self._tick_ref = self._tick_rows = None

    def _c_compute(self, estimate: Estimate, reference: np.ndarray,
                   plate_angles: np.ndarray, t0: float) -> ControlOutput | None:
        out = super()._c_compute(estimate, reference, plate_angles, t0)
        if out is None and self._c_obstacle:     # (the C tick left it to the QP)
            out = self._c_qp_tick(estimate, self._reference_rows(reference), plate_angles,
                                  t0)
        return out

    def _c_qp_tick(self, estimate: Estimate, ref: np.ndarray, plate_angles: np.ndarray,
                   t0: float) -> ControlOutput | None:
        """:meth:`compute` on a tick that solves the QP: C before and after the backend.

        As the MPC's own C QP tick (``MPC._c_qp_compute``): one C call (``mpc_qp_data``)
        gives the initial state, the base MPC's linear term and its rows' bounds; one
        (``obstacle_qp``, :meth:`_c_keepout_qp`) the keep-out rows, the stacked QP, DAQP's
        bounds and its start (else numpy: :meth:`obstacle_rows`, :meth:`_with_rows`,
        :meth:`_solve_qp`); DAQP solves; one C call after the solve (``mpc_qp_finish``)
        checks the solution's rates, clips them and gives the command and the plan. The
        general path's arithmetic (:meth:`_solve`, ``_check``, ``_conclude``;
        tests/control/test_obstacle_qp.py); None (the general
        path acts) for an argument that is not a float64 array or a number that is not
        finite. A failed solve ends in the general path's fallback.
        """
        past = self._ref_past
        gmap = self._gradient_maps_t.get(0 if past is None else len(past))
        if gmap is None:
            return None
        m = len(self._C)
        g, lo, hi, x0 = np.empty(self.n_z), np.empty(m), np.empty(m), np.empty(NX)
        d = estimate.d if self.uses_disturbance else self._zero_d
        lo_c, hi_c, _ = self._row_bounds
        g_qp = None
        if self._c_keepout:     # (the base MPC's linear term straight into the QP's)
            g_qp = np.empty(self.n_qp)
            g_qp[self.n_z:] = self._g_obstacle
            g = g_qp[:self.n_z]
        try:
            status = FAST.mpc_qp_data(gmap, self._g0, self._row_map_t, lo_c, hi_c,
                                      *self._model_c, estimate.x, self._x0_tail, d,
                                      plate_angles, self._u_sent,
                                      _NONE if past is None else past, ref,
                                      self._qp_consts[np.inf], x0, g, lo, hi)
        except (TypeError, ValueError):
            return None
        if status != 1:
            return None
        ux, _ = self._affine_plan(x0, d, ref)
        rates = ux[:self._n_u]
        made = self._tick_rows
        self._tick_rows = None
        started = (self._c_keepout_qp(x0, d, g_qp, lo, hi, rates) if g_qp is not None
                   else None)
        if started is not None:
            result = self._solve_started(*started)
        else:
            rows = (made[1] if made is not None and np.array_equal(made[0], x0)
                    else self.obstacle_rows(x0, d, self._guess()))
            base = QPProblem.unchecked(self._H, g, self._C, lo, hi, self._lb, self._ub)
            result = self._solve_qp(self._with_rows(base, rows,
                                                    pad=type(self.solver) is DAQPSolver),
                                    rates)
        self._remember_reference(ref)
        if result.status == "solved":
            n = self.N
            plan, u, cmd = np.empty((n + 1, NX)), np.empty(self._n_u), np.empty(5)
            status = FAST.mpc_qp_finish(result.x, self._u_accept, self._umax_all,
                                        self._S_all_t, x0, d, plate_angles,
                                        self._tick_consts, plan, u, cmd)
            if status == 1:
                self._plan_u = u.reshape(n, NU)
                self._fallbacks = 0
                self._u_sent, self._theta_last = cmd[:2], cmd[2:4]
                self.last_slack = float(np.max(result.x[self.n_z:], initial=0.0))
                self.last_result = result
                return ControlOutput(plate_angles=cmd[2:4], plate_rates=cmd[:2],
                                     status=_CLAMPED if cmd[4] else "ok",
                                     iterations=result.iterations,
                                     solve_time=result.solve_time, plan=plan)
            why = ("QP solution outside the input bounds" if status == 0
                   else "QP returned a non-finite solution")
        else:
            why = f"QP {result.status}"
        return self._conclude(x0, d, np.array(plate_angles, dtype=float), None, why, result,
                              [], True, t0)

    def _c_keepout_qp(self, x0: np.ndarray, d: np.ndarray, g: np.ndarray, lo: np.ndarray,
                      hi: np.ndarray, rates: np.ndarray) -> tuple | None:
        """The tick's QP, DAQP's bounds and its start in one C call (``obstacle_qp``).

        The same QP as :meth:`_with_rows` (padded) of :meth:`obstacle_rows` around
        :meth:`_guess`, and the same start as :meth:`_obstacle_start` (rates ``rates``
        (2N,), the unconstrained plan's):
        ``g`` (n_qp,) the QP's linear term, ``lo``, ``hi`` (m_s,) the base MPC's rows'
        bounds. Returns ``(problem, start, warm, (upper, lower))`` for
        :meth:`_solve_started` (DAQP's bounds ``[box; rows]``, clipped); None (the numpy
        path acts) for a number that is not finite or an argument the kernel refuses.
        """
        m_s, n, n_qp = len(self._C), self.N, self.n_qp
        total = n_qp + m_s + n
        c = np.empty((m_s + n, n_qp))
        upper, lower = np.empty(total), np.empty(total)
        keep, start = np.empty(m_s, dtype=np.int32), np.empty(total, dtype=np.int32)
        last = self._last_qp        # (the last tick's QP: one pass per tick here)
        if last is None:
            lam, keep_last, n_p_last = _NONE, _NO_INDEX, 0
        else:
            lam, keep_last, _, n_p_last = last
            if lam.dtype == np.int32:     # (a working set's flags: their multipliers' sign)
                lam = np.where(lam == ACTIVE_UPPER, 1.0, np.where(lam == ACTIVE_LOWER,
                                                                  -1.0, 0.0))
            if keep_last.dtype != np.int32:       # (a mask, from the numpy path's tick)
                keep_last = np.flatnonzero(keep_last).astype(np.int32)
        plan = _NONE if self._plan_u is None else self._plan_u.ravel()
        try:
            n_k = FAST.obstacle_qp(self._pos_maps_t, self._su_pos_c, self._circle, x0, d,
                                   plan, self._C_state_c, self._row_reach, lo, hi,
                                   self._lb_ext, self._ub_ext, PAD_ROWS, self.n_s, lam,
                                   keep_last, self._row_src, n_p_last, rates, self._umax_all,
                                   c, lower, upper, keep, start)
        except (TypeError, ValueError):
            return None
        if n_k < 0:
            return None
        n_p = min(-(-n_k // PAD_ROWS) * PAD_ROWS, m_s)
        t = n_qp + n_p + n
        self._layout = (keep[:n_k], n_k, n_p)
        problem = QPProblem.unchecked(self._H_ext, g, c[:n_p + n], lower[n_qp:t],
                                      upper[n_qp:t], self._lb_ext, self._ub_ext)
        return problem, start[:t], last is not None, (upper[:t], lower[:t])

    def _reference_rows(self, reference: np.ndarray) -> np.ndarray:
        tick = self._tick_ref
        if tick is not None and tick[0] is reference:
            return tick[1]
        rows = super()._reference_rows(reference)
        return rows if self.planner is None else self.planner.rows(rows)

    def _guess(self) -> np.ndarray:
        """The previous plan shifted by one tick (zeros when there is none)."""
        guess = np.zeros((self.N, NU))
        if self._plan_u is not None:
            guess[:-1] = self._plan_u[1:]
        return guess

    def obstacle_rows(self, x0: np.ndarray, d: np.ndarray, u_guess: np.ndarray
                      ) -> tuple[np.ndarray, np.ndarray]:
        """Linearised keep-out rows ``(Crow (N, n_z + N), lower (N,))``.

        ``n_z``: the base MPC's variables (``2N`` rates and its state slacks).

        Around the positions predicted from ``x0`` with the plan ``u_guess`` (N, 2): one
        product per axis over the whole horizon. (Written into a kept buffer instead of a
        copy of the template they take 2 us longer: the products' temporaries stay.)
        """
        n_u = NU * self.N
        # (a dozen numpy calls on small arrays: this runs every tick, QP or not)
        free = (self._sx_pos @ x0 + self._sd_pos @ d).reshape(self.N, 2)     # (N, 2)
        pbar = free + (self._su_pos @ u_guess.ravel()).reshape(self.N, 2)    # (N, 2)
        rel = pbar - self._centre
        dist = np.hypot(rel[:, 0], rel[:, 1])
        r = self.obstacle.radius
        if dist.min() > 1e-9:
            normal = rel / dist[:, None]
            rhs = (r * r + dist * dist) / (2.0 * dist)
        else:   # a predicted position at the centre: push away from the ball
            ok = dist > 1e-9
            normal = np.zeros_like(rel)
            normal[ok] = rel[ok] / dist[ok, None]
            away = x0[list(POSITIONS)] - self._centre
            norm = np.linalg.norm(away)
            normal[~ok] = away / norm if norm > 1e-9 else np.array([1.0, 0.0])
            safe = np.maximum(dist, 1e-9)
            rhs = np.where(ok, (r * r + dist * dist) / (2.0 * safe), r)
        rows = self._rows_template.copy()
        rows[:, :n_u] = normal[:, :1] * self._su_x + normal[:, 1:] * self._su_y
        lower = rhs - (normal * (free - self._centre)).sum(axis=1)
        return rows, lower

    def build_obstacle_problem(self, x0: np.ndarray, d: np.ndarray, xr: np.ndarray,
                               ur: np.ndarray, u_guess: np.ndarray,
                               rows: tuple[np.ndarray, np.ndarray] | None = None
                               ) -> QPProblem:
        """The tick's QP; ``rows``: :meth:`obstacle_rows` for ``u_guess`` if already made."""
        base = self.build_problem(x0, d, xr, ur)
        return self._with_rows(base, rows if rows is not None
                               else self.obstacle_rows(x0, d, u_guess))

    def _with_rows(self, base: QPProblem, rows: tuple[np.ndarray, np.ndarray],
                   pad: bool = False) -> QPProblem:
        """The base MPC's QP ``base`` with the keep-out rows and their slacks.

        The needed state rows (``screen_rows``) and the keep-out rows stacked into one new
        array (the backend sees new rows by identity); the arrays' shapes are right by
        construction, so the problem is built unchecked (the backend checks the numbers).
        ``pad``: the needed state rows padded with idle rows (a state row with infinite
        bounds: never active, the same QP) to a multiple of :data:`PAD_ROWS`, so that the
        QPs come in a few sizes and DAQP keeps a model for each (its Hessian's factor:
        half a setup; ``DAQPSolver.solve_from``).
        """
        c_rows, lower = rows
        n_z, n_qp = self.n_z, self.n_qp
        g = np.empty(n_qp)
        g[:n_z] = base.g
        g[n_z:] = self._g_obstacle
        if base.C is None:
            return QPProblem.unchecked(self._H_ext, g, c_rows.copy(), lower.copy(),
                                       self._upper_obstacle, self._lb_ext, self._ub_ext)
        lo_state, hi_state = base.l, base.u
        if self.obstacle.screen_rows:
            keep = self.needed_rows(lo_state, hi_state)
            n_k = int(np.count_nonzero(keep))
        else:
            keep, n_k = None, len(lo_state)
        n_p = n_k
        if pad and keep is not None:
            n_p = min(-(-n_k // PAD_ROWS) * PAD_ROWS, len(keep))
            self._layout = (keep, n_k, n_p)
        m = n_p + self.N
        c, lo, hi = np.empty((m, n_qp)), np.empty(m), np.empty(m)
        if keep is None:
            c[:n_k], lo[:n_k], hi[:n_k] = self._C_state_ext, lo_state, hi_state
        else:
            np.compress(keep, self._C_state_ext, axis=0, out=c[:n_k])
            np.compress(keep, lo_state, out=lo[:n_k])
            np.compress(keep, hi_state, out=hi[:n_k])
            if n_p > n_k:
                c[n_k:n_p] = self._C_state_ext[0]
                lo[n_k:n_p] = -np.inf
                hi[n_k:n_p] = np.inf
        c[n_p:] = c_rows
        lo[n_p:] = lower
        hi[n_p:] = np.inf
        return QPProblem.unchecked(self._H_ext, g, c, lo, hi, self._lb_ext, self._ub_ext)

    @property
    def n_qp(self) -> int:
        """The QP's variables: the base MPC's ``n_z`` and the keep-out slacks ``n_s``."""
        return self.n_z + self.n_s

    @staticmethod
    def _keeps_out(rows: tuple[np.ndarray, np.ndarray], u: np.ndarray) -> bool:
        """Whether the rates ``u`` (2N,) keep every keep-out row with zero slacks."""
        return bool((rows[0][:, :u.size] @ u >= rows[1]).all())

    def _fast_plan_keeps(self, x0: np.ndarray, d: np.ndarray, u: np.ndarray) -> bool:
        # The unconstrained plan, if it keeps the state bounds and the rows linearised
        # around the guess with zero slacks, solves this tick's QP; it also keeps out of
        # the true circle (the linearisation is conservative) and is a fixed point of
        # further linearise-and-solve passes (the row at the plan itself holds).
        if self._c_keepout:     # (in C: the rows made again by the QP tick's kernel)
            plan = _NONE if self._plan_u is None else self._plan_u.ravel()
            try:
                keeps = FAST.obstacle_keeps(self._pos_maps_t, self._su_pos_c, self._circle,
                                            x0, d, plan, u)
            except (TypeError, ValueError):
                keeps = -1
            if keeps == 1:
                self.last_slack = 0.0
                return True
            if keeps == 0:
                return False
        rows = self.obstacle_rows(x0, d, self._guess())
        if not self._keeps_out(rows, u):
            self._tick_rows = (x0, rows)     # (the same rows for this tick's QP: _solve)
            return False
        self.last_slack = 0.0
        return True

    def _affine_plan(self, x0: np.ndarray, d: np.ndarray, ref: np.ndarray
                     ) -> tuple[np.ndarray, bool]:
        """The affine law's rates and states stacked (2N + 6N,); whether they keep every bound.

        The test of ``_unconstrained_tick``, which drops the plan off a bound: here its
        rates also give the QP's start (:meth:`_solve_qp`).
        """
        past = self._ref_past
        k = 0 if past is None else len(past)
        maps = self._affine.get(k)
        if FAST is not None and maps is not None:     # (in C: control/_fastpath.c)
            ux = np.empty(self._ux_limit.size)
            parts = (x0, d, ref) if past is None else (x0, d, past, ref)
            try:
                keep = FAST.affine_check(maps[3], self._ux_limit, ux, *parts)
            except (TypeError, ValueError):      # (a non-contiguous argument: numpy below)
                pass
            else:
                return ux, bool(keep)
        maps, v = self._affine_data(x0, d, ref, past)
        ux = maps[2] @ v
        return ux, bool((np.abs(ux) <= self._ux_limit).all())

    def _solve_qp(self, problem: QPProblem, rates: np.ndarray | None) -> QPResult:
        """The backend's solve; on DAQP from a guess of the optimum's working set.

        The first QP of a tick (:meth:`_obstacle_start`): the last tick's working set shifted
        by one tick when the last tick solved a QP and the unconstrained plan ``rates``
        (2N,) does not reverse it, else the unconstrained plan's (the rate bounds it
        reaches or leaves, the slacks at zero, the rows inactive). A later pass of the
        same tick (``iterations`` > 1) starts from the pass before, unshifted, its rate
        bounds those that ``rates`` (there: the pass's solution) reaches. The solution is
        the QP's optimum from any start (tests/control/test_obstacle_qp.py: the cold
        solve's to DAQP's tolerance); only the iterations change (docs/qp.md). A solve
        that fails from the last working set is repeated from the slacks at zero.
        """
        solver = self.solver
        if type(solver) is not DAQPSolver:
            return solver.solve(problem)
        n_u, n_qp = self._n_u, self.n_qp
        start = np.zeros(problem.n + problem.n_in, dtype=np.int32)
        layout = self._layout
        if self._this_qp is None:
            self._obstacle_start(start, rates)
            return self._solve_started(problem, start, self._last_qp is not None)
        warm = layout is not None
        if warm:
            keep, n_k, n_p = layout
            ws, keep_last, n_k_last, n_p_last = self._this_qp
            ws = _flags(ws)
            start[n_u:n_qp] = ws[n_u:n_qp]
            if n_k and n_k_last:
                rows = self._state_row_flags(ws, keep_last, n_k_last)
                np.compress(keep, rows, out=start[n_qp:n_qp + n_k])
            start[n_qp + n_p:] = ws[n_qp + n_p_last:]
        else:
            start[n_u:n_qp] = ACTIVE_LOWER
        if rates is not None:
            umax = self._umax_all
            start[:n_u][rates >= umax] = ACTIVE_UPPER
            start[:n_u][rates <= -umax] = ACTIVE_LOWER
        return self._solve_started(problem, start, warm)

    def _state_row_flags(self, ws: np.ndarray, keep_last: np.ndarray, n_k_last: int
                         ) -> np.ndarray:
        """The last QP's flags ``ws`` on its needed state rows, per state row (m_s,).

        ``keep_last``: those rows (indices or a mask), ``n_k_last`` of them; the others 0.
        """
        rows = np.zeros(len(self._C), dtype=np.int32)
        rows[keep_last] = ws[self.n_qp:self.n_qp + n_k_last]
        return rows

    def _obstacle_start(self, start: np.ndarray, rates: np.ndarray | None) -> None:
        """DAQP's start for a tick's first QP, written into ``start`` (n_qp + n_p + N,).

        As :func:`~stewart.control.controllers.mpc.guess_working_set` for this QP's
        layout (``_layout``: the needed state rows, padded): the last tick's working set
        (``_last_qp``) with the rates' bounds and the state rows shifted by one tick (a
        rate's bound to the next node's rate, the last node's kept; a state row's to the
        row of the state one step later, matched among the last QP's needed rows, a row
        new to the QP inactive) and the slacks and keep-out rows where they were (the rows
        are made anew round the shifted plan each tick, and while the ball brakes at the
        circle its contact stays at the same nodes: shifting them too took 1,041 instead
        of 714 iterations on the tests' closed loop, docs/qp.md), unless the unconstrained plan
        ``rates`` (2N,) drives a rate past the bound opposite to the one the shifted set
        holds (the plan turned, :func:`~stewart.control.controllers.mpc.plan_turned`); else
        the plan's (:func:`~stewart.control.controllers.mpc.plan_working_set`).
        """
        n_u, n_qp = self._n_u, self.n_qp
        last, umax = self._last_qp, self._umax_all
        if last is not None and self._layout is not None:
            keep, n_k, n_p = self._layout
            ws, keep_last, n_k_last, n_p_last = last
            ws = _flags(ws)
            held = ws[NU:n_u]
            if rates is None or not plan_turned(rates, -umax, umax, held == ACTIVE_LOWER,
                                                held == ACTIVE_UPPER):
                start[:n_u - NU] = held
                start[n_u - NU:n_u] = ws[n_u - NU:n_u]
                start[n_u:n_qp] = ws[n_u:n_qp]           # (every slack where it was)
                if n_k and n_k_last:
                    rows = self._state_row_flags(ws, keep_last, n_k_last)
                    start[n_qp:n_qp + n_k] = rows[self._row_src[keep]]
                start[n_qp + n_p:] = ws[n_qp + n_p_last:]  # (the keep-out rows: their node)
                return
        if rates is None:
            start[:] = 0
            start[n_u:n_qp] = ACTIVE_LOWER
        else:
            plan_working_set(start, rates, -umax, umax, n_qp)

    def _solve_started(self, problem: QPProblem, start: np.ndarray, warm: bool,
                       bounds: tuple[np.ndarray, np.ndarray] | None = None) -> QPResult:
        """DAQP's solve from ``start`` (:meth:`_solve_qp`); its multipliers kept.

        ``warm``: ``start`` holds the last QP's working set (a failed solve is then
        repeated from the slacks at zero). ``bounds``: DAQP's ``(upper, lower)`` made by
        the C kernel (:meth:`_c_keepout_qp`; ``DAQPSolver.solve_from_bounds``). The
        working set is kept as the multipliers (their sign: which bound is active).
        """
        solver = self.solver
        result = (solver.solve_from(problem, start) if bounds is None
                  else solver.solve_from_bounds(problem, start, *bounds))
        if warm and result.status != "solved":
            start[:] = 0
            start[self._n_u:self.n_qp] = ACTIVE_LOWER
            result = solver.solve_from(problem, start)
        lam = solver.multipliers()
        layout = self._layout
        self._this_qp = None if lam is None or layout is None else (lam, *layout)
        return result

    def _solve(self, x0: np.ndarray, d: np.ndarray, ref: np.ndarray
               ) -> tuple[np.ndarray | None, str, QPResult]:
        t0, c0 = time.perf_counter(), time.thread_time()
        guess = self._guess()
        # (for the check below or the first QP: the C tick's, if it made them this tick)
        made = self._tick_rows
        self._tick_rows = None
        rows = (made[1] if made is not None and np.array_equal(made[0], x0)
                else self.obstacle_rows(x0, d, guess))
        rates = None
        if self.settings.unconstrained_first:
            # (as in _fast_plan_keeps, for the ticks that the C tick leaves to this path)
            ux, keep = self._affine_plan(x0, d, ref)
            rates = ux[:self._n_u]
            if keep and self._keeps_out(rows, rates):
                self._fast_states = ux[self._n_u:]
                self.last_slack = 0.0
                return rates.reshape(self.N, NU), "", self._unconstrained_result(
                    rates, self.n_qp, time.perf_counter() - t0, time.thread_time() - c0)
        # The base MPC's part (it depends on the state and the reference, not on the
        # linearisation: the same for every pass), in C where it can (tick_problem).
        base = self.tick_problem(x0, d, ref, self._ref_past)
        kept = type(self.solver) is DAQPSolver       # (DAQP's model kept: _with_rows)
        u, why, result = None, "", None
        iterations, elapsed, cpu = 0, 0.0, 0.0
        for _ in range(self.obstacle.iterations):
            if rows is None:                      # later passes linearise around the plan
                rows = self.obstacle_rows(x0, d, guess)
            result = self._solve_qp(self._with_rows(base, rows, pad=kept), rates)
            rows = None
            iterations += result.iterations
            elapsed += result.solve_time
            cpu += result.cpu_time
            u, why = self._check(result)
            if u is None:
                break
            guess = u
            rates = result.x[:self._n_u]        # (the next pass starts where this one ended)
        if u is not None:
            self.last_slack = float(np.max(result.x[self.n_z:], initial=0.0))
        result = QPResult(result.x, result.status, iterations, elapsed, result.objective,
                          result.y, result.z, result.backend, cpu)
        return u, why, result
