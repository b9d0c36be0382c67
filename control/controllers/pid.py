"""The baseline PID controller (thesis section III-E, eqs. 17-18), one per axis.

Per axis, with ``e = p - p_ref`` the position error and ``e_v`` its difference quotient
(eq. 18, or the observer's velocity error when ``use_estimated_velocity``):

    u = -s (K_p e + K_i sum(e) + K_d e_v)

where ``u`` is the plate angle of that axis (``beta`` for x, ``alpha`` for y) and ``s`` the
project's sign of the axis: ``x_b'' = +5/7 g beta`` (s = +1) and ``y_b'' = -5/7 g alpha``
(s = -1). The thesis writes ``u = K_p e + ...`` with its own (opposite) signs; the minus
sign here is what stabilises the full model (docs/eq14_discrepancies.md).

Eq. 17 sums the errors from the first sample up to and including the current one, without
the sample time; so does this controller: a constant error ``e`` held for ``n`` ticks gives
an integral term of ``n K_i e``, i.e. ``K_i / T_s`` per second (with the thesis's ``K_i = 1``
that is an integral gain of 200 per second at 200 Hz). The output is clamped to
``output_limit`` and the integrator does not wind up: it stops integrating while the output
is saturated in the direction of the error (conditional integration), and ``|K_i sum(e)|``
never exceeds ``integrator_limit``.

``derivative_filter`` (a time constant ``T_f``, default 0: off) low-passes the velocity error
before ``K_d`` (first order, backward Euler: ``e_f += T_s / (T_f + T_s) (e_v - e_f)``). On the
full model the unfiltered derivative passes the touch film's noise and the plate's jitter
straight to the servos; the gain search of section V-B (docs/pid_search.md) needs it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from stewart.control.interfaces import Controller, ControlOutput, Estimate
from stewart.exceptions import InputError, plain

#: Project sign of each axis's plate angle: x_b'' = +5/7 g beta, y_b'' = -5/7 g alpha.
AXIS_SIGNS = np.array([1.0, -1.0])


@dataclass(frozen=True)
class PIDSettings:
    """PID gains and limits (the thesis's defaults, section V-B1).

    Attributes:
        kp: proportional gain [rad/m].
        ki: integral gain [rad/m per sample] (eq. 17 sums without Ts).
        kd: derivative gain [rad/(m/s)].
        output_limit: largest plate angle [rad] (the thesis's 0.2).
        integrator_limit: largest |K_i sum(e)| [rad].
        use_estimated_velocity: use the observer's velocity instead of eq. 18's quotient.
        sample_time: Ts [s].
        derivative_filter: time constant of the velocity error's low-pass [s] (0: none).
    """

    kp: float = 15.2
    ki: float = 1.0
    kd: float = 4.2
    output_limit: float = 0.2
    integrator_limit: float = 0.2
    use_estimated_velocity: bool = False
    sample_time: float = 0.005
    derivative_filter: float = 0.0

    def __post_init__(self) -> None:
        for name in ("kp", "ki", "kd"):
            value = getattr(self, name)
            if not (np.isfinite(value) and 0 <= value <= 1e4):
                raise InputError(f"PID {name} = {plain(value)}: allowed [0, 1e4]")
        for name in ("output_limit", "integrator_limit"):
            value = getattr(self, name)
            if not 0 < value <= 1.0:
                raise InputError(f"PID {name} = {plain(value)} rad: allowed (0, 1]")
        if not 1e-4 <= self.sample_time <= 0.1:
            raise InputError(f"PID sample_time = {plain(self.sample_time)} s: allowed [1e-4, 0.1]")
        if not (np.isfinite(self.derivative_filter) and 0 <= self.derivative_filter <= 1.0):
            raise InputError(f"PID derivative_filter = {plain(self.derivative_filter)} s: "
                             "allowed [0, 1]")


class PID(Controller):
    """Two decoupled PID loops (x -> beta, y -> alpha)."""

    def __init__(self, settings: PIDSettings | None = None) -> None:
        self.settings = settings or PIDSettings()
        self.reset()

    def reset(self) -> None:
        self._sum = np.zeros(2)
        self._previous: tuple[np.ndarray, np.ndarray] | None = None
        self._rate: np.ndarray | None = None

    def compute(self, estimate: Estimate, reference: np.ndarray, plate_angles: np.ndarray
                ) -> ControlOutput:
        s = self.settings
        ref = np.asarray(reference, float)
        ref_now = ref[0] if ref.ndim == 2 else ref
        position = estimate.x[[0, 2]]
        error = position - ref_now
        if s.use_estimated_velocity or self._previous is None:
            ref_rate = ((ref[1] - ref[0]) / s.sample_time if ref.ndim == 2 and len(ref) > 1
                        else np.zeros(2))
            error_rate = estimate.x[[1, 3]] - ref_rate if s.use_estimated_velocity \
                else np.zeros(2)
        else:
            previous_position, previous_ref = self._previous
            error_rate = ((position - previous_position) - (ref_now - previous_ref)) \
                / s.sample_time
        self._previous = (position.copy(), ref_now.copy())
        if s.derivative_filter > 0 and self._rate is not None:
            weight = s.sample_time / (s.derivative_filter + s.sample_time)
            error_rate = self._rate + weight * (error_rate - self._rate)
        self._rate = error_rate
        # Eq. 17's sum includes the current error, unless that would deepen a saturation.
        rest = s.kp * error + s.kd * error_rate
        candidate = self._sum + error
        if s.ki > 0:
            limit = s.integrator_limit / s.ki
            candidate = np.clip(candidate, -limit, limit)
        unclamped = -AXIS_SIGNS * (rest + s.ki * candidate)
        # Conditional integration: not while saturated in the direction the error pushes.
        pushing = -AXIS_SIGNS * error
        saturated = (np.abs(unclamped) > s.output_limit) & (np.sign(pushing) == np.sign(
            unclamped))
        self._sum = np.where(saturated, self._sum, candidate)
        unclamped = -AXIS_SIGNS * (rest + s.ki * self._sum)
        output = np.clip(unclamped, -s.output_limit, s.output_limit)
        if not np.all(np.isfinite(output)):
            return ControlOutput(plate_angles=np.zeros(2), status="fallback: non-finite PID "
                                 "output, level plate commanded")
        return ControlOutput(plate_angles=output)
