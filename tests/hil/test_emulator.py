"""The platform emulator: its firmware side of the protocol and its physics."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart import geometry as geo
from stewart.ball.models import G
from stewart.exceptions import InputError
from stewart.hil.emulator.device import PlatformEmulator
from stewart.hil.emulator.settings import EmulatorSettings, FaultSettings
from stewart.hil.protocol import (
    PROTOCOL_VERSION,
    Acknowledgement,
    BallMeasurement,
    Configuration,
    MessageDecoder,
    ServoSetpoints,
    Status,
)
from stewart.hil.servo_map import load_servo_map
from stewart.kinematics.analytic import analytic_ik


class FakeLink:
    def __init__(self) -> None:
        self.out = bytearray()

    def write_raw(self, data: bytes) -> None:
        self.out += data

    def messages(self):
        return MessageDecoder().feed(bytes(self.out))


def _configure(emu, link, **kw):
    emu.handle(link, 0.0, Configuration(**kw))
    return [m for m in link.messages() if isinstance(m, Acknowledgement)][-1]


def test_configuration_is_acknowledged_and_a_bad_version_refused(params):
    emu = PlatformEmulator(params, load_servo_map())
    link = FakeLink()
    ack = _configure(emu, link, version=PROTOCOL_VERSION + 1, servos_enabled=True, seq=5)
    assert ack.status == Status.BAD_VERSION and ack.acked_seq == 5 and not emu.enabled
    ack = _configure(emu, link, measurement_rate_hz=100, servos_enabled=True)
    assert ack.status == Status.BAD_VALUE and not emu.enabled
    ack = _configure(emu, link, servos_enabled=True, streaming=True, seq=9)
    assert ack.status == Status.OK and ack.servos_enabled and ack.streaming and emu.enabled


def test_tilted_base_rolls_the_ball_downhill(params):
    tilt = 0.01  # about the base's y axis: acts like beta, x_b'' = +5/7 g beta
    emu = PlatformEmulator(params, load_servo_map(),
                           EmulatorSettings(ball=(0.0, 0.0), base_tilt=(0.0, tilt),
                                            hand=False))
    t = 0.4
    for _ in range(round(t / emu.dt)):
        m = emu.sample()
    expected = 0.5 * 5 / 7 * G * np.sin(tilt) * t**2
    assert m.contact and m.x == pytest.approx(expected, rel=0.05)
    assert abs(m.y) < 0.05 * expected


def test_setpoints_move_the_plate_only_when_enabled(params):
    smap = load_servo_map()
    emu = PlatformEmulator(params, smap, EmulatorSettings(ball=(0.0, 0.0)))
    link = FakeLink()

    def setpoint(beta: float) -> ServoSetpoints:
        pose = geo.home_pose(params)
        pose[4] = beta  # beta > 0: the ball rolls towards +x
        return ServoSetpoints(angles=tuple(smap.to_firmware(
            analytic_ik(params, pose).servo_angles[0])))

    tilt = setpoint(0.05)
    emu.handle(link, 0.0, tilt)
    for _ in range(20):
        m = emu.sample()
    assert abs(m.x) < 1e-9 and emu.counts["setpoints_ignored"] == 1
    # On enable the servos go to the setpoint kept while off (at the servos' speed).
    _configure(emu, link, servos_enabled=True)
    for _ in range(80):
        emu.handle(link, 0.0, tilt)
        m = emu.sample()
    assert m.x > 0.01 and abs(m.y) < 0.1 * m.x
    assert emu.monitor.total_unsafe == 0
    # A jump from +0.05 to -0.05 rad of tilt in one setpoint is faster than the servos.
    emu.handle(link, 0.0, setpoint(-0.05))
    assert emu.monitor.unsafe["too_fast"] == 1 and emu.monitor.total_unsafe == 1


def test_the_ball_falls_off_and_contact_is_lost(params):
    emu = PlatformEmulator(params, load_servo_map(),
                           EmulatorSettings(ball=(0.08, 0.0), base_tilt=(0.0, 0.05),
                                            hand=False))
    seen = [emu.sample().contact for _ in range(200)]
    assert seen[0] and not seen[-1]


def test_full_model_emulator_steps(params):
    emu = PlatformEmulator(params, load_servo_map(),
                           EmulatorSettings(model="full", ball=(0.01, 0.0), hand=False))
    m = [emu.sample() for _ in range(10)][-1]
    assert m.contact and abs(m.x - 0.01) < 2e-3


def test_settings_are_checked():
    with pytest.raises(InputError, match="drop"):
        FaultSettings(drop=0.9)
    with pytest.raises(InputError, match="jitter"):
        FaultSettings(jitter=0.01)
    with pytest.raises(InputError, match="model"):
        EmulatorSettings(model="mujoco")


def test_settings_of_pushes_are_checked():
    with pytest.raises(InputError, match="push"):
        FaultSettings(pushes=((0.5, 9.0, 0.0),))
    with pytest.raises(InputError, match="reduced"):
        EmulatorSettings(model="full", faults=FaultSettings(pushes=((0.5, 1.0, 0.0),)))


# -- the hand: the ball is held while the servos are off -------------------------------------
@pytest.mark.parametrize("model", ["reduced", "full"])
def test_a_hand_holds_the_ball_until_the_servos_are_enabled(params, model):
    """On a tilted base the ball stays put while the servos are off (the PC's start-up
    needs 40 sane readings), rolls downhill once they are on, and is held again (put back
    at its start when it fell off) once they are off."""
    tilt = 0.02
    emu = PlatformEmulator(params, load_servo_map(), EmulatorSettings(
        model=model, ball=(0.02, 0.0), base_tilt=(0.0, tilt)))
    link = FakeLink()
    held = [emu.sample() for _ in range(200)]  # 1 s
    assert all(m.contact and m.x == pytest.approx(0.02, abs=1e-9) for m in held)
    _configure(emu, link, servos_enabled=True)
    for _ in range(40):
        m = emu.sample()
    assert m.x > 0.02 + 0.3 * 0.5 * 5 / 7 * G * tilt * 0.2**2  # downhill (+x)
    if model == "reduced":  # roll it off the plate, then switch the servos off
        for _ in range(400):
            m = emu.sample()
        assert not m.contact
    _configure(emu, link, servos_enabled=False)
    again = [emu.sample() for _ in range(5)]
    if model == "reduced":
        assert again[-1].contact and again[-1].x == pytest.approx(0.02, abs=1e-9)
    assert again[-1].x == pytest.approx(again[0].x, abs=1e-12)  # at rest in the hand


def test_a_push_gives_the_ball_its_velocity(params):
    emu = PlatformEmulator(params, load_servo_map(), EmulatorSettings(
        ball=(0.0, 0.0), faults=FaultSettings(pushes=((0.0, 1.5, 0.0),))))
    link = FakeLink()
    _configure(emu, link, servos_enabled=True)
    xs = [emu.sample().x for _ in range(4)]
    assert np.allclose(np.diff(xs), 1.5 * emu.dt, rtol=0.02) and emu.counts["pushes"] == 1


# -- section 10: what a firmware accepts ------------------------------------------------------
#: The accepted ranges of PROTOCOL.md section 10, written out independently of the code.
RANGES = {"servo_rate_hz": (50, 400), "film_oversampling": (1, 16),
          "film_contact_threshold": (1, 65535), "film_settle_us": (0, 2000),
          "watchdog_ms": (20, 5000)}
LIMITS = {"servo_rate_hz": 65535, "film_oversampling": 255, "film_contact_threshold": 65535,
          "film_settle_us": 65535, "watchdog_ms": 65535, "measurement_rate_hz": 65535}


@given(field=st.sampled_from(sorted(LIMITS)), fraction=st.floats(0, 1),
       enabled=st.booleans())
def test_section_10_ranges_refused_with_bad_value_and_nothing_applied(params, field,
                                                                      fraction, enabled):
    emu = PlatformEmulator(params, load_servo_map())
    link = FakeLink()
    value = round(fraction * LIMITS[field])
    if field == "measurement_rate_hz":
        accepted = value == 200
    else:
        low, high = RANGES[field]
        accepted = low <= value <= high
    if field == "film_settle_us":  # at 200 Hz the whole range fits the period
        accepted = accepted and 2 * (value + 20 * 4) <= 5000
    cfg = Configuration(servos_enabled=enabled, streaming=True, **{field: value})
    ack = _configure(emu, link, **{k: getattr(cfg, k) for k in (
        "servos_enabled", "streaming", field)}, seq=3)
    assert ack.acked_seq == 3 and ack.acked_type == 0x43
    if accepted:
        assert ack.status == Status.OK and emu.enabled == enabled and emu.streaming
    else:
        assert ack.status == Status.BAD_VALUE
        assert not emu.enabled and not emu.streaming  # the boot state: nothing applied
        assert not ack.servos_enabled and not ack.streaming
        assert emu.watchdog_s == Configuration().watchdog_ms * 1e-3


def test_bad_version_is_checked_before_the_values(params):
    emu = PlatformEmulator(params, load_servo_map())
    ack = _configure(emu, FakeLink(), version=PROTOCOL_VERSION - 1, servo_rate_hz=0)
    assert ack.status == Status.BAD_VERSION


def test_the_film_read_must_fit_the_period(params):
    """At 400 Hz (2500 us) a 2000 us settling time per axis does not fit; 1000 us does."""
    emu = PlatformEmulator(params, load_servo_map(), EmulatorSettings(rate_hz=400.0))
    link = FakeLink()
    ack = _configure(emu, link, measurement_rate_hz=400, film_settle_us=2000)
    assert ack.status == Status.BAD_VALUE
    ack = _configure(emu, link, measurement_rate_hz=400, film_settle_us=1000,
                     film_oversampling=4)
    assert ack.status == Status.OK


# -- section 9.7: the firmware's own watchdog -------------------------------------------------
def _level_setpoint(params, smap, beta: float = 0.0) -> ServoSetpoints:
    pose = geo.home_pose(params)
    pose[4] = beta
    return ServoSetpoints(angles=tuple(smap.to_firmware(
        analytic_ik(params, pose).servo_angles[0])))


def test_firmware_watchdog_levels_disables_reports_fault_and_is_cleared(params):
    smap = load_servo_map()
    emu = PlatformEmulator(params, smap, EmulatorSettings(ball=(0.0, 0.0)))
    link = FakeLink()
    level = _level_setpoint(params, smap)
    tilted = _level_setpoint(params, smap, beta=0.03)
    emu.handle(link, 0.0, level)                     # kept while off: the safe pose
    emu.handle(link, 0.0, Configuration(servos_enabled=True, watchdog_ms=100))
    t = 0.0
    for _ in range(40):                              # 0.2 s of setpoints, tilting
        t += emu.dt
        emu.handle(link, t, tilted)
        emu.firmware_watchdog(link, t)
        emu.sample()
    last = t
    tilted_crank = emu.physics.crank.copy()
    assert np.max(np.abs(tilted_crank - smap.to_physical(np.array(level.angles)))) > 0.01
    # No setpoint: nothing happens before watchdog_ms, the watchdog fires at it.
    emu.firmware_watchdog(link, last + 0.0999)
    assert emu.counts["watchdog"] == 0
    emu.firmware_watchdog(link, last + 0.1)
    assert emu.counts["watchdog"] == 1 and emu.enabled
    # A setpoint after the watchdog fired is not applied.
    emu.handle(link, last + 0.1, tilted)
    assert emu.counts["setpoints_ignored"] == 2  # the level one while off, and this one
    # The servos slew to the safe pose at the servos' speed, then are disabled.
    t, n = last + 0.1, 0
    while emu.enabled:
        emu.sample()
        t += emu.dt
        n += 1
        emu.firmware_watchdog(link, t)
        assert n < 1.0 / emu.dt + 2, "disabled within 1 s"
    safe = smap.to_physical(np.array(level.angles))
    assert np.max(np.abs(emu.physics.crank - safe)) < 1e-3
    speed = np.max(np.abs(tilted_crank - safe)) / params.servo.max_speed
    assert n * emu.dt >= speed - emu.dt  # not faster than the servos
    acks = [m for m in link.messages() if isinstance(m, Acknowledgement)]
    fault = acks[-1]
    assert (fault.status, fault.acked_type, fault.acked_seq, fault.servos_enabled,
            fault.streaming) == (Status.FAULT, 0, 0, False, True)
    m = emu.sample()
    assert isinstance(m, BallMeasurement) and not m.servos_enabled and emu.streaming
    # A setpoint while faulted is neither applied nor kept; the next configuration clears.
    emu.handle(link, t, tilted)
    assert emu.fault and emu.counts["setpoints_ignored"] == 3
    ack = _configure(emu, link, servos_enabled=False, streaming=True)
    assert ack.status == Status.OK and not emu.fault
    emu.handle(link, t + 0.5, Configuration(servos_enabled=True, watchdog_ms=100))
    ack = [m for m in link.messages() if isinstance(m, Acknowledgement)][-1]
    assert ack.status == Status.OK and ack.servos_enabled
    emu.firmware_watchdog(link, t + 0.5 + 0.099)  # timed from the enable
    assert emu.enabled and emu.counts["watchdog"] == 1


def test_firmware_watchdog_without_a_setpoint_holds_the_pose_of_the_enable(params):
    emu = PlatformEmulator(params, load_servo_map(), EmulatorSettings(ball=(0.0, 0.0)))
    link = FakeLink()
    start = emu.physics.crank.copy()
    emu.handle(link, 0.0, Configuration(servos_enabled=True, watchdog_ms=20))
    emu.firmware_watchdog(link, 0.02)
    assert not emu.enabled and emu.fault  # already at its safe pose: disabled at once
    assert np.allclose(emu.physics.crank, start)


def test_a_configuration_with_values_out_of_range_does_not_clear_the_fault(params):
    emu = PlatformEmulator(params, load_servo_map())
    link = FakeLink()
    emu.handle(link, 0.0, Configuration(servos_enabled=True, watchdog_ms=20))
    emu.firmware_watchdog(link, 0.05)
    assert emu.fault
    ack = _configure(emu, link, servos_enabled=True, watchdog_ms=10)
    assert ack.status == Status.BAD_VALUE and emu.fault and not emu.enabled
