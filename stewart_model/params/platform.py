"""The validated platform: :class:`PlatformParams`, its checks and the per-leg layout.

Every field is checked in ``__post_init__`` (ranges, per-leg calibration values, and that
the mechanism assembles at home); the first bad field raises
:class:`~stewart.exceptions.ParameterError` naming the field, the value and the range.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, fields, replace
from typing import Any

import numpy as np

from stewart.checks import check_range, check_vector
from stewart.exceptions import ParameterError
from stewart.params.parts import LinkParams, ServoDynamicsParams, ServoParams, check_inertia

N_LEGS = 6

#: The touch film's affine map when it is not calibrated: reading = position.
IDENTITY_FILM_MAP = ((1.0, 0.0, 0.0), (0.0, 1.0, 0.0))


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
    object.__setattr__(p, "plate_inertia", check_inertia("plate.inertia", p.plate_inertia))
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


def field_names() -> list[str]:
    """Names of the :class:`PlatformParams` fields (for documentation and tests)."""
    return [f.name for f in fields(PlatformParams)]
