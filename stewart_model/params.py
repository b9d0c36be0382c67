"""Platform parameters: the one source of truth for the geometry, masses and limits.

A parameter file is TOML (see ``stewart_model/platforms/default.toml``). Lengths are in
metres, masses in kilograms, inertias in kg m^2, speeds in rad/s. Angles are written in
degrees in the file, under keys that end in ``_deg`` (the file is an edge where people
type numbers from drawings and from the thesis's Table II); inside the code they are
radians. :func:`load_params` reads and validates a file into :class:`PlatformParams`;
every invalid field raises :class:`~stewart.exceptions.ParameterError` naming the
field, the value and the allowed range.
"""

from __future__ import annotations

import difflib
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from stewart.checks import check_range, check_vector, is_number, range_text, type_name
from stewart.exceptions import ParameterError

#: Path of the bundled default platform's parameter file.
DEFAULT_PARAMS_PATH = Path(str(resources.files("stewart.platforms") / "default.toml"))

N_LEGS = 6

#: The touch film's affine map when it is not calibrated: reading = position.
IDENTITY_FILM_MAP = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


def _check_inertia(name: str, value: Any) -> tuple[float, float, float]:
    inertia = check_vector(name, value, 3, 0.0, 10.0, unit="kg m^2")
    a, b, c = inertia
    if a + b < c or b + c < a or a + c < b:
        raise ParameterError(name, value, "principal moments that satisfy the triangle "
                             "inequality (Ixx + Iyy >= Izz, and so on)")
    return inertia  # type: ignore[return-value]


@dataclass(frozen=True)
class LinkParams:
    """Mass properties and the visual/collision radius of one kind of moving link.

    Attributes:
        mass: mass [kg].
        inertia: principal moments about the link's centre of mass, in the link frame
            [kg m^2], shape (3,).
        radius: radius of the cylinder that draws the link and checks its collisions [m].
    """

    mass: float
    inertia: tuple[float, float, float]
    radius: float

    def validated(self, prefix: str) -> LinkParams:
        return LinkParams(
            mass=check_range(f"{prefix}.mass", self.mass, 0.0, 100.0, unit="kg"),
            inertia=_check_inertia(f"{prefix}.inertia", self.inertia),
            radius=check_range(f"{prefix}.radius", self.radius, 0.0, 0.05, unit="m"),
        )


@dataclass(frozen=True)
class ServoParams:
    """Servo limits in the project's servo convention (see :mod:`stewart.geometry`).

    Attributes:
        angle_min: lower crank angle limit [rad].
        angle_max: upper crank angle limit [rad].
        max_speed: maximum crank speed [rad/s].
        body_size: servo body box (along the arm, across, vertical) [m], shape (3,).
    """

    angle_min: float
    angle_max: float
    max_speed: float
    body_size: tuple[float, float, float]


@dataclass(frozen=True)
class ServoDynamicsParams:
    """The servo model: command -> crank angle (see :mod:`stewart.dynamics.servo`).

    A command is delayed, quantised and rate-limited into a reference; the crank follows
    the reference through the servo's internal position loop, modelled as a PD torque on
    the crank with the motor's reflected inertia (armature), a deadband on the error and
    a torque limit. Its nominal response is a second-order lag.

    Attributes:
        transport_delay: from a command's arrival to the servo acting on it [s].
        quantisation: command resolution [rad] (1 us of PWM is about 0.0016 rad).
        deadband: position error the servo's loop ignores [rad].
        natural_frequency: nominal natural frequency of the position loop [rad/s].
        damping_ratio: nominal damping ratio of the position loop [-].
        armature: motor and gearbox inertia reflected to the crank [kg m^2].
        torque_limit: stall torque [N m].
    """

    transport_delay: float
    quantisation: float
    deadband: float
    natural_frequency: float
    damping_ratio: float
    armature: float
    torque_limit: float

    def validated(self) -> ServoDynamicsParams:
        return ServoDynamicsParams(
            transport_delay=check_range("servo_model.transport_delay", self.transport_delay,
                                         0.0, 0.1, open_low=False, unit="s"),
            quantisation=check_range("servo_model.quantisation", self.quantisation, 0.0,
                                      0.1, open_low=False, unit="rad"),
            deadband=check_range("servo_model.deadband", self.deadband, 0.0, 0.1,
                                  open_low=False, unit="rad"),
            natural_frequency=check_range("servo_model.natural_frequency",
                                           self.natural_frequency, 1.0, 2000.0,
                                           unit="rad/s"),
            damping_ratio=check_range("servo_model.damping_ratio", self.damping_ratio, 0.0,
                                       5.0, unit=""),
            armature=check_range("servo_model.armature", self.armature, 0.0, 1.0,
                                  unit="kg m^2"),
            torque_limit=check_range("servo_model.torque_limit", self.torque_limit, 0.0,
                                      100.0, unit="N m"),
        )


