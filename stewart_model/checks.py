"""Input checks shared by the physics: numbers and vectors, with errors that name them.

Two families. The parameter checks (:func:`check_range`, :func:`check_vector`) validate the
fields of a parameter file and raise :class:`~stewart.exceptions.ParameterError` with the
field, the value and the allowed range (kept as ``bounds`` so that a file's degrees can be
shown). The array check (:func:`finite_vector`) validates a vector handed to a solver or a
simulator at run time and raises :class:`~stewart.exceptions.InputError`.
"""

from __future__ import annotations

import math
import numbers
from typing import Any

import numpy as np

from stewart.exceptions import InputError, ParameterError, plain


def is_number(value: Any) -> bool:
    """A real number, not a bool (TOML's ``true`` is no length) and not a string."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def type_name(value: Any) -> str:
    """What a value is, in the words of a parameter file."""
    if isinstance(value, (bool, np.bool_)):
        return "a boolean"
    if isinstance(value, str):
        return "a string"
    if isinstance(value, (list, tuple)):
        return f"a list of {len(value)}"
    if isinstance(value, dict):
        return "a table"
    if value is None:
        return "nothing"
    if isinstance(value, numbers.Real):
        return "a number"
    return f"a {type(value).__name__} value"


def range_text(low: float, high: float, open_low: bool, unit: str,
               open_high: bool = False) -> str:
    """An interval as the errors print it: ``(0, 0.5] m``."""
    bracket = "(" if open_low else "["
    close = ")" if open_high else "]"
    return f"{bracket}{low:g}, {high:g}{close}{(' ' + unit) if unit else ''}"


def check_range(
    name: str, value: float, low: float, high: float, *, open_low: bool = True, unit: str = "",
    open_high: bool = False,
) -> float:
    """Return ``value`` as float if ``low < value <= high`` (``<=``/``<`` as not open/open)."""
    bounds = (low, high, open_low, open_high, unit)
    if not is_number(value):
        raise ParameterError(name, value,
                             f"a number in {range_text(low, high, open_low, unit, open_high)}",
                             detail=f"got {type_name(value)}", bounds=bounds)
    v = float(value)
    lower_ok = v > low if open_low else v >= low
    upper_ok = v < high if open_high else v <= high
    if not (math.isfinite(v) and lower_ok and upper_ok):
        raise ParameterError(name, value, range_text(low, high, open_low, unit, open_high),
                             bounds=bounds)
    return v


def check_vector(
    name: str, value: Any, length: int, low: float, high: float, *, open_low: bool = True,
    unit: str = "",
) -> tuple[float, ...]:
    """``value`` as a tuple of ``length`` floats, each checked by :func:`check_range`."""
    if isinstance(value, (str, bytes)) or not hasattr(value, "__len__") or len(value) != length:
        raise ParameterError(name, value, f"a list of {length} numbers in "
                             f"{range_text(low, high, open_low, unit)}",
                             bounds=(low, high, open_low, False, unit))
    return tuple(
        check_range(f"{name}[{i}]", v, low, high, open_low=open_low, unit=unit)
        for i, v in enumerate(value)
    )


def finite_vector(name: str, value: Any, size: int, what: str = "numbers"
                  ) -> np.ndarray:
    """``value`` as a float array of shape ``(size,)`` with every entry finite.

    Args:
        name: the argument's name, for the error.
        value: anything numpy reads as an array.
        size: the vector's length.
        what: what the vector holds, for the error: ``"q must be 27 finite configuration
            entries; got shape (26,)"``.

    Returns:
        ``np.asarray(value, dtype=float)`` (no copy when ``value`` already is one).

    Raises:
        InputError: another shape, or a NaN or infinite entry.
    """
    arr = np.asarray(value, dtype=float)
    if arr.shape != (size,) or not np.isfinite(arr).all():
        got = f"shape {arr.shape}" if arr.shape != (size,) else plain(arr)
        raise InputError(f"{name} must be {size} finite {what}; got {got}")
    return arr
