"""``stewart servo`` against an emulator whose servos hide their signs and zeros.

The independent truth is the emulator's physics: its true crank angles, read through the
Python API (the link carries no angle: the platform has none). An "eye"
(:func:`stewart.hil.emulator.truth.look` on the true crank angle) stands in for the
person who judges "arm horizontal"; it drives the same actions as the keys. The interactive
form runs as two processes, ``stewart emulate --pty`` and ``stewart servo`` with its keys
typed into a pseudo-terminal.
"""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
import time

import numpy as np
import pytest
from test_hil_e2e import EmulatorThread  # the emulator thread of stewart hil's end-to-end tests

from stewart.cli.app import main
from stewart.exceptions import InputError
from stewart.hil.bench import start_emulator, stop_emulator
from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.settings import EmulatorSettings, FaultSettings
from stewart.hil.emulator.truth import HIGHER, LEVEL, LOWER, hidden_map, look
from stewart.hil.servo_map import load_servo_map
from stewart.hil.servo_setup.runner import SetupSettings, run_actions, run_servo_setup
from stewart.hil.servo_setup.script import flag_actions, parse_script
from stewart.hil.servo_setup.search import level_by_eye
from stewart.hil.servo_setup.steps import KEYS, Action, ServoSetup, write_servo_map
from stewart.hil.servo_setup.terminal import KeyReader

#: The hidden mounting: signs unlike the default map's on servos 2 and 3, zeros off the
#: step sizes' grid.
SIGNS = (1, 1, -1, -1, 1, -1)
ZEROS_DEG = (2.37, -3.61, 3.14, -1.23, 0.58, 2.91)


class HiddenEmulator(EmulatorThread):
    """An emulator with the hidden mounting, serving a fresh pty from a thread."""

    def __init__(self, params, faults: FaultSettings | None = None) -> None:
        settings = EmulatorSettings(faults=faults or FaultSettings())
        super().__init__(params, settings)
        self.truth = hidden_map(load_servo_map(), SIGNS, ZEROS_DEG)
        self.emulator = PlatformEmulator(params, self.truth, settings)

    def crank(self) -> np.ndarray:
        """The true crank angles [rad], (6,)."""
        return np.array(self.emulator.physics.crank)

    def eye(self, servo: int) -> str:
        return look(float(self.crank()[servo - 1]))


# -- the pieces -------------------------------------------------------------------------------
def test_hidden_map_puts_signs_and_zeros_in_and_checks_them():
    truth = hidden_map(load_servo_map(), SIGNS, ZEROS_DEG)
    assert [c.sign for c in truth.channels] == list(SIGNS)
    assert np.allclose(np.degrees([c.zero for c in truth.channels]), ZEROS_DEG)
    # firmware at the zero: arm horizontal; one degree more lifts a +1 servo's tip
    fw = np.radians(ZEROS_DEG)
    assert np.allclose(truth.to_physical(fw), 0.0)
    assert np.allclose(truth.to_physical(fw + np.radians(1.0)), np.radians(SIGNS))
    for bad in ((1, 1, 1, 1, 1), (1, 1, 0, 1, 1, 1)):
        with pytest.raises(InputError, match="hidden-sign"):
            hidden_map(load_servo_map(), bad)
    with pytest.raises(InputError, match="servo 2"):
        hidden_map(load_servo_map(), None, (0, 95, 0, 0, 0, 0))
    assert look(math.radians(0.2)) == HIGHER and look(math.radians(-0.2)) == LOWER
    assert look(math.radians(0.01)) == LEVEL


