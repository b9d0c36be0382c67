"""The one number format of the URDF and MJCF writers: text that reads back exactly."""

from __future__ import annotations

from collections.abc import Iterable


def number(value: float, zero_below: float | None = 0.0) -> str:
    """Shortest text that reads back as the same double; ``"0"`` when ``|value| <= zero_below``.

    ``zero_below = 0`` writes ``0.0`` and ``-0.0`` as ``0``; the URDF's frames pass 1e-15 so
    that the rounding noise of a rotation's zeros is written as the zero it is; ``None``
    writes every value as Python spells it (``0.0``), as the committed URDF's joint limits are.
    """
    v = float(value)
    return "0" if zero_below is not None and abs(v) <= zero_below else repr(v)


def numbers(values: Iterable[float], zero_below: float | None = 0.0) -> str:
    """:func:`number` of each value, separated by spaces (an XML vector attribute)."""
    return " ".join(number(v, zero_below) for v in values)
