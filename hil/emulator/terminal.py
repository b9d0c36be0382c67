"""A raw pseudo-terminal for the emulator: the serial port without a serial device.

:func:`open_pty` gives the master side as a port that :class:`~stewart.hil.transport.Link`
can serve, and the slave's path, which the PC side opens like any serial port.
"""

from __future__ import annotations

import os
import pty
import tty


class FdPort:
    """The minimum of a pyserial port that :class:`~stewart.hil.transport.Link` needs, on an fd."""

    def __init__(self, fd: int, name: str) -> None:
        self.fd, self.name = fd, name

    def close(self) -> None:
        try:
            os.close(self.fd)
        except OSError:
            pass


def open_pty() -> tuple[FdPort, str, int]:
    """A raw pseudo-terminal: (the master as a port, the slave's path, the slave fd).

    Keep the slave fd open while serving: the PC side may then close and reopen the path.
    """
    master, slave = pty.openpty()
    tty.setraw(master)
    tty.setraw(slave)
    return FdPort(master, f"pty master {os.ttyname(slave)}"), os.ttyname(slave), slave
