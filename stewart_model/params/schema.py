"""The parameter file's contract: its sections, keys, types and shapes, and its errors.

:data:`FILE_SCHEMA` lists every key a file may hold; :func:`check_file_table` checks a
parsed file against it before any value is read, and :func:`as_file_error` turns an error
on a field (SI units, radians) into one on the file's key in the file's units.
"""

from __future__ import annotations

import difflib
import math
from typing import Any

from stewart.checks import is_number, range_text, type_name
from stewart.exceptions import ParameterError

_LINK_KEYS = {"mass": ("number", "kg"), "inertia": (3, "kg m^2"), "radius": ("number", "m")}

#: Every key a parameter file may hold, per section (``links`` has the sub-tables
#: ``crank``, ``rod`` and ``cross``), with its shape and unit: ``"string"``, ``"number"``,
#: ``n`` (a list of n numbers) or ``(2, 3)`` (two rows of three). A file is a contract:
#: a name not listed here is an error (a misspelt key would otherwise be ignored, and a
#: misspelt ``[calibraton]`` would drop a whole calibration without a word).
FILE_SCHEMA: dict[str, dict[str, Any]] = {
    "meta": {"name": ("string", "")},
    "layout": {"servo_position_angles_deg": (6, "deg"), "plate_joint_angles_deg": (6, "deg"),
               "servo_mount_angles_deg": (6, "deg")},
    "geometry": {"base_radius": ("number", "m"), "plate_joint_radius": ("number", "m"),
                 "arm_length": ("number", "m"), "rod_length": ("number", "m")},
    "servo": {"angle_min_deg": ("number", "deg"), "angle_max_deg": ("number", "deg"),
              "max_speed": ("number", "rad/s"), "body_size": (3, "m")},
    "plate": {"size": (2, "m"), "thickness": ("number", "m"), "mass": ("number", "kg"),
              "inertia": (3, "kg m^2"), "surface_height": ("number", "m"),
              "touch_film_half_size": (2, "m")},
    "ball": {"radius": ("number", "m"), "mass": ("number", "kg")},
    "links": {"crank": _LINK_KEYS, "rod": _LINK_KEYS, "cross": _LINK_KEYS},
    "base": {"thickness": ("number", "m"), "axis_height": ("number", "m")},
    "limits": {"universal_joint_max_angle_deg": ("number", "deg"),
               "spherical_joint_max_angle_deg": ("number", "deg")},
    "servo_model": {"transport_delay": ("number", "s"), "quantisation": ("number", "rad"),
                    "deadband": ("number", "rad"), "natural_frequency": ("number", "rad/s"),
                    "damping_ratio": ("number", ""), "armature": ("number", "kg m^2"),
                    "torque_limit": ("number", "N m")},
    "calibration": {"arm_lengths": (6, "m"), "rod_lengths": (6, "m"), "base_radii": (6, "m"),
                    "plate_joint_radii": (6, "m"), "servo_zero_offsets_deg": (6, "deg"),
                    "base_tilt_deg": (2, "deg"), "touch_film_map": ((2, 3), "")},
}
#: Sections a file may leave out (every key of the others is required).
OPTIONAL_SECTIONS = ("calibration",)

#: Fields checked in radians whose file keys are in degrees: field -> (section, key).
_DEGREE_FIELDS = {
    "servo.angle_min": ("servo", "angle_min_deg"),
    "servo.angle_max": ("servo", "angle_max_deg"),
    "layout.servo_position_angles": ("layout", "servo_position_angles_deg"),
    "layout.plate_joint_angles": ("layout", "plate_joint_angles_deg"),
    "layout.servo_mount_angles": ("layout", "servo_mount_angles_deg"),
    "limits.universal_joint_max_angle": ("limits", "universal_joint_max_angle_deg"),
    "limits.spherical_joint_max_angle": ("limits", "spherical_joint_max_angle_deg"),
    "calibration.servo_zero_offsets": ("calibration", "servo_zero_offsets_deg"),
    "calibration.base_tilt": ("calibration", "base_tilt_deg"),
}


def _unknown(where: str, name: str, value: Any, allowed: list[str]) -> ParameterError:
    """The error for a name the schema does not know, with a close match if there is one."""
    close = difflib.get_close_matches(name, allowed, n=1, cutoff=0.6)
    kind = "key" if where else "section"
    return ParameterError(
        f"{where}.{name}" if where else name, value,
        (f"the keys of [{where}]: " if where else "the sections: ") + ", ".join(allowed),
        detail=f"an unknown {kind}" + (f"; did you mean {close[0]!r}?" if close else ""),
        shown_as=f"[{where}].{name}" if where else f"[{name}]",
        show_value=not isinstance(value, dict))


