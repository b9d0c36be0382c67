"""Moving horizon estimator (thesis eq. 22) on the augmented ball model, with ProxSuite.

Model, input timing, weights and outlier test are the Kalman filter's
(:mod:`stewart.control.observers.kalman`): ``xi = [x_b, x_b', y_b, y_b', d_beta, d_alpha]``, input
the plate angles held over each tick, output the ball position.

At tick k the window holds the last ``n_w = min(k + 1, L)`` measurements, ticks
``s = k - n_w + 1 .. k``. The QP (condensed: the dynamics are substituted, so there are no
equality constraints) has the decision variables ``z = [xi_s, w_s, ..., w_{s+L-2}]``
(``6 L`` values, 60 for L = 10); the states follow as ``xi_{s+j} = Phi_j z + c_j`` with the
known-input response ``c_j``. It minimises

``|xi_s - xi_bar_s|^2_{P_s^-1} + sum_j r_j |y_j - C xi_j|^2_{R^-1} + sum_j |w_j|^2_{Q^-1}``

subject to the state bounds on every state of the window (section IV-A's
``|x_b| <= 0.09``, ``|x_b'| <= 5``, ``|y_b| <= 0.11``, ``|y_b'| <= 5`` [m, m/s] and
``|d| <= 0.2`` rad). ``r_j`` is 1, or 0 for an outlier or an invalid reading (VI-A: zero
weight replicates a prediction-only step).

Arrival cost: ``xi_bar_s = A xi_hat_{s-1} + B u_{s-1}`` from the MHE's own estimate of
tick ``s - 1``, and ``P_s`` the predicted covariance ``P_{s|s-1}`` of a Kalman filter run
alongside (it skips the same measurements). Unconstrained, this MHE is the Kalman filter
exactly (the prior is then the exact summary of the older data).

Start-up from the first measurement: the horizon grows until L measurements are there (the
first window's arrival cost is the filter's prior). The QP keeps its size: the slots past the
data carry zero measurement weight and no bounds, so their noises are zero at the optimum
and change nothing. The constraint matrix is therefore constant; each tick updates H, g and
the bounds of the one ProxSuite dense QP built at construction, and warm-starts it from the
previous primal solution shifted by one tick.

Variables are scaled (``z = D zeta``, D from the steady-state filter's spreads and
``sqrt(Q)``), so that ``eps_abs`` is in units of standard deviations.

Unconstrained first (``MHESettings.unconstrained_first``, the default): the unconstrained
minimiser comes from a precomputed inverse of the window's constant Hessian part by the
Woodbury identity (the arrival information is a rank-6 update, each slot weighted 0 a
rank-2 downdate); when the window's states it gives keep every bound it is the QP's
solution and ProxSuite is not called (status ``"unconstrained"``). ProxSuite solves the
windows with an active bound. For a full window with at most two slots weighted 0 (nearly
every tick) that step is fused further: the window's states are two products with
matrices built at construction and one (6, 6) solve
(:mod:`stewart.control.observers.mhe_unconstrained`), on the window's inputs and readings
kept in a ring buffer.
"""

from __future__ import annotations

import itertools
import time
from collections import deque

import numpy as np
import proxsuite

from stewart.control.interfaces import Estimate, Measurement, Observer
from stewart.control.observers.kalman import KalmanFilter, steady_state_covariance
from stewart.control.observers.mhe_settings import UNCONSTRAINED, MHESettings, SolverInfo
from stewart.control.observers.mhe_unconstrained import UnconstrainedWindow
from stewart.control.observers.outliers import OutlierGate
from stewart.control.observers.support import check_measurement, spd_solve
from stewart.exceptions import InputError

#: The fused step's maps are built for the windows with at most this many slots weighted
#: 0 (56 patterns for L = 10, 50 kB each; one for L > 12, none for L > 30).
_FUSED_ZEROS = 2
#: The reading kept for a slot weighted 0 (its value does not enter the window's cost).
_ZERO2 = np.zeros(2)
_ZERO2.setflags(write=False)


