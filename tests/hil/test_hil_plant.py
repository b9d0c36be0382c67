"""The serial-link plant against the in-process emulator: guard, delay handling, watchdog."""

from __future__ import annotations

import os
import threading
import time
from dataclasses import replace

import numpy as np
import pytest

from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.settings import EmulatorSettings, FaultSettings
from stewart.hil.emulator.terminal import open_pty
from stewart.hil.errors import FirmwareFault, HandshakeFailed
from stewart.hil.failsafe import (
    CLAMPED,
    NONFINITE,
    SLEWED,
    UNREACHABLE,
    FailSafeSettings,
    State,
    Watchdog,
)
from stewart.hil.plant import HilPlant, HilSettings
from stewart.hil.protocol import ANGLE_SCALE, Configuration, Status
from stewart.hil.servo_map import load_servo_map
from stewart.hil.transport import Link, open_port

#: The controller's computation the tests stand in for by a sleep [s] (< the 5 ms period).
COMPUTE = 0.003


class Rig:
    """Emulator thread on a pty + a HilPlant on its other end."""

    def __init__(self, params, emulator: EmulatorSettings | None = None,
                 hil: HilSettings | None = None) -> None:
        self.emulator = PlatformEmulator(params, load_servo_map(), emulator)
        self.port, path, self._slave = open_pty()
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=lambda: self.emulator.serve(Link(self.port), stop=self.stop.is_set),
            daemon=True)
        self.thread.start()
        self.plant = HilPlant(Link(open_port(path)), params, load_servo_map(), hil,
                              ticks=4000)

    def close(self) -> None:
        if self.stop.is_set():
            return
        self.plant.close()
        self.stop.set()
        self.thread.join(5.0)
        self.port.close()
        os.close(self._slave)