@dataclass(frozen=True)
class PlatformParams:
    """A validated rotary 6-6 Stewart platform with its plate and ball.

    Angles are radians. Servo ``i`` (thesis numbering ``i = 1..6``) is index ``i - 1`` of
    every per-leg tuple. Shapes are given as (6,) for per-leg tuples.

    Attributes:
        name: short name of the platform.
        servo_position_angles: r_i of Table II, angle of servo ``i``'s rotation centre
            about the base z axis [rad], shape (6,).
        plate_joint_angles: r_i^p of Table II, angle of the rod-to-plate joint ``i`` about
            the plate z axis [rad], shape (6,).
        servo_mount_angles: r_ti of Table II, the servo mounting angle [rad], shape (6,).
        base_radius: r_b, radius of the circle of servo rotation centres [m].
        plate_joint_radius: r_p, radius of the circle of rod-to-plate joints [m].
        arm_length: r_m, servo crank length, rotation centre to arm-tip joint [m].
        rod_length: d, rod length, arm-tip joint centre to plate joint centre [m].
        servo: servo limits.
        plate_size: plate outline (x, y) [m], shape (2,).
        plate_thickness: plate thickness [m].
        plate_mass: plate mass, film and joint brackets included [kg].
        plate_inertia: plate principal moments about its centre of mass [kg m^2].
        plate_surface_height: height of the plate's top surface above the plane of the
            rod-to-plate joints (the plate frame's xy plane) [m].
        touch_film_half_size: half extents (x, y) of the area where the touch film measures
            the ball [m], shape (2,). The thesis's state bounds give (0.09, 0.11).
        ball_radius: ball radius [m].
        ball_mass: ball mass [kg].
        crank: mass properties of one servo crank arm.
        rod: mass properties of one rod.
        cross: mass properties of one universal-joint cross (the small link between the
            two revolute joints of the universal joint).
        base_thickness: thickness of the base plate under the servos [m].
        base_axis_height: height of the servo axes (the base frame's xy plane) above the
            base plate's top [m]; the servos stand on brackets of that height, and the
            arms must clear the plate when they swing down.
        universal_joint_max_angle: largest bend of each universal-joint axis away from its
            home angle [rad].
        spherical_joint_max_angle: largest cone angle between the rod and the plate
            normal's home direction at the rod-to-plate joint [rad].
        servo_model: the servo's dynamic model (delay, quantisation, deadband, lag).
        arm_lengths: per-servo crank lengths [m], shape (6,), or ``None`` for the uniform
            ``arm_length`` (the optional ``[calibration]`` section of the file).
        rod_lengths: per-leg rod lengths [m], shape (6,), or ``None`` for ``rod_length``.
        base_radii: per-servo radius of the servo rotation centre [m], shape (6,), or
            ``None`` for ``base_radius``.
        plate_joint_radii: per-joint radius of the rod-to-plate joint [m], shape (6,), or
            ``None`` for ``plate_joint_radius``.
        servo_zero_offsets: per-servo zero offset [rad], shape (6,): the true crank angle
            is the commanded angle plus the offset (see
            :func:`stewart.geometry.physical_servo_angles`). Zeros by default.
        base_tilt: the base's orientation in the world, ``(tilt_x, tilt_y)`` [rad], the
            base rotated by ``Ry(tilt_y) Rx(tilt_x)`` (as ``DynamicsSettings.base_tilt``).
            Found by calibration; the simulators take their own tilt setting.
        touch_film_map: the touch film's affine map, rows ``[a11, a12, b1]`` and
            ``[a21, a22, b2]``, shape (2, 3): a ball at ``(x, y)`` in the plate frame reads
            ``A [x, y] + b`` [m]. The identity by default.
    """

    name: str
    servo_position_angles: tuple[float, ...]
    plate_joint_angles: tuple[float, ...]
    servo_mount_angles: tuple[float, ...]
    base_radius: float
    plate_joint_radius: float
    arm_length: float
    rod_length: float
    servo: ServoParams
    plate_size: tuple[float, float]
    plate_thickness: float
    plate_mass: float
    plate_inertia: tuple[float, float, float]
    plate_surface_height: float
    touch_film_half_size: tuple[float, float]
    ball_radius: float
    ball_mass: float
    crank: LinkParams
    rod: LinkParams
    cross: LinkParams
    base_thickness: float
    base_axis_height: float
    universal_joint_max_angle: float
    spherical_joint_max_angle: float
    servo_model: ServoDynamicsParams
    arm_lengths: tuple[float, ...] | None = None
    rod_lengths: tuple[float, ...] | None = None
    base_radii: tuple[float, ...] | None = None
    plate_joint_radii: tuple[float, ...] | None = None
    servo_zero_offsets: tuple[float, ...] = (0.0,) * N_LEGS
    base_tilt: tuple[float, float] = (0.0, 0.0)
    touch_film_map: tuple[tuple[float, float, float], tuple[float, float, float]] = (
        IDENTITY_FILM_MAP)
    source: str = field(default="<memory>", compare=False)

    def __post_init__(self) -> None:
        _validate(self)

    # Numpy views (copies: the dataclass stays immutable) --------------------------------
    @property
    def servo_position_angles_array(self) -> np.ndarray:
        """r_i as an array [rad], shape (6,)."""
        return np.array(self.servo_position_angles)

    @property
    def plate_joint_angles_array(self) -> np.ndarray:
        """r_i^p as an array [rad], shape (6,)."""
        return np.array(self.plate_joint_angles)

    @property
    def servo_mount_angles_array(self) -> np.ndarray:
        """r_ti as an array [rad], shape (6,)."""
        return np.array(self.servo_mount_angles)

    @property
    def arm_lengths_array(self) -> np.ndarray:
        """Per-servo crank lengths r_m [m], shape (6,) (``arm_length`` when uniform)."""
        return _per_leg(self.arm_lengths, self.arm_length)

    @property
    def rod_lengths_array(self) -> np.ndarray:
        """Per-leg rod lengths d [m], shape (6,) (``rod_length`` when uniform)."""
        return _per_leg(self.rod_lengths, self.rod_length)

    @property
    def base_radii_array(self) -> np.ndarray:
        """Per-servo radii of the rotation centres [m], shape (6,)."""
        return _per_leg(self.base_radii, self.base_radius)

    @property
    def plate_joint_radii_array(self) -> np.ndarray:
        """Per-joint radii of the rod-to-plate joints [m], shape (6,)."""
        return _per_leg(self.plate_joint_radii, self.plate_joint_radius)

    @property
    def servo_zero_offsets_array(self) -> np.ndarray:
        """Servo zero offsets [rad], shape (6,): physical = commanded + offset."""
        return np.array(self.servo_zero_offsets)

    @property
    def touch_film_map_array(self) -> np.ndarray:
        """The touch film's affine map ``[A | b]``, shape (2, 3)."""
        return np.array(self.touch_film_map)

    @property
    def is_calibrated(self) -> bool:
        """Whether any calibration value differs from the uniform, uncalibrated default."""
        return (any(getattr(self, k) is not None for k in PER_LEG_OVERRIDES)
                or any(self.servo_zero_offsets) or any(self.base_tilt)
                or self.touch_film_map != IDENTITY_FILM_MAP)

    def with_changes(self, **changes: Any) -> PlatformParams:
        """Return a validated copy with some fields replaced."""
        return replace(self, **changes)


