"""The unconstrained-first MPC tick: the QP's minimiser as one affine law of the tick's data.

Without active constraints the minimiser ``U = -H^-1 g`` of the condensed QP is linear in
the tick's data (``x0``, ``d``, the reference history and preview), so
:meth:`AffineLaw.affine_plan` gives the plan and its states as two matrix products with
matrices built once. When that plan keeps every bound with the slacks at zero it is the
QP's solution (KKT with zero multipliers) and the backend is not called
(``QPResult.backend == "unconstrained"``). :class:`AffineLaw` is a mixin of
:class:`stewart.control.controllers.mpc.MPC`; its bound test has a C twin
(``affine_check`` of the control fast path).
"""

from __future__ import annotations

import time
from collections.abc import Callable

import numpy as np

from stewart.control.controllers.mpc_qp import tick_data
from stewart.control.controllers.mpc_settings import ND, NU
from stewart.control.fastpath import FAST
from stewart.control.qp import QPResult


class AffineLaw:
    """The affine law of the unconstrained MPC (a mixin of the condensed MPC).

    Reads the MPC's ``N``, ``Sx``, ``Su``, ``Sd``, its QP's ``_H_inv``, ``_H_uu`` and
    ``_ux_limit`` (:class:`stewart.control.controllers.mpc_qp.CondensedQP`) and its
    :meth:`targets`; keeps the maps per reference-history length in ``_affine``.
    """

    def unconstrained_plan(self, x0: np.ndarray, d: np.ndarray, xr: np.ndarray,
                           ur: np.ndarray) -> tuple[np.ndarray, np.ndarray, float]:
        """The minimiser of the QP's cost without its constraints (slacks at zero).

        Returns the rates ``U`` (2N,), the predicted states ``x_1..x_N`` stacked (6N,) and
        the objective ``1/2 U'HU + g'U`` (the QP's, at zero slacks).
        """
        g = self._gradient(x0, d, xr, ur)
        u = -(self._H_inv @ g)
        return u, self.Sx @ x0 + self.Sd @ d + self.Su @ u, 0.5 * float(g @ u)

    def affine_plan(self, x0: np.ndarray, d: np.ndarray, reference: np.ndarray,
                    past: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """:meth:`unconstrained_plan` as one affine law of the tick's data.

        Without active constraints the MPC is linear in ``(x0, d, past, reference)``
        (``past``: the reference rows of the last ticks that :meth:`targets` takes), so
        the rates ``U`` (2N,) and the states ``x_1..x_N`` (6N,) are two matrix products;
        the matrices are found once per ``len(past)`` by feeding the unit vectors through
        :meth:`targets` and :meth:`unconstrained_plan` (exact: every step is linear).
        """
        maps, v = self._affine_data(x0, d, reference, past)
        return maps[0] @ v, maps[1] @ v

    def _affine_data(self, x0: np.ndarray, d: np.ndarray, reference: np.ndarray,
                     past: np.ndarray | None) -> tuple[tuple[np.ndarray, ...], np.ndarray]:
        """The affine law's maps (:meth:`_affine_maps`) for this history and its data."""
        k = 0 if past is None else len(past)
        maps = self._affine.get(k)
        if maps is None:
            maps = self._affine[k] = self._affine_maps(k, reference.shape)
        return maps, tick_data(x0, d, reference, past)

    def _affine_maps(self, k: int, ref_shape: tuple[int, ...]
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``(m_u, m_x, m_ux, m_ux^T)``: rates, states, both stacked, transposed.

        (The stacked map gives both in one product; the C fast path reads it transposed.)
        """
        n_ref = int(np.prod(ref_shape))
        nx = self._nx
        size = nx + ND + 2 * k + n_ref
        m_u, m_x = np.zeros((NU * self.N, size)), np.zeros((nx * self.N, size))
        for i in range(size):
            v = np.zeros(size)
            v[i] = 1.0
            x0, d = v[:nx], v[nx:nx + ND]
            past = v[nx + ND:nx + ND + 2 * k].reshape(k, 2) if k else None
            xr, ur = self.targets(v[nx + ND + 2 * k:].reshape(ref_shape), d, past)
            m_u[:, i], m_x[:, i], _ = self.unconstrained_plan(x0, d, xr, ur)
        m_ux = np.vstack([m_u, m_x])
        return m_u, m_x, m_ux, np.ascontiguousarray(m_ux.T)

    def _affine_within_bounds(self, x0: np.ndarray, d: np.ndarray, ref: np.ndarray,
                              past: np.ndarray | None) -> np.ndarray | None:
        """The affine law's rates and states stacked (2N + 6N,), or None off a bound.

        Rates and states in one product, checked against one limit vector (the test of
        :meth:`within_bounds`, with inf for the states without a bound).
        """
        maps = self._affine.get(0 if past is None else len(past))
        if FAST is not None and maps is not None:   # the same in C (control/_fastpath.c)
            ux = np.empty(self._ux_limit.size)
            parts = (x0, d, ref) if past is None else (x0, d, past, ref)
            try:
                keep = FAST.affine_check(maps[3], self._ux_limit, ux, *parts)
            except (TypeError, ValueError):      # (a non-contiguous reference: numpy below)
                pass
            else:
                return ux if keep else None
        maps, v = self._affine_data(x0, d, ref, past)
        ux = maps[2] @ v
        return ux if (np.abs(ux) <= self._ux_limit).all() else None   # (None for NaN too)

    def _unconstrained_tick(self, x0: np.ndarray, d: np.ndarray, ref: np.ndarray, n: int,
                            t0: float, c0: float,
                            keeps: Callable[[np.ndarray], bool] | None = None
                            ) -> tuple[np.ndarray, str, QPResult] | None:
        """The tick's plan without the backend, or None when it would leave a bound.

        The affine law's plan, kept when it satisfies every bound and ``keeps(U)`` (a
        subclass's further rows, slacks at zero); ``n``: the QP's variables.
        """
        ux = self._affine_within_bounds(x0, d, ref, self._ref_past)
        if ux is None:
            return None
        u, x = ux[:self._n_u], ux[self._n_u:]
        if keeps is not None and not keeps(u):
            return None
        self._fast_states = x
        return u.reshape(self.N, NU), "", self._unconstrained_result(
            u, n, time.perf_counter() - t0, time.thread_time() - c0)

    def _unconstrained_result(self, u: np.ndarray, n: int, elapsed: float, cpu: float
                              ) -> QPResult:
        """The QP result of an unconstrained minimiser that kept every bound (n values).

        Its objective ``1/2 U'HU + g'U`` is ``-1/2 U'HU`` (``g = -HU`` at the minimiser);
        ``elapsed``, ``cpu``: its wall and thread CPU time [s].
        """
        z = np.zeros(n)
        z[:u.size] = u
        objective = -0.5 * float(u @ (self._H_uu @ u))
        return QPResult(z, "solved", 0, elapsed, objective, backend="unconstrained",
                        cpu_time=cpu)
