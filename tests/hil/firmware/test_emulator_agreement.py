"""``stewart emulate`` and the firmware answer a session alike.

One scripted session -- refusals, streaming, a setpoint while off, enable, control, silence
until the firmware's watchdog fires, setpoints after it, a corrupted frame, the clearing
configuration, the end -- runs against the emulator (``PlatformEmulator`` on a pty) and
against the firmware's core (``fw_host`` on a pty). Everything the protocol fixes is
compared: each acknowledgement (what it answers, status, flags, version, rx_errors), the
flags of the measurements around each step, and the watchdog's timing counted in
measurements (never before ``watchdog_ms``, done within its second).

Only what PROTOCOL.md leaves to each device is not compared: the film's timing limit for
``film_settle_us`` (both devices' own), positions and time stamps.
"""

from __future__ import annotations

import os
import subprocess
import threading
from dataclasses import replace

import pytest
from fw_project import (
    Acknowledgement,
    BallMeasurement,
    Configuration,
    EmulatorSettings,
    Link,
    PlatformEmulator,
    ServoSetpoints,
    Status,
    encode_message,
    load_params,
    load_servo_map,
    open_port,
    open_pty,
)

WATCHDOG_MS = 100
LEVEL = ServoSetpoints(angles=(0.0,) * 6)


class Device:
    """The PC's end of a session: send, and collect what comes back, counted."""

    def __init__(self, path: str) -> None:
        self.link = Link(open_port(path))
        self.seq_out = 0

    def send(self, msg) -> int:
        seq = self.link.encoder.next_seq
        self.link.send(msg)
        return seq

    def next(self, timeout: float = 3.0):
        got = self.link.receive(timeout)
        assert got is not None, "the device went quiet"
        return got[1]

    def configure(self, **kw) -> tuple:
        """Send a Configuration; its acknowledgement, as compared."""
        seq = self.send(Configuration(**kw))
        while True:
            m = self.next()
            if isinstance(m, Acknowledgement) and m.acked_type == 0x43:
                assert m.acked_seq == seq
                return ("ack", int(m.status), m.servos_enabled, m.streaming, m.version,
                        m.rx_errors)

    def measurements(self, n: int, answer: bool = False) -> tuple:
        """The flags of the next n measurements (answered with the level pose if asked)."""
        flags = set()
        got = 0
        while got < n:
            m = self.next()
            if isinstance(m, BallMeasurement):
                got += 1
                flags.add((m.contact, m.servos_enabled))
                if answer:
                    self.send(replace(LEVEL, reply=True, reply_to=m.seq))
            else:
                flags.add(("unexpected", type(m).__name__))
        return ("measurements", n, tuple(sorted(flags, key=str)))


def session(dev: Device) -> tuple[list, int]:
    """The script; returns what was observed and the measurements until the FAULT."""
    seen = [dev.configure(version=1, streaming=True, servos_enabled=True)]
    for field, value in (("measurement_rate_hz", 199), ("servo_rate_hz", 49),
                         ("servo_rate_hz", 401), ("film_oversampling", 0),
                         ("film_oversampling", 17), ("film_contact_threshold", 0),
                         ("film_settle_us", 2001), ("watchdog_ms", 19), ("watchdog_ms", 5001)):
        seen.append((field, value, dev.configure(streaming=True, servos_enabled=True,
                                                 **{field: value})))
    for field, value in (("servo_rate_hz", 50), ("servo_rate_hz", 400),
                         ("film_contact_threshold", 1), ("watchdog_ms", 5000)):
        seen.append((field, value, dev.configure(**{field: value}, streaming=False)))
    seen.append(dev.configure(streaming=True, watchdog_ms=WATCHDOG_MS))
    seen.append(dev.measurements(10))
    dev.send(LEVEL)  # kept while off
    seen.append(dev.measurements(5))
    seen.append(dev.configure(streaming=True, servos_enabled=True, watchdog_ms=WATCHDOG_MS))
    seen.append(dev.measurements(40, answer=True))
    # silence: count the measurements until the unsolicited FAULT
    quiet = 0
    while True:
        m = dev.next()
        if isinstance(m, BallMeasurement):
            quiet += 1
            assert quiet < 400, "no FAULT within 2 s of silence"
        elif isinstance(m, Acknowledgement):
            seen.append(("status", m.acked_type, m.acked_seq, int(m.status), m.servos_enabled,
                         m.streaming))
            break
    seen.append(dev.measurements(5))
    dev.send(replace(LEVEL, angles=(0.1,) * 6))  # after the watchdog fired: not applied
    seen.append(dev.measurements(10))
    bad = bytearray(encode_message(Configuration(streaming=True, servos_enabled=True)))
    bad[5] ^= 0x10  # a corrupted frame: no answer, one rx error
    dev.link.write_raw(bytes(bad))
    seen.append(dev.configure(streaming=True, servos_enabled=False))  # clears the fault
    seen.append(dev.measurements(5))
    seen.append(dev.configure(streaming=False))
    return seen, quiet


@pytest.fixture()
def emulator_session():
    emu = PlatformEmulator(load_params(), load_servo_map(), EmulatorSettings(ball=(0.0, 0.0)))
    port, path, slave = open_pty()
    stop = threading.Event()
    thread = threading.Thread(target=lambda: emu.serve(Link(port), stop=stop.is_set),
                              daemon=True)
    thread.start()
    try:
        yield session(Device(path))
    finally:
        stop.set()
        thread.join(5.0)
        port.close()
        os.close(slave)


@pytest.fixture()
def firmware_session(firmware_host):
    fw = subprocess.Popen([str(firmware_host / "fw_host"), "--pty", "--ball", "0.5", "0.5"],
                          stdout=subprocess.PIPE, text=True)
    try:
        path = fw.stdout.readline().split()[1]
        yield session(Device(path))
    finally:
        fw.terminate()
        fw.wait(10)


def test_the_emulator_and_the_firmware_answer_alike(emulator_session, firmware_session):
    (emulated, quiet_emu), (firmware, quiet_fw) = emulator_session, firmware_session
    for quiet in (quiet_emu, quiet_fw):
        # never before watchdog_ms (a measurement per 5 ms), done within its second
        assert WATCHDOG_MS // 5 - 1 <= quiet <= (WATCHDOG_MS + 1000) // 5 + 5
    assert len(emulated) == len(firmware)
    for step, (a, b) in enumerate(zip(emulated, firmware, strict=True)):
        assert a == b, f"step {step}: emulator {a}, firmware {b}"
    # and what both said is what PROTOCOL.md says
    ok, fault = int(Status.OK), int(Status.FAULT)
    assert firmware[0] == ("ack", int(Status.BAD_VERSION), False, False, 2, 0)
    assert all(s[2][1] == int(Status.BAD_VALUE) and not s[2][2] for s in firmware[1:10])
    assert all(s[2][1] == ok for s in firmware[10:14])
    status = next(s for s in firmware if s[0] == "status")
    assert status == ("status", 0, 0, fault, False, True)
    assert firmware[-3] == ("ack", ok, False, True, 2, 1)
