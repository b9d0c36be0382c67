"""The line budget: whether a baud rate carries one measurement and one setpoint per tick.

:func:`line_budget` computes the line time per tick of the layout's per-tick messages
(SLIP-framed, with worst, typical or no escaping); :func:`check_line_budget` refuses a
configuration whose line time and computation reserve exceed the period, naming the lowest
standard baud rate that would fit.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from stewart.exceptions import InputError, plain
from stewart.hil.protocol.layout import LAYOUT
from stewart.hil.protocol.slip import framed_size

#: Rates a PC serial port or USB-serial adapter commonly offers [baud].
STANDARD_BAUD_RATES = (115200, 230400, 460800, 500000, 921600, 1000000, 1500000, 2000000)


@dataclass(frozen=True)
class LineBudget:
    """Line time per control tick, both directions, for one serial configuration.

    The tick's chain is: the film is sampled, the measurement frame crosses the line
    (``from_platform_time``), the PC computes (``reserve``), the setpoint frame crosses the
    line (``to_platform_time``); for the thesis's constant one-period delay the whole chain
    must end before the next sample, so ``line_time + reserve <= period``. (Each direction
    alone being below the period is necessary for throughput, and implied.)

    Attributes:
        baud: line rate [bit/s].
        rate_hz: tick rate [Hz].
        escaping: SLIP escaping assumed: "worst", "typical" or "none".
        to_platform_bytes: framed bytes per tick, PC -> platform.
        from_platform_bytes: framed bytes per tick, platform -> PC.
        reserve: time the PC needs inside the tick for computation [s].
        bits_per_byte: 10 for 8N1 (start bit, 8 data bits, stop bit).
    """

    baud: int
    rate_hz: float
    escaping: str
    to_platform_bytes: int
    from_platform_bytes: int
    reserve: float = 0.0
    bits_per_byte: int = 10

    @property
    def period(self) -> float:
        """Tick period [s]."""
        return 1.0 / self.rate_hz

    @property
    def byte_time(self) -> float:
        """Time of one byte on the line [s]."""
        return self.bits_per_byte / self.baud

    @property
    def to_platform_time(self) -> float:
        return self.to_platform_bytes * self.byte_time

    @property
    def from_platform_time(self) -> float:
        return self.from_platform_bytes * self.byte_time

    @property
    def line_time(self) -> float:
        """Both directions' line time per tick [s]."""
        return self.to_platform_time + self.from_platform_time

    @property
    def spare(self) -> float:
        """What is left of the period after line time and reserve [s] (negative: too much)."""
        return self.period - self.line_time - self.reserve

    @property
    def fits(self) -> bool:
        return self.spare >= 0.0

    @property
    def min_baud(self) -> float:
        """The lowest baud rate at which this traffic fits [bit/s] (inf if none)."""
        room = self.period - self.reserve
        if room <= 0:
            return math.inf
        return (self.to_platform_bytes + self.from_platform_bytes) * self.bits_per_byte / room

    def describe(self) -> str:
        """The numbers, on one line."""
        return (f"{self.baud} baud ({self.bits_per_byte} bits/byte, "
                f"{self.byte_time * 1e6:.1f} us/byte), {self.rate_hz:g} Hz "
                f"({self.period * 1e3:.3f} ms per tick), {self.escaping} SLIP escaping: "
                f"platform->PC {self.from_platform_bytes} B = "
                f"{self.from_platform_time * 1e3:.3f} ms, PC->platform "
                f"{self.to_platform_bytes} B = {self.to_platform_time * 1e3:.3f} ms, "
                f"line {self.line_time * 1e3:.3f} ms + reserve {self.reserve * 1e3:.3f} ms "
                f"= {(self.line_time + self.reserve) * 1e3:.3f} ms, spare "
                f"{self.spare * 1e3:.3f} ms")


def _per_tick_sizes(direction: str) -> tuple[int, ...]:
    return tuple(s.size for s in LAYOUT if s.per_tick and s.direction == direction)


def line_budget(baud: int, *, to_platform: Iterable[int] | None = None,
                from_platform: Iterable[int] | None = None, rate_hz: float = 200.0,
                escaping: str = "worst", reserve: float = 0.0,
                bits_per_byte: int = 10) -> LineBudget:
    """Compute the line time per tick (no check; see :func:`check_line_budget`).

    Args:
        baud: line rate [bit/s].
        to_platform: sizes [bytes] of the messages sent each tick PC -> platform, before
            SLIP framing; default: the layout's per-tick messages (one ServoSetpoints).
        from_platform: the same platform -> PC; default: one BallMeasurement.
        rate_hz: tick rate [Hz].
        escaping: "worst" (every byte escaped), "typical" (random bytes) or "none".
        reserve: computation time the tick needs besides the line [s].
        bits_per_byte: bits on the line per byte (10 for 8N1).
    """
    if not (isinstance(baud, int) and baud > 0):
        raise InputError(f"baud must be a positive integer; got {plain(baud)}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate_hz must be positive; got {plain(rate_hz)}")
    if not (math.isfinite(reserve) and reserve >= 0):
        raise InputError(f"reserve must be >= 0 s; got {plain(reserve)}")
    if bits_per_byte < 8:
        raise InputError(f"bits_per_byte must be at least 8; got {plain(bits_per_byte)}")
    down = _per_tick_sizes("pc->platform") if to_platform is None else tuple(to_platform)
    up = _per_tick_sizes("platform->pc") if from_platform is None else tuple(from_platform)
    for n in (*down, *up):
        if not (isinstance(n, int) and n >= 0):
            raise InputError(f"message sizes must be non-negative integers; got {plain(n)}")
    return LineBudget(
        baud=baud, rate_hz=float(rate_hz), escaping=escaping,
        to_platform_bytes=sum(framed_size(n, escaping) for n in down),
        from_platform_bytes=sum(framed_size(n, escaping) for n in up),
        reserve=float(reserve), bits_per_byte=bits_per_byte)


def check_line_budget(baud: int, *, to_platform: Iterable[int] | None = None,
                      from_platform: Iterable[int] | None = None, rate_hz: float = 200.0,
                      escaping: str = "worst", reserve: float = 0.0,
                      bits_per_byte: int = 10) -> LineBudget:
    """:func:`line_budget`, refusing a configuration that cannot keep the tick rate.

    Returns:
        The :class:`LineBudget` when it fits.

    Raises:
        InputError: the line time plus ``reserve`` exceeds the period; the message has the
            numbers and the lowest standard baud rate that would fit.
    """
    budget = line_budget(baud, to_platform=to_platform, from_platform=from_platform,
                         rate_hz=rate_hz, escaping=escaping, reserve=reserve,
                         bits_per_byte=bits_per_byte)
    if budget.fits:
        return budget
    need = budget.min_baud
    better = next((b for b in STANDARD_BAUD_RATES if b >= need), None)
    hint = (f"needs at least {need:.0f} baud" + (f" (e.g. {better})" if better else "")
            if math.isfinite(need) else "the reserve alone exceeds the period")
    raise InputError(f"the serial line cannot keep {rate_hz:g} Hz: {budget.describe()}; "
                     f"{hint}")
