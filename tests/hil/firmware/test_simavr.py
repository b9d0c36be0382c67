"""The board image itself (``build/mega2560/firmware.elf``) on a simulated ATmega2560
(``mega_sim``, simavr): USART0 on the PC's pty through the harness, the film on the ADC, the
servo pulses measured on the timers' compare pins, the CPU's awake cycles counted per tick.

``stewart hil`` completes the start-up and streams; the measurements' firmware time stamps
show that sampling never slips, the pulses' widths and period are the table's, and the
firmware's work per 5 ms tick stays within its budget. The hardware watchdog resets a stalled
firmware, which comes back with its servos off.
"""

from __future__ import annotations

import subprocess
import time

import numpy as np
import pytest
from fil_platform import PlatformProcess
from fw_project import (
    Acknowledgement,
    BallMeasurement,
    Configuration,
    Link,
    RunSettings,
    ServoSetpoints,
    Status,
    load_params,
    open_port,
    run_hil,
)

TICK_CYCLES = 80_000  # 5 ms at 16 MHz
STATIC_RAM = 915  # data + bss of the image (make size); the test reads it again below
#: The firmware's budget: at most a quarter of the MCU in every 5 ms tick, interrupts included.
TICK_BUDGET = 0.25


def static_ram(elf) -> int:
    out = subprocess.run(["avr-size", "-A", str(elf)], capture_output=True, text=True,
                         check=True).stdout
    sizes = {p[0]: int(p[1]) for p in (line.split() for line in out.splitlines()) if len(p) >= 2
             and p[1].isdigit()}
    return sizes.get(".data", 0) + sizes.get(".bss", 0) + sizes.get(".noinit", 0)


def stream(tmp_path, seconds: float):
    with PlatformProcess(tmp_path, "--simavr", "--ball", "0.03", "-0.02") as platform:
        result = run_hil(load_params(), RunSettings(port=platform.path, duration=seconds,
                                                    controller="offset-free-mpc",
                                                    log=tmp_path / "sim.tlog"))
        report = platform.stop()
    return result, report


def check_stream(result, report, seconds: float, elf) -> None:
    assert result.ok and result.reason == "end of run", result.reason
    assert report["unsafe_total"] == 0, report["unsafe"]
    sim = report["firmware"]
    assert sim["boots"] == 1 and sim["wdt_resets"] == 0 and sim["film_violations"] == 0
    # one measurement per 5 ms of the firmware's clock, none lost: sampling never slipped
    m = report["measurements"]
    ts = np.array(m["timestamp_us"], dtype=np.int64)
    assert len(ts) >= 200 * seconds
    sent = report["from_firmware"]  # every message's sequence number was seen, in order
    assert sent["missing"] == 0 and sent["seq_jumps"] == 0 and sent["crc_errors"] == 0
    dt = np.diff(ts) % 2**32
    assert np.all(np.abs(dt - 5000) <= 10), (dt.min(), dt.max())
    assert result.summary["decoder"]["crc_errors"] == 0
    # the pulses: the table's widths, at the configured 200 Hz
    for ch in sim["pulses"]:
        assert ch["period_us"] == pytest.approx(5000.0, abs=0.1)
        assert 750.0 <= ch["width_us"] <= 2250.0 and ch["count"] > 0
    # the firmware's work per 5 ms tick, interrupts included, in CPU cycles
    tick = sim["tick"]
    assert tick["count"] >= 200 * seconds
    assert tick["busy_mean_cycles"] < 0.25 * TICK_CYCLES, tick
    assert tick["busy_max_cycles"] < 0.5 * TICK_CYCLES, tick
    # RAM: static data, bss and the deepest stack within half of the 8 KiB
    assert 0 < sim["stack_bytes"] < 1024
    assert static_ram(elf) + sim["stack_bytes"] <= 4096


def test_stewart_hil_starts_and_streams_on_the_simulated_board(simavr, board_image, tmp_path):
    result, report = stream(tmp_path, 3.0)
    check_stream(result, report, 3.0, board_image)
    assert np.linalg.norm(report["ball"]) < 0.02  # balancing (3 s: not yet settled)


@pytest.mark.slow
def test_ten_seconds_at_200_hz_on_the_simulated_board(simavr, board_image, tmp_path):
    result, report = stream(tmp_path, 10.0)
    check_stream(result, report, 10.0, board_image)
    assert np.linalg.norm(report["ball"]) < 3e-3
    # every tick within the budget, the worst one included (simulated cycles: the same on a
    # loaded host, up to how the PC's setpoints bunch; the firmware handles two per tick)
    tick = report["firmware"]["tick"]
    assert tick["busy_max_cycles"] < TICK_BUDGET * TICK_CYCLES, tick
    assert tick["busy_p99_percent"] < 100 * TICK_BUDGET, tick
    assert tick["busy_mean_cycles"] < 0.15 * TICK_CYCLES, tick


