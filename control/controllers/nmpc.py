"""Nonlinear MPC on the exact reduced ball model, one real-time iteration per tick.

Model (:class:`stewart.control.models.exact_ball.ExactTickModel`): the state
``x = [x_b, x_b', y_b, y_b', beta, alpha, omega_n]``, eq. 21's six states (the plate
angles driven by their rates, the input ``u = [beta', alpha']``) and the ball's spin
about the plate normal, with the ball's exact reduced dynamics (every transport term of
the plate's rotation, the spin's coupling), the plate moving within a tick as the
reduced-model plant moves it (``plate_motion="quintic"``) or at a constant rate (eq. 21's
assumption), RK4 in ``substeps`` steps per tick ``Ts = 5 ms``. CasADi builds the tick's map
and its Jacobians; compiled to C where a compiler is found (``NMPCSettings.compile``).

The optimal control problem is the linear MPC's (eq. 20 with the thesis's weights and
bounds, :class:`stewart.control.controllers.mpc.MPC`) with the nonlinear model: the same
Q, R, the terminal weight (the Riccati solution of eq. 21, zero on the spin), the
feed-forward targets from the reference preview, the input bounds hard, the angle bounds
hard, the ball-state bounds soft (one slack per ball state shared over the horizon, L1 and
quadratic penalties), the rows normalised.

Real-time iteration (Diehl's RTI, acados's ``SQP_RTI``): one SQP iteration per tick on a
multiple-shooting linearisation, condensed to the rates, in two phases:

* Preparation (:meth:`NMPC.prepare`, after the command has been sent: the control loop
  calls it then; a caller that does not, gets it at the start of the next
  :meth:`NMPC.compute`): the shooting nodes are the plan's predicted states shifted by
  one tick, node 0 the model's prediction of the next state under the command just sent
  (``s_0 = F(x_0, u_sent)``), the inputs the plan's shifted (the last repeated; before
  the first tick, in :meth:`NMPC.reset`: every node the model at rest, the rates zero,
  so that the first tick is a feedback like the others); one
  mapped call gives ``F(s_k, u_k)``, ``A_k``, ``B_k``; the gaps ``F(s_k, u_k) - s_{k+1}``
  and the sensitivities are condensed to ``X = f_0 + Phi (x_0 - s_0) + Gamma U``. Then
  everything that does not need the next estimate: the QP's Hessian ``2 (Gamma' Qbar
  Gamma + Rbar)`` and, the whole tick being affine in ``z = [x_0 - s_0, the reference
  rows, 1]`` (the feed-forward targets are linear maps of the reference, built once),
  the maps ``M`` of the unconstrained minimiser and its states (``[U; x_0; X] = M z``,
  the Hessian's solve done here) and ``G`` of the linear term (``g = G z``); when the QP
  may be due (:data:`_LOAD_MARGIN`), its normalised state rows too, loaded into DAQP,
  which factors them now (:class:`stewart.control.controllers.nmpc_qp.PreparedDAQP`).
* Feedback (:meth:`NMPC.compute`, when the estimate arrives): ``z``, one product
  ``M z``, its bound test; as in the linear MPC the unconstrained minimiser is exact when
  it keeps every bound with the slacks at zero (it is then the QP's solution). Else the
  linear term and the rows' bounds (two products and a few vector operations; the rows
  formed and loaded first if the preparation did not expect the QP), DAQP's update of
  just those and its solve (ProxSuite: the QP as a whole, :mod:`stewart.control.qp`); the
  first rate is the command.

Why the step is damped: the exact model's centripetal term grows with the square of the
plate's rate (``5/7 omega^2 x_b``, about 0.9 m/s^2 at 4 rad/s with the ball 8 cm out).
Linearised on a plan with fast rates, it says that reversing the rates brakes the ball
(the tangent of ``omega^2`` at ``-4`` falls to ``-48 x_b`` at ``+4``, where the term is
``+16 x_b``); a full step takes that, and the next linearisation the opposite: the rates
chatter between their bounds and the ball is lost (stiff weights from the film's
corner). A proximal term ``rho |U - U_bar|^2`` (``step_weight``, default 1, five times R)
and, optionally, a trust region (``step_bound``) keep each iteration's step where its
linearisation holds.

The plan's states (``ControlOutput.plan``) are the QP's linearised prediction. The spin at
the tick comes from the model's own prediction (no sensor sees it). The disturbance
estimate is not used (as the plain MPC). ``last_timing`` holds the two phases' times.
(The equations are those of the first, one-call implementation; the tests hold the
commands of a closed loop against it.)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg.lapack import dpotrf as _dpotrf
from scipy.linalg.lapack import dtrtri as _dtrtri

from stewart.ball.base import BallParams, ball_params
from stewart.control.controllers.mpc import MPC, guess_working_set, shift_map
from stewart.control.controllers.mpc_settings import BALL_STATES, NU, MPCSettings
from stewart.control.controllers.nmpc_qp import NONE, PreparedDAQP
from stewart.control.interfaces import Controller, ControlOutput, Estimate
from stewart.control.models.exact_ball import NX_EXACT, PLATE_MOTIONS, ExactTickModel
from stewart.control.qp import QPProblem, QPResult, make_solver
from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams, load_params

#: The linear MPC's settings that the NMPC cannot honour, with the values it needs.
_FIXED = {"delay_compensation": False, "state_constraints": True, "normalise_rows": True,
          "signs": "project"}
#: The reference rows of the ticks before that the feed-forward targets use (at most).
_PAST = 3
#: The preparation loads the QP into DAQP (0.1 ms here) when the last tick solved it or
#: its plan came within this fraction of a bound; otherwise a feedback that needs the QP
#: loads it first (on the jumps of ``stewart bench control``: 16 of 10,000 ticks, while
#: three in four preparations skip the load; 0.5: none such, half the preparations load).
_LOAD_MARGIN = 0.7


@dataclass(frozen=True)
class NMPCSettings:
    """NMPC settings: the linear MPC's weights and bounds, and the model's choices.

    Attributes:
        mpc: the horizon, ``Ts``, weights, bounds, terminal weight, reference handling,
            soft bounds, QP backend and its limits, exactly as for the linear MPC
            (:class:`stewart.control.controllers.mpc_settings.MPCSettings`; ``q`` and the
            bounds on eq. 21's six states, the spin has no weight and no bound). Not
            available here: ``delay_compensation``, hard-off state constraints,
            unnormalised rows, the thesis's signs.
        plate_motion: the plate's profile within a tick in the model: "quintic" (the
            reduced-model plant's) or "constant_rate" (eq. 21's assumption).
        substeps: RK4 steps per tick (the reduced-model plant takes 5).
        compile: generate C with CasADi and compile it (cached); False, or no compiler:
            CasADi's virtual machine.
        step_weight: ``rho`` of the proximal term ``rho |U - U_bar|^2`` on the step from
            the linearisation's rates ``U_bar`` (the shifted plan) [cost / (rad/s)^2];
            0: none. It damps the step, not the answer: a plan that the iterations
            reproduce (``U = U_bar``) is the optimal control problem's own solution.
        step_bound: the trust region ``|U - U_bar| <= step_bound`` per rate [rad/s]
            (inf: none), so that one real-time iteration does not step beyond where its
            linearisation holds (the module docstring says why it matters).
    """

    mpc: MPCSettings = field(default_factory=MPCSettings)
    plate_motion: str = "quintic"
    substeps: int = 5
    compile: bool = True
    step_weight: float = 1.0
    step_bound: float = math.inf

    def __post_init__(self) -> None:
        if not isinstance(self.mpc, MPCSettings):
            raise InputError("NMPCSettings.mpc must be an MPCSettings")
        for name, value in _FIXED.items():
            if getattr(self.mpc, name) != value:
                raise InputError(f"NMPCSettings.mpc.{name} = {plain(getattr(self.mpc, name))}"
                                 f": the NMPC needs {plain(value)}")
        if self.plate_motion not in PLATE_MOTIONS:
            raise InputError(f"NMPCSettings.plate_motion must be one of {PLATE_MOTIONS}; "
                             f"got {plain(self.plate_motion)}")
        if not (isinstance(self.substeps, int) and not isinstance(self.substeps, bool)
                and self.substeps >= 1):
            raise InputError(f"NMPCSettings.substeps = {plain(self.substeps)}: must be an "
                             "int >= 1")
        if not isinstance(self.compile, bool):
            raise InputError("NMPCSettings.compile must be a bool")
        if not (math.isfinite(self.step_weight) and self.step_weight >= 0):
            raise InputError(f"NMPCSettings.step_weight = {plain(self.step_weight)}: must be "
                             "finite and >= 0")
        if not self.step_bound > 0:
            raise InputError(f"NMPCSettings.step_bound = {plain(self.step_bound)}: must be "
                             "> 0 (inf: none)")


@dataclass
class _Prepared:
    """The preparation's output for the next feedback (module docstring).

    ``z`` (:attr:`NMPC.n_in`,) is ``[x_0 - s_0 (7), the reference of the last ticks (2 x
    3, oldest first, zeros before the first ticks), the preview (2 (N+1)), 1]``. ``f0``,
    ``phi`` and ``gamma`` are views of the model's kept results (the next preparation's
    call overwrites them, after the feedback that uses them).
    """

    s0: np.ndarray          # the linearisation's initial state (7,)
    m: np.ndarray           # [U; 0 (7); X] of the unconstrained minimiser per z (9N+7, n_in)
    lo: np.ndarray | None   # the bounds of M z that the unconstrained minimiser must keep
    hi: np.ndarray          # (lo None: -hi, the bounds symmetric)
    g_map: np.ndarray       # the QP's linear term in the rates per z (2N, n_in)
    f0: np.ndarray          # the free response at x0 = s0, U = 0 (7N,)
    phi: np.ndarray         # dX/dx0 (7N, 7)
    gamma: np.ndarray       # dX/dU (7N, 2N)
    h_uu: np.ndarray        # the rates' Hessian (2N, 2N)
    lb: np.ndarray          # the box: the rates' with the trust region, the slacks' (n_z,)
    ub: np.ndarray
    why: str                # "" or why this linearisation cannot be used
    # The QP's rows, made when the QP may be due (NMPC._qp_rows), else None:
    scale: np.ndarray | None = None    # the ordered rows' norms (rows,)
    rows: np.ndarray | None = None     # the normalised state rows, with the slacks (rows, n_z)
    hessian: np.ndarray | None = None  # the QP's Hessian with the slacks (n_z, n_z)


class NMPC(Controller):
    """The nonlinear MPC (module docstring): one real-time iteration per tick.

    Args:
        settings: the weights, bounds, model and backend (:class:`NMPCSettings`).
        params: the ball (or the platform it is read from; default: the bundled platform).
    """

    def __init__(self, settings: NMPCSettings | None = None,
                 params: BallParams | PlatformParams | None = None) -> None:
        self.settings = settings or NMPCSettings()
        s = self.settings.mpc
        self.N = n = s.horizon
        self.linear = MPC(s.replace(unconstrained_first=False))
        ball = ball_params(params if params is not None else load_params())
        self.ball = BallParams(ball.radius, ball.height, ball.mass, ball.inertia_factor,
                               s.gravity)
        nx = NX_EXACT
        p7 = np.zeros((nx, nx))
        p7[:6, :6] = self.linear.P
        self._r2 = np.tile(2.0 * np.asarray(s.r), n)            # 2 Rbar (diagonal)
        self._h_diag = self._r2 + 2.0 * self.settings.step_weight
        self._diag = np.diag_indices(NU * n)
        self._p_terminal = p7
        self._qdiag = np.tile(np.concatenate([s.q, [0.0]]), n)[:, None]
        m = self.settings
        self.model = ExactTickModel(self.ball, s.dt, m.substeps, m.plate_motion, n, m.compile)
        xmax = np.tile(np.concatenate([s.state_bound, [np.inf]]), n)
        self._rows = np.flatnonzero(np.isfinite(xmax))
        self._xmax = xmax[self._rows]
        component = self._rows % nx
        self._soft = (np.isin(component, BALL_STATES) if s.soft_state_bounds
                      else np.zeros(len(self._rows), bool))
        self.n_slack = len(BALL_STATES) if self._soft.any() else 0
        soft_idx, hard_idx = np.flatnonzero(self._soft), np.flatnonzero(~self._soft)
        self._row_order = np.concatenate([hard_idx, soft_idx, soft_idx])
        n_hard, n_soft = len(hard_idx), len(soft_idx)
        # The slacks' entries in the rows: upper rows -1/scale, lower rows +1/scale.
        col = np.searchsorted(BALL_STATES, component[soft_idx]) + NU * n
        self._slack_entries = (np.arange(n_hard, n_hard + 2 * n_soft), np.tile(col, 2),
                               np.repeat([-1.0, 1.0], n_soft), np.tile(soft_idx, 2))
        self._n_u = NU * n
        self.n_z = self._n_u + self.n_slack
        umax = np.tile(np.asarray(s.input_bound), n)
        self._umax = umax
        self._lb = np.concatenate([-umax, np.zeros(self.n_slack)])
        self._ub = np.concatenate([umax, np.full(self.n_slack, np.inf)])
        self._g_slack = np.full(self.n_slack, s.slack_linear)
        self._u_accept = umax * (1.0 + 1e-3) + 10 * s.eps_abs
        self._hessian_slack = np.zeros((self.n_z, self.n_z))
        self._hessian_slack[self._n_u:, self._n_u:] = (2.0 * s.slack_quadratic
                                                       * np.eye(self.n_slack))
        # The ordered QP rows (hard, soft upper, soft lower): their states and bounds.
        self._rows_ord = self._rows[self._row_order]
        self._xmax_ord = self._xmax[self._row_order]
        self._soft_upper = slice(n_hard, n_hard + n_soft)
        self._soft_lower = slice(n_hard + n_soft, n_hard + 2 * n_soft)
        # z = [x0 - s0, the last ticks' reference, the preview, 1] (_Prepared)
        self._ref_start = nx + NU * _PAST
        self.n_in = self._ref_start + NU * (n + 1) + 1
        self._past_slot = slice(nx, self._ref_start)
        self._ref_slot = slice(self._ref_start, self.n_in - 1)
        self._spin0 = np.zeros(1)
        # The feed-forward targets as linear maps of z's reference part, per history length.
        self._b_maps, self._r2tu = [], []
        for k in range(_PAST + 1):
            tx, tu = self._target_maps(k)
            b = np.zeros((nx * n, self.n_in))
            b[:, nx:-1] = -tx
            self._b_maps.append(b)
            self._r2tu.append(self._r2[:, None] * tu)
        # The bounds the unconstrained minimiser [U; x0; X] must keep (x0: none).
        x_bound = np.concatenate([np.full(nx, np.inf), xmax])
        self._unconstrained_first = s.unconstrained_first
        self._y_lo = np.concatenate([-umax, -x_bound])
        self._y_hi = np.concatenate([umax, x_bound])
        self._y_reach = 1.0 / self._y_hi          # (|y| / its bound; 0 where there is none)
        # DAQP's start on a QP tick (_guess_start), per constraint [box (n_z); rows (hard,
        # soft upper, soft lower)]; the shift by one tick: per constraint, the one whose
        # state is at the next step (the same rate, the same row of the same group; the
        # last step's itself).
        self._shift_src = shift_map(self._n_u, self.n_z, self._rows,
                                    (hard_idx, soft_idx, soft_idx), nx)
        self._start = np.zeros(len(self._shift_src), dtype=np.int32)
        if s.solver == "daqp":
            self._daqp: PreparedDAQP | None = PreparedDAQP(self.n_z, len(self._row_order))
            self._daqp.g[self._n_u:] = self._g_slack
            self.solver = self._daqp
            self._none = NONE
        else:
            self._daqp = None
            self.solver = make_solver(s.solver, eps_abs=s.eps_abs, max_iter=s.max_iter,
                                      max_iter_in=s.max_iter_in, initial_guess=s.initial_guess)
            self._none = np.inf
        self.reset()

    def _target_maps(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """The targets' maps from z's reference part: ``(x (7N, 2 (3+N+1)), u (2N, ...))``.

        With ``k`` rows of the ticks before (the last ``k`` of z's three), from the linear
        MPC's own :meth:`~stewart.control.controllers.mpc.MPC.targets` (linear in the
        reference: the disturbance is not used) at each unit vector.
        """
        n, nx = self.N, NX_EXACT
        rows = k + n + 1
        width = NU * (_PAST + n + 1)
        tx, tu = np.zeros((nx * n, width)), np.zeros((NU * n, width))
        offset = NU * (_PAST - k)
        for j in range(NU * rows):
            unit = np.zeros(NU * rows)
            unit[j] = 1.0
            full = unit.reshape(rows, NU)
            xr, ur = self.linear.targets(full[k:], np.zeros(NU), full[:k] if k else None)
            x_target = np.zeros((n, nx))
            x_target[:, :6] = xr[1:]
            tx[:, offset + j] = x_target.ravel()
            tu[:, offset + j] = ur[:-1].ravel()
        return tx, tu

    # ---------------------------------------------------------------------------------
    # The model's predictions

    def predict(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The model's states ``x_0..x_N`` (N+1, 7) from ``x0`` (7,) under ``u`` (N, 2)."""
        return self.model.simulate(np.asarray(x0, float), np.asarray(u, float))

    # ---------------------------------------------------------------------------------
    # Preparation

    def prepare(self) -> None:
        """The next tick's preparation (module docstring), once after each :meth:`compute`.

        The plan shifted by one tick, node 0 the model's prediction from the estimate
        under the command just computed. The control loop calls it after the command has
        gone out; without that call the next :meth:`compute` runs it first (the same
        commands). A second call, or one before the first tick, does nothing.
        """
        if not self._pending:
            return
        t0 = time.perf_counter()
        self._pending = False
        x0, plan_x, plan_u = self._x0, self._plan_x, self._plan_u
        x_now = x0 if math.isfinite(x0.sum()) else np.where(np.isfinite(x0), x0, plan_x[0])
        nodes, inputs = np.empty((self.N, NX_EXACT)), np.empty((self.N, NU))
        nodes[0] = self.model.step(x_now, self._u_sent)
        nodes[1:] = plan_x[1:]
        inputs[:-1] = plan_u[1:]
        inputs[-1] = plan_u[-1]
        self.prepare_at(nodes, inputs)
        self.last_timing["preparation"] = time.perf_counter() - t0

    def prepare_at(self, nodes: np.ndarray, inputs: np.ndarray) -> None:
        """Linearise at the shooting nodes (N, 7) and inputs (N, 2); prepare the feedback."""
        nx, n_u = NX_EXACT, self._n_u
        # (views of the model's kept results: valid until the next preparation's call)
        free, phi, gamma = self.model.condense(nodes, inputs, copy=False)
        qg = self._qdiag * gamma                                   # Qbar Gamma
        qg[-nx:] = self._p_terminal @ gamma[-nx:]
        h_uu = 2.0 * (gamma.T @ qg)
        h_uu[self._diag] += self._h_diag
        h_uu = 0.5 * (h_uu + h_uu.T)
        # The linear term g = 2 Gamma' Qbar (free - x_target) - 2 Rbar u_target
        # - 2 rho U_bar, per z: free = f0 + Phi (x0 - s0), the targets linear in z.
        k = self._k
        b = self._b_maps[k]
        b[:, :nx] = phi
        b[:, -1] = free
        g_map = qg.T @ b
        g_map *= 2.0
        g_map[:, nx:-1] -= self._r2tu[k]
        u_bar = inputs.ravel()
        rho = self.settings.step_weight
        if rho:
            g_map[:, -1] -= 2.0 * rho * u_bar
        # The unconstrained minimiser U = -H^-1 g and its states, per z. (H = C'C, H^-1 =
        # C^-1 C^-T: numpy's products for the 56 right-hand sides, not LAPACK's
        # triangular solves, which OpenBLAS runs on several threads and, on a loaded
        # machine, then takes milliseconds.)
        factor, info = _dpotrf(h_uu)
        if info == 0:
            factor, info = _dtrtri(factor)
        m = np.empty((n_u + nx + len(free), self.n_in))
        np.matmul(factor, factor.T @ g_map, out=m[:n_u])
        m[:n_u] *= -1.0
        m[n_u:n_u + nx] = 0.0                   # (x0's rows: the feedback writes x0)
        np.matmul(gamma, m[:n_u], out=m[n_u + nx:])
        m[n_u + nx:, :nx] += phi
        m[n_u + nx:, -1] += free
        lb, ub, lo, hi = self._lb, self._ub, None, self._y_hi
        bound = self.settings.step_bound
        if math.isfinite(bound):
            lb, ub, lo, hi = lb.copy(), ub.copy(), self._y_lo.copy(), hi.copy()
            np.maximum(lb[:n_u], u_bar - bound, out=lb[:n_u])
            np.minimum(ub[:n_u], u_bar + bound, out=ub[:n_u])
            lo[:n_u], hi[:n_u] = lb[:n_u], ub[:n_u]
        why = ""
        if info != 0:
            why = "the linearisation's Hessian is not positive definite"
        elif not math.isfinite(m.sum() + g_map.sum()):
            why = "non-finite linearisation"
        self._prep = p = _Prepared(nodes[0].copy(), m, lo, hi, g_map, free, phi, gamma, h_uu,
                                   lb, ub, why)
        if not why and self._qp_due(bound):    # (else the feedback does it if it must)
            self._qp_rows(p)

    def _qp_rows(self, p: _Prepared) -> None:
        """The QP's normalised rows (hard, soft upper, soft lower) and Hessian, into ``p``.

        With the slacks' entries; loaded into DAQP (which factors them now).
        """
        n_u = self._n_u
        gr = p.gamma[self._rows_ord]
        scale = np.sqrt(np.einsum("ij,ij->i", gr, gr))
        scale[scale == 0.0] = 1.0
        rows = np.zeros((len(gr), self.n_z))
        np.divide(gr, scale[:, None], out=rows[:, :n_u])
        if self.n_slack:
            r, col, sign, _ = self._slack_entries
            rows[r, col] = sign / scale[r]
            hessian = self._hessian_slack.copy()
            hessian[:n_u, :n_u] = p.h_uu
        else:
            hessian = p.h_uu
        p.scale, p.rows, p.hessian = scale, rows, hessian
        if self._daqp is not None:
            self._daqp.load(hessian, rows, p.lb, p.ub)

    def _qp_due(self, step_bound: float) -> bool:
        """Whether the next feedback may need the QP (:data:`_LOAD_MARGIN`)."""
        y = self._y_last
        return (y is None or self._qp_last or not self._unconstrained_first
                or math.isfinite(step_bound)
                or float((np.abs(y) * self._y_reach).max()) > _LOAD_MARGIN)

    # ---------------------------------------------------------------------------------
    # Feedback

    def _feedback(self, p: _Prepared, x0: np.ndarray, z: np.ndarray, t0: float
                  ) -> tuple[np.ndarray | None, str, QPResult | None]:
        """One QP at the prepared linearisation ``p`` for the state ``x0`` and ``z`` (filled).

        Returns ``(y = [U; x_0; X] (9N + 7,) or None, why, result)``; result None when the
        unconstrained minimiser kept every bound (:attr:`last_result` builds it).
        """
        if p.why:
            return None, p.why, None
        n_u, nx = self._n_u, NX_EXACT
        if self._unconstrained_first:
            y = p.m @ z
            if ((np.abs(y) <= p.hi).all() if p.lo is None     # (symmetric bounds)
                    else (y >= p.lo).all() and (y <= p.hi).all()):
                y[n_u:n_u + nx] = x0
                self._fast = (p, y[:n_u], time.perf_counter() - t0)
                self._free_last = True
                return y, "", None
        self._qp_last = True
        g = p.g_map @ z
        free = p.f0 + p.phi @ z[:nx]
        f = free[self._rows_ord]
        if p.rows is None:                 # (the preparation did not expect the QP)
            self._qp_rows(p)
        qp = self._daqp
        if qp is not None:
            upper, lower = qp.upper_rows, qp.lower_rows
            qp.g[:n_u] = g
        else:
            upper, lower = np.empty(len(f)), np.empty(len(f))
        np.subtract(self._xmax_ord, f, out=upper)
        upper /= p.scale
        np.subtract(-self._xmax_ord, f, out=lower)
        lower /= p.scale
        if self.n_slack:
            upper[self._soft_lower] = self._none
            lower[self._soft_upper] = -self._none
        if qp is not None:
            rates = y[:n_u] if self._unconstrained_first else None
            result = qp.solve(self._start if self._guess_start(p, rates) else None)
        else:
            problem = QPProblem.unchecked(p.hessian, np.concatenate([g, self._g_slack]),
                                          p.rows, lower, upper, p.lb, p.ub)
            result = self.solver.solve(problem)
        if result.status != "solved" or not result.ok:
            return None, f"QP {result.status}", result
        u = result.x[:n_u]
        if not (np.abs(u) <= self._u_accept).all():
            return None, "QP solution outside the input bounds", result
        y = np.empty(n_u + nx + len(free))
        np.clip(u, -self._umax, self._umax, out=y[:n_u])
        y[n_u:n_u + nx] = x0
        np.matmul(p.gamma, y[:n_u], out=y[n_u + nx:])
        y[n_u + nx:] += free
        return y, "", result

    def _guess_start(self, p: _Prepared, rates: np.ndarray | None) -> bool:
        """DAQP's start (``_start``) for this tick's QP, as the linear MPC's.

        ``rates`` (2N,): the unconstrained minimiser's (None: no guess, the hot start
        from the last working set stays; False). The last QP's working set unless the
        last tick was unconstrained; the box ``p.lb``, ``p.ub`` (the trust region's too)
        (:func:`stewart.control.controllers.mpc.guess_working_set`).
        """
        free, self._free_last = self._free_last, False
        if rates is None:
            return False
        n_u = self._n_u
        guess_working_set(self._start, None if free else self._daqp.lam, self._shift_src,
                          rates, p.lb[:n_u], p.ub[:n_u], self.n_z)
        return True

    # ---------------------------------------------------------------------------------
    # Controller

    def reset(self) -> None:
        self.solver.reset()
        self.linear.reset()
        self._prep: _Prepared | None = None
        self._pending = False
        self._k = 0                          # (the reference rows of the ticks before in z)
        self._y_last: np.ndarray | None = None    # (the last plan [U; x0; X], _qp_due)
        self._qp_last = False
        self._free_last = False              # (the last feedback's the unconstrained one)
        self._z = np.zeros(self.n_in)
        self._z[-1] = 1.0
        self._plan_u: np.ndarray | None = None
        self._plan_x: np.ndarray | None = None
        self._u_sent = np.zeros(NU)
        self._fallbacks = 0
        self.last_result = None
        self.last_timing = {"feedback": 0.0, "preparation": 0.0}
        # The first tick's preparation, now: at the model at rest (every node the
        # equilibrium, the rates zero), so that the first compute() is a feedback like any
        # other (the linearisation and DAQP's setup here, before the first measurement).
        zero = np.zeros((self.N, NU))
        self.prepare_at(self.predict(np.zeros(NX_EXACT), zero)[:-1], zero)

    @property
    def last_result(self) -> QPResult | None:
        """The last tick's QP result (None before the first and after a non-finite input).

        (When the unconstrained minimiser kept every bound: its result, built on first
        read, with the objective ``1/2 g'U`` of the QP at it.)
        """
        if self._fast is not None:          # (its objective 1/2 g'U = -1/2 U'H U)
            p, u, elapsed = self._fast
            self._fast = None
            objective = -0.5 * float(u @ (p.h_uu @ u))
            self._last_result = QPResult(np.concatenate([u, np.zeros(self.n_slack)]),
                                         "solved", 0, elapsed, objective,
                                         backend="unconstrained")
        return self._last_result

    @last_result.setter
    def last_result(self, result: QPResult | None) -> None:
        self._last_result, self._fast = result, None

    @property
    def plan_inputs(self) -> np.ndarray | None:
        """The current plan's rates ``u_0..u_{N-1}`` (N, 2), None before the first tick."""
        return None if self._plan_u is None else self._plan_u.copy()

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        if self._pending:                 # (no prepare() since the last tick: now, then)
            self.prepare()
        t0 = time.perf_counter()
        lin, nx, z = self.linear, NX_EXACT, self._z
        ref = lin._reference_rows(reference)
        p = self._prep
        x0 = np.concatenate((estimate.x, plate_angles, self._spin0 if p is None else p.s0[6:]))
        theta = x0[4:6]
        why, result, plan = "", None, None
        self._last_result = self._fast = None
        self._y_last, self._qp_last = None, False
        z[self._ref_slot] = ref.ravel()
        if p is not None:
            np.subtract(x0, p.s0, out=z[:nx])
        if p is None or not math.isfinite(z.sum()):
            why = "non-finite estimate, plate angles or reference"
        else:
            y, why, result = self._feedback(p, x0, z, t0)
            self._last_result = result   # (None: the unconstrained minimiser's, lazily)
            past = z[self._past_slot]    # (this tick's reference row joins the history)
            past[:-NU] = past[NU:]
            past[-NU:] = ref[0]
            self._k = min(self._k + 1, _PAST)
        if not why:
            n_u = self._n_u
            self._y_last = y
            self._plan_u = y[:n_u].reshape(self.N, NU)
            self._plan_x = y[n_u + nx:].reshape(self.N, nx)
            self._fallbacks = 0
            status = "ok"
            plan = y[n_u:].reshape(self.N + 1, nx)[:, :6]
            plan.flags.writeable = False        # (a view of the plan the next tick uses)
        else:
            self._fallbacks += 1
            if self._plan_u is None:
                self._plan_u = np.zeros((self.N, NU))
                self._plan_x = np.tile(np.where(np.isfinite(x0), x0, 0.0), (self.N, 1))
            else:
                self._plan_u = np.vstack([self._plan_u[1:], np.zeros((1, NU))])
                self._plan_x = np.vstack([self._plan_x[1:], self._plan_x[-1:]])
            status = f"fallback: {why}; shifted previous plan ({self._fallbacks} tick(s))"
            plan = np.vstack([x0[None, :6], self._plan_x[:, :6]])
        theta_ok = theta if math.isfinite(theta[0] + theta[1]) else lin._theta_last
        rate, new_theta, clamped = lin._safe_command(self._plan_u[0], theta_ok)
        if clamped:
            status += " (command clamped to the bounds)"
        lin._theta_last = new_theta
        self._x0, self._u_sent, self._pending = x0, rate, True
        t1 = time.perf_counter()
        self.last_timing["feedback"] = t1 - t0
        return ControlOutput(plate_angles=new_theta, plate_rates=rate, status=status,
                             iterations=result.iterations if result is not None else 0,
                             solve_time=t1 - t0, plan=plan)
