"""``stewart hil --boot-wait``: an Arduino Mega resets when its USB serial port opens and
sits 1.5-2 s in its bootloader, so the PC waits that long before its handshake.

On a fake link to a board that never answers and a fake clock that only the wait moves: the
wait comes once, before anything is read or written, then what arrived meanwhile is drained
and the first configuration goes out. No wall-clock timing is asserted.
"""

from __future__ import annotations

import pytest
from fw_project import (
    HandshakeFailed,
    HilPlant,
    HilSettings,
    InputError,
    MessageEncoder,
    cli_main,
    load_servo_map,
)


class SilentBoard:
    """A link to a board that never answers, recording what the plant does and when."""

    def __init__(self, clock: list[float], events: list) -> None:
        self.clock, self.events = clock, events
        self.encoder = MessageEncoder()

    def drain(self) -> None:
        self.events.append(("drain", self.clock[0]))

    def send(self, message) -> int:
        self.events.append(("send", self.clock[0], type(message).__name__))
        return len(self.encoder.encode(message))

    def receive(self, timeout: float):
        self.events.append(("receive", self.clock[0]))
        return None


@pytest.mark.parametrize("boot_wait", [2.0, 0.0])
def test_the_boot_wait_comes_before_the_first_write(params, boot_wait):
    clock, events = [0.0], []

    def sleep(seconds: float) -> None:
        events.append(("sleep", clock[0], seconds))
        clock[0] += seconds

    settings = HilSettings(boot_wait=boot_wait, ack_timeout=0.01, ack_attempts=2)
    plant = HilPlant(SilentBoard(clock, events), params, load_servo_map(), settings,
                     ticks=16, sleep=sleep)
    with pytest.raises(HandshakeFailed, match="no acknowledgement"):
        plant.start()
    sends = [e for e in events if e[0] == "send"]
    assert [e[2] for e in sends] == ["Configuration", "Configuration"]
    assert sum(e[0] == "sleep" for e in events) == (1 if boot_wait else 0)
    if boot_wait:
        # the whole wait, once, before anything is read or written; then what the
        # bootloader said is drained, and the first configuration goes out after the wait
        assert events[0] == ("sleep", 0.0, 2.0)
        assert events[1] == ("drain", 2.0)
        assert sends[0][1] == 2.0


def test_a_bad_boot_wait_is_refused(capsys):
    for bad in (-1.0, float("nan"), 31.0):
        with pytest.raises(InputError, match="boot_wait"):
            HilSettings(boot_wait=bad)
    assert cli_main(["hil", "--port", "x", "--boot-wait", "-1", "--no-log"]) == 2
    assert "boot_wait" in capsys.readouterr().err
