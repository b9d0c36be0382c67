"""The one family of exceptions raised by the project.

Every error a user can trigger with bad input derives from :class:`StewartError`, and the
input errors also derive from :class:`ValueError`, so that ``except ValueError`` keeps
working for callers that do not know this package.
"""

from __future__ import annotations


class StewartError(Exception):
    """Root of every exception raised on purpose by this project."""


def plain(value: object) -> str:
    """``value`` as a user reads it: numbers plain (``10.0``, never ``np.float64(10.0)``).

    Numpy scalars and arrays become Python numbers and lists; tuples and lists are shown
    as lists; strings keep their quotes (so that ``"0.1"`` reads as text, not a number).
    """
    if hasattr(value, "tolist") and not isinstance(value, (str, bytes)):
        value = value.tolist()  # numpy scalar or array
    if isinstance(value, bool) or value is None:
        return repr(value)
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, int):
        return str(value)
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(plain(v) for v in value) + "]"
    return repr(value)


class ParameterError(StewartError, ValueError):
    """A parameter file or a parameter value is invalid.

    Attributes:
        field: dotted name of the offending field (``"geometry.arm_length"``); for an error
            in a parameter file, the key as the file spells it (``"servo.angle_min_deg"``).
        value: the value that was given (as the file gave it, for a file).
        allowed: human-readable description of the allowed range.
        unit: the unit of ``value`` as shown ("" when none or part of ``allowed``).
        bounds: ``(low, high, open_low, open_high, unit)`` of a range check, or ``None``.
    """

    def __init__(self, field: str, value: object, allowed: str, detail: str = "", *,
                 unit: str = "", bounds: tuple | None = None, shown_as: str | None = None,
                 show_value: bool = True) -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        self.unit = unit
        self.bounds = bounds
        self.detail = detail
        self.shown_as = shown_as
        self.show_value = show_value
        message = shown_as or field
        if show_value:
            message += f" = {plain(value)}{' ' + unit if unit else ''}"
        message += f" is invalid: allowed {allowed}"
        if detail:
            message += f" ({detail})"
        super().__init__(message)

    def with_detail(self, extra: str) -> ParameterError:
        """The same error with ``extra`` added to its detail (e.g. the file it is in)."""
        detail = "; ".join(d for d in (self.detail, extra) if d)
        return ParameterError(self.field, self.value, self.allowed, detail, unit=self.unit,
                              bounds=self.bounds, shown_as=self.shown_as,
                              show_value=self.show_value)


class InputError(StewartError, ValueError):
    """An argument has the wrong shape, is not finite, or is out of its domain."""


class UnreachablePoseError(StewartError, ValueError):
    """A plate pose cannot be reached by the platform (raised only on explicit request).

    The solvers return ``found=False`` results instead; this exception is for callers that
    ask for a pose to be enforced (``result.raise_if_not_found()``).
    """


class ConvergenceError(StewartError, RuntimeError):
    """An iterative solver did not converge where convergence was required."""


class UrdfError(StewartError, ValueError):
    """The URDF (or its loop-closure elements) is malformed or inconsistent."""
