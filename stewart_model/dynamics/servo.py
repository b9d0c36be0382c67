"""The servo model: a command becomes a crank torque that makes the crank follow it.

A hobby servo is a position actuator. Per servo, in this order:

1. **transport delay**: a command acts ``transport_delay`` seconds after it arrives;
2. **quantisation**: the command is rounded to the servo's resolution;
3. **rate limit**: the servo's internal reference moves towards the command at no more than
   ``[servo].max_speed``;
4. **position loop**: the crank torque is a PD law on the reference error, with a
   **deadband** (errors smaller than ``deadband`` produce no torque) and saturation at the
   stall torque. Acting on the crank joint whose inertia includes the motor's reflected
   inertia (``armature``), it makes a second-order lag with nominal natural frequency
   ``natural_frequency`` and damping ratio ``damping_ratio`` (nominal: for the armature
   and the crank alone; the plate and the ball, seen through the linkage, add inertia and
   lower it a little).

Defaults for a digital hobby servo are in the parameter file's ``[servo_model]`` table.
"""

from __future__ import annotations

from collections import deque

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.params import PlatformParams


def position_loop_gains(params: PlatformParams) -> tuple[float, float]:
    """Gains of the servos' position loop: ``(kp [N m / rad], kd [N m s / rad])``.

    ``kp = I wn^2`` and ``kd = 2 zeta wn I`` with ``I`` the armature plus the crank's own
    inertia about its axis (a uniform bar of ``[links.crank].mass`` and ``arm_length``):
    the loop's nominal natural frequency ``wn`` and damping ratio ``zeta`` are those of the
    crank alone. Used by :class:`ServoBank` and by the MJCF export's position actuators.
    """
    sp = params.servo_model
    crank_inertia = params.crank.mass * params.arm_length**2 / 3.0
    inertia = sp.armature + crank_inertia
    return (inertia * sp.natural_frequency**2,
            2.0 * sp.damping_ratio * sp.natural_frequency * inertia)


class ServoBank:
    """The six servos of the platform (state: pending commands and the references).

    Args:
        params: the platform (``servo`` limits and ``servo_model``).
        initial_angles: crank angles at the start [rad], (6,); also the first command.
    """

    def __init__(self, params: PlatformParams, initial_angles: np.ndarray) -> None:
        sp = params.servo_model
        self.params = params
        self.delay = sp.transport_delay
        self.quantum = sp.quantisation
        self.deadband = sp.deadband
        self.max_speed = params.servo.max_speed
        self.torque_limit = sp.torque_limit
        #: Proportional gain [N m / rad] and damping gain [N m s / rad].
        self.kp, self.kd = position_loop_gains(params)
        self.reference = np.array(initial_angles, dtype=float)
        self.target = self.reference.copy()
        self._pending: deque[tuple[float, np.ndarray]] = deque()
        self.saturated = np.zeros(6, dtype=bool)

    def command(self, t: float, angles: np.ndarray) -> None:
        """A command arriving at time ``t`` [s]: crank angles [rad], (6,)."""
        a = np.asarray(angles, dtype=float)
        if a.shape != (6,) or not np.all(np.isfinite(a)):
            raise InputError(f"a servo command must be 6 finite angles; got {plain(a)}")
        low, high = self.params.servo.angle_min, self.params.servo.angle_max
        if np.any(a < low) or np.any(a > high):
            bad = int(np.flatnonzero((a < low) | (a > high))[0])
            raise InputError(f"servo {bad + 1} command {a[bad]:.4f} rad is outside the servo "
                             f"limits [{low:.4f}, {high:.4f}] rad")
        if self.quantum > 0:
            a = np.round(a / self.quantum) * self.quantum
        self._pending.append((t + self.delay, a))

    def advance(self, t: float, dt: float) -> None:
        """Move the references for one physics step ending at ``t`` [s] of length ``dt``."""
        while self._pending and self._pending[0][0] <= t + 1e-12:
            self.target = self._pending.popleft()[1]
        step = self.max_speed * dt
        self.reference += np.clip(self.target - self.reference, -step, step)

    def torques(self, angles: np.ndarray, rates: np.ndarray) -> np.ndarray:
        """Crank torques [N m], (6,), for crank angles [rad] and rates [rad/s], (6,)."""
        error = self.reference - angles
        error = np.sign(error) * np.maximum(np.abs(error) - self.deadband, 0.0)
        tau = self.kp * error - self.kd * rates
        self.saturated = np.abs(tau) > self.torque_limit
        return np.clip(tau, -self.torque_limit, self.torque_limit)
