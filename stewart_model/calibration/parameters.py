"""The calibration's 50 parameters: names, groups, typical errors, and the vector form.

Per servo ``i = 1..6``: ``servo_zero_offset_i`` [rad] (physical crank angle = commanded +
offset), ``arm_length_i`` and ``rod_length_i`` [m], the servo rotation centre
``base_radius_i`` [m] and ``base_angle_i`` [rad], the rod-to-plate joint ``plate_radius_i``
[m] and ``plate_angle_i`` [rad]; then ``base_tilt_x``, ``base_tilt_y`` [rad] and the touch
film's map ``film_a11 .. film_b2``. :func:`params_to_vector` and :func:`vector_to_params`
convert between a :class:`~stewart.params.PlatformParams` and the vector (50,).
"""

from __future__ import annotations

import numpy as np

from stewart.exceptions import InputError
from stewart.params import N_LEGS, PlatformParams

#: Per-leg parameter kinds, in the order of each leg's block.
LEG_PARAMETERS = ("servo_zero_offset", "arm_length", "rod_length", "base_radius",
                  "base_angle", "plate_radius", "plate_angle")
FILM_PARAMETERS = ("film_a11", "film_a12", "film_b1", "film_a21", "film_a22", "film_b2")
PARAMETER_NAMES = (*(f"{kind}_{i}" for kind in LEG_PARAMETERS for i in range(1, N_LEGS + 1)),
                   "base_tilt_x", "base_tilt_y", *FILM_PARAMETERS)
N_GEOMETRY = len(LEG_PARAMETERS) * N_LEGS          # 42: what forward kinematics depends on
TILT_INDEX = np.array([N_GEOMETRY, N_GEOMETRY + 1])
FILM_INDEX = np.arange(N_GEOMETRY + 2, N_GEOMETRY + 8)
#: Groups of parameters for ``--free`` / ``--fix``.
GROUPS = {
    **{group: tuple(f"{kind}_{i}" for i in range(1, N_LEGS + 1)) for group, kind in (
        ("offsets", "servo_zero_offset"), ("arm_lengths", "arm_length"),
        ("rod_lengths", "rod_length"), ("base_radii", "base_radius"),
        ("base_angles", "base_angle"), ("plate_radii", "plate_radius"),
        ("plate_angles", "plate_angle"))},
    "base_tilt": ("base_tilt_x", "base_tilt_y"),
    "film": FILM_PARAMETERS,
    "geometry": tuple(PARAMETER_NAMES[:N_GEOMETRY]),
}
#: Unit of each parameter kind (SI) and the unit reports use.
ANGLE_PARAMETERS = ("servo_zero_offset", "base_angle", "plate_angle", "base_tilt")


def is_angle(name: str) -> bool:
    """Whether a parameter is an angle [rad] (else a length [m] or a film coefficient)."""
    return name.startswith(ANGLE_PARAMETERS)


def is_length(name: str) -> bool:
    """Whether a parameter is a length [m] (film offsets included)."""
    return name.startswith(("arm_length", "rod_length", "base_radius", "plate_radius",
                            "film_b"))


def typical_scale(name: str) -> float:
    """The standard deviation of a realistic error of a parameter, SI units and radians.

    Used to scale the Jacobian (identifiability, the solver's steps, the pose design) and
    as the uncertainty of a parameter the data cannot determine. About the standard
    deviation of the synthetic tests' uniform errors (3 deg, 1 mm, 1 deg, 0.02 rad).
    """
    if name.startswith("servo_zero_offset"):
        return float(np.radians(2.0))
    if name.startswith(("base_angle", "plate_angle")):
        return float(np.radians(0.6))
    if name.startswith("base_tilt"):
        return 0.01
    if name.startswith("film_b"):
        return 2e-3
    if name.startswith("film_a"):
        return 0.02
    return 6e-4


def resolve_names(spec: str | list[str] | tuple[str, ...]) -> tuple[str, ...]:
    """Parameter names from a comma-separated list of names and group names."""
    items = spec.split(",") if isinstance(spec, str) else list(spec)
    out: list[str] = []
    for item in (i.strip() for i in items):
        if not item:
            continue
        if item == "all":
            names = PARAMETER_NAMES
        elif item in GROUPS:
            names = GROUPS[item]
        elif item in PARAMETER_NAMES:
            names = (item,)
        else:
            raise InputError(f"unknown parameter or group {item!r}; groups: "
                             f"{', '.join(['all', *GROUPS])}; or a name such as "
                             "arm_length_3")
        out.extend(n for n in names if n not in out)
    return tuple(out)


# ------------------------------------------------------------------------ vector <-> params
def params_to_vector(p: PlatformParams) -> np.ndarray:
    """The 50 calibration parameters of a platform, SI units and radians, shape (50,)."""
    per_leg = np.stack([p.servo_zero_offsets_array, p.arm_lengths_array, p.rod_lengths_array,
                        p.base_radii_array, p.servo_position_angles_array,
                        p.plate_joint_radii_array, p.plate_joint_angles_array])
    return np.concatenate([per_leg.ravel(), np.array(p.base_tilt),
                           p.touch_film_map_array.ravel()])


def vector_to_params(nominal: PlatformParams, x: np.ndarray, name: str | None = None
                     ) -> PlatformParams:
    """A platform with the calibration parameters ``x`` (50,) and the rest of ``nominal``."""
    x = np.asarray(x, float)
    legs = x[:N_GEOMETRY].reshape(len(LEG_PARAMETERS), N_LEGS)
    two_pi = 2.0 * np.pi

    def per_leg(row: int) -> tuple[float, ...]:
        return tuple(float(v) for v in legs[row])

    return nominal.with_changes(
        name=name or nominal.name,
        servo_zero_offsets=per_leg(0), arm_lengths=per_leg(1), rod_lengths=per_leg(2),
        base_radii=per_leg(3), servo_position_angles=tuple(float(v) % two_pi for v in legs[4]),
        plate_joint_radii=per_leg(5),
        plate_joint_angles=tuple(float(v) % two_pi for v in legs[6]),
        base_tilt=(float(x[N_GEOMETRY]), float(x[N_GEOMETRY + 1])),
        touch_film_map=(tuple(float(v) for v in x[FILM_INDEX[:3]]),
                        tuple(float(v) for v in x[FILM_INDEX[3:]])))