class MovingHorizonEstimator(UnconstrainedWindow, Observer):
    """Eq. 22 as a condensed, warm-started ProxSuite dense QP (module docstring).

    :attr:`Estimate.solve_time` is the wall time of the whole call (the filter alongside,
    building and solving the QP); :attr:`Estimate.iterations` ProxSuite's iterations; its
    own timings and status are in :attr:`last_info`. The disturbance bound (0.2 rad) is the
    thesis's plate-angle bound, as the offset must stay within what the angles can undo.

    Attributes (read only): :attr:`xi` (6,), the last estimate; :attr:`trajectory`
    (n_w, 6), the window's estimated states; :attr:`last_info` (:class:`SolverInfo`);
    :attr:`kalman`, the filter that propagates the arrival covariance.
    """

    def __init__(self, settings: MHESettings | None = None) -> None:
        self.settings = s = settings or MHESettings()
        self.kalman = KalmanFilter(s.kalman)
        self.model = self.kalman.model
        self.gate = OutlierGate(s.kalman.outliers)
        n, L = 6, s.horizon
        self._n, self._L, self._nz = n, L, n * L
        A, C = self.model.A, self.model.C
        Q, R = s.kalman.Q, s.kalman.R
        self._R_inv = np.linalg.inv(R)
        # Scaling: xi_s by the steady-state predicted spreads, w by sqrt(Q).
        P_ss, _ = steady_state_covariance(self.model, Q, R)
        self._scale = np.concatenate([np.sqrt(np.diag(P_ss)), np.tile(np.sqrt(np.diag(Q)),
                                                                      L - 1)])
        # Phi_j: state of slot j as a function of z (unscaled), stacked (L, 6, nz).
        phi = np.zeros((L, n, self._nz))
        phi[0, :, :n] = np.eye(n)
        for j in range(L - 1):
            phi[j + 1] = A @ phi[j]
            phi[j + 1, :, n * (j + 1):n * (j + 2)] += np.eye(n)
        self._phi = phi * self._scale                 # scaled: xi_j = phi_j zeta + c_j
        self._phi_flat = self._phi.reshape(L * n, self._nz)
        self._psi = (C @ self._phi).reshape(2 * L, self._nz)      # outputs, (2 L, nz)
        self._psi_w = (self._R_inv @ (C @ self._phi)).reshape(2 * L, self._nz)
        self._psi_psi_w = self._psi.T @ self._psi_w
        self._psi_slots = self._psi.reshape(L, 2, self._nz)       # slot j's output rows
        # gamma[j - 1, :, 2 i:2 i + 2] = A^(j - 1 - i) B: slot j's response to input i < j.
        gamma = np.zeros((max(L - 1, 1), n, 2 * max(L - 1, 1)))
        power = np.eye(n)
        powers = []
        for _ in range(L - 1):
            powers.append(power @ self.model.B)
            power = A @ power
        for j in range(1, L):
            for i in range(j):
                gamma[j - 1, :, 2 * i:2 * i + 2] = powers[j - 1 - i]
        self._gamma = gamma
        h_w = np.zeros(self._nz)
        h_w[n:] = np.tile(1.0 / np.diag(Q), L - 1)
        self._H_noise = np.diag(h_w * self._scale**2)
        self._d0d0 = np.outer(self._scale[:n], self._scale[:n])
        # The Hessian without the arrival cost, inverted once for the usual window (None
        # when the window alone does not determine the states, e.g. L = 1).
        self._B_inv = self._window_inverse(np.ones(2 * L))
        if self._B_inv is not None:
            self._B_inv_cols = self._B_inv[:, :n].copy()
            self._B_inv_00 = self._B_inv[:n, :n].copy()
        # The window's rows (u_{j-1}, y_j) for the fused path, twice over (2 L, 4), so that
        # the last L rows are always one contiguous slice: ``_ring[_ring_at:_ring_at + L]``.
        self._ring = np.zeros((2 * L, 4))
        self._ring_at = 0
        self._mask_all = (1 << L) - 1
        self._fused_info = SolverInfo(UNCONSTRAINED, 0, 0.0, 0.0, L, 0, False)
        self._bounds = np.array(s.state_bounds + s.disturbance_bounds)
        # (the fused step's constants, the same for every weight pattern)
        self._neg_d0, self._inv_d0d0 = -self._scale[:n], 1.0 / self._d0d0
        self._bounds_window = np.tile(self._bounds, L)
        # The fused full-window step per pattern of slots weighted 0 (a bit mask, bit i for
        # the slot i ticks old; None: that window's Hessian part is singular), built here
        # for the patterns with at most _FUSED_ZEROS slots weighted 0 (outliers sliding
        # through the window); the other windows take the general path. (Built on first
        # use instead, a pair of outliers cost a build on each of its ten ticks: 1-2 ms.)
        self._fused: dict[int, dict[str, np.ndarray] | None] = {}
        self._rows_maps: tuple[np.ndarray, np.ndarray] | None = None
        self._zero_mask = 0
        if L > 1:
            # (fewer patterns for long windows: their maps grow as L^2, their count as L^2)
            most = _FUSED_ZEROS if L <= 12 else (1 if L <= 30 else 0)
            for zeros in range(most + 1):
                for slots in itertools.combinations(range(L), zeros):
                    mask = sum(1 << i for i in slots)
                    self._fused[mask] = self._fused_maps(mask)
        self._qp = proxsuite.proxqp.dense.QP(self._nz, 0, n * L)
        self._qp.settings.eps_abs = s.eps_abs
        self._qp.settings.eps_rel = 0.0
        self._qp.settings.max_iter = s.max_iter
        self._qp.settings.verbose = False
        self._qp.settings.compute_timings = True
        self._qp_ready = False
        self._started = False
        self._xi = np.zeros(n)
        self._traj = np.zeros((0, n))
        self.last_info: SolverInfo | None = None

    # -- read-only state -----------------------------------------------------------------

    @property
    def xi(self) -> np.ndarray:
        return self._xi.copy()

    @property
    def trajectory(self) -> np.ndarray:
        return self._traj.copy()

    @property
    def arrival(self) -> tuple[np.ndarray, np.ndarray]:
        """The window's arrival cost: prior mean ``xi_bar_s`` (6,) and covariance (6, 6)."""
        xi_bar, P = self._prior[0]
        return xi_bar.copy(), P.copy()

    @property
    def weights(self) -> np.ndarray:
        """Measurement weights of the window's slots, (n_w,): 1, or 0 for a skipped one."""
        return np.array(self._r, dtype=float)

    # -- Observer ------------------------------------------------------------------------

    def reset(self, measurement: Measurement) -> Estimate:
        """Start from the filter's prior and the first measurement (a window of one)."""
        t0 = time.perf_counter()
        y = check_measurement(measurement)
        kf = self.kalman
        kf.reset(Measurement(measurement.t, y, valid=False))   # the prior, no correction
        self.gate.reset()
        L = self._L
        self._y: deque[np.ndarray] = deque(maxlen=L)
        self._r: deque[float] = deque(maxlen=L)
        self._u: deque[np.ndarray] = deque(maxlen=L - 1)
        self._prior: deque[tuple[np.ndarray, np.ndarray]] = deque(maxlen=L)
        self._prior.append((kf.xi, kf.P))
        self._prev = None
        self._ring[:] = 0.0
        self._ring_at = 0
        self._zero_mask = 0
        self._tick = 0
        self._started = True
        outlier = kf._gate_and_correct(y, measurement.valid, self.gate, kf.xi)
        self._new_slot(np.zeros(2), y, measurement.valid and not outlier)
        return self._solve(outlier, t0)

    def update(self, measurement: Measurement, plate_angles: np.ndarray,
               plate_rates: np.ndarray | None = None) -> Estimate:
        """One tick: the angles held since the last tick and the new measurement.

        ``plate_angles``: ``[beta, alpha]`` (2,) [rad]; ``plate_rates`` is not used.
        """
        t0 = time.perf_counter()
        if not self._started:
            raise InputError("MovingHorizonEstimator.update before reset: call "
                             "reset(measurement) first")
        # (the filter's predict, this window's prediction xi_bar = A xi + B u, the gate on
        # it and the filter's correction: one call, in C when the fast paths are built)
        kf = self.kalman
        outlier, u, y, xi_bar, P_pred = kf.gated_step(plate_angles, measurement, self.gate,
                                                      self._xi)
        self._u.append(u)
        self._prior.append((xi_bar, P_pred))     # (the arrival cost: predicted, not corrected)
        self._tick += 1
        self._new_slot(u, y, measurement.valid and not outlier)
        return self._solve(outlier, t0)

    def _new_slot(self, u: np.ndarray, y: np.ndarray, weighted: bool) -> None:
        """The window's new slot: input held ``u_{k-1}`` (2,), reading ``y_k`` (2,), weight.

        ``weighted``: 1, or 0 if skipped. Into the general path's deques and, as the row
        ``(u_{k-1}, y_k)`` (4,), both copies of the fused path's ring. A slot weighted 0
        stores ``y = 0`` (its reading may be NaN; its value does not enter the window's
        cost, its columns in the fused maps are zero) and sets bit 0 of the zero-weight
        mask.
        """
        self._y.append(y if weighted else _ZERO2)
        self._r.append(1.0 if weighted else 0.0)
        i, ring = self._ring_at, self._ring
        ring[i, :2] = u
        ring[i, 2:] = y if weighted else 0.0
        ring[i + self._L] = ring[i]
        self._ring_at = i + 1 if i + 1 < self._L else 0
        self._zero_mask = ((self._zero_mask << 1) | (not weighted)) & self._mask_all

    # -- internals -----------------------------------------------------------------------

    def _solve(self, outlier: bool, t0: float) -> Estimate:
        n, L, nz = self._n, self._L, self._nz
        n_w = len(self._y)
        start = self._tick - n_w + 1                 # tick of the window's first slot
        xi_bar, P = self._prior[0]
        maps = self._fused.get(self._zero_mask) if n_w == L else None
        if maps is not None and self.settings.unconstrained_first:
            fused = self._fused_tick(maps, xi_bar, P)
            if fused is not None:
                traj, data = fused
                self._traj = traj
                self._xi = traj[-1].copy()
                self._prev = (start, None, (maps, P, data))
                self.last_info = self._fused_info    # (frozen: the same every such tick)
                return Estimate(x=self._xi[:4].copy(), d=self._xi[4:].copy(),
                                outlier=outlier, solve_time=time.perf_counter() - t0,
                                iterations=0)
        # Known-input response c_j of the window's slots: c_{j+1} = A c_j + B u_j, c_0 = 0,
        # as one product with the stacked impulse responses (slot j, input i < j).
        c = np.zeros((L, n))
        if n_w > 1:
            held = self._u if len(self._u) == n_w - 1 else list(self._u)[-(n_w - 1):]
            inputs = np.concatenate(held)                                 # (2 (n_w - 1),)
            c[1:n_w] = (self._gamma[:n_w - 1, :, :inputs.size] @ inputs)
        r = np.zeros(L)
        r[:n_w] = self._r
        y = np.zeros((L, 2))
        y[:n_w] = np.asarray(self._y)
        resid = y - c @ self.model.C.T                                   # (L, 2)
        # Cost: prior + weighted measurements + process noise (scaled variables).
        d0 = self._scale[:n]
        r2 = np.repeat(r, 2)
        g = np.zeros(nz)
        g[:n] = -d0 * spd_solve(P, xi_bar)
        g -= (resid.ravel() * r2) @ self._psi_w
        H, zeta = None, None
        if self.settings.unconstrained_first:
            if self._B_inv is not None:
                zeta = self._unconstrained_woodbury(P, g, r)
            else:
                H = self._hessian(P, r2)
                zeta = self._unconstrained(H, g)
            if zeta is not None:
                traj = (self._phi_flat[:n * n_w] @ zeta).reshape(n_w, n) + c[:n_w]
                if not (np.abs(traj) <= self._bounds).all():      # (False for NaN too)
                    zeta = None
        if zeta is not None:          # the QP's solution: no bound is active
            status, iterations, setup_time, solve_time, solved = UNCONSTRAINED, 0, 0.0, \
                0.0, True
        else:
            if H is None:
                H = self._hessian(P, r2)
            lo = np.full((L, n), -np.inf)
            hi = np.full((L, n), np.inf)
            lo[:n_w] = -self._bounds - c[:n_w]
            hi[:n_w] = self._bounds - c[:n_w]
            qp = self._qp
            if not self._qp_ready:
                qp.init(H, g, None, None, self._phi_flat, lo.ravel(), hi.ravel())
                self._qp_ready = True
            else:
                qp.update(H=H, g=g, l=lo.ravel(), u=hi.ravel())
            x0, z0 = self._warm_start(start, xi_bar)
            if x0 is None:
                qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.NO_INITIAL_GUESS
                qp.solve()
            else:
                qp.settings.initial_guess = proxsuite.proxqp.InitialGuess.WARM_START
                qp.solve(x0, None, z0)
            info = qp.results.info
            status, iterations = info.status.name, int(info.iter)
            setup_time, solve_time = info.setup_time * 1e-6, info.solve_time * 1e-6
            solved = info.status == proxsuite.proxqp.QPSolverOutput.PROXQP_SOLVED
            zeta = np.array(qp.results.x)
            traj = (self._phi_flat[:n * n_w] @ zeta).reshape(n_w, n) + c[:n_w]
        if solved and (status == UNCONSTRAINED or np.isfinite(traj).all()):
            self._traj = traj
            self._xi = traj[-1].copy()
            self._prev = (start, zeta, None)
            active = (0 if status == UNCONSTRAINED else   # (inside every bound, checked)
                      int(np.sum(np.abs(traj) >= self._bounds * (1.0 - 1e-6))))
        else:
            self._xi = np.clip(self.kalman.xi, -self._bounds, self._bounds)
            self._traj = np.vstack([self._traj, self._xi])[-n_w:]
            self._prev = None
            active = 0
        self.last_info = SolverInfo(status, iterations, setup_time, solve_time, n_w, active,
                                    not solved)
        return Estimate(x=self._xi[:4].copy(), d=self._xi[4:].copy(), outlier=outlier,
                        solve_time=time.perf_counter() - t0, iterations=iterations)

    def _hessian(self, P: np.ndarray, r2: np.ndarray) -> np.ndarray:
        """The window's Hessian (nz, nz).

        For the arrival covariance ``P`` (6, 6) and the measurement weights ``r2`` (2 L,).
        """
        n = self._n
        H = self._H_noise.copy()
        H[:n, :n] += np.linalg.inv(P) * self._d0d0
        # (every slot weighted 1, the usual case: the product is cached, bit for bit)
        H += self._psi_psi_w if r2.all() else (self._psi.T * r2) @ self._psi_w
        return 0.5 * (H + H.T)

    def _warm_start(self, start: int, xi_bar: np.ndarray
                    ) -> tuple[np.ndarray | None, np.ndarray | None]:
        """The previous primal solution, shifted by one tick when the window slid.

        The duals start at zero: ProxSuite 0.8 warm-started with the shifted duals too
        stopped at points it declared solved that were not optimal (objective 4e-2 above
        the optimum, the estimate off by 2 mm/s) when bounds were active.
        """
        if not self.settings.warm_start or self._prev is None:
            return None, None
        old_start, zeta, fused = self._prev
        if zeta is None:            # a fused tick: the minimiser from its data
            f, P, data = fused
            zeta = f["Zv"] @ self._fused_v(f, P, data) + f["Zs"] @ data
        dual = np.zeros(self._n * self._L)
        if start == old_start:                       # growing horizon: same slots
            return zeta, dual
        if start != old_start + 1:
            return None, None
        n, L = self._n, self._L
        z = np.zeros_like(zeta)
        # new xi_s = old xi_{s+1} (scaled), the noises shift left, the last one is zero
        z[:n] = (self._traj[1] if L > 1 else xi_bar) / self._scale[:n]
        z[n:n * (L - 1)] = zeta[2 * n:]
        return z, dual
