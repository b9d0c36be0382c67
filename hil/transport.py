"""The serial link: a pyserial port (device, pty or ``socket://`` URL) carrying messages.

:func:`open_port` opens any port pyserial knows (``/dev/ttyUSB0``, a pseudo-terminal's
``/dev/pts/N``, ``socket://host:port``, ``loop://``) and sets ``TCP_NODELAY`` on a socket
(pyserial does not, and two writes per tick would then cost a whole period: FACTS.md).

:class:`Link` frames outgoing messages (:mod:`stewart.hil.protocol`) and decodes incoming bytes.
:meth:`Link.receive` is a *blocking read with a timeout* on the port's file descriptor
(``select``), not a polling sleep: it returns as soon as a whole message has arrived. A
port that reports data but reads nothing, or raises, is gone: :class:`~stewart.hil.errors.LinkLost`.
"""

from __future__ import annotations

import argparse
import os
import select
import socket
import time
from collections import deque

import serial

from stewart.exceptions import InputError, plain
from stewart.hil.errors import LinkLost
from stewart.hil.protocol import Message, MessageDecoder, MessageEncoder, encode_message

#: The line rate of the reference firmware (hil/firmware: exact from its 16 MHz clock) [baud].
DEFAULT_BAUD = 500000


def add_link_arguments(parser: argparse.ArgumentParser) -> None:
    """The serial commands' link arguments: ``--port``, ``--baud``, ``--boot-wait``."""
    parser.add_argument("--port", required=True,
                        help="serial device or pyserial URL: /dev/ttyUSB0, /dev/ttyACM0, "
                             "/dev/pts/N, socket://HOST:PORT")
    parser.add_argument("--baud", type=int, default=DEFAULT_BAUD,
                        help=f"line rate [baud] (default {DEFAULT_BAUD}, the reference "
                             "firmware's; checked against the 200 Hz line budget)")
    parser.add_argument("--boot-wait", type=float, default=0.0, metavar="SECONDS",
                        help="wait after opening the port, before the handshake [s]: an "
                             "Arduino Mega resets when its port opens (2 s; default 0, the "
                             "emulator's)")


def open_port(url: str, baud: int = DEFAULT_BAUD, *, exclusive: bool = True
              ) -> serial.SerialBase:
    """Open a serial port by device path or pyserial URL.

    Args:
        url: ``/dev/ttyUSB0``, ``/dev/pts/3``, ``socket://127.0.0.1:5000``, ``loop://`` ...
        baud: line rate [baud] (ignored by ptys and sockets).
        exclusive: lock a device port against other programs (POSIX devices only).

    Raises:
        InputError: the port cannot be opened (the message names it).
    """
    if baud <= 0:
        raise InputError(f"baud = {plain(baud)}: must be positive")
    try:
        if "://" in url:
            port = serial.serial_for_url(url, baudrate=baud, timeout=0.0, write_timeout=0.5)
        else:
            port = serial.Serial(url, baudrate=baud, timeout=0.0, write_timeout=0.5,
                                 exclusive=exclusive)
    except (serial.SerialException, OSError, ValueError) as exc:
        raise InputError(f"cannot open serial port {plain(url)}: {exc}") from None
    sock = getattr(port, "_socket", None)
    if isinstance(sock, socket.socket):
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    return port