@pytest.fixture
def rig_factory(params):
    rigs = []

    def make(**kw):
        rigs.append(Rig(params, **kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def test_adversarial_commands_never_reach_the_wire(params, rig_factory):
    rig = rig_factory(emulator=EmulatorSettings(ball=(0.0, 0.0)))
    plant = rig.plant
    plant.reset()
    level = plant.guard.level
    rng = np.random.default_rng(1)
    bad_leg = level.copy()
    bad_leg[0] = 1.2  # one crank far up, the others level: the rods cannot close
    commands = []
    for k in range(300):
        kind = k % 6
        if kind == 0:
            commands.append(np.full(6, np.nan))
        elif kind == 1:
            commands.append(level + rng.uniform(-3, 3, 6))      # far outside the limits
        elif kind == 2:
            commands.append(np.array([np.inf, 0, 0, 0, 0, -np.inf]))
        elif kind == 3:
            commands.append(bad_leg)
        else:
            commands.append(level + rng.uniform(-0.4, 0.4, 6))  # big jumps
    for c in commands:
        plant.apply(c)
    flags = plant.log.arrays()["guard_flags"].astype(int)
    for bit in (NONFINITE, CLAMPED, SLEWED, UNREACHABLE):
        assert np.any(flags & bit), bit
    rig.close()
    monitor = rig.emulator.monitor
    assert monitor.checked >= 300 and monitor.total_unsafe == 0, monitor.unsafe
    assert monitor.worst_speed <= 0.8 + 1e-3  # the guard's slew fraction


def test_delay_handling_sends_the_planned_input_on_arrival(params, rig_factory):
    # (a watchdog that a stall of a loaded machine does not trip: a hold would send the last
    # command again instead of the request; the subject is which command is written when)
    rig = rig_factory(hil=HilSettings(send_on_arrival=True, failsafe=FailSafeSettings(
        watchdog_timeout=0.5, level_after=1.0)))
    plant = rig.plant
    plant.reset()
    level = plant.guard.level
    requests = [level + 1e-3 * np.sin(0.1 * k + np.arange(6)) for k in range(100)]
    returned = []
    for r in requests:
        plant.apply(r)
        returned.append(time.perf_counter() - plant.t0)
        time.sleep(COMPUTE)          # the controller's work after each measurement
    log = plant.log.arrays()
    # The command given after measurement j is written when measurement j + 1 arrives.
    assert np.all(np.isnan(log["command"][0]))
    assert np.allclose(log["command"][1:101], requests, atol=1e-12)
    # ... at once: after that arrival and before apply returns it, i.e. before the
    # computation that follows (an order of events, not a speed).
    assert np.all(log["written"][1:101] >= log["arrival"][1:101])
    assert np.all(log["written"][1:101] <= np.array(returned))


def test_immediate_mode_sends_each_command_for_its_own_measurement(params, rig_factory):
    # (a watchdog that a stall of a loaded machine does not trip: the subject is the timing
    # of the writes, not the fail-safe)
    rig = rig_factory(hil=HilSettings(failsafe=FailSafeSettings(watchdog_timeout=0.5,
                                                                level_after=1.0)))
    plant = rig.plant
    plant.reset()
    level = plant.guard.level
    requests = [level + 1e-3 * np.cos(0.1 * k + np.arange(6)) for k in range(50)]
    for r in requests:
        time.sleep(COMPUTE)          # the controller's work between measurement and command
        plant.apply(r)
    log = plant.log.arrays()
    assert np.allclose(log["command"][:50], requests, atol=1e-12)
    # Written after the computation: never sooner than it after the measurement's arrival.
    assert np.all(log["latency"][:50] >= COMPUTE)
    # One measurement per tick. A tick that fell behind (this machine is shared) starts from
    # the newest waiting measurement and counts the older ones as stale: every gap in the
    # sequence numbers is such a count, none is a lost message.
    seq = log["seq"][:50].astype(int)
    skipped = np.diff(seq) % 256 - 1
    assert np.all(skipped >= 0)
    assert np.array_equal(skipped, np.diff(log["stale"][:50]).astype(int))
    assert np.all(log["missing"][:50] == 0)


def test_watchdog_holds_then_levels_then_rearms_after_a_blackout(params, rig_factory):
    failsafe = FailSafeSettings(watchdog_timeout=0.02, level_after=0.1, rearm_ticks=40)
    rig = rig_factory(emulator=EmulatorSettings(
        ball=(0.0, 0.0), faults=FaultSettings(blackouts=((0.6, 0.4),))),
        hil=HilSettings(failsafe=failsafe))
    plant = rig.plant
    plant.reset()
    tilted = plant.guard.level.copy()
    tilted[[0, 1]] += 0.004  # a slight tilt: the ball stays on the film
    for _ in range(300):  # 1.5 s: through the blackout and back
        plant.apply(tilted)
        restart = plant.take_restart()
        if restart:
            break
    log = plant.log.arrays()
    timeout = log["timeout"] > 0.5
    first = int(np.argmax(timeout))
    gap = log["arrival"][first] - log["arrival"][first - 1]
    assert gap >= 0.0195, gap  # hold 20 ms after the last measurement, never before
    state = log["state"].astype(int)
    t_level = log["arrival"][np.argmax(state == State.LEVEL)] - log["arrival"][first - 1]
    assert t_level >= 0.1195, t_level  # timeout + level_after, never before
    # In order: armed, hold, level (all during the 0.4 s blackout), then re-armed.
    changes = [int(v) for k, v in enumerate(state) if k == 0 or v != state[k - 1]]
    assert changes == [State.ARMED, State.HOLD, State.LEVEL], changes
    assert np.all(timeout[np.argmax(state == State.LEVEL) - 1:][:2])
    hold_cmd = log["command"][(state == State.HOLD)]
    assert np.allclose(hold_cmd, hold_cmd[0])  # hold: the last command, repeated
    lev = log["command"][state == State.LEVEL]
    dist = np.max(np.abs(lev - plant.guard.level), axis=1)
    assert np.all(np.diff(dist) <= 1e-12) and dist[-1] < 1e-9  # slewed down to level
    # Re-armed only after 40 good measurements in a row.
    assert restart and plant.watchdog.state == State.ARMED
    back = np.where(~timeout)[0]
    back = back[back > first]
    # (the row of the 40th is completed with its command by the next apply)
    assert len(back) + 1 == 40
    assert plant.watchdog.trips == 1 and plant.watchdog.rearms == 1


def test_ball_lost_levels_the_plate(params, rig_factory):
    rig = rig_factory(emulator=EmulatorSettings(faults=FaultSettings(lifts=((0.5, 0.3),))))
    plant = rig.plant
    plant.reset()
    tilted = plant.guard.level.copy()
    tilted[[2, 3]] -= 0.03
    valid = []
    for _ in range(160):
        valid.append(plant.apply(tilted).valid)
    log = plant.log.arrays()
    lost = np.where(log["contact"] < 0.5)[0]
    assert lost.size > 40
    # Three readings without contact -> level (contact_loss_ticks = 3).
    assert log["state"][lost[2] + 1] == State.LEVEL
    assert log["state"][lost[1]] != State.LEVEL
    # No reading without contact is handed to the observer as valid.
    assert not np.any(np.array(valid)[lost[lost < len(valid)] - 1])
    lev = log["command"][log["state"] == State.LEVEL]
    assert np.max(np.abs(lev[-1] - plant.guard.level)) < 1e-9


# -- the firmware's side: FAULT, servos switched off, failed start-ups, the reply flag -------
class ScriptedEmulator(PlatformEmulator):
    """The emulator, recording every message from the PC, with scripted firmware faults.

    Args:
        fault_after: measurements sent with the servos enabled before the fault.
        fault: "fault_on" (an unsolicited FAULT, servos still on), "fault_off" (FAULT and
            the servos off), "silent_off" (the servos off without a word), "lie" (the
            first configuration acknowledged with the servos on), or None.
    """

    def __init__(self, *args, fault: str | None = None, fault_after: int = 100,
                 **kw) -> None:
        super().__init__(*args, **kw)
        self.fault_kind, self.fault_after = fault, fault_after
        self.received: list[tuple[str, object]] = []  # ("S" | "C", message) in order
        self.faulted_at: int | None = None  # index into received when the fault happened
        self._enabled_sent = 0

    def handle(self, link, arrival, msg):
        from stewart.hil.protocol import Configuration, ServoSetpoints

        if isinstance(msg, ServoSetpoints):
            self.received.append(("S", msg))
        elif isinstance(msg, Configuration):
            self.received.append(("C", msg))
            if self.fault_kind == "lie" and len(self.received) == 1:
                # a firmware that enables its servos against the PC's request
                super().handle(link, arrival, replace(msg, servos_enabled=True))
                return
        super().handle(link, arrival, msg)

    def sample(self):
        m = super().sample()
        if self.enabled and self.fault_kind in ("fault_on", "fault_off", "silent_off"):
            self._enabled_sent += 1
            if self._enabled_sent == self.fault_after and self.faulted_at is None:
                self.faulted_at = len(self.received)
                self.fault_seq = self.seq_out  # the FAULT's seq, or the silent measurement's
                if self.fault_kind != "fault_on":
                    self.enabled = False
                if self.fault_kind != "silent_off":
                    self._status(self._link, 0, 0, Status.FAULT)
                m = replace(m, servos_enabled=self.enabled)
        return m


class ScriptedRig(Rig):
    def __init__(self, params, fault=None, fault_after=100, emulator=None, hil=None):
        self.emulator = ScriptedEmulator(params, load_servo_map(), emulator, fault=fault,
                                         fault_after=fault_after)
        self.port, path, self._slave = open_pty()
        self.stop = threading.Event()
        self.thread = threading.Thread(
            target=lambda: self.emulator.serve(Link(self.port), stop=self.stop.is_set),
            daemon=True)
        self.thread.start()
        self.plant = HilPlant(Link(open_port(path)), params, load_servo_map(), hil,
                              ticks=4000)


@pytest.fixture
def scripted(params):
    rigs = []

    def make(**kw):
        rigs.append(ScriptedRig(params, **kw))
        return rigs[-1]

    yield make
    for r in rigs:
        r.close()


def emu_seq(rig) -> int:
    return rig.emulator.fault_seq


def _drive(plant, ticks: int = 400) -> Exception | None:
    plant.reset()
    tilted = plant.guard.level.copy()
    tilted[[0, 1]] += 0.004
    try:
        for _ in range(ticks):
            plant.apply(tilted)
    except FirmwareFault as exc:
        return exc
    return None


@pytest.mark.parametrize("kind", ["fault_on", "fault_off", "silent_off"])
def test_the_firmware_taking_the_servos_ends_the_run_levelled(params, scripted, kind):
    """A FAULT (servos on or off) or measurements reporting the servos off: the plant
    raises FirmwareFault at once; close() levels the plate if the servos are still on
    (only setpoints toward level, none answering a tick) and sends no setpoint at all if
    the firmware said they are off; then disables the servos and stops the streaming."""
    # The emulator's own watchdog (250 ms by default) must not fire on a PC stalled by a
    # loaded machine: its FAULT would take the scripted fault's sequence number.
    rig = scripted(fault=kind, fault_after=60, emulator=EmulatorSettings(ball=(0.0, 0.0)),
                   hil=HilSettings(configuration=Configuration(watchdog_ms=5000)))
    plant = rig.plant
    exc = _drive(plant)
    assert isinstance(exc, FirmwareFault) and exc.servos_off == (kind != "fault_on")
    assert plant.controlling() is False and plant.fault
    rig.close()
    # It ended at the fault: no row for a measurement the firmware sent after it (the
    # silent case: the measurement that showed the servos off is the last one).
    last = int(np.max(plant.log.arrays()["seq"]))
    assert last == emu_seq(rig) if kind == "silent_off" else last < emu_seq(rig)
    emu = rig.emulator
    after = emu.received[emu.faulted_at:]
    setpoints = [m for k, m in after if k == "S"]
    configs = [m for k, m in after if k == "C"]
    assert len(configs) == 1 and not configs[0].servos_enabled and not configs[0].streaming
    assert after[-1][0] == "C"  # the disable is the last message
    assert not emu.enabled and not emu.streaming
    # At most one answer (a tick's command already on its way), then only the ramp.
    ramp = [m for m in setpoints if not m.reply]
    assert len(setpoints) - len(ramp) <= 1
    if kind == "fault_on":
        level = plant.servo_map.to_firmware(plant.guard.level, plant.offsets)
        assert len(ramp) >= 5 and np.allclose(ramp[-1].angles, level, atol=2e-4)
    else:
        assert ramp == []


def test_a_fault_on_the_plant_trips_the_watchdog_and_restarts_its_run():
    """Watchdog.trip starts the run of good measurements again (a FAULT between good
    measurements must not hand the plate back one tick later)."""
    w = Watchdog(FailSafeSettings(rearm_ticks=40))
    for k in range(40):
        w.measurement(0.005 * k, True, True)
    assert w.state == State.ARMED
    t = 0.2
    for _ in range(10):  # a trip before every measurement: never re-armed
        w.trip(State.LEVEL)
        t += 0.005
        w.measurement(t, True, True)
        assert w.state == State.LEVEL
    for _ in range(38):  # 39 good ones since the last trip
        t += 0.005
        w.measurement(t, True, True)
    assert w.state == State.LEVEL
    w.measurement(t + 0.005, True, True)  # the 40th
    assert w.state == State.ARMED and w.trips == 1 and w.rearms == 1


@pytest.mark.parametrize("case", ["no sane measurements", "refused", "lie"])
def test_a_failed_start_up_stops_the_firmware(params, scripted, case):
    """Whatever makes the start-up fail, the PC's last word is Configuration(servos off,
    streaming off), and no setpoint was ever sent."""
    emulator = {"no sane measurements": EmulatorSettings(ball=(0.2, 0.0)),  # off the film
                "refused": EmulatorSettings(rate_hz=100.0)}.get(case)
    rig = scripted(fault="lie" if case == "lie" else None, emulator=emulator,
                   hil=HilSettings(start_timeout=0.5, ack_timeout=0.1))
    with pytest.raises(HandshakeFailed) as info:
        rig.plant.reset()
    assert info.value.stage == {"no sane measurements": "measurements", "refused": "ack",
                                "lie": "ack"}[case]
    rig.close()
    emu = rig.emulator
    kinds = [k for k, _ in emu.received]
    assert "S" not in kinds
    last = emu.received[-1][1]
    assert kinds[-1] == "C" and not last.servos_enabled and not last.streaming
    assert not emu.enabled and not emu.streaming


@pytest.mark.parametrize("deferred", [False, True])
def test_reply_is_set_exactly_on_the_answers_to_measurements(params, scripted, deferred):
    """Every setpoint that reached the firmware, in order: the enable's level pose
    (reply 0), one per written row of the PC's log (reply 1 with that measurement's seq,
    or reply 0 for a hold repeat or level step on a timeout), then the exit ramp
    (reply 0). A blackout makes timeouts; with the thesis's delay handling the answer to
    measurement k carries k + 1's seq."""
    rig = scripted(emulator=EmulatorSettings(ball=(0.0, 0.0), faults=FaultSettings(
        blackouts=((0.6, 0.15),))), hil=HilSettings(send_on_arrival=deferred))
    plant = rig.plant
    assert _drive(plant, 300) is None
    rig.close()
    log = plant.log.arrays()
    setpoints = [m for k, m in rig.emulator.received if k == "S"]
    written = np.isfinite(log["written"])
    rows = np.where(written)[0]
    timeouts = log["timeout"][rows] > 0.5
    assert timeouts.sum() >= 3 and (~timeouts).sum() >= 250
    first, ticks, ramp = setpoints[0], setpoints[1:1 + rows.size], setpoints[1 + rows.size:]
    assert (first.reply, first.reply_to) == (False, 0)
    assert len(ramp) >= 5 and all((m.reply, m.reply_to) == (False, 0) for m in ramp)
    for row, m in zip(rows, ticks, strict=True):
        seq = int(log["seq"][row])
        assert (m.reply, m.reply_to) == ((True, seq) if seq >= 0 else (False, 0))
        assert np.allclose(m.angles, log["firmware"][row], atol=ANGLE_SCALE)
    if deferred:
        assert not written[0]  # measurement 0's answer is written on 1's arrival


@pytest.mark.parametrize("case", ["fault", "servos off", "no sane measurements"])
def test_stewart_hil_exits_3_when_the_device_fails(params, case, capsys):
    """The device's failures are not bad input (exit 2): stewart hil exits 3, saying why."""
    from stewart.cli import main

    fault = {"fault": "fault_on", "servos off": "silent_off"}.get(case)
    emulator = EmulatorSettings(ball=(0.2, 0.0)) if case == "no sane measurements" else None
    emu = ScriptedEmulator(params, load_servo_map(), emulator, fault=fault, fault_after=100)
    port, path, slave = open_pty()
    stop = threading.Event()
    thread = threading.Thread(target=lambda: emu.serve(Link(port), stop=stop.is_set),
                              daemon=True)
    thread.start()
    try:
        rc = main(["hil", "--port", path, "--controller", "pid", "--duration", "3",
                   "--no-log", "--quiet"])
    finally:
        stop.set()
        thread.join(5.0)
        port.close()
        os.close(slave)
    err = capsys.readouterr().err
    assert rc == 3, err
    expected = {"fault": "firmware reported FAULT", "servos off": "reports the servos off",
                "no sane measurements": "start-up failed (measurements)"}[case]
    assert expected in err
    assert not emu.enabled and not emu.streaming


@pytest.mark.parametrize("deferred", [False, True])
def test_send_writes_the_command_and_receive_waits_for_the_next_measurement(
        params, rig_factory, deferred):
    """apply's halves: send's bytes are on the wire when it returns (with send_on_arrival
    they wait for the next arrival, which receive writes); the loop's preparation runs
    between them, after the write and before the read."""
    rig = rig_factory(hil=HilSettings(send_on_arrival=deferred,
                                      failsafe=FailSafeSettings(watchdog_timeout=0.5,
                                                                level_after=1.0)))
    plant = rig.plant
    plant.reset()
    level = plant.guard.level
    for k in range(30):
        before = plant.link.bytes_out
        rows = plant.log.n
        plant.send(level + 1e-3 * np.sin(0.1 * k + np.arange(6)))
        sent = plant.link.bytes_out
        assert (sent == before) if deferred else (sent > before and plant.log.n == rows + 1)
        m = plant.receive()
        assert m.valid
        assert (plant.link.bytes_out > sent) if deferred else plant.link.bytes_out == sent
    plant.apply(level)                       # (apply: the two in turn)
    log = plant.log.arrays()
    assert np.all(np.isfinite(log["latency"][1:30]))


def test_the_loop_prepares_after_the_hil_plant_wrote_the_command(params, rig_factory):
    from stewart.control.interfaces import Controller, ControlOutput
    from stewart.control.loop import ControlLoop
    from stewart.control.observers.direct import DirectObserver
    from stewart.control.references import Setpoint

    rig = rig_factory(hil=HilSettings(failsafe=FailSafeSettings(watchdog_timeout=0.5,
                                                                level_after=1.0)))
    link = rig.plant.link
    seen = []

    class Preparing(Controller):
        def reset(self):
            pass

        def compute(self, estimate, reference, plate_angles):
            seen.append(("compute", link.bytes_out, link.bytes_in))
            return ControlOutput(plate_angles=np.zeros(2))

        def prepare(self):
            seen.append(("prepare", link.bytes_out, link.bytes_in))

    loop = ControlLoop(params, rig.plant, DirectObserver(), Preparing(), Setpoint((0.0, 0.0)))
    log = loop.run(0.1).arrays()
    assert len(seen) == 2 * 20 and log["prepare_time"].shape == (20,)
    for (what_c, out_c, in_c), (what_p, out_p, in_p) in zip(seen[::2], seen[1::2],
                                                            strict=True):
        assert (what_c, what_p) == ("compute", "prepare")
        assert out_p > out_c            # the command's bytes went out before the preparation
        assert in_p == in_c             # and no read happened in between
