"""Exceptions of the hardware link (all are :class:`~stewart.exceptions.StewartError`)."""

from __future__ import annotations

from stewart.exceptions import StewartError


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


class FirmwareFault(HilError):
    """The firmware took the servos away (FAULT, or its servos off while the PC had them on).

    It reported FAULT, or its measurements say the servos are off while the PC has them
    enabled (its own watchdog fired, servo power failed).

    Attributes:
        servos_off: the firmware said its servos are off (the PC then sends no setpoint).
    """

    def __init__(self, message: str, servos_off: bool) -> None:
        super().__init__(message)
        self.servos_off = servos_off
