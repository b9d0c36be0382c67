"""MPC on the platform model: the servo lag and delay, the pivot height, the operating point.

:class:`PlatformMPC` is :class:`stewart.control.controllers.mpc.MPC` (the same cost, bounds, QP,
fallbacks, delay handling and unconstrained-first plan) predicting with
:func:`stewart.control.models.platform.platform_model` instead of eq. 21. Its state is eq. 21's
six states followed by the servo lag's (the actual plate angles and, for a second-order
lag, their rates), which carry no weight and no bound.

**The servo states.** The estimators give the ball state and ``d``; the plate's actual
angles come from the controller's own copy of the servo model, driven by the commands it
was given as ``plate_angles`` (the loop's applied commands, so a command that the IK
refused is not counted): each tick ``s_k = A_ss s_{k-1} + B_new theta_k + B_old
theta_{k-1}`` (and the commands before those for a delay of a tick or more, which also
enter the prediction's initial state;
:func:`stewart.control.models.platform.angle_input_form`), the same numbers as the
platform Kalman filter's (:class:`stewart.control.observers.kalman_platform.PlatformKalmanFilter`),
so that the estimate and the prediction agree.

**The reference.** eq. 21's feed-forward (``reference_velocity="feedforward"``: the plate
angles whose acceleration the preview asks for) does not fit a model with a lag: the
commanded angle must lead the actual one by the lag, and the ball is pushed by the plate's
angular acceleration. ``reference="inversion"`` (the default here) fits the model's own
trajectory to the preview instead: the initial state and inputs ``(xi_0, u_0..u_{N})``
that minimise ``sum |C xi_i - r_i|^2 / sigma_p^2 + |u_i - u_{i-1}|^2 / sigma_u^2`` over the
preview
(and the reference rows of the last ticks, which make node 0 an interior point) under the
model with the tick's ``d``. It is linear in the preview and ``d`` (precomputed matrices),
so the unconstrained plan stays one affine law of the tick's data. On a constant set point
it is the steady state of
:func:`stewart.control.controllers.mpc_prediction.steady_state_maps` (the ball at rest on
the point, the plate at ``-d``).

**Tick time.** The prediction matrices, the Hessian, its inverse and the affine laws are
built at construction. With the C fast paths a tick is two C calls: the servo update and
the tick's extra states (the servo states and the past commands) as one product
(``affine_check`` with the map of :meth:`PlatformMPC._c_servo_update`), then the MPC's
whole unconstrained tick with those states as its tail (``mpc_tick``, or the QP tick's
``mpc_qp_data`` / ``mpc_qp_finish`` when a bound is reached). Without them (or under
``STEWART_PURE_PYTHON=1``) the numpy lines of :meth:`PlatformMPC.compute` and the MPC's
general path do the same arithmetic (tests/test_fastpath.py checks both ways).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace

import numpy as np

from stewart.control.controllers.mpc import MPC, ND, NU, MPCSettings
from stewart.control.fastpath import FAST
from stewart.control.interfaces import ControlOutput, Estimate
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.platform import PlatformModelSettings, angle_input_form, platform_model
from stewart.exceptions import InputError

REFERENCES = ("inversion", "feedforward")
_C_MAX_V = 512             # (the most data values of the C product affine_check: MAX_V)


@dataclass(frozen=True)
class PlatformSettings:
    """What the platform MPC adds to :class:`stewart.control.controllers.mpc.MPCSettings`.

    Attributes:
        model: the prediction model's options (its ``dt``, ``signs`` and ``gravity`` are
            taken from the MPC's settings).
        reference: "inversion" (the model's own trajectory through the preview, module
            docstring) or "feedforward" (eq. 21's, as :class:`stewart.control.controllers.mpc.MPC`
            builds it from ``MPCSettings.reference_velocity``).
        sigma_p: position tolerance of the inversion [m].
        sigma_u: scale of the rate changes from node to node of the inversion [rad/s]
            (the smoothest trajectory through the preview: penalising the rates
            themselves would pull them to zero and the fit to a lagging one).
        extension: nodes beyond the preview that the fit continues the reference over,
            at its last velocity (its end effects fall there).
        history: reference rows of the past ticks the fit starts from (before the first
            tick: the first row, the ball waiting there); with few, the start of the fit
            is loose and its plate angles jump from tick to tick by up to a milliradian.
    """

    model: PlatformModelSettings = field(default_factory=PlatformModelSettings)
    reference: str = "inversion"
    sigma_p: float = 1e-6
    sigma_u: float = 0.1
    extension: int = 0
    history: int = 3

    def __post_init__(self) -> None:
        if not isinstance(self.model, PlatformModelSettings):
            raise InputError(f"PlatformSettings.model = {self.model!r}: allowed a "
                             "PlatformModelSettings")
        if self.reference not in REFERENCES:
            raise InputError(f"PlatformSettings.reference = {self.reference!r}: allowed "
                             f"{REFERENCES}")
        if not (isinstance(self.history, int) and 3 <= self.history <= 100):
            raise InputError(f"PlatformSettings.history = {self.history!r}: allowed an "
                             "int in [3, 100]")
        if not (isinstance(self.extension, int) and 0 <= self.extension <= 200):
            raise InputError(f"PlatformSettings.extension = {self.extension!r}: allowed an "
                             "int in [0, 200]")
        for name in ("sigma_p", "sigma_u"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and np.isfinite(v) and v > 0):
                raise InputError(f"PlatformSettings.{name} = {v!r}: allowed a finite value > 0")


class PlatformMPC(MPC):
    """:class:`stewart.control.controllers.mpc.MPC` on the platform model (module docstring).

    Args:
        settings: the MPC's settings (weights, bounds, horizon, solver).
        platform: :class:`PlatformSettings` (model variant, reference).
    """

    def __init__(self, settings: MPCSettings | None = None,
                 platform: PlatformSettings | None = None) -> None:
        s = settings if settings is not None else MPCSettings()
        p = platform if platform is not None else PlatformSettings()
        if not isinstance(p, PlatformSettings):
            raise InputError(f"platform must be PlatformSettings; got {type(p).__name__}")
        m = p.model
        self.platform = p
        self.platform_model = platform_model(replace(m, dt=s.dt, signs=s.signs,
                                                     gravity=s.gravity))
        form = angle_input_form(self.platform_model)
        ns = self.platform_model.n - 6
        self._servo_A = form.A[4:, 4:]
        self._servo_B = form.B_history[:, 4:]       # (m + 2, n_servo, 2)
        self._n_past = form.history - 1             # commands kept as states (m)
        self._n_servo = ns - 2 * self._n_past
        # The servo update and the tick's extra states in one C product (affine_check):
        # [s_k; theta_{k-1} .. theta_{k-m}] = M [s_{k-1}; theta_k, theta_{k-1}, ...]
        # (the commands newest first), M = [[A_ss, B_0, B_1, ...], [0, the rows that
        # copy the past commands]]: the einsum's products summed in another order (equal
        # to rounding; a copied entry is 1 x v plus zeros, exact).
        n_s, n_hist = self._n_servo, 2 * len(self._servo_B)
        tail_map = np.zeros((ns, n_s + n_hist))
        tail_map[:n_s, :n_s] = self._servo_A
        tail_map[:n_s, n_s:] = np.hstack(list(self._servo_B))
        tail_map[n_s:, n_s + NU:n_s + NU + 2 * self._n_past] = np.eye(2 * self._n_past)
        self._tail_map_t = np.ascontiguousarray(tail_map.T)
        self._tail_limit = np.full(ns, np.inf)
        self._c_servo = FAST is not None and n_s > 0 and n_s + n_hist <= _C_MAX_V
        self._inversion: dict[int, tuple[np.ndarray, np.ndarray]] = {}
        super().__init__(s)
        if (s.unconstrained_first and p.reference == "inversion"
                and p.history not in self._affine):      # (built now, not in a tick)
            self._affine[p.history] = self._affine_maps(p.history, (self.N + 1, NU))

    def _prediction_model(self, s: MPCSettings) -> DiscreteModel:
        return self.platform_model

    # -- the reference --------------------------------------------------------------------

    def _inversion_maps(self, rows: int, k: int) -> tuple[np.ndarray, np.ndarray]:
        """``(Lr, Ld)``: ``[xi_{-k}; u_{-k}..u_{rows-2}] = Lr vec(ref) + Ld d`` (cached).

        ``ref``: the ``k`` past rows and the ``rows - k`` preview rows (rows, 2).
        """
        key = rows * 8 + k
        maps = self._inversion.get(key)
        if maps is not None:
            return maps
        a, b, e, c = self.model.A, self.model.B, self.model.Bd, self.model.C
        p = self.platform
        given = rows
        # Beyond the preview the reference goes on at its last velocity (extension rows,
        # a linear map of the last two): the fit's end effects fall there, not on the
        # horizon's last nodes (whose error the terminal cost would weigh).
        ext = np.zeros((2 * (given + p.extension), 2 * given))
        ext[:2 * given, :2 * given] = np.eye(2 * given)
        for j in range(1, p.extension + 1):
            row = 2 * (given - 1 + j)
            ext[row:row + 2, 2 * (given - 1):2 * given] = (1 + j) * np.eye(2)
            ext[row:row + 2, 2 * (given - 2):2 * (given - 1)] = -j * np.eye(2)
        rows = given + p.extension
        n, steps = a.shape[0], rows - 1
        # outputs y_i = C xi_i, i = 0..steps, as maps of (xi_0, U) and d
        oy_x = np.zeros((2 * rows, n))
        oy_u = np.zeros((2 * rows, 2 * steps))
        oy_d = np.zeros((2 * rows, ND))
        xi_x, xi_u, xi_d = np.eye(n), np.zeros((n, 2 * steps)), np.zeros((n, ND))
        for i in range(rows):
            oy_x[2 * i:2 * i + 2] = c @ xi_x
            oy_u[2 * i:2 * i + 2] = c @ xi_u
            oy_d[2 * i:2 * i + 2] = c @ xi_d
            if i < steps:
                xi_x, xi_u, xi_d = a @ xi_x, a @ xi_u, a @ xi_d + e
                xi_u[:, 2 * i:2 * i + 2] += b
        w_p, w_u = 1.0 / p.sigma_p, 1.0 / p.sigma_u
        # smoothness: the changes of the rate from one node to the next
        diff = (np.eye(2 * steps) - np.eye(2 * steps, k=-2))[2:]
        lhs = np.vstack([w_p * np.hstack([oy_x, oy_u]),
                         np.hstack([np.zeros((2 * steps - 2, n)), w_u * diff])])
        pinv = np.linalg.pinv(lhs, rcond=1e-12)
        cols = pinv[:, :2 * rows] * w_p            # only the output rows have data
        keep = n + 2 * (given - 1)                  # xi_0 and the given nodes' inputs
        maps = ((cols @ ext)[:keep], (-cols @ oy_d)[:keep])
        self._inversion[key] = maps
        return maps

    def targets(self, reference: np.ndarray, d: np.ndarray, past: np.ndarray | None = None
                ) -> tuple[np.ndarray, np.ndarray]:
        """Per-node targets ``(xr (N+1, nx), ur (N+1, 2))``; see the module docstring."""
        if self.platform.reference == "feedforward" or len(reference) < 2:
            return super().targets(reference, d, past)
        k = 0 if past is None else len(past)
        full = reference if not k else np.vstack([past, reference])
        rows = len(full)
        lr, ld = self._inversion_maps(rows, k)
        sol = lr @ full.ravel() + ld @ d
        n = self._nx
        a, b, e = self.model.A, self.model.B, self.model.Bd
        u = sol[n:].reshape(rows - 1, NU)
        xi = sol[:n]
        xs = [xi]
        for i in range(rows - 1):
            xi = a @ xi + b @ u[i] + e @ d
            xs.append(xi)
        xr = np.array(xs[k:])
        ur = np.vstack([u[k:], u[-1:]])
        return xr, ur

    def _remember_reference(self, ref: np.ndarray) -> None:
        """Keep :attr:`PlatformSettings.history` rows (padded with the first row)."""
        if self.platform.reference != "inversion":
            super()._remember_reference(ref)
            return
        past = self._ref_past
        k = self.platform.history
        self._ref_past = (np.repeat(ref[:1], k, axis=0) if past is None
                          else np.concatenate([past[1:], ref[:1]]))

    # -- the servo states -----------------------------------------------------------------

    def reset(self) -> None:
        super().reset()
        self._servo = np.zeros(self._n_servo)
        self._theta_prev: np.ndarray | None = None    # (m + 2, 2): newest first
        self._theta_hist: np.ndarray | None = None    # (the same flat: the C update's)
        self._x0_tail = np.zeros(self._nx - 6)

    @property
    def servo_state(self) -> np.ndarray:
        """The servo lag's states at this tick (actual angles, rates), (n_servo,)."""
        return self._servo.copy()

    @property
    def command_history(self) -> np.ndarray | None:
        """The commands the servo copy was given, newest first, (m + 2, 2) [rad].

        None before the first tick.
        """
        if self._theta_hist is not None:
            return self._theta_hist.reshape(-1, NU).copy()
        return None if self._theta_prev is None else self._theta_prev.copy()

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        theta = np.asarray(plate_angles, dtype=float)
        if self._c_servo:
            self._c_servo_update(theta)
            return super().compute(estimate, reference, plate_angles)
        if theta.shape == (2,) and np.isfinite(theta).all() and self._n_servo:
            if self._theta_prev is None:
                self._theta_prev = np.repeat(theta[None], len(self._servo_B), axis=0)
            else:
                self._theta_prev = np.vstack([theta[None], self._theta_prev[:-1]])
                self._servo = (self._servo_A @ self._servo
                               + np.einsum("jnc,jc->n", self._servo_B, self._theta_prev))
        if self._n_past and self._theta_prev is not None:
            self._x0_tail = np.concatenate([self._servo,
                                            self._theta_prev[1:1 + self._n_past].ravel()])
        elif not self._n_past:
            self._x0_tail = self._servo
        return super().compute(estimate, reference, plate_angles)

    def _c_servo_update(self, theta: np.ndarray) -> None:
        """:meth:`compute`'s servo update in C: the same numbers as its numpy lines."""
        if not (theta.shape == (2,) and math.isfinite(theta[0]) and math.isfinite(theta[1])):
            return                          # (the servos keep what they were given)
        hist = self._theta_hist
        if hist is None:                    # (the first tick: the plate at rest there)
            self._theta_hist = np.tile(theta, len(self._servo_B))
            self._x0_tail = np.concatenate(
                [self._servo, self._theta_hist[NU:NU + 2 * self._n_past]])
            return
        self._theta_hist = hist = np.concatenate((theta, hist[:-NU]))
        tail = np.empty(len(self._tail_limit))
        FAST.affine_check(self._tail_map_t, self._tail_limit, tail, self._servo, hist)
        self._servo, self._x0_tail = tail[:self._n_servo], tail


class PlatformOffsetFreeMPC(PlatformMPC):
    """The offset-free :class:`PlatformMPC`: ``estimate.d`` shifts prediction and target."""

    uses_disturbance = True
