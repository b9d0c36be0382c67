"""Exceptions of the hardware link (all are :class:`~stewart_model.exceptions.StewartError`)."""

from __future__ import annotations

from stewart_model.exceptions import StewartError


class HilError(StewartError):
    """Root of the errors raised by :mod:`hil`."""


class LinkLost(HilError):
    """The serial port vanished or failed (unplugged adapter, closed pty, I/O error)."""


class HandshakeFailed(HilError):
    """The firmware did not acknowledge the configuration, or its measurements are not sane.

    Attributes:
        stage: which step of the start-up lifecycle failed ("ack", "measurements", "enable").
    """

    def __init__(self, message: str, stage: str) -> None:
        super().__init__(message)
        self.stage = stage
