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
multiple-shooting linearisation, condensed to the rates.

* Preparation (at the end of each tick, for the next one): the shooting nodes are the
  plan's predicted states shifted by one tick, node 0 the model's prediction of the next
  state under the command just sent (``s_0 = F(x_0, u_sent)``), the inputs the plan's
  shifted (the last repeated); one mapped call gives ``F(s_k, u_k)``, ``A_k``, ``B_k``;
  the gaps ``F(s_k, u_k) - s_{k+1}`` and the sensitivities are condensed to
  ``X = f_0 + Phi (x_0 - s_0) + Gamma U``, and the QP's Hessian ``2 (Gamma' Qbar Gamma +
  Rbar)``, its gradient map and its normalised state rows are formed.
* Feedback (when the estimate arrives): ``x_0 - s_0`` (the initial-value embedding) gives
  the linear term and the rows' bounds; the QP is solved once (DAQP by default, ProxSuite
  too, :mod:`stewart.control.qp`); the first rate is sent. As in the linear MPC the
  unconstrained minimiser is tried first (exact: when it keeps every bound with the
  slacks at zero it is the QP's solution).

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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from stewart.ball.base import BallParams, ball_params
from stewart.control.controllers.mpc import MPC
from stewart.control.controllers.mpc_settings import BALL_STATES, NU, MPCSettings
from stewart.control.interfaces import Controller, ControlOutput, Estimate
from stewart.control.models.exact_ball import NX_EXACT, PLATE_MOTIONS, ExactTickModel
from stewart.control.qp import QPProblem, QPResult, make_solver
from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams, load_params

#: The linear MPC's settings that the NMPC cannot honour, with the values it needs.
_FIXED = {"delay_compensation": False, "state_constraints": True, "normalise_rows": True,
          "signs": "project"}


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
    """The preparation phase's output for one tick (module docstring)."""

    s0: np.ndarray          # the linearisation's initial state (7,)
    f0: np.ndarray          # the free response at x0 = s0, U = 0 (7N,)
    phi: np.ndarray         # dX/dx0 (7N, 7)
    gamma: np.ndarray       # dX/dU (7N, 2N)
    grad: np.ndarray        # 2 Gamma' Qbar (2N, 7N)
    hessian: np.ndarray     # the QP's Hessian with the slacks (n_z, n_z)
    chol: tuple             # the rates' block's Cholesky factor
    rows: np.ndarray        # the QP's normalised state rows (with the slacks)
    scale: np.ndarray       # the rows' norms (per bounded state)
    inputs: np.ndarray      # the linearisation's rates U_bar (2N,)
    lb: np.ndarray          # the rates' box with the trust region, the slacks' (n_z,)
    ub: np.ndarray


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
        self.solver = make_solver(s.solver, eps_abs=s.eps_abs, max_iter=s.max_iter,
                                  max_iter_in=s.max_iter_in, initial_guess=s.initial_guess)
        self.reset()

    # ---------------------------------------------------------------------------------
    # The model's predictions

    def predict(self, x0: np.ndarray, u: np.ndarray) -> np.ndarray:
        """The model's states ``x_0..x_N`` (N+1, 7) from ``x0`` (7,) under ``u`` (N, 2)."""
        return self.model.simulate(np.asarray(x0, float), np.asarray(u, float))

    # ---------------------------------------------------------------------------------
    # Preparation

    def prepare(self, nodes: np.ndarray, inputs: np.ndarray) -> None:
        """Linearise at the shooting nodes (N, 7) and inputs (N, 2); condense the QP."""
        free, phi, gamma = self.model.condense(nodes, inputs)
        qg = self._qdiag * gamma                                   # Qbar Gamma
        qg[-NX_EXACT:] = self._p_terminal @ gamma[-NX_EXACT:]
        h_uu = 2.0 * (gamma.T @ qg)
        h_uu[self._diag] += self._r2 + 2.0 * self.settings.step_weight
        h_uu = 0.5 * (h_uu + h_uu.T)
        scale = np.sqrt(np.einsum("ij,ij->i", gamma[self._rows], gamma[self._rows]))
        scale[scale == 0.0] = 1.0
        order = self._row_order                   # (hard rows, soft upper, soft lower)
        rows = np.zeros((len(order), self.n_z))
        rows[:, :self._n_u] = gamma[self._rows[order]] / scale[order, None]
        if self.n_slack:
            r, col, sign, src = self._slack_entries
            rows[r, col] = sign / scale[src]
            hessian = self._hessian_slack.copy()
            hessian[:self._n_u, :self._n_u] = h_uu
        else:
            hessian = h_uu
        u_bar = inputs.ravel().copy()
        lb, ub = self._lb, self._ub
        bound = self.settings.step_bound
        if math.isfinite(bound):
            lb, ub = lb.copy(), ub.copy()
            np.maximum(lb[:self._n_u], u_bar - bound, out=lb[:self._n_u])
            np.minimum(ub[:self._n_u], u_bar + bound, out=ub[:self._n_u])
        self._prep = _Prepared(nodes[0].copy(), free, phi, gamma, 2.0 * qg.T, hessian,
                               cho_factor(h_uu), rows, scale, u_bar, lb, ub)

    # ---------------------------------------------------------------------------------
    # Feedback

    def _targets(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The stacked state (7N,) and rate (2N,) targets of the preview ``ref``."""
        xr, ur = self.linear.targets(ref, np.zeros(2), self.linear._ref_past)
        x_target = np.zeros((self.N, NX_EXACT))
        x_target[:, :6] = xr[1:]
        return x_target.ravel(), ur[:-1].ravel()

    def _bounds(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The normalised state rows' bounds for the free response ``free`` (7N,)."""
        f, scale = free[self._rows], self._prep.scale
        lo, hi = (-self._xmax - f) / scale, (self._xmax - f) / scale
        if not self.n_slack:
            return lo, hi
        soft, hard = self._soft, ~self._soft
        inf = np.full(int(soft.sum()), np.inf)
        return (np.concatenate([lo[hard], -inf, lo[soft]]),
                np.concatenate([hi[hard], hi[soft], inf]))

    def feedback(self, x0: np.ndarray, ref: np.ndarray
                 ) -> tuple[np.ndarray | None, np.ndarray, str, QPResult | None]:
        """One QP at the prepared linearisation: ``(U (N, 2) or None, X (7N,), why, result)``."""
        t0 = time.perf_counter()
        p = self._prep
        free = p.f0 + p.phi @ (x0 - p.s0)
        x_target, u_target = self._targets(ref)
        g = p.grad @ (free - x_target) - self._r2 * u_target
        if self.settings.step_weight:
            g -= 2.0 * self.settings.step_weight * p.inputs
        if self.settings.mpc.unconstrained_first:
            u = -cho_solve(p.chol, g)
            xs = free + p.gamma @ u
            n_u = self._n_u
            if ((u >= p.lb[:n_u]).all() and (u <= p.ub[:n_u]).all()
                    and (np.abs(xs[self._rows]) <= self._xmax).all()):
                z = np.concatenate([u, np.zeros(self.n_slack)])
                result = QPResult(z, "solved", 0, time.perf_counter() - t0,
                                  0.5 * float(g @ u), backend="unconstrained")
                return u.reshape(self.N, NU), xs, "", result
        lo, hi = self._bounds(free)
        problem = QPProblem.unchecked(p.hessian, np.concatenate([g, self._g_slack]), p.rows,
                                      lo, hi, p.lb, p.ub)
        result = self.solver.solve(problem)
        if result.status != "solved" or not result.ok:
            return None, free, f"QP {result.status}", result
        u = result.x[:self._n_u]
        if not (np.abs(u) <= self._u_accept).all():
            return None, free, "QP solution outside the input bounds", result
        u = u.clip(-self._umax, self._umax)
        return u.reshape(self.N, NU), free + p.gamma @ u, "", result

    # ---------------------------------------------------------------------------------
    # Controller

    def reset(self) -> None:
        self.solver.reset()
        self.linear.reset()
        self._prep: _Prepared | None = None
        self._plan_u: np.ndarray | None = None
        self._plan_x: np.ndarray | None = None
        self._u_sent = np.zeros(NU)
        self._fallbacks = 0
        self.last_result: QPResult | None = None
        self.last_timing = {"feedback": 0.0, "preparation": 0.0}

    @property
    def plan_inputs(self) -> np.ndarray | None:
        """The current plan's rates ``u_0..u_{N-1}`` (N, 2), None before the first tick."""
        return None if self._plan_u is None else self._plan_u.copy()

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        t0 = time.perf_counter()
        lin = self.linear
        ref = lin._reference_rows(reference)
        theta = np.asarray(plate_angles, dtype=float).reshape(NU)
        xb = np.asarray(estimate.x, dtype=float).reshape(4)
        spin = 0.0 if self._prep is None else float(self._prep.s0[6])
        x0 = np.concatenate([xb, theta, [spin]])
        why, result = "", None
        if not (math.isfinite(x0.sum()) and math.isfinite(ref.sum())):
            why = "non-finite estimate, plate angles or reference"
        else:
            if self._prep is None:       # (the first tick: nodes from the model at rest)
                zero = np.zeros((self.N, NU))
                self.prepare(self.predict(x0, zero)[:-1], zero)
            u, xs, why, result = self.feedback(x0, ref)
            lin._remember_reference(ref)
        self.last_result = result
        if not why:
            self._plan_u, self._plan_x, self._fallbacks = u, xs.reshape(self.N, NX_EXACT), 0
            status = "ok"
        else:
            self._fallbacks += 1
            if self._plan_u is None:
                self._plan_u = np.zeros((self.N, NU))
                self._plan_x = np.tile(np.where(np.isfinite(x0), x0, 0.0), (self.N, 1))
            else:
                self._plan_u = np.vstack([self._plan_u[1:], np.zeros((1, NU))])
                self._plan_x = np.vstack([self._plan_x[1:], self._plan_x[-1:]])
            status = f"fallback: {why}; shifted previous plan ({self._fallbacks} tick(s))"
        theta_ok = theta if math.isfinite(theta.sum()) else lin._theta_last
        rate, new_theta, clamped = lin._safe_command(self._plan_u[0], theta_ok)
        if clamped:
            status += " (command clamped to the bounds)"
        lin._theta_last = new_theta
        t1 = time.perf_counter()
        plan = np.vstack([x0[None, :6], self._plan_x[:, :6]])
        self._prepare_next(x0, rate)
        self.last_timing = {"feedback": t1 - t0, "preparation": time.perf_counter() - t1}
        self._u_sent = rate
        return ControlOutput(plate_angles=new_theta, plate_rates=rate, status=status,
                             iterations=result.iterations if result is not None else 0,
                             solve_time=t1 - t0, plan=plan)

    def _prepare_next(self, x0: np.ndarray, rate: np.ndarray) -> None:
        """The next tick's preparation: the plan shifted, node 0 predicted from the command."""
        x_now = np.where(np.isfinite(x0), x0, self._plan_x[0])
        nodes = np.vstack([self.model.step(x_now, rate)[None, :], self._plan_x[1:]])
        inputs = np.vstack([self._plan_u[1:], self._plan_u[-1:]])
        self.prepare(nodes, inputs)
