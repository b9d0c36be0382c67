"""A platform emulator that speaks the firmware's protocol (``stewart emulate``).

It plays the platform on the other end of a serial link: it answers configurations with
acknowledgements, streams a :class:`~stewart.hil.protocol.BallMeasurement` every period from a
simulated ball (the exact reduced ball model on the plate the servos put in place, or the
full Pinocchio model), and moves the plate by the :class:`~stewart.hil.protocol.ServoSetpoints` it
receives (firmware angles, mapped back through the servo map and the servos' true zero
offsets). The reduced model's servos follow at most ``max_speed``; the full model has the
complete servo model.

Its firmware side follows ``hil/PROTOCOL.md`` as a firmware must: configurations are
applied only within the ranges of section 10 (else ``BAD_VERSION`` / ``BAD_VALUE``, nothing
applied), and the firmware's own watchdog of section 9.7 (no setpoint for
``Configuration.watchdog_ms`` while enabled: slew to the safe pose, disable, report FAULT,
keep streaming; cleared by the next configuration applied). While the servos are off a
hand holds the ball at rest (``EmulatorSettings.hand``), as a person holds it on the
real platform until the run starts: on a tilted base it would otherwise roll off before
the PC has even connected; a ball that fell off is put back at its start position.

Faults on demand (:class:`FaultSettings`): corrupted frames (a flipped byte), dropped
frames, garbage bytes between frames, send jitter, measurement outliers, blackouts (no
frames for a while), the ball lifting (no contact) and pushes (the ball given a velocity,
e.g. knocked off the plate at speed). The emulator also judges every
setpoint that reaches it (:class:`SafetyMonitor`): outside the firmware's or the cranks'
limits, faster than the servos, or not assembling (forward kinematics) counts as unsafe;
and it times the PC: from its measurement written to the setpoint that answers it.

:meth:`PlatformEmulator.serve` may record every period into a live feed
(:class:`stewart.hil.live_feed.LiveFeed`, ``stewart emulate --view``): the true ball, the
measurement sent, the true cranks and plate angles, and the period's work time (physics
step and film reading), whose median, p99 and max the report gives (``step_time_us``).
"""

from __future__ import annotations

import time
from dataclasses import replace

import numpy as np

from stewart.hil.emulator.physics import FullBall, ReducedBall
from stewart.hil.emulator.safety import SafetyMonitor
from stewart.hil.emulator.settings import EmulatorSettings
from stewart.hil.errors import LinkLost
from stewart.hil.protocol import (
    PROTOCOL_VERSION,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    ServoSetpoints,
    Status,
    encode_message,
    spec_for,
)
from stewart.hil.servo_map import ServoMap
from stewart.hil.transport import Link
from stewart.kinematics.closed_loop import Kinematics
from stewart.model import build_model
from stewart.params import PlatformParams