#: Per-leg override fields and the uniform field each one replaces.
PER_LEG_OVERRIDES = {"arm_lengths": "arm_length", "rod_lengths": "rod_length",
                     "base_radii": "base_radius", "plate_joint_radii": "plate_joint_radius"}

#: Allowed ranges [m] of the lengths (uniform or per leg).
_LENGTH_RANGES = {"base_radius": (0.01, 1.0), "plate_joint_radius": (0.01, 1.0),
                  "arm_length": (0.005, 0.5), "rod_length": (0.01, 1.0)}


def _per_leg(values: tuple[float, ...] | None, uniform: float) -> np.ndarray:
    return np.full(N_LEGS, uniform) if values is None else np.array(values)


def _validate_calibration(p: PlatformParams) -> None:
    for key, uniform in PER_LEG_OVERRIDES.items():
        value = getattr(p, key)
        if value is not None:
            low, high = _LENGTH_RANGES[uniform]
            object.__setattr__(p, key, check_vector(f"calibration.{key}", value, N_LEGS,
                                                     low, high, unit="m"))
    object.__setattr__(p, "servo_zero_offsets", check_vector(
        "calibration.servo_zero_offsets", p.servo_zero_offsets, N_LEGS, -0.5, 0.5,
        open_low=False, unit="rad"))
    object.__setattr__(p, "base_tilt", check_vector(
        "calibration.base_tilt", p.base_tilt, 2, -0.5, 0.5, unit="rad"))
    film = p.touch_film_map
    if (isinstance(film, (str, bytes)) or not hasattr(film, "__len__") or len(film) != 2):
        raise ParameterError("calibration.touch_film_map", film,
                             "two rows [a11, a12, b1], [a21, a22, b2]")
    rows = []
    for r, row in enumerate(film):
        linear = check_vector(f"calibration.touch_film_map[{r}]", row, 3, -2.0, 2.0)
        offset = check_range(f"calibration.touch_film_map[{r}][2]", linear[2], -0.5, 0.5,
                              unit="m")
        rows.append((linear[0], linear[1], offset))
    det = rows[0][0] * rows[1][1] - rows[0][1] * rows[1][0]
    if abs(det) < 0.1:
        raise ParameterError("calibration.touch_film_map", film,
                             "a linear part with |det| >= 0.1 (an invertible map)")
    object.__setattr__(p, "touch_film_map", tuple(rows))