def _check_shape(section: str, key: str, value: Any, shape: Any, unit: str) -> None:
    """Raise :class:`ParameterError` unless ``value`` has the schema's type and shape."""
    shown = f"[{section}].{key}"
    units = f" [{unit}]" if unit else ""

    def fail(allowed: str, got: Any) -> ParameterError:
        return ParameterError(f"{section}.{key}", value, allowed,
                              detail=f"got {type_name(got)}", shown_as=shown)

    if shape == "string":
        if not isinstance(value, str):
            raise fail("a string", value)
    elif shape == "number":
        if not is_number(value):
            raise fail(f"a number{units}", value)
    elif isinstance(shape, int):
        if not isinstance(value, (list, tuple)) or len(value) != shape:
            raise fail(f"a list of {shape} numbers{units}", value)
        for i, v in enumerate(value):
            if not is_number(v):
                raise ParameterError(f"{section}.{key}[{i}]", v, f"a number{units}",
                                     detail=f"got {type_name(v)}",
                                     shown_as=f"{shown}[{i}]")
    else:
        rows, cols = shape
        if (not isinstance(value, (list, tuple)) or len(value) != rows
                or not all(isinstance(r, (list, tuple)) and len(r) == cols for r in value)):
            raise fail(f"{rows} rows of {cols} numbers", value)
        for i, row in enumerate(value):
            for j, v in enumerate(row):
                if not is_number(v):
                    raise ParameterError(f"{section}.{key}[{i}][{j}]", v, "a number",
                                         detail=f"got {type_name(v)}",
                                         shown_as=f"{shown}[{i}][{j}]")


def _check_keys(where: str, table: Any, schema: dict[str, Any], required: bool) -> None:
    """Unknown, missing and mistyped keys of one section (``where``: its dotted name)."""
    if not isinstance(table, dict):
        raise ParameterError(where, table, f"a [{where}] table", shown_as=f"[{where}]",
                             detail=f"got {type_name(table)}")
    allowed = list(schema)
    for key, value in table.items():
        if key not in schema:
            raise _unknown(where, key, value, allowed)
        spec = schema[key]
        if isinstance(spec, dict):
            _check_keys(f"{where}.{key}", value, spec, required=True)
        else:
            _check_shape(where, key, value, *spec)
    if required:
        for key, spec in schema.items():
            if key not in table:
                if isinstance(spec, dict):
                    raise ParameterError(f"{where}.{key}", None,
                                         f"a [{where}.{key}] table in the file",
                                         detail="it is missing", shown_as=f"[{where}.{key}]",
                                         show_value=False)
                raise ParameterError(f"{where}.{key}", None, "a value",
                                     detail="the key is missing from the parameter file",
                                     shown_as=f"[{where}].{key}", show_value=False)


def check_file_table(table: dict[str, Any]) -> None:
    """Check a parsed parameter file against :data:`FILE_SCHEMA` (names, types, shapes).

    Raises:
        ParameterError: naming the section and the key as the file spells them, the
            allowed names (with a close match when there is one) or the expected type.
    """
    sections = list(FILE_SCHEMA)
    for name, value in table.items():
        if name not in FILE_SCHEMA:
            if not isinstance(value, dict):
                close = difflib.get_close_matches(name, sections, n=1, cutoff=0.6)
                raise ParameterError(name, value, "keys inside a [section]; the sections: "
                                     + ", ".join(sections),
                                     detail="a key outside any section"
                                     + (f"; did you mean [{close[0]}]?" if close else ""))
            raise _unknown("", name, value, sections)
    for name, schema in FILE_SCHEMA.items():
        if name not in table:
            if name in OPTIONAL_SECTIONS:
                continue
            raise ParameterError(name, None, f"a [{name}] table in the file",
                                 detail="it is missing", shown_as=f"[{name}]",
                                 show_value=False)
        _check_keys(name, table[name], schema, required=name not in OPTIONAL_SECTIONS)


def as_file_error(exc: ParameterError, table: dict[str, Any]) -> ParameterError:
    """``exc`` (raised on a field in SI units and radians) as the file's key and units.

    ``servo.angle_min = 1.2217 rad`` becomes ``[servo].angle_min_deg = 70 deg`` with the
    range in degrees; other fields keep their value and unit, shown as ``[section].key``.
    """
    field, index = exc.field, ""
    if "[" in field:
        field, index = field[:field.index("[")], field[field.index("["):]
    if field in _DEGREE_FIELDS:
        section, key = _DEGREE_FIELDS[field]
        value: Any = table.get(section, {}).get(key)
        for part in index.strip("[]").split("]["):
            if part and isinstance(value, (list, tuple)) and int(part) < len(value):
                value = value[int(part)]
        allowed = exc.allowed
        if exc.bounds is not None:
            low, high, open_low, open_high, _ = exc.bounds
            allowed = range_text(math.degrees(low), math.degrees(high), open_low, "deg",
                                  open_high)
        return ParameterError(f"{section}.{key}{index}", value, allowed, detail=exc.detail,
                              unit="deg" if is_number(value) else "", bounds=exc.bounds,
                              shown_as=f"[{section}].{key}{index}")
    section, _, key = field.rpartition(".")
    if not section or section.split(".")[0] not in FILE_SCHEMA:
        return exc
    return ParameterError(exc.field, exc.value, exc.allowed, detail=exc.detail, unit=exc.unit,
                          bounds=exc.bounds, shown_as=f"[{section}].{key}{index}")