class Link:
    """Messages over an open port.

    Args:
        port: an open pyserial port (see :func:`open_port`).
        busy_wait: :meth:`receive` polls the port without blocking until its deadline
            instead of sleeping in ``select``: the thread keeps its core and its caches
            (a tick after a sleep runs about twice as slow on a VM), at the price of a
            core. Not with SCHED_FIFO (a thread that never sleeps is throttled).

    Attributes:
        decoder: the :class:`~stewart.hil.protocol.MessageDecoder` (its counters).
        encoder: the :class:`~stewart.hil.protocol.MessageEncoder` (outgoing sequence numbers).
        bytes_in, bytes_out: byte counts.
        last_rx_time: ``time.perf_counter()`` right after the read that completed the last
            message [s].
    """

    def __init__(self, port: serial.SerialBase, busy_wait: bool = False) -> None:
        self.port = port
        self.busy_wait = bool(busy_wait)
        self.bytes_dropped = 0
        self._drop_when_full = False
        self.decoder = MessageDecoder()
        self.encoder = MessageEncoder()
        self.pending: deque[tuple[float, Message]] = deque()
        self.bytes_in = 0
        self.bytes_out = 0
        self.last_rx_time = 0.0
        sock = getattr(port, "_socket", None)
        self._sock = sock if isinstance(sock, socket.socket) else None
        fd = getattr(port, "fd", None)
        self._fd = fd if isinstance(fd, int) else None
        self.closed = False

    # -- sending ----------------------------------------------------------------------------
    def send(self, message: Message) -> int:
        """Stamp, frame and write one message; returns the bytes written.

        Raises:
            LinkLost: the write failed (port gone).
        """
        frame = self.encoder.encode(message)
        self.write_raw(frame)
        return len(frame)

    def write_raw(self, data: bytes) -> None:
        """Write bytes as they are (the emulator uses it for garbage)."""
        try:
            if self._fd is not None:
                view = memoryview(data)
                while view:
                    try:
                        n = os.write(self._fd, view)
                    except BlockingIOError:
                        if not self._drop_when_full:
                            raise
                        self.bytes_dropped += len(view)
                        self.bytes_out -= len(view)
                        break
                    view = view[n:]
            elif self._sock is not None:
                self._sock.sendall(data)
            else:
                self.port.write(data)
        except (OSError, serial.SerialException) as exc:
            raise LinkLost(f"write to {self.port.name} failed: {exc}") from None
        self.bytes_out += len(data)

    def drop_when_full(self) -> None:
        """Writes never block from now on: bytes that find the port's buffer full are lost.

        They are counted (``bytes_dropped``), as a UART transmits into the void. For the
        emulator: with nobody reading a pty (the PC killed) its buffer fills in a
        few seconds, and a blocking write would stall the firmware, its watchdog and its
        reaction to SIGTERM. Only for ports with a file descriptor (a pty, a device).
        """
        if self._fd is not None:
            os.set_blocking(self._fd, False)
            self._drop_when_full = True

    @staticmethod
    def frame(message: Message) -> bytes:
        """The frame of ``message`` as given (its own seq), without sending it."""
        return encode_message(message)

    # -- receiving --------------------------------------------------------------------------
    def _read_some(self, timeout: float) -> bytes:
        """Bytes that arrive within ``timeout`` [s] (b"" if none); raises LinkLost."""
        try:
            if self._fd is not None or self._sock is not None:
                handle = self._fd if self._fd is not None else self._sock
                ready, _, _ = select.select([handle], [], [], max(timeout, 0.0))
                if not ready:
                    return b""
                data = (os.read(self._fd, 4096) if self._fd is not None
                        else self._sock.recv(4096))  # type: ignore[union-attr]
                if not data:
                    raise LinkLost(f"{self.port.name}: readable but no data (port closed)")
                return data
            self.port.timeout = max(timeout, 0.0)
            first = self.port.read(1)
            if not first:
                return b""
            return first + self.port.read(self.port.in_waiting)
        except (OSError, serial.SerialException, ValueError) as exc:
            raise LinkLost(f"read from {self.port.name} failed: {exc}") from None

    def poll(self, timeout: float) -> int:
        """Read what arrives within ``timeout`` [s] into the pending queue; new messages."""
        data = self._read_some(timeout)
        if not data:
            return 0
        now = time.perf_counter()
        self.bytes_in += len(data)
        messages = self.decoder.feed(data)
        for m in messages:
            self.pending.append((now, m))
        if messages:
            self.last_rx_time = now
        return len(messages)

    def receive(self, timeout: float) -> tuple[float, Message] | None:
        """The next message and its arrival time (``perf_counter`` [s]), or None.

        Blocks until a whole message has arrived or ``timeout`` [s] has passed.
        """
        if self.pending:
            return self.pending.popleft()
        deadline = time.perf_counter() + timeout
        while True:
            remaining = deadline - time.perf_counter()
            self.poll(0.0 if self.busy_wait else remaining)
            if self.pending:
                return self.pending.popleft()
            if remaining <= 0:
                return None

    def drain(self) -> None:
        """Forget pending messages and anything waiting in the port."""
        self.pending.clear()
        while self._read_some(0.0):
            pass

    def close(self) -> None:
        """Close the port (idempotent, never raises)."""
        if self.closed:
            return
        self.closed = True
        try:
            self.port.close()
        except (OSError, serial.SerialException):
            pass
