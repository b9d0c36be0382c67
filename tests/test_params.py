import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart_model.exceptions import ParameterError
from stewart_model.params import (
    DEFAULT_PARAMS_PATH,
    dump_params,
    load_params,
    params_from_dict,
    params_to_dict,
)


def test_default_loads_table_ii_in_radians(params):
    assert params.name == "default"
    assert np.allclose(np.degrees(params.servo_position_angles), [120, 60, 0, 300, 240, 180])
    assert np.allclose(np.degrees(params.plate_joint_angles), [135, 45, 15, 285, 255, 165])
    assert np.allclose(np.degrees(params.servo_mount_angles), [90, 90, 330, 330, 210, 210])
    assert params.touch_film_half_size == (0.09, 0.11)
    assert params.servo.angle_min < 0 < params.servo.angle_max


def test_dump_then_load_round_trips(tmp_path, params):
    path = tmp_path / "copy.toml"
    path.write_text(dump_params(params))
    again = load_params(path)
    assert again == params


def _table():
    return params_to_dict(load_params())


@pytest.mark.parametrize(("section", "key", "value", "field"), [
    ("geometry", "arm_length", -0.01, "geometry.arm_length"),
    ("geometry", "rod_length", 0.02, "geometry.rod_length"),   # cannot assemble
    ("geometry", "base_radius", float("nan"), "geometry.base_radius"),
    ("geometry", "plate_joint_radius", "big", "geometry.plate_joint_radius"),
    ("servo", "angle_max_deg", 0.0, "servo.angle_max"),
    ("servo", "max_speed", 0.0, "servo.max_speed"),
    ("plate", "touch_film_half_size", [0.2, 0.11], "plate.touch_film_half_size[0]"),
    ("plate", "inertia", [1.0, 0.1, 0.1], "plate.inertia"),     # triangle inequality
    ("ball", "radius", 0.0, "ball.radius"),
    ("layout", "servo_mount_angles_deg", [90, 90, 330], "layout.servo_mount_angles"),
])
def test_invalid_field_is_named_with_its_range(section, key, value, field):
    table = _table()
    table[section][key] = value
    with pytest.raises(ParameterError) as info:
        params_from_dict(table)
    assert info.value.field == field
    assert "allowed" in str(info.value)


def test_missing_key_and_bad_files(tmp_path):
    table = _table()
    del table["ball"]["mass"]
    with pytest.raises(ParameterError, match=r"ball\.mass"):
        params_from_dict(table)
    bad = tmp_path / "bad.toml"
    bad.write_text("[meta\nname=")
    with pytest.raises(ParameterError, match="valid TOML"):
        load_params(bad)
    with pytest.raises(ParameterError, match="readable"):
        load_params(tmp_path / "missing.toml")


def test_bundled_file_is_the_default():
    assert DEFAULT_PARAMS_PATH.name == "default.toml"
    assert load_params(DEFAULT_PARAMS_PATH) == load_params(None)


@given(scale=st.floats(0.0, 3.0), key=st.sampled_from(
    ["base_radius", "plate_joint_radius", "arm_length", "rod_length"]))
def test_any_length_either_loads_or_raises_parameter_error(scale, key):
    table = _table()
    table["geometry"][key] *= scale
    try:
        p = params_from_dict(table)
    except ParameterError as exc:
        assert exc.field.startswith(("geometry.", "layout"))
    else:
        assert math.isfinite(getattr(p, key))


def _calibrated(params):
    return params.with_changes(
        name="cal", arm_lengths=(0.0401, 0.0399, 0.04, 0.0402, 0.0398, 0.04),
        rod_lengths=(0.0905, 0.09, 0.0895, 0.09, 0.0901, 0.09),
        base_radii=(0.0801,) * 6, plate_joint_radii=(0.0699,) * 6,
        servo_zero_offsets=tuple(math.radians(v) for v in (1.5, -2, 0.5, 0, -1, 3)),
        base_tilt=(0.01, -0.005), touch_film_map=((1.01, 0.002, 0.001), (-0.003, 0.99, -0.002)))


def test_default_has_no_calibration_section(params):
    assert not params.is_calibrated
    assert "[calibration]" not in dump_params(params)
    assert np.array_equal(params.arm_lengths_array, np.full(6, params.arm_length))
    assert params.servo_zero_offsets == (0.0,) * 6 and params.base_tilt == (0.0, 0.0)


def test_calibration_section_round_trips(tmp_path, params):
    cal = _calibrated(params)
    text = dump_params(cal)
    assert "[calibration]" in text and "servo_zero_offsets_deg = [1.5, -2.0, 0.5" in text
    path = tmp_path / "cal.toml"
    path.write_text(text)
    again = load_params(path)
    assert again.is_calibrated
    assert dump_params(again) == text
    for name in ("arm_lengths", "rod_lengths", "base_radii", "plate_joint_radii",
                 "servo_zero_offsets", "base_tilt"):
        assert np.allclose(getattr(again, name), getattr(cal, name), rtol=0, atol=1e-12)
    assert again.touch_film_map == cal.touch_film_map


@pytest.mark.parametrize(("key", "value", "field"), [
    ("arm_lengths", [0.04] * 5, "calibration.arm_lengths"),
    ("rod_lengths", [0.09] * 5 + [0.03], "calibration.rod_lengths[5]"),   # cannot assemble
    ("servo_zero_offsets_deg", [0, 0, 0, 0, 0, 40], "calibration.servo_zero_offsets[5]"),
    ("base_tilt_deg", [0.0, 45.0], "calibration.base_tilt[1]"),
    ("touch_film_map", [[1, 0, 0], [1, 0, 0]], "calibration.touch_film_map"),
    ("touch_film_map", [[1, 0, 0.9], [0, 1, 0]], "calibration.touch_film_map[0][2]"),
    ("wobble", 1.0, "calibration.wobble"),
])
def test_invalid_calibration_field_is_named(key, value, field):
    table = _table()
    table["calibration"] = {key: value}
    with pytest.raises(ParameterError) as info:
        params_from_dict(table)
    assert info.value.field == field
