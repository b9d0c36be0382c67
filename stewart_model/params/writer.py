"""Writing :class:`~stewart.params.PlatformParams` back as a table and as TOML text.

:func:`params_to_dict` is the inverse of :func:`~stewart.params.params_from_dict` (angles
back to degrees) and :func:`dump_params` the TOML text that
:func:`~stewart.params.load_params` reads back exactly.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Any

from stewart.params.parts import LinkParams, ServoDynamicsParams
from stewart.params.platform import PER_LEG_OVERRIDES, PlatformParams


def params_to_dict(p: PlatformParams) -> dict[str, Any]:
    """The inverse of :func:`params_from_dict` (angles back to degrees)."""

    def deg(values: tuple[float, ...] | float) -> Any:
        # Rounded to 1e-10 deg (2e-12 rad) so that a file's round numbers survive a
        # radians -> degrees -> radians round trip exactly.
        if isinstance(values, tuple):
            return [round(math.degrees(v), 10) for v in values]
        return round(math.degrees(values), 10)

    def link(lp: LinkParams) -> dict[str, Any]:
        return {"mass": lp.mass, "inertia": list(lp.inertia), "radius": lp.radius}

    return {
        "meta": {"name": p.name},
        "layout": {
            "servo_position_angles_deg": deg(p.servo_position_angles),
            "plate_joint_angles_deg": deg(p.plate_joint_angles),
            "servo_mount_angles_deg": deg(p.servo_mount_angles),
        },
        "geometry": {
            "base_radius": p.base_radius,
            "plate_joint_radius": p.plate_joint_radius,
            "arm_length": p.arm_length,
            "rod_length": p.rod_length,
        },
        "servo": {
            "angle_min_deg": deg(p.servo.angle_min),
            "angle_max_deg": deg(p.servo.angle_max),
            "max_speed": p.servo.max_speed,
            "body_size": list(p.servo.body_size),
        },
        "plate": {
            "size": list(p.plate_size),
            "thickness": p.plate_thickness,
            "mass": p.plate_mass,
            "inertia": list(p.plate_inertia),
            "surface_height": p.plate_surface_height,
            "touch_film_half_size": list(p.touch_film_half_size),
        },
        "ball": {"radius": p.ball_radius, "mass": p.ball_mass},
        "links": {"crank": link(p.crank), "rod": link(p.rod), "cross": link(p.cross)},
        "base": {"thickness": p.base_thickness, "axis_height": p.base_axis_height},
        "limits": {
            "universal_joint_max_angle_deg": deg(p.universal_joint_max_angle),
            "spherical_joint_max_angle_deg": deg(p.spherical_joint_max_angle),
        },
        "servo_model": {f.name: getattr(p.servo_model, f.name)
                        for f in fields(ServoDynamicsParams)},
        **({"calibration": _calibration_to_dict(p, deg)} if p.is_calibrated else {}),
    }


def _calibration_to_dict(p: PlatformParams, deg: Any) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in PER_LEG_OVERRIDES:
        if getattr(p, key) is not None:
            out[key] = list(getattr(p, key))
    out["servo_zero_offsets_deg"] = deg(p.servo_zero_offsets)
    out["base_tilt_deg"] = deg(p.base_tilt)
    out["touch_film_map"] = [list(row) for row in p.touch_film_map]
    return out


def _toml_value(value: Any) -> str:
    if isinstance(value, str):
        return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, (list, tuple)):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    return repr(float(value))


def dump_params(p: PlatformParams) -> str:
    """Serialise parameters to TOML text that :func:`load_params` reads back exactly."""
    lines = [f"# Platform parameters '{p.name}'. SI units; angles in degrees under *_deg keys."]

    def emit(prefix: str, table: dict[str, Any]) -> None:
        scalars = {k: v for k, v in table.items() if not isinstance(v, dict)}
        if scalars:
            lines.append("")
            lines.append(f"[{prefix}]")
            lines.extend(f"{k} = {_toml_value(v)}" for k, v in scalars.items())
        for k, v in table.items():
            if isinstance(v, dict):
                emit(f"{prefix}.{k}", v)

    for section, table in params_to_dict(p).items():
        emit(section, table)
    return "\n".join(lines) + "\n"
