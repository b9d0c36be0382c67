"""A prediction model that knows the platform: servo lag and delay, pivot height, operating point.

Eq. 21 (the thesis's MPC model) takes the plate angle as the integral of the commanded rate
and the ball as rolling on a plate that turns about the ball's own contact point. On this
platform neither holds. The model-mismatch study (``stewart study mismatch``) ranks what
that costs over the MPC's 0.1 s horizon: the servo dynamics and delay first (8 mm), then
the plate's rotation about a point below the ball (the ball centre sits ``h = 35 mm`` above
the plate frame origin, about 5 mm), the rest below 1 mm. :func:`platform_model` adds them,
each an option of :class:`PlatformModelSettings`:

1. **servo lag and delay** (``lag``, a :class:`stewart.control.models.servo_lag.ServoLag`,
identified
   from the full model by :mod:`stewart.validation.identification`): the actual plate angle
   ``theta_a`` follows the servo input ``v`` by a first- or second-order lag. The servos
   take angle set points: the command ``theta_c`` computed at tick k reaches them as a
   step ``tau_d`` later, so over a tick ``v = theta_c,k`` on ``[0, tau_d)`` and
   ``theta_c,k + Ts u_k`` on ``[tau_d, Ts)``. That is discretised exactly (two
   zero-order-hold pieces). A delay of a tick or more, ``tau_d = m Ts + d'``, keeps the
   ``m`` commands before ``theta_c`` as states (a shift register): the servos then see the
   command of ``m`` ticks before on ``[0, d')`` and that of ``m - 1`` ticks before after
   it.
2. **pivot height** (``transport_height``, ``h_eff = h + 2/5 r`` [m], 43 mm here; 0: eq.
   21): the exact reduced model's transport terms. Linearised, ``x_b'' = 5/7 g theta -
   5/7 h_eff theta''`` (x with beta; y with alpha and the opposite signs): every plate
   move pushes the ball. In the coordinates ``z = x_b + 5/7 (h_eff/g) k theta`` (``k`` the
   signed gain of eq. 21) the transport term vanishes, ``z'' = k theta``: the model is
   built in ``z`` and mapped back, ``x_b = z - c theta_a``, ``x_b' = z' - c theta_a'``.
3. **compliance** (``compliance`` = kappa [rad/m]): under the ball's weight the servos'
   position loops (and their deadband) give way, and the plate tilts towards the ball by
   about ``kappa`` per metre of ball position (``beta += kappa x_b``, ``alpha -= kappa
   y_b``): a destabilising spring ``5/7 g kappa`` on the ball. Identified from the full
   model's closed-loop responses (:func:`stewart.validation.compliance.identify_compliance`).
4. **operating point** (``operating_point = (beta_0, alpha_0)``): the gravity terms
   ``g sin(beta)`` and ``-g cos(beta) sin(alpha)`` linearised there (gains ``cos beta_0``
   and ``cos beta_0 cos alpha_0``, a cross term ``sin beta_0 sin alpha_0``) instead of at
   zero. (The remainder ``sin(theta_0) - theta_0 cos(theta_0)`` is below 3.4e-4 rad at
   0.1 rad and left to the disturbance estimate.)

State (physical coordinates; the first six are eq. 21's, so that the MPC's weights,
bounds and command handling carry over)::

    x = [x_b, x_b', y_b, y_b', beta_c, alpha_c,  beta_a, alpha_a,  beta_a', alpha_a',
                                                 (lag order >= 1)  (lag order 2)
         beta_c_1, alpha_c_1, ..., beta_c_m, alpha_c_m]
         (the commands of 1..m ticks before: a delay of m whole ticks or more)

``beta_c, alpha_c``: the commanded angles (the integral of the input ``u = [beta_c',
alpha_c']``); ``beta_a, alpha_a``: the plate's actual angles. Order 0 has no actual-angle
states (the plate follows the command; with ``transport_height`` the command moves
within each tick and rests at the ticks, as the reduced plant's quintic moves do, so the
ball velocity at a tick is ``z'``). The disturbance ``d`` adds to the actual angle
(``z'' = k (theta_a + d)``); the output is ``[x_b, y_b]``.

With ``lag = NO_LAG``, ``transport_height = 0`` and the operating point at zero the model
is eq. 21 (:func:`stewart.control.models.thesis.rate_input_model`) to rounding (a test).

:func:`angle_input_form` gives the same model for an observer that takes the commanded
angles as inputs (the commanded angles then leave the state: they are known).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy.linalg import expm

from stewart.ball.base import SIGNS, BallParams, G
from stewart.ball.linear import eq21
from stewart.control.models.discrete import DiscreteModel
from stewart.control.models.servo_lag import NO_LAG, ServoLag
from stewart.control.models.thesis import (
    BALL_OUTPUTS,
    BALL_STATES,
    DISTURBANCES,
    RATE_INPUTS,
    TS_DEFAULT,
)
from stewart.exceptions import InputError
from stewart.params import PlatformParams

#: ``h + 2/5 r`` of the default platform [m]: ball centre 35 mm above the plate frame
#: origin, radius 20 mm (a test checks it against the parameter file).
DEFAULT_TRANSPORT_HEIGHT = 0.043
COMMANDED = ("beta_c", "alpha_c")
ACTUAL = ("beta_a", "alpha_a")
ACTUAL_RATES = ("beta_a_dot", "alpha_a_dot")


def history_names(m: int) -> tuple[str, ...]:
    """Names of the past commands kept for a delay of ``m`` whole ticks (2 m,)."""
    return tuple(f"{axis}_c_{j}" for j in range(1, m + 1) for axis in ("beta", "alpha"))


def transport_height(params: PlatformParams | BallParams) -> float:
    """``h + k r`` [m]: the ball centre's height above the plate's pivot plus ``k r``.

    ``k`` = 2/5 (solid ball): the rolling ball's own inertia adds ``k r`` to the lever of
    the plate's angular acceleration (:func:`stewart.ball.exact.exact_rhs`).
    """
    ball = params if isinstance(params, BallParams) else BallParams.from_platform(params)
    return ball.height + ball.inertia_factor * ball.radius


@dataclass(frozen=True)
class PlatformModelSettings:
    """Which of the platform's effects the prediction model has (module docstring).

    Attributes:
        lag: the servo lag and delay (:data:`stewart.control.models.servo_lag.NO_LAG`: none, eq.
        21). transport_height: ``h_eff`` [m] (0: eq. 21's rotation about the contact point).
        compliance: kappa [rad/m], the plate's tilt towards the ball per metre (0: rigid).
        operating_point: ``(beta_0, alpha_0)`` [rad] of the gravity terms' linearisation.
        dt: sampling time [s].
        signs: "project" (or "thesis", only with the operating point at zero).
        gravity: g [m/s^2].
    """

    lag: ServoLag = field(default_factory=lambda: NO_LAG)
    transport_height: float = 0.0
    compliance: float = 0.0
    operating_point: tuple[float, float] = (0.0, 0.0)
    dt: float = TS_DEFAULT
    signs: str = "project"
    gravity: float = G

    def __post_init__(self) -> None:
        if not isinstance(self.lag, ServoLag):
            raise InputError(f"PlatformModelSettings.lag = {self.lag!r}: allowed a ServoLag")
        if not (math.isfinite(self.dt) and 0 < self.dt <= 0.1):
            raise InputError(f"PlatformModelSettings.dt = {self.dt!r} s: allowed (0, 0.1]")
        if self.lag.order == 0 and self.lag.delay > 0:
            raise InputError("a servo delay needs a lag of order 1 or 2 (order 0 takes the "
                             "plate as following the command at once)")
        if not (math.isfinite(self.transport_height) and 0 <= self.transport_height <= 0.5):
            raise InputError(f"PlatformModelSettings.transport_height = "
                             f"{self.transport_height!r} m: allowed [0, 0.5]")
        if not (math.isfinite(self.compliance) and 0 <= self.compliance <= 1.0):
            raise InputError(f"PlatformModelSettings.compliance = {self.compliance!r} rad/m: "
                             "allowed [0, 1]")
        op = tuple(float(v) for v in self.operating_point)
        if len(op) != 2 or not all(math.isfinite(v) and abs(v) <= 0.5 for v in op):
            raise InputError(f"PlatformModelSettings.operating_point = "
                             f"{self.operating_point!r}: allowed two angles within +-0.5 rad")
        object.__setattr__(self, "operating_point", op)
        if self.signs not in SIGNS:
            raise InputError(f"PlatformModelSettings.signs = {self.signs!r}: allowed {SIGNS}")
        if self.signs == "thesis" and any(op):
            raise InputError("an operating point other than zero needs signs='project'")
        if not (math.isfinite(self.gravity) and self.gravity > 0):
            raise InputError(f"PlatformModelSettings.gravity = {self.gravity!r}: allowed > 0")

    @property
    def n_servo(self) -> int:
        """States of the servo lag: 0, 2 (actual angles) or 4 (and their rates)."""
        return 2 * self.lag.order

    @property
    def history(self) -> int:
        """Whole ticks of the servo delay, ``m = floor(tau_d / Ts)``: past commands kept."""
        return math.floor(self.lag.delay / self.dt + 1e-9)

    @property
    def delay_fraction(self) -> float:
        """The delay's part within a tick, ``tau_d - m Ts`` [s] (``0 <= . < Ts``)."""
        return max(0.0, self.lag.delay - self.history * self.dt)

    def label(self) -> str:
        """A short name of the variant for tables."""
        parts = []
        if self.lag.order:
            parts.append(f"lag{self.lag.order}+delay" if self.lag.delay else
                         f"lag{self.lag.order}")
        if self.transport_height:
            parts.append("pivot")
        if self.compliance:
            parts.append("compliance")
        if any(self.operating_point):
            parts.append("op")
        return "+".join(parts) or "eq21"


def gravity_gains(settings: PlatformModelSettings) -> np.ndarray:
    """``[x_b''; y_b''] = J [beta; alpha]``: J (2, 2) [m/s^2/rad] at the operating point.

    At zero, eq. 21's ``diag(5/7 g, -5/7 g)`` (project signs).
    """
    a = eq21(settings.signs, settings.gravity).A
    k = np.diag([a[1, 4], a[3, 5]])
    if not any(settings.operating_point):
        return k
    b0, a0 = settings.operating_point
    c = 5.0 / 7.0 * settings.gravity
    # d/d(beta, alpha) of  g sin(beta)  and  -g cos(beta) sin(alpha)  (times 5/7)
    return c * np.array([[math.cos(b0), 0.0],
                         [math.sin(b0) * math.sin(a0), -math.cos(b0) * math.cos(a0)]])


def _continuous(settings: PlatformModelSettings) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``w' = F w + G v + H d`` in z coordinates, ``w = [z (4), servo states]``.

    Returns F (nw, nw), G (nw, 2) (servo input; for order 0 the plate angle itself) and
    H (nw, 2).
    """
    j = gravity_gains(settings)
    lag = settings.lag
    ns = settings.n_servo
    nw = 4 + ns
    f, g, h = np.zeros((nw, nw)), np.zeros((nw, 2)), np.zeros((nw, 2))
    f[0, 1] = f[2, 3] = 1.0
    h[[1, 3]] = j                                    # z'' = J (theta_a + d)
    # compliance: z'' += J K x_b with x_b = z - c theta_a (K = diag(kappa, -kappa))
    jk = j @ np.diag([settings.compliance, -settings.compliance])
    f[np.ix_([1, 3], [0, 2])] = jk
    c = j * settings.transport_height / settings.gravity
    if lag.order == 0:
        g[[1, 3]] = j - jk @ c                       # theta_a = v (the held input)
        return f, g, h
    f[[1, 3], 4:6] = j - jk @ c
    if lag.order == 1:
        f[4:6, 4:6] = -np.eye(2) / lag.time_constant
        g[4:6] = np.eye(2) / lag.time_constant
    else:
        wn, zeta = lag.natural_frequency, lag.damping_ratio
        f[4:6, 6:8] = np.eye(2)
        f[6:8, 4:6] = -wn * wn * np.eye(2)
        f[6:8, 6:8] = -2.0 * zeta * wn * np.eye(2)
        g[6:8] = wn * wn * np.eye(2)
    return f, g, h


def _zoh(f: np.ndarray, inputs: np.ndarray, s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(exp(F s), int_0^s exp(F t) dt inputs)`` by one matrix exponential."""
    n, m = inputs.shape
    big = np.zeros((n + m, n + m))
    big[:n, :n], big[:n, n:] = f, inputs
    e = expm(big * s)
    return e[:n, :n], e[:n, n:]


def platform_model(settings: PlatformModelSettings | None = None) -> DiscreteModel:
    """The discrete platform model (module docstring): rate input, physical coordinates.

    Returns a :class:`stewart.control.models.discrete.DiscreteModel` with ``n = 6 + n_servo``
    states, input ``[beta_c', alpha_c']`` [rad/s], output ``[x_b, y_b]`` and the disturbance
    ``d``.
    """
    s = settings or PlatformModelSettings()
    ts, lag = s.dt, s.lag
    f, g, h = _continuous(s)
    nw = f.shape[0]
    if lag.order == 0:
        # theta_c ramps over the tick: add it to the state and integrate the rate exactly.
        n = nw + 2
        fa = np.zeros((n, n))
        fa[:nw, :nw], fa[:nw, nw:] = f, g
        ba = np.zeros((n, 2))
        ba[nw:] = np.eye(2)
        phi, gam = _zoh(fa, np.hstack([ba, np.vstack([h, np.zeros((2, 2))])]), ts)
        a_z, b_z, e_z = phi, gam[:, :2], gam[:, 2:]
    else:
        # The servo input is held: with tau_d = m Ts + d', over tick k the servos see the
        # command sent m + 1 ticks before on [0, d') and the one sent m ticks before on
        # [d', Ts) (m = 0: theta_c, then theta_c + Ts u).
        hist, tau = s.history, s.delay_fraction
        gh = np.hstack([g, h])
        phi, _ = _zoh(f, gh, ts)
        phi_late, gam_late = _zoh(f, gh, ts - tau)
        _, gam_early = _zoh(f, gh, tau)
        early = phi_late @ gam_early                 # the older command's effect
        n = nw + 2 + 2 * hist
        a_z = np.zeros((n, n))
        a_z[:nw, :nw] = phi
        b_z = np.zeros((n, 2))
        theta = slice(nw, nw + 2)
        b_z[theta] = ts * np.eye(2)
        a_z[theta, theta] = np.eye(2)
        if hist == 0:
            a_z[:nw, theta] = early[:, :2] + gam_late[:, :2]
            b_z[:nw] = ts * gam_late[:, :2]
        else:
            def slot(j: int) -> slice:             # H_j = the command of j ticks before
                return slice(nw + 2 * j, nw + 2 * j + 2)
            a_z[:nw, slot(hist)] = early[:, :2]
            a_z[:nw, slot(hist - 1)] += gam_late[:, :2]
            for j in range(1, hist + 1):            # the shift register
                a_z[slot(j), slot(j - 1)] = np.eye(2)
        e_z = np.zeros((n, 2))
        e_z[:nw] = early[:, 2:] + gam_late[:, 2:]
    # z-state order: [z (4), servo (ns), theta_c (2), H_1..H_m (2m)]; physical order:
    # [ball (4), theta_c (2), servo (ns), H_1..H_m]. perm maps physical index -> z index.
    ns = s.n_servo
    perm = [0, 1, 2, 3, nw, nw + 1, *range(4, 4 + ns), *range(nw + 2, n)]
    p = np.zeros((n, n))
    p[np.arange(n), perm] = 1.0                       # x_perm = P x_z
    t = transport_map(s) @ p                          # physical = T x_z
    t_inv = np.linalg.inv(t)
    a = t @ a_z @ t_inv
    b = t @ b_z
    e = t @ e_z
    c = np.zeros((2, n))
    c[0, 0] = c[1, 2] = 1.0
    names = (BALL_STATES + COMMANDED + (ACTUAL if ns else ()) + (ACTUAL_RATES if ns == 4
                                                                 else ())
             + history_names(s.history if lag.order else 0))
    return DiscreteModel(a, b, c, e, np.zeros((2, 2)), ts, names, RATE_INPUTS, BALL_OUTPUTS,
                         DISTURBANCES, f"platform({s.label()})", s.signs)


def transport_map(settings: PlatformModelSettings) -> np.ndarray:
    """``x = M x_perm``: z coordinates (in the physical order) to physical ones, (n, n).

    ``x_b = z - c theta_a`` and ``x_b' = z' - c theta_a'`` per axis with ``c = J
    h_eff / g`` (J from :func:`gravity_gains`, so that ``c theta`` has the sign of eq. 21's
    gain); ``theta_a`` is the commanded angle for lag order 0 (whose rate is zero at the
    ticks), and for order 1 ``theta_a' = (theta_c - theta_a) / tau`` (the input held at
    the tick is still the last command).
    """
    s = settings
    hist = s.history if s.lag.order else 0
    n = 6 + s.n_servo + 2 * hist
    m = np.eye(n)
    if not s.transport_height:
        return m
    c = gravity_gains(s) * s.transport_height / s.gravity       # (2, 2): rows x, y
    pos, vel = [0, 2], [1, 3]
    if s.lag.order == 0:
        m[np.ix_(pos, [4, 5])] -= c
        return m
    m[np.ix_(pos, [6, 7])] -= c
    if s.lag.order == 1:
        tau = s.lag.time_constant
        held = [4, 5] if not hist else [8 + 2 * hist - 2, 8 + 2 * hist - 1]
        m[np.ix_(vel, held)] -= c / tau
        m[np.ix_(vel, [6, 7])] += c / tau
    else:
        m[np.ix_(vel, [8, 9])] -= c
    return m


@dataclass(frozen=True)
class AngleInputForm:
    """The platform model for an observer that is given the commanded angles.

    ``x+ = A x + sum_j B_history[j] theta_{k-j} + E d``, ``y = C x``, with ``x = [x_b,
    x_b', y_b, y_b', servo states]`` (the commanded angles and their history left out:
    they are known), ``theta_k`` the command sent at the start of the tick,
    ``theta_{k-1}`` the one before it (which the servos still see for ``tau_d`` when the
    delay is shorter than a tick) and so on back to ``theta_{k-1-m}`` for a delay of ``m``
    whole ticks and a fraction. The same numbers as the rate-input model with ``u =
    (theta_k - theta_{k-1}) / Ts``.

    Attributes: A (n, n), B_history (m + 2, n, 2), E (n, 2), C (2, n), state_names.
    """

    A: np.ndarray
    B_history: np.ndarray
    E: np.ndarray
    C: np.ndarray
    state_names: tuple[str, ...]

    @property
    def B_new(self) -> np.ndarray:
        """The coefficient (n, 2) of the command sent at the start of the tick."""
        return self.B_history[0]

    @property
    def B_old(self) -> np.ndarray:
        """The coefficient (n, 2) of the command sent at the tick before."""
        return self.B_history[1]

    @property
    def history(self) -> int:
        """How many commands before the current one the tick needs (``m + 1``)."""
        return len(self.B_history) - 1

    def step(self, x: np.ndarray, commands: np.ndarray, d: np.ndarray | None = None
             ) -> np.ndarray:
        """``x+`` from ``x`` (n,) and ``commands`` (m + 2, 2): ``theta_k, theta_{k-1}, ...``."""
        out = self.A @ x + np.einsum("jnc,jc->n", self.B_history, commands)
        return out if d is None else out + self.E @ d


def angle_input_form(model: DiscreteModel) -> AngleInputForm:
    """:class:`AngleInputForm` of a :func:`platform_model` (states 4 and 5: the commands)."""
    if model.state_names[4:6] != COMMANDED and model.state_names[4:6] != ("beta", "alpha"):
        raise InputError(f"angle_input_form: states 4, 5 of {model.source!r} are "
                         f"{model.state_names[4:6]}, not the commanded angles")
    past = [i for i, name in enumerate(model.state_names) if name.count("_c_")]
    known = [4, 5, *past]
    keep = [i for i in range(model.n) if i not in known]
    a_rr = model.A[np.ix_(keep, keep)]
    b_r = model.B[keep] / model.Ts
    coefs = [b_r, model.A[np.ix_(keep, [4, 5])] - b_r]
    coefs += [model.A[np.ix_(keep, past[j:j + 2])] for j in range(0, len(past), 2)]
    return AngleInputForm(a_rr, np.array(coefs), model.Bd[keep], model.C[:, keep],
                          tuple(model.state_names[i] for i in keep))
