"""The one family of exceptions raised by the project.

Every error a user can trigger with bad input derives from :class:`StewartError`, and the
input errors also derive from :class:`ValueError`, so that ``except ValueError`` keeps
working for callers that do not know this package.
"""

from __future__ import annotations


class StewartError(Exception):
    """Root of every exception raised on purpose by this project."""


class ParameterError(StewartError, ValueError):
    """A parameter file or a parameter value is invalid.

    Attributes:
        field: dotted name of the offending field (``"geometry.arm_length"``).
        value: the value that was given.
        allowed: human-readable description of the allowed range.
    """

    def __init__(self, field: str, value: object, allowed: str, detail: str = "") -> None:
        self.field = field
        self.value = value
        self.allowed = allowed
        message = f"{field} = {value!r} is invalid: allowed {allowed}"
        if detail:
            message += f" ({detail})"
        super().__init__(message)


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
