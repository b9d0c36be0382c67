"""The serial-link plant against the in-process emulator: guard, delay handling, watchdog."""

from __future__ import annotations

import os
import threading
import time

import numpy as np
import pytest

from hil.emulator import EmulatorSettings, FaultSettings, PlatformEmulator, open_pty
from hil.failsafe import CLAMPED, NONFINITE, SLEWED, UNREACHABLE, FailSafeSettings, State
from hil.plant import HilPlant, HilSettings
from hil.servo_map import load_servo_map
from hil.transport import Link, open_port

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
    rig = rig_factory(hil=HilSettings(send_on_arrival=True))
    plant = rig.plant
    plant.reset()
    level = plant.guard.level
    requests = [level + 1e-3 * np.sin(0.1 * k + np.arange(6)) for k in range(100)]
    for r in requests:
        plant.apply(r)
        time.sleep(COMPUTE)          # the controller's work after each measurement
    log = plant.log.arrays()
    # The command given after measurement j is written when measurement j + 1 arrives.
    assert np.all(np.isnan(log["command"][0]))
    assert np.allclose(log["command"][1:101], requests, atol=1e-12)
    # ... at once: before the computation (only the guard and the write), so the time
    # from arrival to write is shorter than the computation on nearly every tick.
    assert np.mean(log["latency"][1:101] < COMPUTE) > 0.9


def test_immediate_mode_sends_each_command_for_its_own_measurement(params, rig_factory):
    rig = rig_factory()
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
    assert 0.0195 <= gap <= 0.035, gap  # hold 20 ms after the last measurement, not before
    state = log["state"].astype(int)
    t_level = log["arrival"][np.argmax(state == State.LEVEL)] - log["arrival"][first - 1]
    assert 0.1195 <= t_level <= 0.15, t_level  # timeout + level_after, not before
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
