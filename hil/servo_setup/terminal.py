"""The interactive form of ``stewart servo``: keys from a terminal, a status line.

:class:`KeyReader` puts a terminal in cbreak mode (keys arrive one by one, unechoed;
Ctrl-C still sends SIGINT) and reads whatever was typed without waiting, so that the
set-up keeps ticking at 200 Hz between key presses; the arrows' escape sequences become
one key each. :func:`interactive` is the driver: each key is an action of
:data:`~stewart.hil.servo_setup.steps.KEYS`, applied without waiting (the next ticks move
the servo), and the status line shows the selected servo, its angle, sign, zero and the
step size. When the fail-safe holds a command (a pose that does not assemble), the target
is pulled back to where the servos are, so that the next key moves them at once.
"""

from __future__ import annotations

import math
import os
import select
import termios
import threading
import time
import tty
from typing import TextIO

from stewart.exceptions import InputError
from stewart.hil.servo_setup.runner import Driver, SetupRun
from stewart.hil.servo_setup.steps import KEYS

#: The help line shown at the start.
HELP = ("keys: 1-6 servo, up/down or +/- one step, [ ] step size, s flip sign, "
        "z zero (arm horizontal), w write, q quit (level, servos off)")

#: Status line refresh period [s].
STATUS_PERIOD = 0.1


class KeyReader:
    """Keys typed on a terminal, read without blocking (see the module docstring)."""

    def __init__(self, fd: int) -> None:
        if not os.isatty(fd):
            raise InputError("the interactive form needs a terminal on standard input; "
                             "give --servo/--angle-deg, --sign, --zero or --script instead")
        self.fd = fd
        self._saved: list | None = None
        self._pending = ""

    def __enter__(self) -> KeyReader:
        self._saved = termios.tcgetattr(self.fd)
        tty.setcbreak(self.fd)
        return self

    def __exit__(self, *exc: object) -> None:
        if self._saved is not None:
            termios.tcsetattr(self.fd, termios.TCSADRAIN, self._saved)

    def keys(self) -> list[str]:
        """The keys typed since the last call (an arrow is one key, ESC [ A)."""
        while select.select([self.fd], [], [], 0.0)[0]:
            data = os.read(self.fd, 64)
            if not data:
                break
            self._pending += data.decode(errors="replace")
        out, text = [], self._pending
        while text:
            if text.startswith("\x1b"):
                if len(text) < 3:
                    break  # the rest of the sequence is still on its way
                out.append(text[:3])
                text = text[3:]
            else:
                out.append(text[0])
                text = text[1:]
        self._pending = text
        return out


def status_line(run: SetupRun) -> str:
    """The selected servo, its angle (commanded, target), sign, zero, step, watchdog."""
    setup = run.setup
    assert setup is not None
    i = setup.selected
    sent = math.degrees(run.commanded()[i])
    zero = math.degrees(setup.zero(i))
    return (f"servo {i + 1}  angle {sent:+7.2f} deg (asked {setup.angle_deg(i):+7.2f})  "
            f"sign {setup.signs[i]:+d}  zero {zero:+6.2f} deg"
            f"{' (taken)' if setup.zeroed[i] else ''}  step {math.degrees(setup.step):g} deg"
            f"  {run.plant.watchdog.state.name}")


def interactive(keys: KeyReader, out: TextIO) -> Driver:
    """A driver that applies typed keys until ``q`` (or a stop); see the module docstring."""

    def drive(run: SetupRun, stop: threading.Event) -> str:
        print(HELP, file=out, flush=True)
        shown = 0.0
        guard = run.plant.guard
        while not stop.is_set():
            held = guard.count["unreachable"]
            run.tick()
            if guard.count["unreachable"] > held and run.controlling():
                # The fail-safe held the command: the target stops where the servos are,
                # so that the next key moves them at once.
                i = run.pull_back()
                print(f"\r\x1b[Kservo {i + 1} held by the fail-safe at "
                      f"{math.degrees(run.commanded()[i]):+.2f} deg (a joint of the "
                      "plate at its limit)", file=out, flush=True)
            for key in keys.keys():
                action = KEYS.get(key)
                if action is None:
                    continue
                if action.name == "quit":
                    print("\nquit: levelling, servos off", file=out, flush=True)
                    return "quit"
                try:
                    message = run.act(action, wait=False)
                except InputError as exc:
                    message = f"not done: {exc}"
                print(f"\r\x1b[K{message}", file=out, flush=True)
                shown = 0.0
            now = time.perf_counter()
            if now - shown >= STATUS_PERIOD:
                out.write(f"\r\x1b[K{status_line(run)}")
                out.flush()
                shown = now
        return "stopped"

    return drive
