"""The firmware's constants against the PC and the platform: the line rate `stewart hil`
defaults to, section 10's ranges as PROTOCOL.md states them, the Configuration defaults, the
servo table against hil/firmware_default.toml, the level pose and the servo speed."""

from __future__ import annotations

import json
import math
import re
import subprocess

import numpy as np
import pytest
from fil_platform import SERVO_CENTRE_US, SERVO_US_PER_DEG
from fw_project import (
    HIL_DIR,
    POSITION_SCALE,
    PROTOCOL_VERSION,
    Configuration,
    HilSettings,
    RunSettings,
    analytic_ik,
    check_line_budget,
    geometry,
    load_params,
    load_servo_map,
    stewart_hil_parser,
)


@pytest.fixture(scope="module")
def info(firmware_host) -> dict:
    out = subprocess.run([str(firmware_host / "fw_host"), "--info"], capture_output=True,
                         text=True, check=True).stdout
    return json.loads(out)


def test_line_rate_and_tick_match_the_pc(info):
    assert stewart_hil_parser().parse_args(["--port", "x"]).baud == info["baud"]
    assert RunSettings(port="x").baud == info["baud"]
    check_line_budget(info["baud"])  # fits the 200 Hz tick in the worst case
    assert info["rate_hz"] * HilSettings().control_dt == pytest.approx(1.0)
    assert info["tick_us"] * 1e-6 == pytest.approx(HilSettings().control_dt)
    assert info["protocol_version"] == PROTOCOL_VERSION
    # exact from the Mega's 16 MHz with U2X: 16e6 / (8 (UBRR + 1)) for an integer UBRR
    assert (16_000_000 / (8 * info["baud"])).is_integer()


def test_ranges_are_protocol_md_section_10(info):
    text = (HIL_DIR / "PROTOCOL.md").read_text().split("## 10.")[1]

    def row(name: str) -> tuple[int, int]:
        m = re.search(rf"\| `{name}` \| (\d+) \.\. (\d+)", text)
        assert m, name
        return int(m.group(1)), int(m.group(2))

    r = info["ranges"]
    assert tuple(r["servo_rate_hz"]) == row("servo_rate_hz")
    assert tuple(r["film_oversampling"]) == row("film_oversampling")
    assert r["film_contact_threshold_min"] == row("film_contact_threshold")[0]
    assert r["film_settle_us_max"] == row("film_settle_us")[1]
    assert tuple(r["watchdog_ms"]) == row("watchdog_ms")
    assert re.search(rf"reference firmware: {info['rate_hz']} Hz", text)


def test_boot_settings_are_the_pc_defaults(info):
    c = Configuration()
    d = info["defaults"]
    assert (d["servo_rate_hz"], d["film_oversampling"], d["film_contact_threshold"],
            d["film_settle_us"], d["watchdog_ms"]) == (
        c.servo_rate_hz, c.film_oversampling, c.film_contact_threshold, c.film_settle_us,
        c.watchdog_ms)


def test_film_size_is_the_platforms(info):
    half = np.array(load_params().touch_film_half_size) / POSITION_SCALE
    assert info["film_half_counts"] == [round(h) for h in half]


def test_servo_table_against_the_servo_map_the_level_pose_and_the_speed(info):
    params = load_params()
    servo_map = load_servo_map()
    level = analytic_ik(params, geometry.home_pose(params)).servo_angles[0]
    rest = np.degrees(servo_map.to_firmware(level, params.servo_zero_offsets_array)) * 100
    for s, ch, r in zip(info["servos"], servo_map.channels, rest, strict=True):
        # the firmware's limits are the map's (the PC never sends beyond them)
        assert s["min_cdeg"] == round(math.degrees(ch.fw_min) * 100)
        assert s["max_cdeg"] == round(math.degrees(ch.fw_max) * 100)
        assert s["rest_cdeg"] == round(r)  # it boots at the level pose
        # calibrated for the simulated servos of the firmware-in-the-loop harness
        assert s["centre_half_us"] == 2 * SERVO_CENTRE_US
        assert s["per_cdeg_q16"] / 65536 * 50 == pytest.approx(SERVO_US_PER_DEG, rel=1e-4)
        # every pulse inside the table's range, and shorter than the 400 Hz period
        lo, hi = info["pulse_half_us"]
        shortest_period = 2e6 / info["ranges"]["servo_rate_hz"][1]
        assert lo <= s["pulse_min"] < s["pulse_max"] <= hi < shortest_period
    # the firmware's slew: at most the servos' speed, above the PC guard's 0.8 of it, so
    # that it never bends the PC's commands
    per_tick = math.radians(info["max_step_cdeg"] / 100)
    max_step = params.servo.max_speed * info["tick_us"] * 1e-6
    assert 0.8 * max_step < per_tick <= max_step