def test_a_burst_of_setpoints_is_taken_whole_over_the_next_ticks(simavr, board_image, tmp_path):
    """Twelve setpoints at once (a PC 60 ms behind): the firmware handles two per tick, the
    rest waits in its receive ring; none is lost or damaged, and the last one is where the
    servos go."""
    rep = tmp_path / "burst.json"
    sim = subprocess.Popen([str(simavr), str(board_image), "--pty", "--ball", "0.03", "-0.02",
                            "--report", str(rep)], stdout=subprocess.PIPE, text=True)
    try:
        link = Link(open_port(sim.stdout.readline().split()[1]))
        # the firmware's watchdog at 2 s: the pauses below are no silence to it
        link.send(Configuration(streaming=True, watchdog_ms=2000))
        link.send(ServoSetpoints(angles=(0.0,) * 6))
        link.send(Configuration(streaming=True, servos_enabled=True, watchdog_ms=2000))
        deadline = time.monotonic() + 10.0
        while time.monotonic() < deadline:
            got = link.receive(0.05)
            if got and isinstance(got[1], Acknowledgement) and got[1].servos_enabled:
                break
        step = np.radians(0.25)
        last = tuple(12 * step * s for s in (1, -1, 1, -1, 1, -1))
        link.write_raw(b"".join(link.encoder.encode(ServoSetpoints(
            angles=tuple(k * step * s for s in (1, -1, 1, -1, 1, -1))))
            for k in range(1, 13)))
        time.sleep(0.3)
        link.send(Configuration(streaming=True, servos_enabled=True, watchdog_ms=2000))
        ack = None
        deadline = time.monotonic() + 10.0
        while ack is None and time.monotonic() < deadline:
            got = link.receive(0.05)
            if got and isinstance(got[1], Acknowledgement) and got[1].acked_type:
                ack = got[1]
        assert ack is not None and ack.status == Status.OK and ack.rx_errors == 0
    finally:
        sim.terminate()
        sim.wait(10)
    report = __import__("json").loads(rep.read_text())
    assert report["wdt_resets"] == 0 and report["pulses_on"] == 1
    for ch, angle in zip(report["pulses"], last, strict=True):
        assert ch["width_us"] == pytest.approx(1500.0 + 10.0 * np.degrees(angle), abs=0.6)


def test_the_hardware_watchdog_resets_a_stalled_firmware(simavr, board_image, tmp_path):
    """Timer1 (the tick) stops 300 ms after the servos came on: no tick feeds the watchdog, the
    chip resets, and the firmware comes back quiet, with its servos off."""
    rep = tmp_path / "stall.json"
    sim = subprocess.Popen([str(simavr), str(board_image), "--pty", "--ball", "0.5", "0.5",
                            "--stall-after-ms", "300", "--report", str(rep)],
                           stdout=subprocess.PIPE, text=True)
    try:
        path = sim.stdout.readline().split()[1]
        link = Link(open_port(path))
        link.send(Configuration(streaming=True))
        link.send(ServoSetpoints(angles=(0.0,) * 6))
        link.send(Configuration(streaming=True, servos_enabled=True))
        enabled = rebooted = None
        last_seq = -1
        answered = 0
        deadline = time.monotonic() + 30.0
        while rebooted is None and time.monotonic() < deadline:
            got = link.receive(0.05)
            if got is None:
                # quiet: the ticks stopped. Its main loop may still answer for the watchdog's
                # 60 ms; after the reset only a configuration makes it speak again.
                if enabled is not None:
                    link.send(Configuration(streaming=True))
                continue
            msg = got[1]
            if isinstance(msg, Acknowledgement) and msg.servos_enabled:
                enabled = msg
            elif isinstance(msg, BallMeasurement) and msg.servos_enabled:
                link.send(ServoSetpoints(angles=(0.0,) * 6, reply=True, reply_to=msg.seq))
                answered += 1
            if enabled is not None and msg.seq < last_seq:
                rebooted = msg  # its sequence numbers started again: a fresh boot
            last_seq = msg.seq
        assert enabled is not None and rebooted is not None
        assert answered >= 40  # it ran with the servos on before the stall
        # it came back quiet: the first thing it said was the answer to a configuration
        assert isinstance(rebooted, Acknowledgement) and rebooted.seq == 0
        # let the rebooted firmware run for ten servo periods: its pins must stay quiet
        settle = time.monotonic() + 0.2
        while time.monotonic() < settle:
            link.receive(0.02)
    finally:
        sim.terminate()
        sim.wait(10)
    report = __import__("json").loads(rep.read_text())
    assert report["stalled"] == 1
    assert report["wdt_resets"] == 1 and report["boots"] == 2
    assert report["pulses_on"] == 0
