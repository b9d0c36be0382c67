"""The MPC's settings and constants: weights, bounds, horizon, backend (thesis IV-A, V).

:class:`MPCSettings` holds every choice of :class:`stewart.control.controllers.mpc.MPC`;
the defaults are the thesis's. Section V prints Q as six numbers that are the per-axis
triple (position, velocity, angle) twice; :func:`q_per_axis` maps them to eq. 21's state
order (the module docstring of :mod:`stewart.control.controllers.mpc` says why).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from stewart.ball.base import SIGNS, G
from stewart.control.qp import HAVE_DAQP, INITIAL_GUESSES
from stewart.exceptions import InputError, plain

#: Section V's Q as printed (six numbers; see the module docstring for how they are read).
THESIS_Q_PRINTED = (5.0, 2.0, 0.0, 5.0, 2.0, 0.0)
#: Section V's R for ``[beta', alpha']``.
THESIS_R = (0.2, 0.2)
#: Section IV-A's symmetric state bounds ``[x_b, x_b', y_b, y_b', beta, alpha]``.
STATE_BOUND = (0.09, 5.0, 0.11, 5.0, 0.2, 0.2)
#: Section IV-A's symmetric input bounds ``[beta', alpha']`` [rad/s].
INPUT_BOUND = (5.0, 5.0)
NX, NU, ND = 6, 2, 2
POSITIONS = (0, 2)
ANGLES = (4, 5)
#: The MPC's QP backend by default: DAQP (a project dependency; ProxSuite if it is missing):
#: on the MPC's QPs exact to its tolerance and 2x faster than ProxSuite (``docs/qp.md``).
MPC_SOLVER = "daqp" if HAVE_DAQP else "proxsuite"
#: The ball states ``x_b, x_b', y_b, y_b'`` (their bounds are soft by default).
BALL_STATES = np.array([0, 1, 2, 3])


def q_per_axis(printed: tuple[float, ...] = THESIS_Q_PRINTED) -> tuple[float, ...]:
    """Map per-axis weights ``[x_b, x_b', beta, y_b, y_b', alpha]`` to eq. 21's state order.

    ``q_per_axis((5, 2, 0, 5, 2, 0)) == (5, 2, 5, 2, 0, 0)``.
    """
    if len(printed) != 6:
        raise InputError(f"per-axis weights need 6 numbers; got {len(printed)}")
    px, vx, ax, py, vy, ay = (float(v) for v in printed)
    return (px, vx, py, vy, ax, ay)


def _tuple(name: str, value: object, size: int) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in value)  # type: ignore[union-attr]
    except TypeError as exc:
        raise InputError(f"MPCSettings.{name} must be a sequence of {size} numbers") from exc
    if len(out) != size:
        raise InputError(f"MPCSettings.{name} needs {size} numbers; got {len(out)}")
    return out


@dataclass(frozen=True)
class MPCSettings:
    """MPC settings; the defaults are the thesis's (N = 20, Ts = 5 ms, section IV-A/V).

    Attributes:
        horizon: N, the prediction horizon [ticks].
        dt: Ts, the sampling time [s].
        q: diagonal of Q in eq. 21's state order ``[x_b, x_b', y_b, y_b', beta, alpha]``
            (default ``q_per_axis(THESIS_Q_PRINTED) = (5, 2, 5, 2, 0, 0)``).
        r: diagonal of R for ``[beta', alpha']``.
        state_bound: symmetric bounds ``|x_i| <= state_bound`` (inf: unbounded).
        input_bound: symmetric bounds ``|u_i| <= input_bound`` [rad/s].
        terminal: terminal weight: "dare" (the discrete Riccati solution) or "stage" (Q).
        preview: use the whole reference preview (False: row 0 over the horizon).
        reference_velocity: "feedforward" (the default: velocities, plate angles and rates
            consistent with the preview, see the module docstring; for a constant
            set-point all zero), "finite_difference" (velocity references only) or "zero"
            (a set-point preview).
        delay_compensation: the thesis's VI-A delay handling (see the module docstring).
        state_constraints: impose ``state_bound`` (input bounds are always imposed).
        soft_state_bounds: soften the ball-state bounds (positions, velocities) with slack
            variables, as section IV-A does: one slack per ball state, shared over the
            horizon (the largest violation), with an exact L1 penalty ``slack_linear`` and
            a quadratic ``slack_quadratic`` on top. The angle bounds stay hard (a rate
            within its bound can always keep an angle within its own). False: hard bounds
            (the QP is then infeasible whenever no plan keeps the ball inside, e.g. a
            fast ball near an edge, or a square under a 0.1 rad offset).
        slack_linear: [cost per unit of violation] (m or m/s).
        slack_quadratic: [cost per unit squared].
        normalise_rows: divide the condensed state-constraint rows by their norms (keep
            True; False exists to show why).
        solver: QP backend, "daqp" (the default, :data:`MPC_SOLVER`), "proxsuite" or
            "osqp" (if installed).
        eps_abs: QP accuracy.
        max_iter: QP iteration limit per tick (ProxSuite's outer iterations; feasible
            ticks of the closed loops in ``scripts/mpc_timing.py`` need at most 15).
        max_iter_in: ProxSuite's inner iterations per outer one. The two limits bound
            the time of a tick when the problem is infeasible, which ProxSuite does not
            always detect (it can otherwise iterate for seconds).
        initial_guess: ProxSuite's start, see :class:`stewart.control.qp.ProxSuiteDense`.
        unconstrained_first: before calling the QP backend, try the minimiser of the
            cost without constraints (slacks at zero, one product with precomputed
            matrices); when it keeps every bound it *is* the QP's solution (the KKT
            conditions hold with zero multipliers; a slack's own bound ``s >= 0`` takes
            the multiplier ``slack_linear >= 0``), so the backend is skipped
            (``QPResult.backend == "unconstrained"``). Exact, not an approximation; the
            backend solves every tick with an active bound. False: the backend every tick.
        signs: model sign convention (keep "project", see docs/eq14_discrepancies.md).
        gravity: g [m/s^2].
    """

    horizon: int = 20
    dt: float = 0.005
    q: tuple[float, ...] = q_per_axis(THESIS_Q_PRINTED)
    r: tuple[float, ...] = THESIS_R
    state_bound: tuple[float, ...] = STATE_BOUND
    input_bound: tuple[float, ...] = INPUT_BOUND
    terminal: str = "dare"
    preview: bool = True
    reference_velocity: str = "feedforward"
    delay_compensation: bool = False
    state_constraints: bool = True
    soft_state_bounds: bool = True
    slack_linear: float = 1e3
    slack_quadratic: float = 1e3
    normalise_rows: bool = True
    solver: str = MPC_SOLVER
    eps_abs: float = 1e-5
    max_iter: int = 30
    max_iter_in: int = 30
    initial_guess: str = "warm_reset_mu"
    unconstrained_first: bool = True
    signs: str = "project"
    gravity: float = G

    def __post_init__(self) -> None:
        if not (isinstance(self.horizon, int) and not isinstance(self.horizon, bool)
                and self.horizon >= 1):
            raise InputError(f"MPCSettings.horizon = {plain(self.horizon)}: must be an int >= 1")
        for name in ("dt", "eps_abs", "gravity", "slack_linear", "slack_quadratic"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise InputError(f"MPCSettings.{name} = {plain(value)}: must be finite and > 0")
        for name in ("max_iter", "max_iter_in"):
            value = getattr(self, name)
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise InputError(f"MPCSettings.{name} = {plain(value)}: must be an int >= 1")
        for name, size in (("q", NX), ("r", NU), ("state_bound", NX), ("input_bound", NU)):
            object.__setattr__(self, name, _tuple(name, getattr(self, name), size))
        if not all(math.isfinite(v) and v >= 0 for v in self.q):
            raise InputError(f"MPCSettings.q = {self.q}: must be finite and >= 0")
        if not all(math.isfinite(v) and v > 0 for v in self.r):
            raise InputError(f"MPCSettings.r = {self.r}: must be finite and > 0")
        if not all(v > 0 and not math.isnan(v) for v in self.state_bound):
            raise InputError(f"MPCSettings.state_bound = {self.state_bound}: must be > 0 "
                             "(inf allowed)")
        if not all(math.isfinite(v) and v > 0 for v in self.input_bound):
            raise InputError(f"MPCSettings.input_bound = {self.input_bound}: must be finite "
                             "and > 0")
        choices = {"terminal": ("dare", "stage"),
                   "reference_velocity": ("zero", "finite_difference", "feedforward"),
                   "solver": ("proxsuite", "osqp", "daqp"), "initial_guess": INITIAL_GUESSES,
                   "signs": SIGNS}
        for name, allowed in choices.items():
            if getattr(self, name) not in allowed:
                raise InputError(f"MPCSettings.{name} must be one of {allowed}; "
                                 f"got {plain(getattr(self, name))}")
        for name in ("preview", "delay_compensation", "state_constraints",
                     "soft_state_bounds", "normalise_rows", "unconstrained_first"):
            if not isinstance(getattr(self, name), bool):
                raise InputError(f"MPCSettings.{name} must be a bool")

    def replace(self, **changes: object) -> MPCSettings:
        """A copy with some fields changed (validated again)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        unknown = set(changes) - set(values)
        if unknown:
            raise InputError(f"MPCSettings has no field(s) {sorted(unknown)}")
        values.update(changes)
        return MPCSettings(**values)
