"""The NMPC's tick as first written, for tests: both phases in one call, plain numpy.

:class:`ReferenceNMPC` is :class:`stewart.control.controllers.nmpc.NMPC` with the tick of
its first implementation: ``compute`` runs the feedback (the linear term from the free
response and the targets, the unconstrained minimiser by a Cholesky solve, else the QP
with its Hessian and rows passed to the backend) and then the next preparation (condense,
Hessian, rows), in that order, with the project's generic QP backend. The tests hold the
two-phase NMPC's commands against it.
"""

from __future__ import annotations

import math
import time

import numpy as np
from scipy.linalg import cho_factor, cho_solve

from stewart.control.controllers.mpc_settings import NU
from stewart.control.controllers.nmpc import NMPC
from stewart.control.interfaces import ControlOutput, Estimate
from stewart.control.models.exact_ball import NX_EXACT
from stewart.control.qp import QPProblem, QPResult, make_solver


class ReferenceNMPC(NMPC):
    """The NMPC's first implementation (module docstring); no ``prepare()`` hook."""

    prepare = None      # (the loop sees no preparation: it runs inside compute)

    def __init__(self, *args: object, **kwargs: object) -> None:
        super().__init__(*args, **kwargs)
        s = self.settings.mpc
        self.generic = make_solver(s.solver, eps_abs=s.eps_abs, max_iter=s.max_iter,
                                   max_iter_in=s.max_iter_in, initial_guess=s.initial_guess)
        self.reset()

    def reset(self) -> None:
        super().reset()
        if hasattr(self, "generic"):
            self.generic.reset()
        self._old = None

    def _old_prepare(self, nodes: np.ndarray, inputs: np.ndarray) -> None:
        free, phi, gamma = self.model.condense(nodes, inputs)
        qg = self._qdiag * gamma
        qg[-NX_EXACT:] = self._p_terminal @ gamma[-NX_EXACT:]
        h_uu = 2.0 * (gamma.T @ qg)
        h_uu[self._diag] += self._r2 + 2.0 * self.settings.step_weight
        h_uu = 0.5 * (h_uu + h_uu.T)
        scale = np.sqrt(np.einsum("ij,ij->i", gamma[self._rows], gamma[self._rows]))
        scale[scale == 0.0] = 1.0
        order = self._row_order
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
        self._old = dict(s0=nodes[0].copy(), f0=free, phi=phi, gamma=gamma, grad=2.0 * qg.T,
                         hessian=hessian, chol=cho_factor(h_uu), rows=rows, scale=scale,
                         inputs=u_bar, lb=lb, ub=ub)

    def _old_targets(self, ref: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        xr, ur = self.linear.targets(ref, np.zeros(2), self.linear._ref_past)
        x_target = np.zeros((self.N, NX_EXACT))
        x_target[:, :6] = xr[1:]
        return x_target.ravel(), ur[:-1].ravel()

    def _old_bounds(self, free: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f, scale = free[self._rows], self._old["scale"]
        lo, hi = (-self._xmax - f) / scale, (self._xmax - f) / scale
        if not self.n_slack:
            return lo, hi
        soft, hard = self._soft, ~self._soft
        inf = np.full(int(soft.sum()), np.inf)
        return (np.concatenate([lo[hard], -inf, lo[soft]]),
                np.concatenate([hi[hard], hi[soft], inf]))

    def _old_feedback(self, x0: np.ndarray, ref: np.ndarray):
        t0 = time.perf_counter()
        p = self._old
        free = p["f0"] + p["phi"] @ (x0 - p["s0"])
        x_target, u_target = self._old_targets(ref)
        g = p["grad"] @ (free - x_target) - self._r2 * u_target
        if self.settings.step_weight:
            g -= 2.0 * self.settings.step_weight * p["inputs"]
        if self.settings.mpc.unconstrained_first:
            u = -cho_solve(p["chol"], g)
            xs = free + p["gamma"] @ u
            n_u = self._n_u
            if ((u >= p["lb"][:n_u]).all() and (u <= p["ub"][:n_u]).all()
                    and (np.abs(xs[self._rows]) <= self._xmax).all()):
                z = np.concatenate([u, np.zeros(self.n_slack)])
                result = QPResult(z, "solved", 0, time.perf_counter() - t0,
                                  0.5 * float(g @ u), backend="unconstrained")
                return u.reshape(self.N, NU), xs, "", result
        lo, hi = self._old_bounds(free)
        problem = QPProblem.unchecked(p["hessian"], np.concatenate([g, self._g_slack]),
                                      p["rows"], lo, hi, p["lb"], p["ub"])
        result = self.generic.solve(problem)
        if result.status != "solved" or not result.ok:
            return None, free, f"QP {result.status}", result
        u = result.x[:self._n_u]
        if not (np.abs(u) <= self._u_accept).all():
            return None, free, "QP solution outside the input bounds", result
        u = u.clip(-self._umax, self._umax)
        return u.reshape(self.N, NU), free + p["gamma"] @ u, "", result

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        lin = self.linear
        ref = lin._reference_rows(reference)
        theta = np.asarray(plate_angles, dtype=float).reshape(NU)
        xb = np.asarray(estimate.x, dtype=float).reshape(4)
        spin = 0.0 if self._old is None else float(self._old["s0"][6])
        x0 = np.concatenate([xb, theta, [spin]])
        why, result = "", None
        if not (math.isfinite(x0.sum()) and math.isfinite(ref.sum())):
            why = "non-finite estimate, plate angles or reference"
        else:
            if self._old is None:
                zero = np.zeros((self.N, NU))
                self._old_prepare(self.predict(x0, zero)[:-1], zero)
            u, xs, why, result = self._old_feedback(x0, ref)
            lin._remember_reference(ref)
        self.reference_result = result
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
        plan = np.vstack([x0[None, :6], self._plan_x[:, :6]])
        x_now = np.where(np.isfinite(x0), x0, self._plan_x[0])
        nodes = np.vstack([self.model.step(x_now, rate)[None, :], self._plan_x[1:]])
        inputs = np.vstack([self._plan_u[1:], self._plan_u[-1:]])
        self._old_prepare(nodes, inputs)
        return ControlOutput(plate_angles=new_theta, plate_rates=rate, status=status,
                             iterations=result.iterations if result is not None else 0,
                             solve_time=0.0, plan=plan)