def _validate(p: PlatformParams) -> None:
    """Check every field; raise :class:`ParameterError` on the first bad one."""
    if not isinstance(p.name, str) or not p.name:
        raise ParameterError("meta.name", p.name, "a non-empty string")
    two_pi = 2.0 * math.pi
    for key in ("servo_position_angles", "plate_joint_angles", "servo_mount_angles"):
        object.__setattr__(
            p, key, check_vector(f"layout.{key}", getattr(p, key), N_LEGS, 0.0, two_pi,
                                  open_low=False, unit="rad")
        )
    object.__setattr__(p, "base_radius",
                       check_range("geometry.base_radius", p.base_radius, 0.01, 1.0, unit="m"))
    object.__setattr__(p, "plate_joint_radius", check_range(
        "geometry.plate_joint_radius", p.plate_joint_radius, 0.01, 1.0, unit="m"))
    object.__setattr__(p, "arm_length",
                       check_range("geometry.arm_length", p.arm_length, 0.005, 0.5, unit="m"))
    object.__setattr__(p, "rod_length",
                       check_range("geometry.rod_length", p.rod_length, 0.01, 1.0, unit="m"))
    s = p.servo
    amin = check_range("servo.angle_min", s.angle_min, -math.pi, 0.0, open_low=False,
                        open_high=True, unit="rad")
    amax = check_range("servo.angle_max", s.angle_max, 0.0, math.pi, unit="rad")
    object.__setattr__(p, "servo", ServoParams(
        angle_min=amin, angle_max=amax,
        max_speed=check_range("servo.max_speed", s.max_speed, 0.0, 100.0, unit="rad/s"),
        body_size=check_vector("servo.body_size", s.body_size, 3, 0.0, 0.2, unit="m"),
    ))
    object.__setattr__(p, "plate_size",
                       check_vector("plate.size", p.plate_size, 2, 0.0, 2.0, unit="m"))
    object.__setattr__(p, "plate_thickness", check_range(
        "plate.thickness", p.plate_thickness, 0.0, 0.1, unit="m"))
    object.__setattr__(p, "plate_mass",
                       check_range("plate.mass", p.plate_mass, 0.0, 100.0, unit="kg"))
    object.__setattr__(p, "plate_inertia", _check_inertia("plate.inertia", p.plate_inertia))
    object.__setattr__(p, "plate_surface_height", check_range(
        "plate.surface_height", p.plate_surface_height, 0.0, 0.2, unit="m"))
    half_film = check_vector("plate.touch_film_half_size", p.touch_film_half_size, 2, 0.0,
                              1.0, unit="m")
    object.__setattr__(p, "touch_film_half_size", half_film)
    for axis, (half, size) in enumerate(zip(half_film, p.plate_size, strict=True)):
        if half > size / 2:
            raise ParameterError(f"plate.touch_film_half_size[{axis}]", half,
                                 f"(0, {size / 2:g}] m (half the plate size)")
    object.__setattr__(p, "ball_radius",
                       check_range("ball.radius", p.ball_radius, 0.001, 0.2, unit="m"))
    object.__setattr__(p, "ball_mass",
                       check_range("ball.mass", p.ball_mass, 0.0, 50.0, unit="kg"))
    object.__setattr__(p, "crank", p.crank.validated("links.crank"))
    object.__setattr__(p, "rod", p.rod.validated("links.rod"))
    object.__setattr__(p, "cross", p.cross.validated("links.cross"))
    object.__setattr__(p, "base_thickness", check_range(
        "base.thickness", p.base_thickness, 0.0, 0.1, unit="m"))
    object.__setattr__(p, "base_axis_height", check_range(
        "base.axis_height", p.base_axis_height, p.servo.body_size[2] / 2, 0.3, unit="m"))
    object.__setattr__(p, "universal_joint_max_angle", check_range(
        "limits.universal_joint_max_angle", p.universal_joint_max_angle, 0.0, math.pi / 2,
        unit="rad"))
    object.__setattr__(p, "spherical_joint_max_angle", check_range(
        "limits.spherical_joint_max_angle", p.spherical_joint_max_angle, 0.0, math.pi / 2,
        unit="rad"))
    object.__setattr__(p, "servo_model", p.servo_model.validated())
    _validate_calibration(p)
    _check_assembly(p)


