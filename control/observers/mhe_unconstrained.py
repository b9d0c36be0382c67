"""The MHE's unconstrained window: the QP's minimiser without ProxSuite.

The window's Hessian is a constant part ``B`` (noises and measurements) plus the arrival
information (rank 6) minus the measurements of the slots weighted 0 (rank 2 each), so its
minimiser comes from a precomputed ``B^-1`` by the Woodbury identity
(:meth:`UnconstrainedWindow._unconstrained_woodbury`). For a full window with at most two
slots weighted 0 the step is fused further: the window's states are two products with
matrices built at construction and one (6, 6) solve (:meth:`UnconstrainedWindow._fused_maps`,
:meth:`UnconstrainedWindow._fused_tick`, with a C twin ``mhe_fused`` in the control fast
path). When those states keep every bound they are the QP's solution.
"""

from __future__ import annotations

import numpy as np
from scipy.linalg.lapack import dgesv as _dgesv

from stewart.control.observers.support import spd_solve
from stewart.fastpath import FAST


class UnconstrainedWindow:
    """The unconstrained window step (a mixin of the moving horizon estimator).

    Reads the estimator's window matrices built at construction (``_H_noise``, ``_psi``,
    ``_psi_w``, ``_B_inv``, the scaling ``_d0d0``, the ring buffer of the window's rows).
    """

    def _window_inverse(self, r2: np.ndarray) -> np.ndarray | None:
        """``B_r^-1``: the inverse of the window's Hessian without the arrival cost.

        For the measurement weights ``r2`` (2 L,); None when ``B_r`` is singular (cond >=
        1e10: e.g. L = 1, or too few slots weighted 1 to determine the states).
        """
        base = self._H_noise + (self._psi_psi_w if r2.all()
                                else (self._psi.T * r2) @ self._psi_w)
        base = 0.5 * (base + base.T)
        return np.linalg.inv(base) if np.linalg.cond(base) < 1e10 else None

    def _fused_maps(self, mask: int) -> dict[str, np.ndarray] | None:
        """The full window's unconstrained step as matrices of the tick's data.

        For the window whose slots in ``mask`` (bit i: the slot i ticks old) are weighted
        0 and the others 1, the Woodbury step of :meth:`_unconstrained_woodbury` and the
        window's states are linear in ``data = [g0, rows]`` (6 + 4 L,): ``g0 = -D0 P^-1
        xi_bar`` (the arrival cost's gradient) and the window's rows ``(u_{j-1}, y_j)``
        (the known-input response and the measurement residuals; ``u_{-1}`` is not used,
        a slot weighted 0 has ``y = 0`` there and its columns are zero). Only the arrival
        covariance ``P`` changes from tick to tick, through the (6, 6) capacitance
        ``P / (d0 d0^T) + B_r^-1_00`` (``B_r``: the Hessian without the arrival cost for
        these weights). So, with ``v = cap^-1 (W6 data)``::

            traj = Tv v + Ts data,   zeta = Zv v + Zs data

        ``W6`` (6, 6 + 4L), ``Tv`` (6L, 6), ``Ts`` (6L, 6 + 4L); exact (linear algebra on
        the same matrices), tested against the assembled QP. None when ``B_r`` is singular
        (the general path then decides).
        """
        n, L, nz = self._n, self._L, self._nz
        n_rows = 4 * L
        r2 = np.repeat([0.0 if mask >> (L - 1 - j) & 1 else 1.0 for j in range(L)], 2)
        b_inv = self._window_inverse(r2)
        if b_inv is None:
            return None
        if self._rows_maps is None:
            # The known-input response c (6L,) and the residuals y - C c (2L,) as maps of
            # the rows (the same for every pattern).
            gc = np.zeros((n * L, n_rows))
            for j in range(1, L):
                for i in range(j):                # input u_i sits in row i + 1, columns 0:2
                    gc[n * j:n * (j + 1), 4 * (i + 1):4 * (i + 1) + 2] = \
                        self._gamma[j - 1, :, 2 * i:2 * i + 2]
            pick_y = np.zeros((2 * L, n_rows))
            for j in range(L):
                pick_y[2 * j:2 * j + 2, 4 * j + 2:4 * j + 4] = np.eye(2)
            self._rows_maps = gc, pick_y - np.kron(np.eye(L), self.model.C) @ gc
        gc, resid_map = self._rows_maps
        # g = E g0 - Psi_w^T diag(r2) (y - C c): the data's gradient map (nz, 6 + 4L).
        g_map = np.zeros((nz, n + n_rows))
        g_map[:n, :n] = np.eye(n)
        g_map[:, n:] = -(self._psi_w.T * r2) @ resid_map
        w_map = b_inv @ g_map                                  # w = B_r^-1 g
        zv, zs = np.ascontiguousarray(b_inv[:, :n]), -w_map    # zeta = B_r^-1 E v - w
        ts = self._phi_flat @ zs
        ts[:, n:] += gc
        maps = {"W6": np.ascontiguousarray(w_map[:n]), "Tv": self._phi_flat @ zv,
                "Ts": ts, "Zv": zv, "Zs": zs, "B00": b_inv[:n, :n].copy()}
        if FAST is not None:              # (the C step reads the maps transposed)
            for key in ("W6", "Tv", "Ts"):
                maps[key + "t"] = np.ascontiguousarray(maps[key].T)
        return maps

    def _fused_tick(self, f: dict[str, np.ndarray], xi_bar: np.ndarray, P: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray] | None:
        """The full window's states (L, 6) and data, or None when a bound is not kept.

        (Or when a (6, 6) system is singular.) ``f``: :meth:`_fused_maps`.
        """
        L, at = self._L, self._ring_at
        if FAST is not None:               # the same arithmetic in C (stewart_model/fastpath.py)
            traj, data = np.empty(self._n * L), np.empty(self._n + 4 * L)
            try:
                ok = FAST.mhe_fused(P, xi_bar, self._ring[at:at + L], f["W6t"], f["Tvt"],
                                    f["Tst"], f["B00"], self._neg_d0, self._inv_d0d0,
                                    self._bounds_window, traj, data)
            except (TypeError, ValueError):  # (a non-contiguous P, say: numpy below)
                pass
            else:
                return (traj.reshape(L, self._n), data) if ok == 1 else None
        try:
            g0 = spd_solve(P, xi_bar) * self._neg_d0
            data = np.concatenate((g0, self._ring[at:at + L].ravel()))
            v = self._fused_v(f, P, data)
        except np.linalg.LinAlgError:
            return None
        traj = f["Tv"] @ v + f["Ts"] @ data
        if not (np.abs(traj) <= self._bounds_window).all():   # (False for NaN too)
            return None
        return traj.reshape(L, self._n), data

    def _fused_v(self, f: dict[str, np.ndarray], P: np.ndarray, data: np.ndarray
                 ) -> np.ndarray:
        """The fused step's capacitance solve ``v = cap^-1 (W6 data)`` (6,)."""
        return spd_solve(P * self._inv_d0d0 + f["B00"], f["W6"] @ data)

    def _unconstrained_woodbury(self, P: np.ndarray, g: np.ndarray, r: np.ndarray
                                ) -> np.ndarray | None:
        """``-H^-1 g`` without forming H, from the precomputed ``B^-1`` (None if singular).

        ``B`` is the Hessian of the usual window (every slot weighted 1) without the arrival
        cost (noises and measurements; well conditioned in the scaled variables: cond ~
        1.6e3 with the thesis's weights). This window's Hessian is ``B`` plus the arrival
        information on the first slot's columns ``E`` (scaling ``D0``) minus the
        measurements of the slots weighted 0 (``r`` (L,); outliers, missing readings, the
        slots past the data at start-up), rows ``Psi_j`` (2, nz) each::

            H = B + U C U^T,  U = [E, Psi_0^T ...],  C = diag(D0 P^-1 D0, -R^-1, ...)

        so by the Woodbury identity ``H^-1 = B^-1 - B^-1 U (C^-1 + U^T B^-1 U)^-1 U^T B^-1``:
        products with ``B^-1`` and one (6 + 2 m) square solve for m slots weighted 0.
        """
        n = self._n
        w = self._B_inv @ g
        zero = np.flatnonzero(r == 0.0)
        if not zero.size:
            try:
                v = spd_solve(P / self._d0d0 + self._B_inv_00, w[:n])
            except np.linalg.LinAlgError:
                return None
            return self._B_inv_cols @ v - w
        rows = self._psi_slots[zero].reshape(2 * zero.size, self._nz)    # (2m, nz)
        b_rows = self._B_inv @ rows.T                                      # (nz, 2m)
        m2 = rows.shape[0]
        cap = np.empty((n + m2, n + m2))
        cap[:n, :n] = P / self._d0d0 + self._B_inv_00
        cap[:n, n:] = b_rows[:n]
        cap[n:, :n] = b_rows[:n].T
        cap[n:, n:] = rows @ b_rows - np.kron(np.eye(zero.size), self.settings.kalman.R)
        rhs = np.concatenate([w[:n], rows @ w])
        _, _, v, info = _dgesv(cap, rhs)
        if info != 0:
            return None
        return self._B_inv_cols @ v[:n] + b_rows @ v[n:] - w

    @staticmethod
    def _unconstrained(H: np.ndarray, g: np.ndarray) -> np.ndarray | None:
        """The minimiser of ``1/2 z'Hz + g'z`` (H positive definite), None if singular."""
        try:
            return np.linalg.solve(H, -g)
        except np.linalg.LinAlgError:
            return None