def test_steps_follow_the_sign_and_the_zero_keeps_the_offsets():
    offsets = np.radians([0.5, 0, 0, 0, 0, -1.0])
    base = load_servo_map()
    setup = ServoSetup(base, offsets, np.zeros(6))
    setup.apply(Action("select", 6))
    setup.apply(Action("up"))  # servo 6 has sign -1: up lowers the firmware angle
    assert math.isclose(setup.angle_deg(5), -1.0)
    setup.apply(Action("flip"))
    setup.apply(Action("up"))
    assert math.isclose(setup.angle_deg(5), 0.0, abs_tol=1e-12)
    setup.apply(Action("up"))
    setup.apply(Action("zero"))
    m = setup.servo_map()
    # the arm is horizontal (crank 0) at the firmware angle taken, offsets and all
    assert math.isclose(m.to_physical(setup.target, offsets)[5], 0.0, abs_tol=1e-12)
    assert m.channels[5].sign == 1 and setup.zeroed == [False] * 5 + [True]
    for _ in range(10):
        setup.apply(Action("finer"))
    assert math.isclose(math.degrees(setup.step), 0.05)
    for _ in range(10):
        setup.apply(Action("coarser"))
    assert math.isclose(math.degrees(setup.step), 5.0)
    with pytest.raises(InputError, match="outside its limits"):
        setup.apply(Action("angle", 80.0))
    for _ in range(40):  # up is kept inside the firmware limits
        setup.apply(Action("up"))
    assert math.isclose(setup.angle_deg(5), 75.0)


def test_the_map_file_reads_back(tmp_path):
    setup = ServoSetup(load_servo_map(), np.zeros(6), np.zeros(6))
    setup.apply(Action("sign", -1, servo=1))
    setup.apply(Action("zero_deg", 4.25, servo=3))
    path = write_servo_map(setup.servo_map(), tmp_path / "sub" / "map.toml")
    back = load_servo_map(path)
    assert back.channels == setup.servo_map().channels


def test_script_and_flags_become_actions():
    text = "servo 3  # the third\nangle -5\nup 3\nstep 0.5\nsign -1\nzero\nzero 4.5\n" \
           "hold 0.2\nwrite m.toml\n"
    names = [a.name for a in parse_script(text)]
    assert names == ["select", "angle", "up", "up", "up", "step", "sign", "zero", "zero_deg",
                     "hold", "write"]
    for bad, message in (("angel 5", "line 1: .angel 5.: unknown"), ("servo 7", "1 .. 6"),
                         ("step 9", "allowed"), ("angle x", "not a number"),
                         ("\nsign 2", "line 2")):
        with pytest.raises(InputError, match=message):
            parse_script(bad)
    actions = flag_actions(3, 5.0, ["3=-1"], ["3", "1=2.5"], "m.toml")
    assert [(a.name, a.value, a.servo) for a in actions] == [
        ("select", 3, None), ("angle", 5.0, None), ("sign", -1, 3), ("zero", None, 3),
        ("zero_deg", 2.5, 1), ("write", "m.toml", None)]
    with pytest.raises(InputError, match="needs --servo"):
        flag_actions(None, 5.0, None, None, None)
    for bad in (["3"], ["3=2"], ["9=1"]):
        with pytest.raises(InputError):
            flag_actions(None, None, bad, None, None)


def test_bad_script_line_is_bad_input_before_the_port_opens(tmp_path, capsys):
    script = tmp_path / "s.txt"
    script.write_text("servo 2\nlevel\n")
    assert main(["servo", "--port", "/nonexistent/port", "--script", str(script)]) == 2
    assert "line 2" in capsys.readouterr().err


def test_keys_arrive_whole_even_when_an_arrow_is_split():
    master, slave = os.openpty()
    try:
        with KeyReader(slave) as reader:
            os.write(master, b"3+\x1b[")
            time.sleep(0.05)
            assert reader.keys() == ["3", "+"]
            os.write(master, b"Az\x1bOB")
            time.sleep(0.05)
            assert reader.keys() == ["\x1b[A", "z", "\x1bOB"]
            assert [KEYS[k].name for k in ("\x1b[A", "z", "\x1bOB")] == ["up", "zero", "down"]
    finally:
        os.close(master)
        os.close(slave)


