"""The condensed MPC's quadratic program: cost, state rows, bounds and the tick's problem.

Condensed formulation: the decision variable is ``U = [u_0, ..., u_{N-1}]`` (2N) and the
states are ``X = Sx x_0 + Su U + Sd d``. The Hessian ``H = 2 (Su' Qbar Su + Rbar)`` is fixed;
each tick changes the linear term and the bounds. The state bounds are the rows of ``Su``
with finite bounds, every row divided by its norm; the ball-state rows may be soft (a slack
per state, two one-sided rows each). :class:`CondensedQP` builds these parts once
(:meth:`CondensedQP._assemble_qp`) and the tick's :class:`stewart.control.qp.QPProblem`
(:meth:`CondensedQP.build_problem`); :class:`stewart.control.controllers.mpc.MPC` mixes it in.
"""

from __future__ import annotations

import numpy as np

from stewart.control.controllers.mpc_settings import ANGLES, BALL_STATES, ND, NU, NX, MPCSettings
from stewart.control.fastpath import FAST
from stewart.control.qp import QPProblem, QPResult, QPSolver, make_solver

_NO_PAST = np.zeros(0)                     # (an empty reference history for the C call)
#: ``consts`` of the C assembly (``mpc_qp_data``) for a given ``x0``: no delay, no clip.
_GIVEN_X0 = np.array([0.0, 0.0, np.inf])
_NO_RATE = np.zeros(NU)                    # (the sent rate, unused without the delay)


def tick_data(x0: np.ndarray, d: np.ndarray, reference: np.ndarray,
              past: np.ndarray | None) -> np.ndarray:
    """The tick's data as one vector ``[x0, d, past, reference]`` (the linear maps' input)."""
    if past is None or not len(past):
        return np.concatenate([x0, d, reference.ravel()])
    return np.concatenate([x0, d, past.ravel(), reference.ravel()])