#: ``+1`` for the odd servos (1, 3, 5) and ``-1`` for the even ones, shape (6,): the arm of
#: an even servo points the mirrored way (:mod:`stewart.geometry`).
MIRROR_SIGNS = np.array([1.0, -1.0, 1.0, -1.0, 1.0, -1.0])


def home_leg_heights(p: PlatformParams) -> np.ndarray:
    """Per leg, the plate height at which a level, centred plate meets arm tips at q = 0.

    The arm tip at ``q = 0`` is ``b_i + r_m u_i`` (:func:`stewart.geometry.arm_tips`); the
    heights decide whether the mechanism assembles, so the parameters' own check needs them.

    Returns:
        Heights [m], shape (6,); NaN for a leg whose rod is shorter than the horizontal
        distance from its arm tip to its plate joint.
    """
    r, rt, rp = (p.servo_position_angles_array, p.servo_mount_angles_array,
                 p.plate_joint_angles_array)
    base_xy = p.base_radii_array[:, None] * np.stack([np.cos(r), np.sin(r)], 1)
    arm_xy = MIRROR_SIGNS[:, None] * np.stack([-np.sin(rt), np.cos(rt)], 1)
    tip_xy = base_xy + p.arm_lengths_array[:, None] * arm_xy
    plate_xy = p.plate_joint_radii_array[:, None] * np.stack([np.cos(rp), np.sin(rp)], 1)
    horizontal_sq = np.sum((plate_xy - tip_xy) ** 2, axis=1)
    with np.errstate(invalid="ignore"):
        return np.sqrt(p.rod_lengths_array**2 - horizontal_sq)


def _check_assembly(p: PlatformParams) -> None:
    """The mechanism must assemble at the home pose (arms horizontal, plate level)."""
    heights = home_leg_heights(p)
    min_height = p.servo.body_size[2] / 2 + p.plate_thickness
    rods = p.rod_lengths_array
    for i, h in enumerate(heights):
        if not np.isfinite(h) or h <= min_height:
            horizontal = math.sqrt(max(rods[i]**2 - (h if np.isfinite(h) else 0.0) ** 2, 0))
            per_leg = p.rod_lengths is not None
            raise ParameterError(
                f"calibration.rod_lengths[{i}]" if per_leg else "geometry.rod_length",
                float(rods[i]) if per_leg else p.rod_length,
                f"a rod longer than the horizontal distance from arm tip {i + 1} to plate "
                f"joint {i + 1} with the plate at least {min_height:g} m above the servo axes",
                detail=(f"leg {i + 1}: home height {h:.4g} m" if np.isfinite(h)
                        else f"leg {i + 1} cannot reach its plate joint with the arm "
                        f"horizontal (horizontal distance > {horizontal:.4g} m)"),
            )
    arm = float(np.mean(p.arm_lengths_array))
    if np.ptp(heights) > 0.25 * arm:
        raise ParameterError(
            "layout", "per-leg home heights " + ", ".join(f"{h:.4f}" for h in heights),
            f"legs whose level-plate heights agree within r_m/4 = {arm / 4:.4f} m",
            detail="the plate cannot be level with all arms near horizontal")


# ----------------------------------------------------------------------------------------
# Reading and writing files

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


def _as_file_error(exc: ParameterError, table: dict[str, Any]) -> ParameterError:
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
        raise _as_file_error(exc, table).with_detail(where) from None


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


def field_names() -> list[str]:
    """Names of the :class:`PlatformParams` fields (for documentation and tests)."""
    return [f.name for f in fields(PlatformParams)]
