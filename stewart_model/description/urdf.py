"""URDF generation from the parameter file, with the six loop closures declared inside.

The open tree is plain URDF: base; per leg a revolute servo joint, the crank, a universal
joint (two revolute joints around a small cross link) at the arm tip, the rod; the plate and
the ball as floating bodies. The six closures (rod tip to plate anchor, spherical joints)
are extra ``<loop>`` elements, which URDF parsers that do not know them (urdfdom, hence
Pinocchio, and yourdfpy) ignore. The syntax is documented in ``urdf/README.md``::

    <loop name="leg_1_closure" type="spherical">
      <link1 link="rod_1_tip" xyz="0 0 0"/>
      <link2 link="plate_anchor_1" xyz="0 0 0"/>
    </loop>

At the zero configuration of every servo and universal joint the mechanism is in its home
assembly (for the nominal geometry exactly; for a perturbed one to within the mismatch).
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart import geometry as geo
from stewart.description.numbers import number, numbers
from stewart.exceptions import UrdfError
from stewart.params import PlatformParams

#: Folder of the committed URDF in a source checkout.
URDF_DIR = Path(__file__).resolve().parents[2] / "urdf"
URDF_FILENAME = "stewart_platform.urdf"
#: Crank torque limit written into the URDF (a 15 kg cm hobby servo) [N m].
SERVO_EFFORT = 1.5

COLORS = {
    "base": (0.35, 0.35, 0.38, 1.0),
    "servo": (0.10, 0.12, 0.45, 1.0),
    "crank": (0.95, 0.55, 0.05, 1.0),
    "cross": (0.20, 0.20, 0.20, 1.0),
    "rod": (0.75, 0.75, 0.78, 1.0),
    "plate": (0.15, 0.65, 0.30, 1.0),
    "ball": (0.85, 0.10, 0.10, 1.0),
}


@dataclass(frozen=True)
class LoopClosure:
    """One loop-closure element: a point of ``link1`` coincides with a point of ``link2``.

    Attributes:
        name: the loop's name.
        kind: ``"spherical"`` (a 3-D point constraint) is the only kind supported.
        link1, link2: link names.
        p_in_link1, p_in_link2: the constrained point in each link's frame [m], (3,).
    """

    name: str
    kind: str
    link1: str
    p_in_link1: tuple[float, float, float]
    link2: str
    p_in_link2: tuple[float, float, float]


#: Below this magnitude a frame's entry is written as 0 (the rounding noise of a rotation).
FRAME_ZERO = 1e-15


def _fmt(values: np.ndarray | tuple | list) -> str:
    return numbers(values, FRAME_ZERO)


def _rpy(rotation: np.ndarray) -> np.ndarray:
    """URDF rpy (R = Rz(y) Ry(p) Rx(r)) of a rotation matrix."""
    return geo.angles_from_rotation(rotation)


def _frame(columns: list[np.ndarray]) -> np.ndarray:
    return np.stack(columns, axis=1)


def _origin(parent: ET.Element, xyz: np.ndarray, rotation: np.ndarray | None = None) -> None:
    attrs = {"xyz": _fmt(xyz)}
    attrs["rpy"] = _fmt(_rpy(rotation)) if rotation is not None else "0 0 0"
    ET.SubElement(parent, "origin", attrs)


def _inertial(link: ET.Element, mass: float, inertia: tuple[float, float, float],
              com: np.ndarray) -> None:
    inertial = ET.SubElement(link, "inertial")
    _origin(inertial, com)
    ET.SubElement(inertial, "mass", {"value": number(mass)})
    ixx, iyy, izz = inertia
    ET.SubElement(inertial, "inertia", {"ixx": number(ixx), "ixy": "0", "ixz": "0",
                                        "iyy": number(iyy), "iyz": "0", "izz": number(izz)})


def _shape(link: ET.Element, color: str, xyz: np.ndarray, rotation: np.ndarray | None,
           kind: str, **dims: str) -> None:
    for tag in ("visual", "collision"):
        el = ET.SubElement(link, tag, {"name": f"{link.get('name')}_{tag}"})
        _origin(el, xyz, rotation)
        geometry = ET.SubElement(el, "geometry")
        ET.SubElement(geometry, kind, dims)
        if tag == "visual":
            material = ET.SubElement(el, "material", {"name": color})
            ET.SubElement(material, "color", {"rgba": _fmt(COLORS[color])})


def _joint(robot: ET.Element, name: str, kind: str, parent: str, child: str,
           xyz: np.ndarray, rotation: np.ndarray | None = None,
           axis: tuple[float, float, float] | None = None,
           limits: tuple[float, float, float, float] | None = None) -> None:
    joint = ET.SubElement(robot, "joint", {"name": name, "type": kind})
    _origin(joint, xyz, rotation)
    ET.SubElement(joint, "parent", {"link": parent})
    ET.SubElement(joint, "child", {"link": child})
    if axis is not None:
        ET.SubElement(joint, "axis", {"xyz": _fmt(axis)})
    if limits is not None:
        lower, upper, effort, velocity = limits
        ET.SubElement(joint, "limit", {"lower": number(lower, None),
                                       "upper": number(upper, None),
                                       "effort": number(effort, None),
                                       "velocity": number(velocity, None)})


def universal_joint_frames(p: PlatformParams) -> np.ndarray:
    """Home orientation of each universal joint's frame in the base frame, (6, 3, 3).

    Columns: the first joint axis (the servo axis made perpendicular to the rod), the second
    joint axis, and the rod direction (arm tip to plate joint at the home pose).
    """
    tips = geo.arm_tips(p, np.zeros(6))
    joints = geo.plate_points_in_base(p, geo.home_pose(p)[None])[0]
    rods = joints - tips
    rods /= np.linalg.norm(rods, axis=1, keepdims=True)
    axes = geo.servo_axes(p)
    first = axes - np.sum(axes * rods, axis=1, keepdims=True) * rods
    first /= np.linalg.norm(first, axis=1, keepdims=True)
    second = np.cross(rods, first)
    return np.stack([first, second, rods], axis=2)


def servo_frames(p: PlatformParams) -> np.ndarray:
    """Orientation of each servo joint frame (x along the arm at q = 0, z up), (6, 3, 3)."""
    u = geo.arm_directions(p)
    z = np.array([0.0, 0.0, 1.0])
    return np.stack([_frame([ui, np.cross(z, ui), z]) for ui in u])


def generate_urdf(p: PlatformParams) -> str:
    """The URDF text (with ``<loop>`` closures) of a platform. Deterministic."""
    robot = ET.Element("robot", {"name": f"stewart_{p.name}"})
    robot.append(ET.Comment(
        " Generated by `stewart urdf` from the parameter file; do not edit by hand. "
        "SI units, radians. <loop> elements declare the six rod-to-plate spherical joints "
        "(see urdf/README.md). "))
    base_points = geo.base_points(p)
    plate_points = geo.plate_points(p)
    r_servo = servo_frames(p)
    r_ujoint = universal_joint_frames(p)
    s = p.servo
    body = np.array(s.body_size)
    arm_lengths = p.arm_lengths_array
    rod_lengths = p.rod_lengths_array

    base = ET.SubElement(robot, "link", {"name": "base_link"})
    base_radius = p.base_radius + body[0] / 2
    _shape(base, "base", np.array([0, 0, -p.base_axis_height - p.base_thickness / 2]), None,
           "cylinder", radius=number(base_radius), length=number(p.base_thickness))
    # Servo body and its bracket: from the base plate up to the top of the servo case.
    block = np.array([body[0], body[1], p.base_axis_height + body[2] / 2])
    block_centre = np.array([0.0, 0.0, (body[2] / 2 - p.base_axis_height) / 2])

    for i in range(6):
        n = i + 1
        # Servo body: fixed to the base, drawn as a box below the axis.
        servo = ET.SubElement(robot, "link", {"name": f"servo_{n}_body"})
        _shape(servo, "servo", block_centre, None, "box", size=_fmt(block))
        _joint(robot, f"servo_{n}_mount", "fixed", "base_link", f"servo_{n}_body",
               base_points[i], r_servo[i])

        crank = ET.SubElement(robot, "link", {"name": f"crank_{n}"})
        arm = float(arm_lengths[i])
        _inertial(crank, p.crank.mass, p.crank.inertia, np.array([arm / 2, 0, 0]))
        _shape(crank, "crank", np.array([arm / 2, 0, 0]),
               _frame([np.array([0, 0, -1.0]), np.array([0, 1.0, 0]), np.array([1.0, 0, 0])]),
               "cylinder", radius=number(p.crank.radius), length=number(arm))
        # Positive q lifts the tip: the axis is u x z = -(z x u), i.e. -y of the servo frame.
        _joint(robot, f"servo_{n}", "revolute", "base_link", f"crank_{n}", base_points[i],
               r_servo[i], axis=(0.0, -1.0, 0.0),
               limits=(s.angle_min, s.angle_max, SERVO_EFFORT, s.max_speed))

        cross = ET.SubElement(robot, "link", {"name": f"cross_{n}"})
        _inertial(cross, p.cross.mass, p.cross.inertia, np.zeros(3))
        _shape(cross, "cross", np.zeros(3), None, "sphere", radius=number(p.cross.radius))
        lim = p.universal_joint_max_angle
        _joint(robot, f"ujoint_{n}_a", "revolute", f"crank_{n}", f"cross_{n}",
               np.array([arm, 0, 0]), r_servo[i].T @ r_ujoint[i],
               axis=(1.0, 0.0, 0.0), limits=(-lim, lim, 0.0, 100.0))

        rod = ET.SubElement(robot, "link", {"name": f"rod_{n}"})
        length = float(rod_lengths[i])
        _inertial(rod, p.rod.mass, p.rod.inertia, np.array([0, 0, length / 2]))
        _shape(rod, "rod", np.array([0, 0, length / 2]), None, "cylinder",
               radius=number(p.rod.radius), length=number(length))
        _joint(robot, f"ujoint_{n}_b", "revolute", f"cross_{n}", f"rod_{n}", np.zeros(3),
               None, axis=(0.0, 1.0, 0.0), limits=(-lim, lim, 0.0, 100.0))

        ET.SubElement(robot, "link", {"name": f"rod_{n}_tip"})
        _joint(robot, f"rod_{n}_tip_fixed", "fixed", f"rod_{n}", f"rod_{n}_tip",
               np.array([0, 0, length]))

    plate = ET.SubElement(robot, "link", {"name": "plate"})
    plate_com = np.array([0, 0, p.plate_surface_height - p.plate_thickness / 2])
    _inertial(plate, p.plate_mass, p.plate_inertia, plate_com)
    _shape(plate, "plate", plate_com, None, "box",
           size=_fmt([p.plate_size[0], p.plate_size[1], p.plate_thickness]))
    _joint(robot, "plate_free", "floating", "base_link", "plate", np.zeros(3))
    for i in range(6):
        ET.SubElement(robot, "link", {"name": f"plate_anchor_{i + 1}"})
        _joint(robot, f"plate_anchor_{i + 1}_fixed", "fixed", "plate", f"plate_anchor_{i + 1}",
               plate_points[i])
    ET.SubElement(robot, "link", {"name": "plate_surface"})
    _joint(robot, "plate_surface_fixed", "fixed", "plate", "plate_surface",
           np.array([0, 0, p.plate_surface_height]))

    ball = ET.SubElement(robot, "link", {"name": "ball"})
    inertia_ball = 0.4 * p.ball_mass * p.ball_radius**2
    _inertial(ball, p.ball_mass, (inertia_ball,) * 3, np.zeros(3))
    _shape(ball, "ball", np.zeros(3), None, "sphere", radius=number(p.ball_radius))
    _joint(robot, "ball_free", "floating", "base_link", "ball", np.zeros(3))

    for i in range(6):
        loop = ET.SubElement(robot, "loop", {"name": f"leg_{i + 1}_closure",
                                             "type": "spherical"})
        ET.SubElement(loop, "link1", {"link": f"rod_{i + 1}_tip", "xyz": "0 0 0"})
        ET.SubElement(loop, "link2", {"link": f"plate_anchor_{i + 1}", "xyz": "0 0 0"})

    ET.indent(robot, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(robot, encoding="unicode") + "\n"


def parse_loops(urdf_text: str) -> list[LoopClosure]:
    """Read the ``<loop>`` elements of a URDF text, validating links and attributes."""
    try:
        root = ET.fromstring(urdf_text)
    except ET.ParseError as exc:
        raise UrdfError(f"the URDF is not well-formed XML: {exc}") from None
    links = {el.get("name") for el in root.findall("link")}
    loops = []
    for el in root.findall("loop"):
        name = el.get("name") or "<unnamed>"
        kind = el.get("type", "spherical")
        if kind != "spherical":
            raise UrdfError(f"loop {name!r} has type {kind!r}: only 'spherical' is supported")
        ends = []
        for tag in ("link1", "link2"):
            end = el.find(tag)
            if end is None or end.get("link") not in links:
                got = None if end is None else end.get("link")
                raise UrdfError(f"loop {name!r}: <{tag} link=...> must name a link of the "
                                f"URDF; got {got!r}")
            try:
                xyz = tuple(float(v) for v in end.get("xyz", "0 0 0").split())
            except ValueError:
                xyz = ()
            if len(xyz) != 3 or not all(np.isfinite(xyz)):
                raise UrdfError(f"loop {name!r}: <{tag} xyz=...> must be three finite numbers")
            ends.append((end.get("link"), xyz))
        loops.append(LoopClosure(name, kind, ends[0][0], ends[0][1], ends[1][0], ends[1][1]))
    return loops


#: A decimal number in the generated text (what :mod:`stewart.description.numbers`
#: writes); the group makes ``split`` return the numbers between the texts around them.
_NUMBER = re.compile(r"(-?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?)")
#: Largest difference between two numbers of the same URDF text that still counts as the
#: same file: the generator's numbers come out of trigonometry and linear algebra, whose
#: last bit differs between numpy and libm builds (seen: numpy 2.4.6 wrote -2.094395102393196
#: where an earlier build wrote -2.0943951023931957), which moves no point by more than 1e-15 m.
SAME_URDF_ATOL = 1e-12


def urdf_texts_match(a: str, b: str, atol: float = SAME_URDF_ATOL) -> bool:
    """Whether two URDF texts are the same file up to the last bits of their numbers.

    The texts must be equal outside their numbers, hold the same count of numbers, and
    each pair of numbers must differ by at most ``atol`` (metres, radians, kilograms...).
    """
    parts_a, parts_b = _NUMBER.split(a), _NUMBER.split(b)   # text, number, text, ...
    if len(parts_a) != len(parts_b) or parts_a[0::2] != parts_b[0::2]:
        return False
    nums_a = np.array([float(m) for m in parts_a[1::2]])
    nums_b = np.array([float(m) for m in parts_b[1::2]])
    return bool(np.all(np.abs(nums_a - nums_b) <= atol))


def write_urdf(p: PlatformParams, folder: str | Path = URDF_DIR) -> Path:
    """Write the URDF of a platform into ``folder`` and return its path."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    name = URDF_FILENAME if p.name == "default" else f"stewart_{p.name}.urdf"
    path = folder / name
    path.write_text(generate_urdf(p), encoding="utf-8")
    return path
