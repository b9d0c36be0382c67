"""The servo lag from commanded to actual plate angle, as the controllers' models take it.

The full model's servos (transport delay, rate limit, a PD position loop on cranks that
carry the linkage, the plate and the ball) make the plate follow a commanded angle with a
delay and a lag. :mod:`stewart.validation.identification` fits both a first- and a second-order
lag (each after a transport delay) to the full model's plate-angle steps; the numbers
below are that identification's (``stewart study servo-lag``; a test checks them against a
fresh identification). The controllers' platform model (:mod:`stewart.control.models.platform`)
reads them from here: ``control`` does not import ``validation``.

Identified on the default platform (steps of 0.01-0.03 rad up and down about both axes,
60 ms after each, sampled at 1 kHz, the full model on its default RK4 integrator): the
second-order fit leaves 4.9 % of the step rms (11.8 % at worst), the first-order one 5.4 %
(14.6 %). Both delays exceed the 5 ms tick: the fitted delay holds the servos' own 4 ms
transport delay and the flat start of the PD loop's response; the platform model keeps the
command of the tick before as a state for it. What no linear lag can fit: the
servos' deadband and quantisation (0.01 rad steps end 10 % short or long), the rate limit
(a 0.03 rad step starts slower than a 0.01 rad one) and a slow creep of a few per cent as
the ball's weight shifts on the compliant linkage.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from stewart.exceptions import InputError

LAG_ORDERS = (0, 1, 2)


@dataclass(frozen=True)
class ServoLag:
    """A delayed lag from the commanded to the actual plate angle, per axis.

    Attributes:
        order: 0 (the plate follows the command at once: the thesis's assumption), 1
            (``tau beta_a' = beta_c - beta_a``) or 2 (``beta_a'' = wn^2 (beta_c - beta_a)
            - 2 zeta wn beta_a'``).
        delay: transport delay ``tau_d`` [s] between a command's arrival and its effect
            (a delay of a tick or more keeps past commands as states in the models of
            :mod:`stewart.control.models.platform`).
        time_constant: tau [s] (order 1).
        natural_frequency: wn [rad/s] (order 2).
        damping_ratio: zeta (order 2).
    """

    order: int = 2
    delay: float = 0.0
    time_constant: float = 0.01
    natural_frequency: float = 140.0
    damping_ratio: float = 0.7

    def __post_init__(self) -> None:
        if self.order not in LAG_ORDERS:
            raise InputError(f"ServoLag.order = {self.order!r}: allowed {LAG_ORDERS}")
        if not (math.isfinite(self.delay) and 0.0 <= self.delay <= 0.1):
            raise InputError(f"ServoLag.delay = {self.delay!r} s: allowed [0, 0.1]")
        checks = (("time_constant", 1e-4, 1.0), ("natural_frequency", 1.0, 1e4),
                  ("damping_ratio", 0.01, 10.0))
        for name, low, high in checks:
            value = getattr(self, name)
            if not (math.isfinite(value) and low <= value <= high):
                raise InputError(f"ServoLag.{name} = {value!r}: allowed [{low}, {high}]")

    @property
    def effective_lag(self) -> float:
        """The lag's delay at low frequency [s]: ``tau_d`` plus ``tau`` or ``2 zeta / wn``."""
        if self.order == 0:
            return self.delay
        if self.order == 1:
            return self.delay + self.time_constant
        return self.delay + 2.0 * self.damping_ratio / self.natural_frequency


#: No lag: the plate follows the command (the thesis's eq. 21).
NO_LAG = ServoLag(order=0)
#: The second-order fit to the default platform's full model (module docstring).
IDENTIFIED_LAG = ServoLag(order=2, delay=0.00602, natural_frequency=130.5,
                          damping_ratio=0.908)
#: The first-order fit to the same responses.
IDENTIFIED_LAG_FIRST_ORDER = ServoLag(order=1, delay=0.00959, time_constant=0.01230)