def test_no_terminal_and_a_bad_hidden_sign_are_bad_input(capsys):
    # pytest's standard input is no terminal: the interactive form refuses before the port
    assert main(["servo", "--port", "/nonexistent/port"]) == 2
    assert "needs a terminal" in capsys.readouterr().err
    assert main(["emulate", "--pty", "--hidden-sign", "1,1,1,1,1,2"]) == 2
    assert "servo 6" in capsys.readouterr().err


# -- against the emulator -----------------------------------------------------------------------
@pytest.mark.e2e
def test_the_eye_finds_every_hidden_sign_and_zero(params, tmp_path):
    found: list[dict] = []
    with HiddenEmulator(params) as emu:
        def drive(run, stop):
            for servo in range(1, 7):
                found.append(level_by_eye(run, servo, emu.eye))
            run.act(Action("write", str(tmp_path / "found.toml")))
            return "done"

        result = run_servo_setup(params, SetupSettings(port=emu.path, settle=0.03), drive)
        time.sleep(0.05)
        crank_after = emu.crank()
    assert result.ok and result.reason == "done"
    written = load_servo_map(result.written[0])
    assert [c.sign for c in written.channels] == list(SIGNS)
    error = np.degrees([c.zero for c in written.channels]) - np.array(ZEROS_DEG)
    assert np.max(np.abs(error)) < 0.1, error
    assert [f["flipped"] for f in found] == [False, True, True, False, False, False]
    # The exit levelled in the map found: every arm is horizontal, the servos are off.
    assert np.max(np.abs(np.degrees(crank_after))) < 0.1
    report = emu.report
    assert report["enabled"] is False
    assert report["unsafe"]["firmware_limit"] == report["unsafe"]["crank_limit"] == 0
    assert report["unsafe"]["too_fast"] == 0 and report["checked"] > 50


@pytest.mark.e2e
def test_scripted_move_sign_zero_and_write(params, tmp_path, capsys):
    out = tmp_path / "map.toml"
    with HiddenEmulator(params) as emu:
        code = main(["servo", "--port", emu.path, "--servo", "3", "--angle-deg", "5",
                     "--sign", "3=-1", "--zero", "3", "--zero", "1=2.5", "--hold", "0.2",
                     "--write", str(out), "--settle-ms", "20", "--json"])
        time.sleep(0.05)
        crank_after = emu.crank()
    assert code == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["ok"] and result["written"] == [str(out)]
    m = load_servo_map(out)
    assert m.channels[2].sign == -1 and math.isclose(math.degrees(m.channels[2].zero), 5.0)
    assert math.isclose(math.degrees(m.channels[0].zero), 2.5)
    default = load_servo_map()
    assert [c.sign for c in m.channels[3:]] == [c.sign for c in default.channels[3:]]
    # Levelled in the map found: servo 3 stays at firmware 5 deg, the true crank the
    # hidden mounting makes of it.
    truth = emu.truth
    expect = truth.to_physical(m.to_firmware(np.zeros(6)))
    assert np.allclose(crank_after, expect, atol=math.radians(0.02))
    assert math.isclose(math.degrees(crank_after[2]), (5.0 - 3.14) / -1, abs_tol=0.02)
    assert emu.report["enabled"] is False


