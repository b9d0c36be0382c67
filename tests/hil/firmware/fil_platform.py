"""The platform of firmware-in-the-loop runs: a firmware, the ball it balances, the line.

A firmware process -- ``fw_host`` (the core with its simulated hardware layer) or
``mega_sim`` (the board image in simavr) -- talks to this harness over two sockets: its
serial line and its plant channel (``hil/firmware/host/hostio.h``). The harness owns the
physics. Every 5 ms the firmware reports the servo pulses in effect; the harness turns them
into crank angles through the simulated servos (``SERVO_CENTRE_US``, ``SERVO_US_PER_DEG``:
the hardware, not the firmware's table) and the PC's servo map, steps the emulator's exact
reduced ball model, and answers with the point where the ball presses the film. Until the
servos are first switched on, a hand holds the ball where it was put.

The serial line is relayed to a pseudo-terminal for the PC (``stewart hil``), with the link
faults of ``stewart emulate --faults`` (corrupt, drop, garbage, blackouts) in both
directions and the film faults (lifts, outliers) on the plant side. Both directions are
watched with the PC's own decoder: what the firmware received (after the faults) and what it
sent (before them) are known independently of the firmware's counters. The emulator's
SafetyMonitor judges every set of pulses (limits, speed, assembly) after the run, from the
log, so that judging costs the run no time.

    python tests/hil/firmware/fil_platform.py [--simavr] [--ball X Y] [--faults SPEC]
        [--seed N] [--firmware-report FILE] [--tick-log FILE] [--profile FILE]
        [--report FILE]

prints ``PTY /dev/pts/N`` and runs until SIGTERM or SIGINT; prints ``FAULT <tick>`` when the
firmware reports its watchdog's FAULT, ``SERVOS-OFF <tick>`` once 20 measurements with the
servos off followed it, and ``REPORT`` when the report is written.
"""

from __future__ import annotations

import argparse
import json
import os
import select
import selectors
import signal
import socket
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from fw_project import (
    BOARD_ELF,
    HOST_DIR,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    EmulatorSettings,
    Kinematics,
    MessageDecoder,
    ReducedBall,
    SafetyMonitor,
    ServoSetpoints,
    Status,
    build_model,
    load_params,
    load_servo_map,
    open_pty,
    parse_faults,
)

DT = 0.005
#: The simulated servos: pulse at angle 0 [us] and pulse change per degree [us/deg].
SERVO_CENTRE_US = 1500.0
SERVO_US_PER_DEG = 10.0


def pulses_to_firmware_angles(pulses_half_us: np.ndarray) -> np.ndarray:
    """Where the simulated servos turn for pulses in 0.5 us counts: firmware angles [rad], (6,)."""
    us = np.asarray(pulses_half_us, float) / 2.0
    return np.radians((us - SERVO_CENTRE_US) / SERVO_US_PER_DEG)


class Wire:
    """One direction of the line: faults on the chunks that pass, counted."""

    def __init__(self, faults, rng: np.random.Generator, counts: dict) -> None:
        self.f, self.rng, self.counts = faults, rng, counts

    def apply(self, data: bytes, blackout: bool) -> bytes:
        f, rng, c = self.f, self.rng, self.counts
        if blackout:
            c["blackout"] += 1
            return b""
        if f.drop and rng.random() < f.drop:
            c["dropped"] += 1
            return b""
        if f.corrupt and rng.random() < f.corrupt:
            b = bytearray(data)
            b[int(rng.integers(0, len(b)))] ^= 1 << int(rng.integers(0, 8))
            data = bytes(b)
            c["corrupted"] += 1
        if f.garbage and rng.random() < f.garbage:
            junk = rng.integers(0, 256, int(rng.integers(1, 21)), np.uint8).tobytes()
            data = junk + data
            c["garbage"] += 1
        return data


