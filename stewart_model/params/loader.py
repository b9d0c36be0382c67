"""Reading a parameter file (TOML) into :class:`~stewart.params.PlatformParams`.

Angles are written in degrees in the file, under keys that end in ``_deg``; the loader
converts them to radians. The file is checked against :data:`~stewart.params.FILE_SCHEMA`
first, then every value is validated; errors name the key as the file spells it.
"""

from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Any

from stewart.exceptions import ParameterError
from stewart.params.parts import LinkParams, ServoDynamicsParams, ServoParams
from stewart.params.platform import PER_LEG_OVERRIDES, PlatformParams
from stewart.params.schema import as_file_error, check_file_table

#: Path of the bundled default platform's parameter file.
DEFAULT_PARAMS_PATH = Path(str(resources.files("stewart.platforms") / "default.toml"))


def _get(table: dict[str, Any], section: str, key: str) -> Any:
    try:
        return table[section][key]
    except KeyError:
        raise ParameterError(f"{section}.{key}", None, "a value: the key is missing "
                             "from the parameter file") from None


def _deg(values: Any, name: str) -> Any:
    try:
        if isinstance(values, (list, tuple)):
            return tuple(math.radians(float(v)) for v in values)
        return math.radians(float(values))
    except (TypeError, ValueError):
        raise ParameterError(name, values, "numbers in degrees") from None


def _link(table: dict[str, Any], name: str) -> LinkParams:
    links = {f"links.{name}": table["links"][name]}
    return LinkParams(
        mass=_get(links, f"links.{name}", "mass"),
        inertia=tuple(_get(links, f"links.{name}", "inertia")),
        radius=_get(links, f"links.{name}", "radius"),
    )


def params_from_dict(table: dict[str, Any], source: str = "<memory>") -> PlatformParams:
    """Build :class:`PlatformParams` from a parsed parameter file (degrees under ``_deg``).

    The table is checked against :data:`FILE_SCHEMA` first (unknown sections and keys,
    types and shapes), then every value is validated; an error names the key as the file
    spells it, in the file's units (degrees under ``_deg`` keys).

    Raises:
        ParameterError: the first bad section, key or value.
    """
    where = f"in {source}" if source != "<memory>" else ""
    try:
        check_file_table(table)
    except ParameterError as exc:
        raise exc.with_detail(where) from None
    try:
        return _params_from_checked_table(table, source)
    except ParameterError as exc:
        raise as_file_error(exc, table).with_detail(where) from None


def _params_from_checked_table(table: dict[str, Any], source: str) -> PlatformParams:
    layout = table["layout"]
    servo = table["servo"]
    return PlatformParams(
        name=_get(table, "meta", "name"),
        servo_position_angles=_deg(_get(table, "layout", "servo_position_angles_deg"),
                                   "layout.servo_position_angles_deg"),
        plate_joint_angles=_deg(_get(table, "layout", "plate_joint_angles_deg"),
                                "layout.plate_joint_angles_deg"),
        servo_mount_angles=_deg(layout.get("servo_mount_angles_deg"),
                                "layout.servo_mount_angles_deg"),
        base_radius=_get(table, "geometry", "base_radius"),
        plate_joint_radius=_get(table, "geometry", "plate_joint_radius"),
        arm_length=_get(table, "geometry", "arm_length"),
        rod_length=_get(table, "geometry", "rod_length"),
        servo=ServoParams(
            angle_min=_deg(_get(table, "servo", "angle_min_deg"), "servo.angle_min_deg"),
            angle_max=_deg(_get(table, "servo", "angle_max_deg"), "servo.angle_max_deg"),
            max_speed=_get(table, "servo", "max_speed"),
            body_size=tuple(servo.get("body_size", ())),
        ),
        plate_size=tuple(_get(table, "plate", "size")),
        plate_thickness=_get(table, "plate", "thickness"),
        plate_mass=_get(table, "plate", "mass"),
        plate_inertia=tuple(_get(table, "plate", "inertia")),
        plate_surface_height=_get(table, "plate", "surface_height"),
        touch_film_half_size=tuple(_get(table, "plate", "touch_film_half_size")),
        ball_radius=_get(table, "ball", "radius"),
        ball_mass=_get(table, "ball", "mass"),
        crank=_link(table, "crank"),
        rod=_link(table, "rod"),
        cross=_link(table, "cross"),
        base_thickness=_get(table, "base", "thickness"),
        base_axis_height=_get(table, "base", "axis_height"),
        universal_joint_max_angle=_deg(_get(table, "limits", "universal_joint_max_angle_deg"),
                                       "limits.universal_joint_max_angle_deg"),
        spherical_joint_max_angle=_deg(_get(table, "limits", "spherical_joint_max_angle_deg"),
                                       "limits.spherical_joint_max_angle_deg"),
        servo_model=ServoDynamicsParams(**{
            key: _get(table, "servo_model", key)
            for key in ("transport_delay", "quantisation", "deadband", "natural_frequency",
                        "damping_ratio", "armature", "torque_limit")}),
        **_calibration_from_dict(table.get("calibration", {})),
        source=source,
    )


#: Keys of the optional ``[calibration]`` section.
CALIBRATION_KEYS = (*PER_LEG_OVERRIDES, "servo_zero_offsets_deg", "base_tilt_deg",
                    "touch_film_map")


def _calibration_from_dict(section: Any) -> dict[str, Any]:
    """Keyword arguments of :class:`PlatformParams` from the ``[calibration]`` section."""
    if not isinstance(section, dict):
        raise ParameterError("calibration", section, "a [calibration] table")
    unknown = sorted(set(section) - set(CALIBRATION_KEYS))
    if unknown:
        raise ParameterError(f"calibration.{unknown[0]}", section[unknown[0]],
                             "one of the keys " + ", ".join(CALIBRATION_KEYS))
    out: dict[str, Any] = {}
    for key in PER_LEG_OVERRIDES:
        if key in section:
            value = section[key]
            out[key] = tuple(value) if isinstance(value, list) else value
    if "servo_zero_offsets_deg" in section:
        out["servo_zero_offsets"] = _deg(section["servo_zero_offsets_deg"],
                                         "calibration.servo_zero_offsets_deg")
    if "base_tilt_deg" in section:
        out["base_tilt"] = _deg(section["base_tilt_deg"], "calibration.base_tilt_deg")
    if "touch_film_map" in section:
        film = section["touch_film_map"]
        out["touch_film_map"] = (tuple(tuple(row) if isinstance(row, list) else row
                                       for row in film) if isinstance(film, list) else film)
    return out


def load_params(path: str | Path | None = None) -> PlatformParams:
    """Read and validate a parameter file; ``None`` reads the bundled default platform."""
    file = Path(path) if path is not None else DEFAULT_PARAMS_PATH
    try:
        text = file.read_text(encoding="utf-8")
    except OSError as exc:
        raise ParameterError("--params", str(file), "a readable TOML file",
                             detail=exc.strerror or str(exc)) from None
    try:
        table = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ParameterError("--params", str(file), "valid TOML", detail=str(exc)) from None
    return params_from_dict(table, source=str(file))
