"""The platform emulator: its firmware side of the protocol and its physics."""

from __future__ import annotations

import numpy as np
import pytest

from hil.emulator import EmulatorSettings, FaultSettings, PlatformEmulator
from hil.protocol import (
    PROTOCOL_VERSION,
    Acknowledgement,
    Configuration,
    MessageDecoder,
    ServoSetpoints,
    Status,
)
from hil.servo_map import load_servo_map
from stewart_model import geometry as geo
from stewart_model.analytic_ik import analytic_ik
from stewart_model.ball_models import G
from stewart_model.exceptions import InputError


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
                           EmulatorSettings(ball=(0.0, 0.0), base_tilt=(0.0, tilt)))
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
                           EmulatorSettings(ball=(0.08, 0.0), base_tilt=(0.0, 0.05)))
    seen = [emu.sample().contact for _ in range(200)]
    assert seen[0] and not seen[-1]


def test_full_model_emulator_steps(params):
    emu = PlatformEmulator(params, load_servo_map(),
                           EmulatorSettings(model="full", ball=(0.01, 0.0)))
    m = [emu.sample() for _ in range(10)][-1]
    assert m.contact and abs(m.x - 0.01) < 2e-3


def test_settings_are_checked():
    with pytest.raises(InputError, match="drop"):
        FaultSettings(drop=0.9)
    with pytest.raises(InputError, match="jitter"):
        FaultSettings(jitter=0.01)
    with pytest.raises(InputError, match="model"):
        EmulatorSettings(model="mujoco")
