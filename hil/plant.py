"""The real platform as a control-loop Plant: the serial link with its fail-safe.

``stewart hil`` runs :class:`stewart.control.loop.ControlLoop` on a :class:`HilPlant`, with the
estimators and controllers of the SIL studies. One tick is started by each measurement
that arrives (a blocking read with a timeout, :meth:`stewart.hil.transport.Link.receive`):

- :meth:`HilPlant.apply` sends the servo command for the measurement that started the tick
  (through :class:`~stewart.hil.failsafe.CommandGuard` and the servo map), then blocks until the
  next measurement and returns it; its halves :meth:`HilPlant.send` and
  :meth:`HilPlant.receive` let the loop run a controller's preparation after the bytes are
  written and before the read. With ``send_on_arrival`` (the thesis's VI-A delay
  handling, together with the MPC's ``delay_compensation``) the command is held instead and
  written the moment the next measurement arrives: a constant one-period delay, which the
  controller plans for.
- If the PC falls behind and several measurements are waiting, the newest one starts the
  tick and the older ones are counted as ``stale``.
- No valid measurement for ``watchdog_timeout``: the call returns an invalid measurement,
  the :class:`~stewart.hil.failsafe.Watchdog` takes the servos from the controller (hold, then
  level) and gives them back after a run of good measurements. While it has them
  (:meth:`HilPlant.controlling` is False) the loop runs neither the observer nor the
  controller; on re-arm it restarts both from the measurement (``take_restart``).
- The firmware takes the servos away (an ``Acknowledgement`` with status FAULT, or a
  measurement with ``servos_enabled`` = 0 while the PC has them enabled, e.g. its own
  watchdog fired): :class:`~stewart.hil.errors.FirmwareFault` ends the run (PROTOCOL.md 9.5).

Lifecycle (:meth:`HilPlant.start`, called by ``reset``): first the ``boot_wait`` (a board
that resets when its port opens, as the Arduino Mega does, is in its bootloader meanwhile);
then nothing moves until the configuration is acknowledged (matching protocol version), the
first ``rearm_ticks`` measurements are sane and the enable is acknowledged.
:meth:`HilPlant.close` (every exit path, a failed start-up too) slews to the level pose
(unless the firmware said its servos are off), disables the servos, stops the streaming and
closes the port.

Per-measurement telemetry goes into preallocated arrays (:data:`LINK_CHANNELS`, a
:class:`~stewart.control.ticklog.TickLog`), which :class:`~stewart.hil.logwriter.ChunkedLogWriter`
copies to disk from another process: no I/O but the port's in the tick.

One module, a little over 400 lines: the start-up, the tick and the exit are the one state
machine of :class:`HilPlant` (the watchdog's state, the guard's last command, the log row
of the tick, what the firmware said), and each reads only beside the others.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from stewart.control.interfaces import Measurement, Plant
from stewart.control.ticklog import TickLog
from stewart.exceptions import InputError
from stewart.hil.errors import FirmwareFault, HandshakeFailed, LinkLost
from stewart.hil.failsafe import CommandGuard, FailSafeSettings, State, Watchdog
from stewart.hil.protocol import (
    PROTOCOL_VERSION,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    ServoSetpoints,
    Status,
    spec_for,
)
from stewart.hil.servo_map import ServoMap
from stewart.hil.transport import Link
from stewart.params import PlatformParams

#: Per-measurement channels of the link log (widths).
LINK_CHANNELS = {
    "arrival": 1, "written": 1, "latency": 1, "fw_time": 1, "seq": 1, "timeout": 1,
    "state": 1, "guard_flags": 1, "command": 6, "firmware": 6, "ball": 2, "contact": 1,
    "pressure": 1, "missing": 1, "stale": 1, "rx_errors": 1, "pc_time": 1, "send_time": 1,
}


#: Longest ``boot_wait`` [s].
MAX_BOOT_WAIT = 30.0


@dataclass(frozen=True)
class HilSettings:
    """Settings of :class:`HilPlant`.

    Attributes:
        control_dt: the measurement period [s] (the firmware's rate, 200 Hz).
        send_on_arrival: thesis VI-A delay handling (see the module docstring).
        configuration: what is sent to the firmware (``servos_enabled`` is set by the
            lifecycle).
        ack_timeout: wait per configuration attempt [s]; ack_attempts: attempts.
        start_timeout: wait for the first sane measurements [s].
        exit_ramp_time: longest slew to level on exit [s].
        failsafe: watchdog and guard settings.
        boot_wait: wait after the port was opened, before the handshake [s]. Opening the USB
            serial port of an Arduino Mega resets the board, whose bootloader then listens
            for about 1.5-2 s before the firmware runs: 2 s there; 0 for the emulator and for
            boards that do not reset.
    """

    control_dt: float = 0.005
    send_on_arrival: bool = False
    configuration: Configuration = field(default_factory=Configuration)
    ack_timeout: float = 0.3
    ack_attempts: int = 3
    start_timeout: float = 3.0
    exit_ramp_time: float = 1.0
    failsafe: FailSafeSettings = field(default_factory=FailSafeSettings)
    boot_wait: float = 0.0

    def __post_init__(self) -> None:
        if not 0.001 <= self.control_dt <= 0.1:
            raise InputError(f"control_dt = {self.control_dt!r} s: allowed [0.001, 0.1] s")
        if not 1 <= self.ack_attempts <= 20:
            raise InputError(f"ack_attempts = {self.ack_attempts!r}: allowed 1 .. 20")
        if not 0.0 <= self.boot_wait <= MAX_BOOT_WAIT:
            raise InputError(f"boot_wait = {self.boot_wait!r} s: allowed "
                             f"[0, {MAX_BOOT_WAIT:g}] s")


class HilPlant(Plant):
    """The platform over a :class:`~stewart.hil.transport.Link` (see the module docstring).

    Args:
        link: the open link.
        params: the platform (limits, geometry, film size, servo zero offsets).
        servo_map: the firmware's servo mapping.
        settings: plant settings.
        ticks: capacity of the telemetry log [rows] (one per measurement or timeout).
        shared_log: put the telemetry log in shared memory (for a writer process).
        sleep: how the ``boot_wait`` is waited (``time.sleep``; a test passes a fake clock's).
    """

    def __init__(self, link: Link, params: PlatformParams, servo_map: ServoMap,
                 settings: HilSettings | None = None, ticks: int = 200 * 60,
                 shared_log: bool = False, sleep: Callable[[float], None] = time.sleep) -> None:
        self.link = link
        self._sleep = sleep
        self.params = params
        self.servo_map = servo_map
        self.settings = s = settings or HilSettings()
        self.control_dt = s.control_dt
        self.offsets = params.servo_zero_offsets_array
        self.guard = CommandGuard(params, servo_map, s.failsafe, s.control_dt)
        self.watchdog = Watchdog(s.failsafe)
        self.log = TickLog(ticks, LINK_CHANNELS, shared=shared_log)
        self.half = np.array(params.touch_film_half_size) + s.failsafe.film_margin
        self.enabled = False
        self.started = False
        self.closed = False
        self.configured = False   # a configuration was sent: close() stops the firmware
        self.firmware_off = False  # the firmware said its servos are off (no setpoints then)
        self.fault: str | None = None
        self.last_status: Acknowledgement | None = None
        self.stale = 0
        self.t0 = time.perf_counter()
        self._row: dict | None = None
        self._requested: np.ndarray | None = None
        self._last_meas: BallMeasurement | None = None
        self._last_ball = np.zeros(2)
        self._fw_base: int | None = None
        self._fw_last = 0
        self._fw_wraps = 0
        self._deadline = 0.0
        self._entered = 0.0

    # -- lifecycle --------------------------------------------------------------------------
    def _configure(self, enabled: bool, streaming: bool = True) -> Acknowledgement:
        cfg = replace(self.settings.configuration, servos_enabled=enabled,
                      streaming=streaming)
        type_id = spec_for(Configuration).type_id
        for _ in range(self.settings.ack_attempts):
            seq = self.link.encoder.next_seq
            self.configured = True
            self.link.send(cfg)
            deadline = time.perf_counter() + self.settings.ack_timeout
            while (left := deadline - time.perf_counter()) > 0:
                got = self.link.receive(left)
                if got is None:
                    break
                msg = got[1]
                if (isinstance(msg, Acknowledgement) and msg.acked_type == type_id
                        and msg.acked_seq == seq):
                    if msg.version != PROTOCOL_VERSION:
                        raise HandshakeFailed(f"firmware speaks protocol version "
                                              f"{msg.version}, the PC {PROTOCOL_VERSION}",
                                              "ack")
                    if msg.status != Status.OK:
                        raise HandshakeFailed(f"firmware refused the configuration: "
                                              f"{msg.status.name}", "ack")
                    if msg.servos_enabled != enabled:
                        raise HandshakeFailed(f"firmware acknowledged but reports "
                                              f"servos_enabled={msg.servos_enabled}", "ack")
                    return msg
        raise HandshakeFailed(f"no acknowledgement of the configuration after "
                              f"{self.settings.ack_attempts} attempts of "
                              f"{self.settings.ack_timeout:g} s", "ack")

    def _sane(self, m: BallMeasurement) -> bool:
        return bool(m.contact and abs(m.x) <= self.half[0] and abs(m.y) <= self.half[1])

    def start(self) -> Measurement:
        """Boot wait, configure, wait for sane measurements, enable; the first measurement."""
        if self.settings.boot_wait > 0.0:
            self._sleep(self.settings.boot_wait)
        self.link.drain()  # what came before (a bootloader's output) is no answer
        self._configure(enabled=False)
        need = self.settings.failsafe.rearm_ticks
        good, deadline = 0, time.perf_counter() + self.settings.start_timeout
        last = None
        while good < need:
            left = deadline - time.perf_counter()
            got = self.link.receive(max(left, 0.0))
            if got is None:
                raise HandshakeFailed(f"{good} of {need} sane measurements within "
                                      f"{self.settings.start_timeout:g} s (ball on the "
                                      "film, contact, inside it?)", "measurements")
            msg = got[1]
            if isinstance(msg, Acknowledgement) and msg.status == Status.FAULT:
                self._firmware_fault(msg)
            if isinstance(msg, BallMeasurement):
                if msg.servos_enabled:
                    raise HandshakeFailed("the firmware's measurements report its servos "
                                          "enabled, though the PC configured them off",
                                          "measurements")
                last = msg
                good = good + 1 if self._sane(last) else 0
        # The servos start from the level pose: send it before enabling them.
        self.guard.reset()
        self._write(self.guard.level)
        self.enabled = True  # from here on, close() disables them (even if the ack is lost)
        self._configure(enabled=True)
        self.link.drain()
        got = self.link.receive(self.settings.start_timeout)
        while got is not None and not isinstance(got[1], BallMeasurement):
            got = self.link.receive(self.settings.start_timeout)
        if got is None:
            raise HandshakeFailed("no measurement after enabling the servos", "enable")
        if not got[1].servos_enabled:
            raise HandshakeFailed("the firmware acknowledged the enable, but its next "
                                  "measurement reports the servos off", "enable")
        self.watchdog.state = State.ARMED
        self.watchdog.last_good = got[0]
        self.watchdog.good_run = need
        self.started = True
        self.t0 = got[0]
        return self._accept(got[0], got[1])

    def reset(self, ball: tuple[float, float] = (0.0, 0.0)) -> Measurement:
        """Start the link (``ball`` is ignored: the real ball is where it is)."""
        if self.started:
            raise InputError("HilPlant.reset: the link is already started (one run per plant)")
        return self.start()

    # -- the tick ---------------------------------------------------------------------------
    def _write(self, crank: np.ndarray, reply_to: int | None = None) -> np.ndarray:
        """Send one setpoint; ``reply_to``: the measurement it answers (None: none)."""
        firmware = self.servo_map.to_firmware(crank, self.offsets)
        self.link.send(ServoSetpoints(angles=tuple(firmware), reply=reply_to is not None,
                                      reply_to=0 if reply_to is None else reply_to))
        return firmware

    def _send_for_tick(self) -> None:
        """The one write of a tick: the guarded command (or the safe one) for its row."""
        row = self._row
        if row is None:
            return
        state = self.watchdog.state
        if state == State.ARMED and self._requested is not None:
            cmd, flags = self.guard(self._requested)
        elif state == State.LEVEL:
            cmd, flags = self.guard.toward_level()
        else:  # HOLD: repeat the last command
            cmd, flags = self.guard.last.copy(), 0
        firmware = self._write(cmd, reply_to=int(row["seq"]) if row["seq"] >= 0 else None)
        written = time.perf_counter()
        row.update(written=written - self.t0, latency=written - row["_arrival"],
                   pc_time=self._entered - row["_arrival"], send_time=written - self._entered,
                   command=cmd, firmware=firmware, guard_flags=flags, state=int(state))
        self._commit()

    def _commit(self) -> None:
        row = self._row
        if row is None:
            return
        row.pop("_arrival")
        self.log.record(**row)
        self._row = None

    def _new_row(self, arrival: float, timeout: bool, m: BallMeasurement | None) -> None:
        c = self.link.decoder.counters
        self._commit()  # a row never answered (should not happen) is kept without latency
        self._row = {
            "_arrival": arrival, "arrival": arrival - self.t0, "timeout": float(timeout),
            "seq": -1 if m is None else m.seq, "fw_time": self._fw_seconds(m),
            "ball": self._last_ball if m is None else (m.x, m.y),
            "contact": 0.0 if m is None else float(m.contact),
            "pressure": 0.0 if m is None else m.pressure, "missing": c.missing,
            "stale": self.stale, "rx_errors": c.crc_errors + c.bad_length + c.bad_value
            + c.unknown_type + self.link.decoder.slip.counters.dropped_bad_escape,
            "state": int(self.watchdog.state)}

    def _fw_seconds(self, m: BallMeasurement | None) -> float:
        if m is None:
            return np.nan
        if self._fw_base is None:
            self._fw_base = m.timestamp_us
        elif m.timestamp_us < self._fw_last:
            self._fw_wraps += 1
        self._fw_last = m.timestamp_us
        return (m.timestamp_us + (self._fw_wraps << 32) - self._fw_base) * 1e-6

    def _accept(self, arrival: float, m: BallMeasurement) -> Measurement:
        good = self._sane(m)
        self.watchdog.measurement(arrival, good, m.contact)
        self._new_row(arrival, False, m)
        self._last_meas = m
        if good:
            self._last_ball = np.array([m.x, m.y])
        self._deadline = arrival + self.settings.failsafe.watchdog_timeout
        return Measurement(t=float(self._row["fw_time"]),  # type: ignore[index]
                           ball=np.array([m.x, m.y]), valid=good)

    def _timeout(self, now: float) -> Measurement:
        self.watchdog.check(now)
        self._new_row(now, True, None)
        self._deadline = now + self.control_dt
        return Measurement(t=now - self.t0, ball=self._last_ball.copy(), valid=False)

    def apply(self, servo_angles: np.ndarray) -> Measurement:
        """Send the command for the last measurement; return the next one (see module).

        :meth:`send` then :meth:`receive`.
        """
        self.send(servo_angles)
        return self.receive()

    def send(self, servo_angles: np.ndarray) -> None:
        """The first half of :meth:`apply`: the command's bytes are written on return.

        (With ``send_on_arrival`` it is held, and :meth:`receive` writes it when the next
        measurement arrives.) The loop runs the controller's preparation between this
        and :meth:`receive`.
        """
        if self.closed:
            raise LinkLost("HilPlant.send after close")
        self._entered = time.perf_counter()
        self._requested = np.array(servo_angles, dtype=float)
        if not self.settings.send_on_arrival:
            self._send_for_tick()

    def receive(self) -> Measurement:
        """The second half of :meth:`apply`: the next measurement (or the watchdog's timeout).

        Blocks until it arrives (with ``send_on_arrival``, then writes the held command).
        """
        if self.closed:
            raise LinkLost("HilPlant.receive after close")
        deferred = self.settings.send_on_arrival
        link = self.link
        while True:
            left = self._deadline - time.perf_counter()
            got = link.receive(max(left, 0.0))
            if got is None:
                m = self._timeout(time.perf_counter())
                break
            arrival, msg = got
            if isinstance(msg, Acknowledgement):
                self.last_status = msg
                if msg.status == Status.FAULT:
                    self._firmware_fault(msg)
                continue
            if not isinstance(msg, BallMeasurement):
                continue
            # Backlog: the newest waiting measurement starts the tick (a FAULT waiting
            # among them is not skipped over).
            waiting = [x for x in link.pending if isinstance(x[1], BallMeasurement)]
            if waiting:
                for _, other in link.pending:
                    if isinstance(other, Acknowledgement) and other.status == Status.FAULT:
                        self._accept(arrival, msg)
                        self._firmware_fault(other)
                self.stale += len(waiting)
                arrival, msg = waiting[-1]
                kept = [x for x in link.pending if not isinstance(x[1], BallMeasurement)]
                link.pending.clear()
                link.pending.extend(kept)
            m = self._accept(arrival, msg)
            if not msg.servos_enabled:
                self._firmware_fault(msg)
            break
        if deferred:
            self._send_for_tick()
        return m

    def _firmware_fault(self, msg: Acknowledgement | BallMeasurement) -> None:
        """The firmware took the servos away: level, then end the run (PROTOCOL.md 9.5)."""
        if isinstance(msg, Acknowledgement):
            self.firmware_off = not msg.servos_enabled
            what = (f"the firmware reported FAULT (servos "
                    f"{'on' if msg.servos_enabled else 'off'}: servo power, film or its "
                    "own watchdog)")
        else:
            self.firmware_off = True
            what = (f"measurement {msg.seq} reports the servos off while the PC had them "
                    "enabled (the firmware's own watchdog fired, or servo power failed)")
        self.fault = what
        self.watchdog.trip(State.LEVEL)
        raise FirmwareFault(what, self.firmware_off)

    def controlling(self) -> bool:
        """Whether the controller drives the servos now (the watchdog is ARMED).

        While it does not, the loop runs neither observer nor controller: their output
        would not be sent, and an observer predicting a lost ball runs away.
        """
        return self.started and self.watchdog.state == State.ARMED

    def take_restart(self) -> bool:
        """True once after the watchdog gave the servos back to the controller."""
        return self.watchdog.take_rearmed()

    # -- exit -------------------------------------------------------------------------------
    def close(self) -> None:
        """Slew to level, disable the servos, close the port. Safe to call on any path."""
        if self.closed:
            return
        self.closed = True
        self._commit()
        try:
            if self.enabled and not self.firmware_off:
                steps = int(self.settings.exit_ramp_time / self.control_dt)
                settle = 4  # level reached: hold it a few periods, the servos catch up
                for _ in range(max(steps, 1) + settle):
                    cmd, _ = self.guard.toward_level()
                    self._write(cmd)
                    time.sleep(self.control_dt)
                    if np.max(np.abs(cmd - self.guard.level)) < 1e-9:
                        settle -= 1
                        if settle < 0:
                            break
            if self.configured:
                # Disable and stop streaming, on every exit (a failed start-up too: the
                # firmware may stream or even have enabled its servos); wait briefly for
                # the acknowledgement.
                seq = self.link.encoder.next_seq
                self.link.send(replace(self.settings.configuration, servos_enabled=False,
                                       streaming=False))
                self.enabled = False
                deadline = time.perf_counter() + 0.1
                while (left := deadline - time.perf_counter()) > 0:
                    got = self.link.receive(left)
                    if got is None or (isinstance(got[1], Acknowledgement)
                                       and got[1].acked_seq == seq
                                       and got[1].acked_type == spec_for(Configuration).type_id):
                        break
        except LinkLost:
            pass
        finally:
            self.link.close()

    def summary(self) -> dict:
        """Counters of the link, guard and watchdog (for the log's meta and the report)."""
        return {"decoder": self.link.decoder.summary(), "guard": dict(self.guard.count),
                "watchdog": {"trips": self.watchdog.trips, "rearms": self.watchdog.rearms,
                             "state": self.watchdog.state.name},
                "fault": self.fault,
                "stale": self.stale, "bytes_in": self.link.bytes_in,
                "bytes_out": self.link.bytes_out, "rows": self.log.n}
