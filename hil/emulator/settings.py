"""The emulator's settings: the simulated platform, and the faults it injects on demand.

:class:`EmulatorSettings` chooses the ball model (the exact reduced model or the full
Pinocchio model), the measurement rate and noise, the base tilt, the servos' true zero
offsets and the hand that holds the ball while the servos are off; :class:`FaultSettings`
the faults of the link and of the ball (corrupted, dropped and garbage frames, jitter,
outliers, blackouts, lifts, pushes). Both are validated on construction.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from stewart.exceptions import InputError


@dataclass(frozen=True)
class FaultSettings:
    """Faults the emulator injects.

    Attributes:
        corrupt: probability per frame of one flipped byte inside it.
        drop: probability per frame that it is not sent.
        garbage: probability per period of a burst of 1-20 random bytes between frames.
        jitter: largest extra delay of a frame [s] (uniform in [0, jitter]).
        outlier: probability per measurement of a bad reading (off by up to
            ``outlier_size`` per axis) [-]; outlier_size [m].
        blackouts: ``(start, duration)`` pairs [s] from the start of streaming: no frames.
        lifts: ``(start, duration)`` pairs [s]: the ball lifts off the film (no contact).
        pushes: ``(start, vx, vy)`` [s, m/s, m/s]: at ``start`` the ball's velocity on the
            plate becomes ``(vx, vy)`` (the reduced model only).
    """

    corrupt: float = 0.0
    drop: float = 0.0
    garbage: float = 0.0
    jitter: float = 0.0
    outlier: float = 0.0
    outlier_size: float = 0.03
    blackouts: tuple[tuple[float, float], ...] = ()
    lifts: tuple[tuple[float, float], ...] = ()
    pushes: tuple[tuple[float, float, float], ...] = ()

    def __post_init__(self) -> None:
        for name in ("corrupt", "drop", "garbage", "outlier"):
            if not 0.0 <= getattr(self, name) <= 0.5:
                raise InputError(f"fault {name} = {getattr(self, name)!r}: allowed [0, 0.5]")
        if not 0.0 <= self.jitter <= 0.004:
            raise InputError(f"fault jitter = {self.jitter!r} s: allowed [0, 0.004] s")
        for name in ("blackouts", "lifts"):
            for start, length in getattr(self, name):
                if start < 0 or not 0 < length <= 10:
                    raise InputError(f"fault {name} ({start!r}, {length!r}): start >= 0 s, "
                                     "duration in (0, 10] s")
        for push in self.pushes:
            if (len(push) != 3 or not np.all(np.isfinite(push)) or push[0] < 0
                    or max(abs(push[1]), abs(push[2])) > 5.0):
                raise InputError(f"fault push {push!r}: (start >= 0 s, vx, vy) with |vx|, "
                                 "|vy| <= 5 m/s")

    @property
    def any(self) -> bool:
        return bool(self.corrupt or self.drop or self.garbage or self.jitter or self.outlier
                    or self.blackouts or self.lifts or self.pushes)


@dataclass(frozen=True)
class EmulatorSettings:
    """Settings of :class:`PlatformEmulator`.

    Attributes:
        model: ``"reduced"`` (exact reduced ball model, fast) or ``"full"`` (Pinocchio).
        rate_hz: measurement rate [Hz] (the configuration's rate is checked against it).
        noise: measurement noise per axis [m].
        base_tilt: base tilt ``(tilt_x, tilt_y)`` [rad] (a constant disturbance).
        servo_offsets: the servos' true zero offsets [rad], (6,): a crank sits at
            ``command + offset``.
        ball: the ball's start position on the plate [m], (2,).
        seed: random seed of noise and faults.
        substeps: RK4 steps per period (reduced model).
        faults: what to inject.
        hand: while the servos are off, hold the ball at rest where it is (back at
            ``ball`` if it is off the film), as a person does before a run starts; False:
            the ball rolls from the start, whatever the servos do.
    """

    model: str = "reduced"
    rate_hz: float = 200.0
    noise: float = 0.0
    base_tilt: tuple[float, float] = (0.0, 0.0)
    servo_offsets: tuple[float, ...] = (0.0,) * 6
    ball: tuple[float, float] = (0.03, -0.02)
    seed: int = 0
    substeps: int = 4
    faults: FaultSettings = field(default_factory=FaultSettings)
    hand: bool = True

    def __post_init__(self) -> None:
        if self.model not in ("reduced", "full"):
            raise InputError(f"emulator model = {self.model!r}: allowed 'reduced', 'full'")
        if not 10.0 <= self.rate_hz <= 1000.0:
            raise InputError(f"rate_hz = {self.rate_hz!r}: allowed [10, 1000] Hz")
        if not 0.0 <= self.noise <= 0.01:
            raise InputError(f"noise = {self.noise!r} m: allowed [0, 0.01] m")
        if len(self.base_tilt) != 2 or not all(abs(t) < 0.1 for t in self.base_tilt):
            raise InputError(f"base_tilt = {self.base_tilt!r} rad: allowed |tilt| < 0.1 rad")
        if len(self.servo_offsets) != 6 or not all(abs(o) < 0.1 for o in self.servo_offsets):
            raise InputError(f"servo_offsets = {self.servo_offsets!r}: allowed 6 angles in "
                             "(-0.1, 0.1) rad")
        if self.faults.pushes and self.model != "reduced":
            raise InputError("fault pushes: only with the reduced ball model")
