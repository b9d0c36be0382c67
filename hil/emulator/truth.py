"""The emulator's hidden servo mounting, and what a person sees of an arm.

A platform that was just built has servos whose sign (which way the firmware angle turns
the crank) and zero (the firmware angle with the arm horizontal) nobody knows yet: finding
them is ``stewart servo``'s job (docs/servo_setup.md). The emulator plays such a platform
when it is given a hidden mapping: :func:`hidden_map` puts per-servo signs and zeros into the
emulator's servo map, so that its true crank angle is that hidden mapping of the firmware
angle it receives. Nothing of it goes over the link: the platform has no angle sensor, and
the emulator's measurements stay the ball's.

:func:`look` is what an eye (or a square held against the arm) tells a person: whether an
arm's tip is above, below or level with the horizontal, to a resolution. Tests use it as
the user's stand-in, reading the emulator's true crank angle.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import replace

from stewart.exceptions import InputError, plain
from stewart.hil.servo_map import ServoMap

#: The answers of :func:`look`.
HIGHER, LOWER, LEVEL = "higher", "lower", "level"


def hidden_map(servo_map: ServoMap, signs: Sequence[float] | None = None,
               zeros_deg: Sequence[float] | None = None) -> ServoMap:
    """``servo_map`` with the hidden signs and zeros put in (None: keep the map's own).

    Args:
        servo_map: the firmware's map (scale and limits are kept).
        signs: six signs, +1 or -1, servos 1-6.
        zeros_deg: six zeros [deg]: the firmware angle at which each arm is horizontal.

    Raises:
        InputError: not six values, a sign other than +1 / -1, a zero outside (-90, 90) deg.
    """
    channels = list(servo_map.channels)
    for name, values in (("--hidden-sign", signs), ("--hidden-zero-deg", zeros_deg)):
        if values is not None and len(values) != 6:
            raise InputError(f"{name}: needs 6 values (servos 1-6); got {len(values)}")
    for i, channel in enumerate(channels):
        sign, zero = channel.sign, channel.zero
        if signs is not None:
            if signs[i] not in (1, -1):
                raise InputError(f"--hidden-sign servo {i + 1} = {plain(signs[i])}: allowed "
                                 "+1 or -1")
            sign = int(signs[i])
        if zeros_deg is not None:
            zero = math.radians(zeros_deg[i])
        try:
            channels[i] = replace(channel, sign=sign, zero=zero)
        except InputError as exc:
            raise InputError(f"hidden mapping, servo {i + 1}: {exc}") from None
    return ServoMap(tuple(channels), name=f"{servo_map.name} (hidden mounting)")


def look(crank: float, resolution: float = math.radians(0.03)) -> str:
    """What a person sees of an arm at crank angle ``crank`` [rad]: higher, lower or level.

    ``resolution`` [rad] is the smallest tilt the eye (or a square) tells from level.
    """
    if abs(crank) <= resolution:
        return LEVEL
    return HIGHER if crank > 0 else LOWER