class PlatformEmulator:
    """The platform's firmware and physics, stepped by :meth:`serve` (see the module).

    Args:
        params: the platform.
        servo_map: the firmware's mapping (as the PC's calibration file describes it).
        settings: emulator settings.
    """

    def __init__(self, params: PlatformParams, servo_map: ServoMap,
                 settings: EmulatorSettings | None = None) -> None:
        self.params, self.servo_map = params, servo_map
        self.settings = s = settings or EmulatorSettings()
        self.dt = 1.0 / s.rate_hz
        self.rng = np.random.default_rng(s.seed)
        stewart = build_model(params)
        self.kin = Kinematics(stewart)
        self.offsets = np.array(s.servo_offsets, float)
        self.physics = (ReducedBall(params, self.kin, s, self.dt) if s.model == "reduced"
                        else FullBall(params, stewart, s, self.dt))
        self.monitor = SafetyMonitor(params, servo_map, Kinematics(stewart), self.dt)
        self.enabled = False
        self.streaming = False
        self.command: np.ndarray | None = None  # the command crank angles (before offsets)
        self._held: np.ndarray | None = None  # the last setpoint received while disabled
        self.seq_out = 0
        self.rx_errors = 0
        self.boot = time.perf_counter()
        self.stream_t0: float | None = None
        self.counts = {"measurements": 0, "dropped": 0, "corrupted": 0, "garbage": 0,
                       "outliers": 0, "blackout": 0, "lifted": 0, "setpoints": 0,
                       "setpoints_ignored": 0, "configurations": 0, "refused": 0,
                       "answered": 0, "unanswered": 0, "overruns": 0, "watchdog": 0,
                       "pushes": 0}
        self.rtt: list[float] = []
        self._sent_seq: int | None = None
        self._sent_time = 0.0
        self._answered = True
        self._sent_enabled = False
        # The firmware's own watchdog (PROTOCOL.md 9.7).
        self.watchdog_s = Configuration().watchdog_ms * 1e-3
        self._last_setpoint = 0.0     # last valid setpoint (or the enable) while enabled [s]
        self._safe: np.ndarray | None = None  # the safe pose (command crank angles) [rad]
        self._fired: float | None = None  # when the watchdog fired (slewing to the safe pose)
        self.fault = False            # the watchdog disabled the servos; cleared by a config
        self._slew_periods = 0        # periods stepped since the watchdog fired
        #: each firing: ``quiet_s`` (no setpoint for this long [s]), ``periods`` (stepped
        #: until disabled), ``deviation_rad`` (largest crank error to the safe pose then)
        self.watchdog_events: list[dict] = []
        self._link: Link | None = None
        self._pushes_done: set[int] = set()
        #: the work time of the latest periods (physics step, film reading, feed) [s]
        self.step_times = np.full(self.STEP_TIMES, np.nan)
        self._steps = 0

    # -- the firmware's side of the protocol ------------------------------------------------
    def _now_us(self) -> int:
        return int((time.perf_counter() - self.boot) * 1e6) & 0xFFFFFFFF

    def _send(self, message) -> tuple[bytes, int]:
        """The message's frame with the next sequence number, and that number."""
        seq = self.seq_out
        self.seq_out = (seq + 1) & 0xFF
        return encode_message(replace(message, seq=seq)), seq

    #: Periods whose work time the report's ``step_time_us`` covers (the latest ones).
    STEP_TIMES = 1 << 16

    #: Time of one film ADC sample in the emulator's timing model [µs] (PROTOCOL.md 10).
    FILM_SAMPLE_US = 20

    def check_configuration(self, msg: Configuration) -> Status:
        """The status a firmware answers ``msg`` with (PROTOCOL.md section 10)."""
        if msg.version != PROTOCOL_VERSION:
            return Status.BAD_VERSION
        period_us = 1e6 / self.settings.rate_hz
        film_read_us = 2 * (msg.film_settle_us + self.FILM_SAMPLE_US * msg.film_oversampling)
        ok = (abs(msg.measurement_rate_hz - self.settings.rate_hz) <= 0.5
              and 50 <= msg.servo_rate_hz <= 400
              and 1 <= msg.film_oversampling <= 16
              and 1 <= msg.film_contact_threshold <= 65535
              and 0 <= msg.film_settle_us <= 2000 and film_read_us <= period_us
              and 20 <= msg.watchdog_ms <= 5000)
        return Status.OK if ok else Status.BAD_VALUE

    def _status(self, link: Link, acked_type: int, acked_seq: int, status: Status) -> None:
        # rx_errors: the bad frames received so far, framing and message checks (PROTOCOL.md
        # section 5; the reference firmware counts the same). A link without a decoder (a
        # test's fake) has received none.
        decoder = getattr(link, "decoder", None)
        if decoder is not None:
            c, f = decoder.counters, decoder.slip.counters
            self.rx_errors = (c.crc_errors + c.unknown_type + c.bad_length + c.bad_value
                              + f.dropped_bad_escape + f.dropped_oversize)
        ack = Acknowledgement(acked_type=acked_type, acked_seq=acked_seq, status=status,
                              servos_enabled=self.enabled, streaming=self.streaming,
                              rx_errors=min(self.rx_errors, 0xFFFF),
                              timestamp_us=self._now_us())
        link.write_raw(self._send(ack)[0])

    def handle(self, link: Link, arrival: float, msg) -> None:
        """React to one message from the PC."""
        if isinstance(msg, Configuration):
            self.counts["configurations"] += 1
            status = self.check_configuration(msg)
            if status == Status.OK:
                # An applied configuration clears a watchdog fault (PROTOCOL.md 9.7).
                self.fault, self._fired = False, None
                if msg.servos_enabled and not self.enabled:
                    # On enable the servos go to the last setpoint received while off (the
                    # PC sends the level pose first), else they stay where they are; that
                    # pose is also the watchdog's safe pose.
                    if self._held is not None:
                        self.command = self._held
                    self._safe = (self._held if self._held is not None
                                  else self.physics.crank - self.offsets)
                    self.monitor.restart(self._safe + self.offsets)
                if msg.servos_enabled:
                    self._last_setpoint = arrival
                self.enabled, self.streaming = msg.servos_enabled, msg.streaming
                self.watchdog_s = msg.watchdog_ms * 1e-3
                if self.streaming and self.stream_t0 is None:
                    self.stream_t0 = time.perf_counter()
            else:
                self.counts["refused"] += 1
            self._status(link, spec_for(Configuration).type_id, msg.seq, status)
        elif isinstance(msg, ServoSetpoints):
            self.counts["setpoints"] += 1
            firmware = np.array(msg.angles)
            crank = self.servo_map.to_physical(firmware)  # the command, before the horn
            if self.fault or self._fired is not None:
                # After the watchdog fired a setpoint is not applied, nor kept.
                self.counts["setpoints_ignored"] += 1
                return
            if not self.enabled:
                self.counts["setpoints_ignored"] += 1
                self._held = crank
                return
            self.monitor.check(firmware, crank + self.offsets)
            self.command = crank
            self._last_setpoint = arrival
            if msg.reply and msg.reply_to == self._sent_seq and not self._answered:
                self._answered = True
                self.counts["answered"] += 1
                self.rtt.append(arrival - self._sent_time)

    def firmware_watchdog(self, link: Link, now: float) -> None:
        """The firmware's own watchdog (PROTOCOL.md 9.7), checked once per period.

        With the servos enabled and no valid setpoint for ``watchdog_ms``: the servos slew
        to the safe pose (at the servos' speed); once there, or 1 s after firing at the
        latest, they are disabled and an unsolicited FAULT is sent. Streaming goes on.
        """
        if not self.enabled:
            return
        if self._fired is None:
            if now - self._last_setpoint < self.watchdog_s:
                return
            self._fired, self._slew_periods = now, 0
            self.counts["watchdog"] += 1
            self.command = self._safe
            self.watchdog_events.append({"quiet_s": now - self._last_setpoint})
        safe = self._safe + self.offsets  # type: ignore[operator]
        deviation = float(np.max(np.abs(self.physics.crank - safe)))
        if deviation < 1e-3 or now - self._fired >= 1.0:
            self.enabled, self.fault, self._fired = False, True, None
            self.watchdog_events[-1].update(periods=self._slew_periods,
                                            deviation_rad=deviation)
            self._status(link, 0, 0, Status.FAULT)

    def _in(self, windows: tuple[tuple[float, float], ...], t: float) -> bool:
        return any(a <= t < a + d for a, d in windows)

    def sample(self) -> BallMeasurement:
        """Step the physics one period with the latest command; the film's reading."""
        f, s = self.settings.faults, self.settings
        t_stream = time.perf_counter() - (self.stream_t0 or time.perf_counter())
        if s.hand and not self.enabled:
            self.physics.hold(s.ball)  # a hand holds the ball while the servos are off
        else:
            target = None
            if self.enabled and self.command is not None:
                target = self.command if s.model == "full" else self.command + self.offsets
            for k, (start, vx, vy) in enumerate(f.pushes):
                if k not in self._pushes_done and t_stream >= start:
                    self._pushes_done.add(k)
                    self.physics.push((vx, vy))
                    self.counts["pushes"] += 1
            self.physics.step(target)
            if self._fired is not None:
                self._slew_periods += 1
        pos = self.physics.position
        contact = self.physics.on_plate and bool(
            np.all(np.abs(pos) <= np.array(self.params.touch_film_half_size)))
        if contact and self._in(f.lifts, t_stream):
            contact = False
            self.counts["lifted"] += 1
        if contact:
            if s.noise:
                pos = pos + self.rng.normal(0.0, s.noise, 2)
            if f.outlier and self.rng.random() < f.outlier:
                pos = pos + self.rng.uniform(-f.outlier_size, f.outlier_size, 2)
                self.counts["outliers"] += 1
            pos = np.clip(pos, -0.3, 0.3)
        else:
            pos = np.zeros(2)
        return BallMeasurement(timestamp_us=self._now_us(), x=float(pos[0]), y=float(pos[1]),
                               contact=contact, pressure=900 if contact else 0,
                               servos_enabled=self.enabled)

    # -- the serving loop -------------------------------------------------------------------
    def _wait_until(self, link: Link, t: float) -> None:
        while True:
            left = t - time.perf_counter()
            if left > 0:
                link.poll(left)
            while link.pending:
                arrival, msg = link.pending.popleft()
                self.handle(link, arrival, msg)
            if left <= 0:
                return

    def _record(self, feed, m: BallMeasurement, started: float) -> None:
        """The period's row of the live feed (None: none), and its work time."""
        if feed is not None:
            sent = [m.x, np.nan, m.y, np.nan] if m.contact else np.nan
            ball = self.physics.position if self.physics.on_plate else np.nan
            feed.record(t=started - self.boot, measurement=ball, estimate=sent,
                        plate_angles=self.physics.plate_angles,
                        servo_angles=self.physics.crank,
                        tick_time=self.step_times[(self._steps - 1) % self.STEP_TIMES])
        self.step_times[self._steps % self.STEP_TIMES] = time.perf_counter() - started
        self._steps += 1

    def serve(self, link: Link, duration: float | None = None, stop=None,
              feed=None) -> dict:
        """Play the platform on ``link`` until ``duration`` [s], ``stop()`` or a lost link.

        Args:
            feed: a :class:`stewart.hil.live_feed.LiveFeed` to record every period into
                (the view's row: true ball, measurement sent, cranks, plate angles, the
                previous period's work time), or None.

        Returns:
            :meth:`report`.
        """
        f = self.settings.faults
        link.drop_when_full()  # a firmware never stalls on a line nobody reads
        self._link = link
        next_t = time.perf_counter() + self.dt
        end = None if duration is None else time.perf_counter() + duration
        try:
            while (end is None or next_t < end) and not (stop is not None and stop()):
                self._wait_until(link, next_t)
                started = time.perf_counter()
                self.firmware_watchdog(link, started)
                m = self.sample()
                self._record(feed, m, started)
                next_t += self.dt
                if time.perf_counter() > next_t:  # fell a whole period behind
                    self.counts["overruns"] += 1
                    next_t = time.perf_counter() + self.dt
                if not self.streaming:
                    continue
                t_stream = time.perf_counter() - (self.stream_t0 or 0.0)
                if self._in(f.blackouts, t_stream):
                    self.counts["blackout"] += 1
                    continue
                if f.garbage and self.rng.random() < f.garbage:
                    junk = self.rng.integers(0, 256, int(self.rng.integers(1, 21)), np.uint8)
                    link.write_raw(junk.tobytes())
                    self.counts["garbage"] += 1
                if f.jitter:
                    self._wait_until(link, time.perf_counter() + self.rng.uniform(0, f.jitter))
                # The flag is the servos' state when the measurement is sent (a configuration
                # handled during the jitter may have changed it): PROTOCOL.md 9.4.
                frame, seq = self._send(replace(m, servos_enabled=self.enabled))
                if f.drop and self.rng.random() < f.drop:
                    self.counts["dropped"] += 1
                    continue
                if f.corrupt and self.rng.random() < f.corrupt:
                    b = bytearray(frame)
                    i = int(self.rng.integers(1, len(b) - 1))
                    b[i] ^= 1 << int(self.rng.integers(0, 8))
                    frame = bytes(b)
                    self.counts["corrupted"] += 1
                if not self._answered and self.enabled and self._sent_enabled:
                    self.counts["unanswered"] += 1
                sent = time.perf_counter()  # before the write: a late clock read after it
                link.write_raw(frame)       # would make the PC look faster than it is
                self._sent_time, self._sent_seq = sent, seq
                self._answered = False
                self._sent_enabled = self.enabled
                self.counts["measurements"] += 1
        except LinkLost:
            pass
        return self.report()

    def report(self) -> dict:
        """What happened: counts, the safety monitor, the PC's answer times."""
        link_dropped = self._link.bytes_dropped if self._link is not None else 0
        rtt = np.array(self.rtt) * 1e6
        stats = _stats(rtt)
        steps = self.step_times[np.isfinite(self.step_times)] * 1e6
        return {"counts": dict(self.counts), "unsafe": dict(self.monitor.unsafe),
                "unsafe_total": self.monitor.total_unsafe, "checked": self.monitor.checked,
                "worst_speed_fraction": self.monitor.worst_speed,
                "answer_time_us": stats, "step_time_us": _stats(steps),
                "ball": self.physics.position.tolist(),
                "on_plate": bool(self.physics.on_plate), "enabled": self.enabled,
                "fault": self.fault, "streaming": self.streaming,
                "watchdog": self.watchdog_events, "bytes_dropped": link_dropped}


def _stats(us: np.ndarray) -> dict:
    """Median, p99, max and count of times [us] (just the count when there are none)."""
    if not us.size:
        return {"n": 0}
    return {"median": float(np.median(us)), "p99": float(np.percentile(us, 99)),
            "max": float(us.max()), "n": int(us.size)}