class CondensedQP:
    """The QP of a condensed MPC (a mixin of :class:`stewart.control.controllers.mpc.MPC`).

    Reads the MPC's ``N``, ``P``, ``Q``, ``R``, ``Sx``, ``Su``, ``Sd`` and ``settings``;
    sets the Hessian ``_H``, the constraint rows ``_C`` with their scale, the bounds and
    the backend ``solver``.
    """

    def _assemble_qp(self, s: MPCSettings, nx: int) -> None:
        """The QP's fixed parts from the prediction matrices: Hessian, rows, bounds, solver."""
        n_steps = self.N
        qbar = np.zeros((n_steps * nx, n_steps * nx))
        for i in range(n_steps):
            w = self.P if i == n_steps - 1 else self.Q
            qbar[i * nx:(i + 1) * nx, i * nx:(i + 1) * nx] = w
        rbar = np.kron(np.eye(n_steps), self.R)
        h = 2.0 * (self.Su.T @ qbar @ self.Su + rbar)
        self._H = 0.5 * (h + h.T)
        # The unconstrained minimiser U = -H^-1 g (H is positive definite: R > 0).
        self._H_inv = np.linalg.inv(self._H)
        self._H_uu = self._H.copy()
        self._F = 2.0 * self.Su.T @ qbar           # g = F (free - Xref) - 2 Rbar Uref
        self._Gx = self._F @ self.Sx
        self._Gd = self._F @ self.Sd
        self._R2 = 2.0 * rbar
        # State constraints on x_1..x_N: rows of Su with finite bounds, normalised.
        xmax = np.tile(np.concatenate([s.state_bound, np.full(nx - NX, np.inf)]), n_steps)
        rows = np.flatnonzero(np.isfinite(xmax)) if s.state_constraints else np.zeros(0, int)
        self._rows = rows
        self._rows_all = len(rows) == len(xmax)         # every state bounded: no gather
        self._xmax_rows = xmax[rows]
        c = self.Su[rows]
        scale = np.linalg.norm(c, axis=1) if s.normalise_rows else np.ones(len(rows))
        scale[scale == 0.0] = 1.0
        self._row_scale = scale
        c = c / scale[:, None]
        self._umax = np.asarray(s.input_bound)
        n_u = NU * n_steps
        # Soft ball-state rows: -xmax - s_j <= x_ij <= xmax + s_j, as two one-sided rows
        # each, with the slack s_j (j = the state) in the same normalised units.
        component = rows % nx
        soft = (np.isin(component, BALL_STATES) if s.soft_state_bounds
                else np.zeros(len(rows), bool))
        self._soft = soft
        self.n_slack = len(BALL_STATES) if np.any(soft) else 0
        n_z = n_u + self.n_slack
        self.n_z = n_z
        if self.n_slack:
            slack_cols = np.zeros((len(rows), self.n_slack))
            slack_cols[np.flatnonzero(soft), np.searchsorted(BALL_STATES,
                                                             component[soft])] = (
                1.0 / scale[soft])
            hard = ~soft
            self._C = np.vstack([
                np.hstack([c[hard], np.zeros((int(hard.sum()), self.n_slack))]),
                np.hstack([c[soft], -slack_cols[soft]]),      # upper: C U - s <= hi
                np.hstack([c[soft], slack_cols[soft]]),       # lower: C U + s >= lo
            ])
            h_full = np.zeros((n_z, n_z))
            h_full[:n_u, :n_u] = self._H
            h_full[n_u:, n_u:] = 2.0 * s.slack_quadratic * np.eye(self.n_slack)
            self._H = h_full
            self._g_slack = np.full(self.n_slack, s.slack_linear)
        else:
            self._C = c
            self._g_slack = np.zeros(0)
        self._lb = np.concatenate([-np.tile(self._umax, n_steps), np.zeros(self.n_slack)])
        self._ub = np.concatenate([np.tile(self._umax, n_steps),
                                   np.full(self.n_slack, np.inf)])
        self._amax = np.asarray(s.state_bound)[list(ANGLES)]
        self._umax_all = np.tile(self._umax, n_steps)
        self._umax_list, self._amax_list = self._umax.tolist(), self._amax.tolist()
        # (_check: a solution's rates within the bounds to the backend's accuracy)
        self._u_accept = self._umax_all * (1.0 + 1e-3) + 10 * s.eps_abs
        self._row_reach = np.abs(self._C[:, :n_u]) @ self._umax_all   # see needed_rows
        self._n_u = n_u
        x_limit = np.full(nx * n_steps, np.inf)
        x_limit[rows] = self._xmax_rows
        self._ux_limit = np.concatenate([self._umax_all, x_limit])
        self.solver: QPSolver = make_solver(s.solver, eps_abs=s.eps_abs, max_iter=s.max_iter,
                                            max_iter_in=s.max_iter_in,
                                            initial_guess=s.initial_guess)
        # The general rows' bounds as constants minus one product with [x0; d]:
        # lo = lo_c - W [x0; d], hi = hi_c - W [x0; d] (W: the rows of [Sx Sd] divided by
        # their scale, in the order of _C; inf where a soft row has one side only).
        lo_c, hi_c = -self._xmax_rows / scale, self._xmax_rows / scale
        w = np.hstack([self.Sx, self.Sd])[rows] / scale[:, None]
        if self.n_slack:
            soft, hard = self._soft, ~self._soft
            inf = np.full(int(soft.sum()), np.inf)
            lo_c = np.concatenate([lo_c[hard], -inf, lo_c[soft]])
            hi_c = np.concatenate([hi_c[hard], hi_c[soft], inf])
            w = np.vstack([w[hard], w[soft], w[soft]])
        self._row_bounds = (lo_c, hi_c, w)
        self._gradient_maps: dict[int, np.ndarray] = {}
        # (the same maps for the C assembly: W transposed, G transposed with zero slack
        # columns, and the linear term's constant part)
        self._row_map_t = np.ascontiguousarray(w.T)
        self._g0 = np.concatenate([np.zeros(n_u), self._g_slack])
        self._gradient_maps_t: dict[int, np.ndarray] = {}
        self._c_assembly = FAST is not None and len(rows) > 0     # (tick_problem in C)

    def build_problem(self, x0: np.ndarray, d: np.ndarray, xr: np.ndarray, ur: np.ndarray
                      ) -> QPProblem:
        """The condensed QP for the initial state ``x0``, disturbance ``d`` and targets."""
        free = self.Sx @ x0 + self.Sd @ d
        g = np.concatenate([self._gradient(x0, d, xr, ur), self._g_slack])
        if len(self._rows):
            f = free[self._rows]
            lo = (-self._xmax_rows - f) / self._row_scale
            hi = (self._xmax_rows - f) / self._row_scale
            if self.n_slack:
                soft, hard = self._soft, ~self._soft
                n_soft = int(soft.sum())
                inf = np.full(n_soft, np.inf)
                lo = np.concatenate([lo[hard], -inf, lo[soft]])
                hi = np.concatenate([hi[hard], hi[soft], inf])
            return QPProblem(self._H, g, C=self._C, l=lo, u=hi, lb=self._lb, ub=self._ub)
        return QPProblem(self._H, g, lb=self._lb, ub=self._ub)

    def tick_problem(self, x0: np.ndarray, d: np.ndarray, reference: np.ndarray,
                     past: np.ndarray | None) -> QPProblem:
        """:meth:`build_problem` for the targets of ``reference`` (N+1, 2) and ``past``.

        The same QP in two products: the linear term is linear in the tick's data
        ``v = [x0, d, past, reference]`` (the affine law's, :meth:`_affine_data`), so
        ``g = G v`` with ``G`` found once per ``len(past)`` by feeding the unit vectors
        through :meth:`targets` and :meth:`_gradient` (exact: every step is linear); the
        rows' bounds are constants minus one product with ``[x0, d]``.
        """
        k = 0 if past is None else len(past)
        if self._c_assembly:                    # the same in C (control/_fastpath.c)
            problem = self._c_tick_problem(x0, d, reference, past, k)
            if problem is not None:
                return problem
        gmap = self._gradient_maps.get(k)
        if gmap is None:
            gmap = self._gradient_maps[k] = self._gradient_map(k, reference.shape)
        v = tick_data(x0, d, reference, past)
        n_u = self._n_u
        g = np.empty(self.n_z)
        np.matmul(gmap, v, out=g[:n_u])
        g[n_u:] = self._g_slack
        if not len(self._rows):
            return QPProblem.unchecked(self._H, g, lb=self._lb, ub=self._ub)
        lo_c, hi_c, w = self._row_bounds
        f = w @ v[:self._nx + ND]
        # (the MPC's own arrays, shapes fixed at construction: no checks but the numbers')
        return QPProblem.unchecked(self._H, g, self._C, lo_c - f, hi_c - f, self._lb,
                                   self._ub)

    def _c_tick_problem(self, x0: np.ndarray, d: np.ndarray, reference: np.ndarray,
                        past: np.ndarray | None, k: int) -> QPProblem | None:
        """:meth:`tick_problem` in one C call (``mpc_qp_data``), or None for numpy.

        None when an argument is not a C-contiguous float64 array or a number is not
        finite (numpy then builds the problem and the backend reports it).
        """
        m = len(self._C)
        g, lo, hi, x0_out = np.empty(self.n_z), np.empty(m), np.empty(m), np.empty(len(x0))
        lo_c, hi_c, _ = self._row_bounds
        try:
            status = FAST.mpc_qp_data(
                self._gradient_map_t(k, reference.shape), self._g0, self._row_map_t, lo_c,
                hi_c, *self._model_c, x0[:4], x0[NX:], d, x0[4:NX], _NO_RATE,
                _NO_PAST if past is None else past, reference, _GIVEN_X0, x0_out, g, lo, hi)
        except (TypeError, ValueError):
            return None
        if status != 1:
            return None
        return QPProblem.unchecked(self._H, g, self._C, lo, hi, self._lb, self._ub)

    def _gradient_map_t(self, k: int, ref_shape: tuple[int, ...]) -> np.ndarray:
        """``G^T`` with zero columns for the slacks (size, n_z), C-contiguous (cached)."""
        gt = self._gradient_maps_t.get(k)
        if gt is None:
            gmap = self._gradient_maps.get(k)
            if gmap is None:
                gmap = self._gradient_maps[k] = self._gradient_map(k, ref_shape)
            gt = np.zeros((gmap.shape[1], self.n_z))
            gt[:, :self._n_u] = gmap.T
            self._gradient_maps_t[k] = gt
        return gt

    def _gradient_map(self, k: int, ref_shape: tuple[int, ...]) -> np.ndarray:
        """``G`` (2N, size) with ``g = G [x0, d, past, reference]`` (see :meth:`tick_problem`)."""
        nx, nd = self._nx, ND
        size = nx + nd + 2 * k + int(np.prod(ref_shape))
        gmap = np.zeros((self._n_u, size))
        for i in range(size):
            v = np.zeros(size)
            v[i] = 1.0
            past = v[nx + nd:nx + nd + 2 * k].reshape(k, 2) if k else None
            xr, ur = self.targets(v[nx + nd + 2 * k:].reshape(ref_shape), v[nx:nx + nd], past)
            gmap[:, i] = self._gradient(v[:nx], v[nx:nx + nd], xr, ur)
        return gmap

    def _gradient(self, x0: np.ndarray, d: np.ndarray, xr: np.ndarray, ur: np.ndarray
                  ) -> np.ndarray:
        """The QP's linear term in the rates ``U`` (2N,)."""
        return (self._Gx @ x0 + self._Gd @ d - self._F @ xr[1:].ravel()
                - self._R2 @ ur[:-1].ravel())

    def needed_rows(self, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
        """Which state rows (bool per row of the QP's ``C``) some input can violate.

        For the rows' bounds ``lo``, ``hi`` of this tick: a row whose rate part ``c``
        reaches at most ``|c| . u_max`` over the input box (and whose slack, if it has
        one, is >= 0) cannot leave ``[lo, hi]`` when ``|c| . u_max`` lies inside; it is
        redundant.
        """
        return (lo > -self._row_reach) | (hi < self._row_reach)

    def within_bounds(self, u: np.ndarray, x: np.ndarray) -> bool:
        """Whether rates ``u`` (2N,) and states ``x`` (6N,) keep every bound, slacks at 0."""
        if not (np.abs(u) <= self._umax_all).all():
            return False
        return bool((np.abs(x if self._rows_all else x[self._rows]) <= self._xmax_rows).all())

    def state_slack(self, z: np.ndarray) -> np.ndarray:
        """The ball-state slacks ``[s_x, s_x', s_y, s_y']`` in a QP solution ``z`` (4,).

        (Zeros when the bounds are hard.) A positive slack: the plan leaves the bounds.
        """
        if not self.n_slack:
            return np.zeros(len(BALL_STATES))
        return z[NU * self.N:self.n_z].copy()

    def inputs_of(self, z: np.ndarray) -> np.ndarray:
        """The plan ``u_0..u_{N-1}`` (N, 2) in a QP solution ``z``."""
        return z[:NU * self.N].reshape(self.N, NU)

    def _check(self, result: QPResult) -> tuple[np.ndarray | None, str]:
        """The plan of an acceptable solution, or None and the reason."""
        if result.status != "solved":
            return None, f"QP {result.status}"
        if not result.ok:
            return None, "QP returned a non-finite solution"
        u = result.x[:self._n_u]
        if not (np.abs(u) <= self._u_accept).all():
            return None, "QP solution outside the input bounds"
        return u.clip(-self._umax_all, self._umax_all).reshape(self.N, NU), ""