class Platform:
    """The harness (see the module docstring); :meth:`run` serves until :meth:`stop`."""

    def __init__(self, simavr: bool = False, ball=(0.03, -0.02), faults=None, seed: int = 0,
                 firmware_report: Path | None = None, tick_log: Path | None = None,
                 profile: Path | None = None) -> None:
        self.params = load_params()
        self.servo_map = load_servo_map()
        stewart = build_model(self.params)
        # two RK4 steps of 2.5 ms per period: the ball's motion within a period is smooth
        self.physics = ReducedBall(self.params, Kinematics(stewart),
                                   EmulatorSettings(ball=tuple(ball), seed=seed, substeps=2), DT)
        self.stewart = stewart
        self.half = np.array(self.params.touch_film_half_size)
        self.faults = faults or parse_faults([])
        self.rng = np.random.default_rng(seed)
        self.counts = {k: 0 for k in ("corrupted", "dropped", "garbage", "blackout", "lifted",
                                      "outliers", "pc_bytes_dropped")}
        self.to_fw = Wire(self.faults, self.rng, self.counts)
        self.to_pc = Wire(self.faults, self.rng, self.counts)
        self.seen_in = MessageDecoder()   # what the firmware received
        self.seen_out = MessageDecoder()  # what the firmware sent
        self.tick = 0
        self.stream_tick: int | None = None
        self.released = False
        self.log = {"on": [], "pulses": [], "ball": [], "contact": []}
        self.acks: list[list[int]] = []
        self.setpoints: list[list[int]] = []
        self.configurations: list[list[int]] = []
        self.meas = {"tick": [], "seq": [], "timestamp_us": [], "flags": []}
        self.stopping = False
        self.fault_at: int | None = None
        self.off_after_fault = 0
        # the PC's end
        self.pc_port, self.path, self._slave = open_pty()
        os.set_blocking(self.pc_port.fd, False)
        # the firmware's sockets
        uart_mine, uart_theirs = socket.socketpair()
        plant_mine, plant_theirs = socket.socketpair()
        self.uart, self.plant = uart_mine, plant_mine
        self.plant_buf = b""
        self.fw_report = firmware_report or Path(tempfile.mkstemp(suffix=".json")[1])
        if simavr:
            cmd = [str(HOST_DIR / "mega_sim"), str(BOARD_ELF)]
        else:
            cmd = [str(HOST_DIR / "fw_host")]
        cmd += ["--uart-fd", str(uart_theirs.fileno()), "--plant-fd",
                str(plant_theirs.fileno()), "--seed", str(seed + 1), "--report",
                str(self.fw_report)]
        if simavr and tick_log is not None:
            cmd += ["--tick-log", str(tick_log)]  # mega_sim: busy cycles, bytes in, out per tick
        if simavr and profile is not None:
            cmd += ["--profile", str(profile)]  # mega_sim: awake cycles per flash address
        self.child = subprocess.Popen(cmd, pass_fds=(uart_theirs.fileno(), plant_theirs.fileno()),
                                      stdout=subprocess.DEVNULL)
        uart_theirs.close()
        plant_theirs.close()
        self.uart.setblocking(False)
        self.plant.sendall(self._answer())  # where the ball starts

    # -- the physics ------------------------------------------------------------------------
    def _in(self, windows, tick: int) -> bool:
        if self.stream_tick is None:
            return False
        t = (tick - self.stream_tick) * DT
        return any(a <= t < a + d for a, d in windows)

    def _plant(self, line: bytes) -> bytes:
        parts = line.split()
        on = parts[2] == b"1"
        pulses = np.array([int(p) for p in parts[3:9]])
        target = None
        if on:
            target = self.servo_map.to_physical(pulses_to_firmware_angles(pulses))
            self.released = True
        if self.released:
            self.physics.step(target)
        self.log["on"].append(int(on))
        self.log["pulses"].append(pulses.tolist())
        self.tick += 1
        return self._answer()

    def _answer(self) -> bytes:
        """The film's view of the ball now (for the firmware's next reading)."""
        pos = self.physics.position
        contact = self.physics.on_plate and bool(np.all(np.abs(pos) <= self.half))
        if contact and self._in(self.faults.lifts, self.tick):
            contact = False
            self.counts["lifted"] += 1
        read = pos.copy()
        if contact and self.faults.outlier and self.rng.random() < self.faults.outlier:
            size = self.faults.outlier_size
            read = read + self.rng.uniform(-size, size, 2)
            self.counts["outliers"] += 1
        u, v = (read + self.half) / (2 * self.half)
        self.log["ball"].append(pos.tolist())
        self.log["contact"].append(int(contact))
        return f"B {u:.7f} {v:.7f} {int(contact)}\n".encode()

    # -- the line ---------------------------------------------------------------------------
    def _from_firmware(self, data: bytes) -> None:
        for m in self.seen_out.feed(data):
            if isinstance(m, BallMeasurement):
                if self.stream_tick is None:
                    self.stream_tick = self.tick
                for k, v in (("tick", self.tick), ("seq", m.seq),
                             ("timestamp_us", m.timestamp_us),
                             ("flags", int(m.contact) | int(m.servos_enabled) << 1)):
                    self.meas[k].append(v)
                if self.fault_at is not None and not m.servos_enabled:
                    self.off_after_fault += 1
                    if self.off_after_fault == 20:
                        print(f"SERVOS-OFF {self.tick}", flush=True)
            elif isinstance(m, Acknowledgement):
                self.acks.append([self.tick, m.acked_type, m.acked_seq, int(m.status),
                                  int(m.servos_enabled), int(m.streaming), m.rx_errors])
                if m.acked_type == 0 and m.status == Status.FAULT:
                    self.fault_at = self.tick
                    print(f"FAULT {self.tick}", flush=True)
        out = self.to_pc.apply(data, self._in(self.faults.blackouts, self.tick))
        if out:
            self._to_pc(out)

    def _to_pc(self, out: bytes) -> None:
        """Write every byte to the PC's pty: a non-blocking write may take only part of
        them, and the rest waits (up to 50 ms) for room. What still finds none is lost and
        counted, as a line that nobody reads loses it."""
        view = memoryview(out)
        while view:
            try:
                view = view[os.write(self.pc_port.fd, view):]
            except BlockingIOError:
                if not select.select([], [self.pc_port.fd], [], 0.05)[1]:
                    break
            except OSError:
                break
        self.counts["pc_bytes_dropped"] += len(view)

    def _from_pc(self, data: bytes) -> None:
        out = self.to_fw.apply(data, self._in(self.faults.blackouts, self.tick))
        if not out:
            return
        for m in self.seen_in.feed(out):
            if isinstance(m, ServoSetpoints):
                self.setpoints.append([self.tick, int(m.reply), m.reply_to])
            elif isinstance(m, Configuration):
                self.configurations.append([self.tick, m.seq, int(m.servos_enabled)
                                            | int(m.streaming) << 1])
        self.uart.sendall(out)

    def run(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self.plant, selectors.EVENT_READ, "plant")
        sel.register(self.uart, selectors.EVENT_READ, "uart")
        sel.register(self.pc_port.fd, selectors.EVENT_READ, "pc")
        while not self.stopping:
            for key, _ in sel.select(0.05):
                if key.data == "plant":
                    data = self.plant.recv(4096)
                    if not data:
                        return
                    self.plant_buf += data
                    while b"\n" in self.plant_buf:
                        line, self.plant_buf = self.plant_buf.split(b"\n", 1)
                        self.plant.sendall(self._plant(line))
                elif key.data == "uart":
                    try:
                        data = self.uart.recv(4096)
                    except BlockingIOError:
                        continue
                    if not data:
                        return
                    self._from_firmware(data)
                else:
                    try:
                        data = os.read(self.pc_port.fd, 4096)
                    except (BlockingIOError, OSError):
                        continue
                    if data:
                        self._from_pc(data)

    def judge(self) -> SafetyMonitor:
        """The emulator's safety monitor over every set of pulses the servos got."""
        monitor = SafetyMonitor(self.params, self.servo_map, Kinematics(self.stewart), DT)
        last_on = False
        last = None
        for on, pulses in zip(self.log["on"], self.log["pulses"], strict=True):
            if on:
                firmware = pulses_to_firmware_angles(np.array(pulses))
                crank = self.servo_map.to_physical(firmware)
                if not last_on:
                    monitor.restart(crank)
                if last is None or pulses != last or not last_on:
                    monitor.check(firmware, crank)
                else:
                    monitor.checked += 1  # the same pose again: it assembled a tick ago
                last = pulses
            last_on = bool(on)
        return monitor

    def stop(self) -> dict:
        """End the firmware and return the report."""
        self.uart.close()  # the firmware sees its line end and writes its report
        try:
            self.child.wait(10)
        except subprocess.TimeoutExpired:
            self.child.kill()
            self.child.wait()
        self.plant.close()
        self.pc_port.close()
        os.close(self._slave)
        try:
            firmware = json.loads(self.fw_report.read_text())
        except (OSError, ValueError):
            firmware = {}
        c = self.seen_in.counters
        monitor = self.judge()
        return {
            "ticks": self.tick, "released": self.released, "ball": self.physics.position.tolist(),
            "on_plate": bool(self.physics.on_plate), "unsafe": dict(monitor.unsafe),
            "unsafe_total": monitor.total_unsafe, "checked": monitor.checked,
            "worst_speed_fraction": monitor.worst_speed, "counts": self.counts,
            "to_firmware": self.seen_in.summary(), "from_firmware": self.seen_out.summary(),
            "to_firmware_errors": c.crc_errors + c.unknown_type + c.bad_length + c.bad_value
            + self.seen_in.slip.counters.dropped_bad_escape
            + self.seen_in.slip.counters.dropped_oversize,
            "acks": self.acks, "setpoints": self.setpoints,
            "configurations": self.configurations, "measurements": self.meas, "log": self.log,
            "stream_tick": self.stream_tick, "firmware": firmware,
        }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--simavr", action="store_true", help="the board image in simavr")
    ap.add_argument("--ball", type=float, nargs=2, default=(0.03, -0.02), metavar=("X", "Y"))
    ap.add_argument("--faults", action="append", default=None)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--firmware-report", type=Path, default=None)
    ap.add_argument("--tick-log", type=Path, default=None,
                    help="with --simavr: one line per tick (busy cycles, bytes in, bytes out)")
    ap.add_argument("--profile", type=Path, default=None,
                    help="with --simavr: the awake cycles per flash address of the image")
    ap.add_argument("--report", type=Path, required=True)
    args = ap.parse_args(argv)
    platform = Platform(args.simavr, args.ball, parse_faults(args.faults), args.seed,
                        args.firmware_report, args.tick_log, args.profile)

    def on_signal(*_: object) -> None:
        platform.stopping = True

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, on_signal)
    print(f"PTY {platform.path}", flush=True)
    platform.run()
    report = platform.stop()
    args.report.write_text(json.dumps(report))
    print("REPORT", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())


class PlatformProcess:
    """The harness as a process (``with PlatformProcess(tmp_path, ...) as p: p.path``)."""

    def __init__(self, tmp_path: Path, *args: str) -> None:
        self.report_path = tmp_path / "platform.json"
        self.proc = subprocess.Popen(
            [sys.executable, str(Path(__file__).resolve()), "--report", str(self.report_path),
             *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        line = self.proc.stdout.readline()
        if not line.startswith("PTY "):
            self.proc.kill()
            raise RuntimeError(f"the platform did not start: {line!r} {self.proc.stderr.read()}")
        self.path = line.split()[1]

    def wait_for(self, word: str, timeout: float) -> str:
        """The next output line that starts with ``word`` (its wait never ends early)."""
        ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        while ready:
            line = self.proc.stdout.readline()
            if not line or line.startswith(word):
                return line
            ready, _, _ = select.select([self.proc.stdout], [], [], timeout)
        raise TimeoutError(f"no {word!r} line within {timeout} s")

    def stop(self) -> dict:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
        try:
            self.proc.wait(60)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait()
        return json.loads(self.report_path.read_text())

    def __enter__(self) -> PlatformProcess:
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.stop()