@pytest.mark.e2e
def test_a_move_holds_until_sigterm_then_levels_and_disables(params):
    with HiddenEmulator(params) as emu:
        truth = emu.truth
        there = truth.to_physical(np.radians([0, 0, 5.0, 0, 0, 0]))[2]
        proc = subprocess.Popen([sys.executable, "-m", "stewart", "servo", "--port", emu.path,
                                 "--servo", "3", "--angle-deg", "5"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            deadline = time.monotonic() + 60.0
            while abs(emu.crank()[2] - there) > 1e-4:
                assert time.monotonic() < deadline and proc.poll() is None, "no move"
                time.sleep(0.05)
            time.sleep(0.3)
            assert proc.poll() is None  # it holds
            assert abs(emu.crank()[2] - there) < 1e-4
            proc.send_signal(signal.SIGTERM)
            out, err = proc.communicate(timeout=20.0)
        finally:
            if proc.poll() is None:
                proc.kill()
        time.sleep(0.05)
        crank_after = emu.crank()
    assert proc.returncode == 0, err
    assert "stopped by SIGTERM" in out
    # levelled in the map it started from (the bundled one), then disabled
    level = truth.to_physical(load_servo_map().to_firmware(np.zeros(6)))
    assert np.allclose(crank_after, level, atol=1e-4)
    assert emu.report["enabled"] is False


@pytest.mark.e2e
def test_the_watchdog_keeps_running_during_the_set_up(params):
    faults = FaultSettings(blackouts=((0.4, 0.15),))
    with HiddenEmulator(params, faults) as emu:
        result = run_servo_setup(
            params, SetupSettings(port=emu.path, settle=0.02),
            run_actions([Action("select", 1), Action("angle", 2.0)], final_hold=1.2))
    assert result.ok
    assert result.summary["watchdog"]["trips"] >= 1 and result.summary["watchdog"]["rearms"] >= 1
    assert emu.report["enabled"] is False


# -- the interactive form, two processes ----------------------------------------------------------
def _read_until(fd: int, text: str, timeout: float, seen: bytearray) -> None:
    deadline = time.monotonic() + timeout
    while text.encode() not in seen:
        left = deadline - time.monotonic()
        if left <= 0:
            raise AssertionError(f"no {text!r} within {timeout} s; got {bytes(seen)[-600:]!r}")
        if select.select([fd], [], [], left)[0]:
            try:
                seen += os.read(fd, 4096)
            except OSError:  # the child closed the terminal
                raise AssertionError(f"terminal closed; got {bytes(seen)[-600:]!r}") from None


@pytest.mark.e2e
def test_keys_in_a_terminal_set_sign_and_zero(tmp_path):
    out = tmp_path / "keys.toml"
    emulate, path, report_path = start_emulator(extra=[
        "--hidden-sign", ",".join(map(str, SIGNS)),
        "--hidden-zero-deg", ",".join(map(str, ZEROS_DEG))])
    master, slave = os.openpty()
    servo = None
    try:
        servo = subprocess.Popen([sys.executable, "-m", "stewart", "servo", "--port", path,
                                  "--write", str(out)],
                                 stdin=slave, stdout=slave, stderr=slave, close_fds=True)
        os.close(slave)
        seen = bytearray()
        _read_until(master, "keys:", 60.0, seen)
        for key, echo in (("3", "servo 3 selected"), ("]", "step 2 deg"),
                          ("\x1b[A", "servo 3 up: +2.00"), ("+", "servo 3 up: +4.00"),
                          ("-", "servo 3 down: +2.00"), ("s", "servo 3 sign -1"),
                          ("z", "servo 3 zero +2.00"),
                          # servo 1 10 deg up alone: the plate's joints stop it short
                          ("1", "servo 1 selected"), ("]", "step 5 deg"),
                          ("+", "servo 1 up: +5.00"), ("+", "held by the fail-safe"),
                          ("w", "servo map written"), ("q", "servos off")):
            os.write(master, key.encode())
            _read_until(master, echo, 10.0, seen)
        assert servo.wait(20.0) == 0
    finally:
        if servo is not None and servo.poll() is None:
            servo.kill()
        report = stop_emulator(emulate, report_path)
        os.close(master)
    m = load_servo_map(out)
    assert m.channels[2].sign == -1 and math.isclose(math.degrees(m.channels[2].zero), 2.0)
    default = load_servo_map()
    for i in (0, 1, 3, 4, 5):
        assert m.channels[i] == default.channels[i]
    assert report["enabled"] is False and report["unsafe"]["firmware_limit"] == 0
