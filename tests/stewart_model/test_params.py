import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from stewart.exceptions import ParameterError
from stewart.params import (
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
    ("servo", "angle_max_deg", 0.0, "servo.angle_max_deg"),
    ("servo", "max_speed", 0.0, "servo.max_speed"),
    ("plate", "touch_film_half_size", [0.2, 0.11], "plate.touch_film_half_size[0]"),
    ("plate", "inertia", [1.0, 0.1, 0.1], "plate.inertia"),     # triangle inequality
    ("ball", "radius", 0.0, "ball.radius"),
    ("layout", "servo_mount_angles_deg", [90, 90, 330], "layout.servo_mount_angles_deg"),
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
    with pytest.raises(ParameterError, match=r"\[ball\]\.mass"):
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
    ("servo_zero_offsets_deg", [0, 0, 0, 0, 0, 40], "calibration.servo_zero_offsets_deg[5]"),
    ("base_tilt_deg", [0.0, 45.0], "calibration.base_tilt_deg[1]"),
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


# ------------------------------------------------------------------ the file as a contract


def _load_text(tmp_path, table):
    """Write a table as TOML text and load it from the file (the user's path)."""
    lines = []

    def emit(prefix, sub):
        scalars = {k: v for k, v in sub.items() if not isinstance(v, dict)}
        lines.append(f"[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml(v)}")
        for k, v in sub.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}", v)

    for section, sub in table.items():
        emit(section, sub)
    path = tmp_path / "platform.toml"
    path.write_text("\n".join(lines) + "\n")
    return load_params(path)


def _toml(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, str):
        return f'"{v}"'
    if isinstance(v, list):
        return "[" + ", ".join(_toml(x) for x in v) + "]"
    return repr(v)


@pytest.mark.parametrize(("change", "field", "words"), [
    (lambda t: t["geometry"].update(bogus_length=0.1), "geometry.bogus_length",
     ["[geometry].bogus_length", "unknown key", "base_radius", "rod_length"]),
    (lambda t: t["geometry"].update(rod_lenght=0.09), "geometry.rod_lenght",
     ["[geometry].rod_lenght", "did you mean 'rod_length'"]),
    (lambda t: t.update(bogus={"a": 1}), "bogus", ["[bogus]", "unknown section", "servo_model"]),
    (lambda t: t.update(calibraton={"base_tilt_deg": [0.0, 1.0]}), "calibraton",
     ["[calibraton]", "did you mean 'calibration'"]),
    (lambda t: t["links"]["crank"].update(mas=0.01), "links.crank.mas",
     ["[links.crank].mas", "did you mean 'mass'"]),
    (lambda t: t["links"].update(crnk={"mass": 0.01}), "links.crnk",
     ["[links].crnk", "crank, rod, cross"]),
    (lambda t: t.update(calibration={"wobble": 1.0}), "calibration.wobble",
     ["[calibration].wobble", "servo_zero_offsets_deg"]),
])
def test_unknown_names_in_a_file_are_errors_naming_the_allowed_ones(tmp_path, change, field,
                                                                    words):
    table = _table()
    change(table)
    with pytest.raises(ParameterError) as info:
        _load_text(tmp_path, table)
    assert info.value.field == field
    message = str(info.value)
    for word in words:
        assert word in message
    assert "platform.toml" in message


@pytest.mark.parametrize(("section", "key", "value", "field", "kind"), [
    ("geometry", "base_radius", "0.1", "geometry.base_radius", "a string"),
    ("geometry", "base_radius", True, "geometry.base_radius", "a boolean"),
    ("servo", "angle_min_deg", "-70", "servo.angle_min_deg", "a string"),
    ("servo", "body_size", [0.04, "x", 0.038], "servo.body_size[1]", "a string"),
    ("plate", "inertia", [1e-3, 1e-3], "plate.inertia", "a list of 2"),
    ("limits", "universal_joint_max_angle_deg", False, "limits.universal_joint_max_angle_deg",
     "a boolean"),
    ("meta", "name", 3, "meta.name", "a number"),
])
def test_wrong_types_in_a_file_name_the_key_and_the_type(tmp_path, section, key, value, field,
                                                         kind):
    table = _table()
    table[section][key] = value
    with pytest.raises(ParameterError) as info:
        _load_text(tmp_path, table)
    assert info.value.field == field            # true is not 1.0 m: rod_length is not named
    assert f"got {kind}" in str(info.value)


def test_wrong_types_through_the_api_are_errors_too(params):
    for value in ("0.1", True, np.bool_(True)):
        with pytest.raises(ParameterError, match=r"geometry\.base_radius"):
            params.with_changes(base_radius=value)


# Degree keys, the field they fill, the allowed range in degrees, and a bad value each way.
_DEGREE_KEYS = [
    ("servo", "angle_min_deg", None, (-180.0, 0.0)),
    ("servo", "angle_max_deg", None, (0.0, 180.0)),
    ("limits", "universal_joint_max_angle_deg", None, (0.0, 90.0)),
    ("limits", "spherical_joint_max_angle_deg", None, (0.0, 90.0)),
    ("layout", "servo_position_angles_deg", 2, (0.0, 360.0)),
    ("layout", "plate_joint_angles_deg", 4, (0.0, 360.0)),
    ("layout", "servo_mount_angles_deg", 5, (0.0, 360.0)),
    ("calibration", "servo_zero_offsets_deg", 1, (-28.6479, 28.6479)),
    ("calibration", "base_tilt_deg", 0, (-28.6479, 28.6479)),
]


@given(case=st.sampled_from(_DEGREE_KEYS), beyond=st.floats(0.5, 500.0), up=st.booleans())
def test_degree_keys_are_reported_as_written_in_degrees(case, beyond, up):
    section, key, index, (low, high) = case
    bad = round(high + beyond if up else low - beyond, 3)
    table = _table()
    if section == "calibration":
        table["calibration"] = {"servo_zero_offsets_deg": [0.0] * 6, "base_tilt_deg": [0.0, 0.0]}
    if index is None:
        table[section][key] = bad
    else:
        table[section][key] = list(table[section][key])
        table[section][key][index] = bad
    with pytest.raises(ParameterError) as info:
        params_from_dict(table)
    suffix = "" if index is None else f"[{index}]"
    assert info.value.field == f"{section}.{key}{suffix}"
    message = str(info.value)
    assert message.startswith(f"[{section}].{key}{suffix} = {bad!r} deg is invalid")
    assert f"{low:g}, {high:g}" in message and message.rstrip(")").endswith("deg")
    assert "rad" not in message


def test_no_numpy_reprs_in_parameter_errors(params):
    with pytest.raises(ParameterError) as info:
        params.with_changes(base_radius=np.float64(10.0))
    assert "np." not in str(info.value) and "= 10.0 " in str(info.value)
    with pytest.raises(ParameterError) as info:
        params.with_changes(plate_size=np.array([0.2, np.float64(5.0)]))
    assert "np." not in str(info.value)


def test_every_bundled_file_and_a_written_file_load(tmp_path):
    bundled = sorted(DEFAULT_PARAMS_PATH.parent.glob("*.toml"))
    assert bundled
    for path in bundled:
        load_params(path)
    text = dump_params(_calibrated(load_params()))
    path = tmp_path / "cal.toml"
    path.write_text(text)
    again = load_params(path)
    assert again.is_calibrated and dump_params(again) == text
