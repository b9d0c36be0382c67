"""MJCF export of the platform for MuJoCo, readable by Pinocchio's MJCF parser as well.

:func:`generate_mjcf` writes the mechanism of :func:`stewart.description.urdf.generate_urdf` as a
MuJoCo XML model, from the same parameters and the same frames
(:func:`~stewart.description.urdf.servo_frames`,
:func:`~stewart.description.urdf.universal_joint_frames`, :mod:`stewart.geometry`), masses, inertias
and colours (``urdf.COLORS``). SI units; ``<compiler angle="radian">``, so every angle in the file
is in radians.

Structure (names are the URDF's wherever the concept exists)::

    worldbody
      body base_link              fixed (no joint): base plate and six servo boxes as geoms
        body crank_i              hinge servo_i (axis -y of the servo frame, range = servo
                                  limits), position actuator servo_i
          body cross_i            hinge ujoint_i_a (x)
            body rod_i            hinge ujoint_i_b (y); site rod_i_tip at the rod's far end
        body plate                slide plate_x, plate_y, plate_z + ball plate_rot;
                                  sites plate_anchor_i (rod-to-plate joint centres) and
                                  plate_surface
        body ball                 slide ball_x, ball_y, ball_z + ball ball_rot
    equality: connect leg_i_closure, site1 = rod_i_tip, site2 = plate_anchor_i  (i = 1..6)
    actuator: position servo_i on joint servo_i  (i = 1..6): the project's servo model
    contact: exclude base_link/crank_i, crank_i/rod_i, rod_i/plate (links that touch at a
             joint; MuJoCo filters no parent-child pair whose parent is welded to the world)

The default configuration (MuJoCo's ``qpos0``, Pinocchio's ``referenceConfigurations
["qpos0"]``) is the home assembly: arms horizontal, every universal joint at 0, the plate
level at :func:`stewart.geometry.home_pose`, the ball resting on the plate centre.

Why the plate and the ball are not ``<freejoint>`` bodies (the Pinocchio workarounds):

* Pinocchio 4.1's MJCF parser reads only the *first* top-level body of ``<worldbody>``
  (``get_child("body")``): every other top-level body is silently dropped. Everything must
  therefore hang below one top-level body, ``base_link``.
* MuJoCo accepts a free joint only in a top-level body ("free joint can only be used on top
  level"). A free plate inside ``base_link`` is thus not valid MuJoCo.
* So the plate and the ball each carry three slide joints (along the base axes) and one ball
  joint, in that order, in one body: six degrees of freedom, like a free joint, valid for
  both. The slides have ``ref`` = the home position and the body is placed at home, so the
  joint values are absolute coordinates in the base frame (which is the world frame): the
  plate's ``qpos`` is ``[x, y, z, qw, qx, qy, qz]`` exactly as a free joint's would be.
  Pinocchio merges the four joints of one body into a ``JointModelComposite`` named
  ``Composite_<first joint>`` (``Composite_plate_x``, ``Composite_ball_x``), whose
  configuration ``[x, y, z, qx, qy, qz, qw]`` has the layout of our free-flyers
  (:func:`pinocchio_joint_names` maps the names). Only the velocity differs: the composite's
  linear velocity is in the base frame, a free-flyer's in the body frame.
* The loop closures use the ``site1``/``site2`` form of ``<connect>``: Pinocchio places both
  anchors exactly at the sites. Its ``body1``/``body2``/``anchor`` form computes the second
  anchor from the configuration it parses the file at, which is only right when that
  configuration is assembled.
* ``autolimits="true"`` is explicit (Pinocchio otherwise dereferences a missing ``limited``
  attribute), and ``inertiafromgeom="false"`` with an ``<inertial>`` in every body keeps
  both readers from deriving masses from the geoms (the fixed base is massless, as in the
  URDF). No ``<default>`` classes are used: every attribute is written where it applies.

The servos (``[servo_model]`` of the parameter file, :mod:`stewart.dynamics.servo`): each
``servo_i`` is a MuJoCo position actuator whose ``ctrl`` is the commanded crank angle [rad]
(``ctrlrange`` = the crank limits ``[servo].angle_min/max``, clamped), with the project's
position loop: ``kp`` and ``kv`` = :func:`stewart.dynamics.servo.position_loop_gains` (118 N m/rad
and 1.18 N m s/rad by default), the motor's reflected inertia as the hinge's ``armature``,
the stall torque as ``forcerange`` (and the hinge's ``actuatorfrcrange``), and the transport
delay as the actuator's ``delay`` with a ``nsample`` history buffer (MuJoCo >= 3.5;
``servo_delay=False`` / ``stewart mjcf --no-delay`` leaves it out for older MuJoCo, and the
caller then delays ``ctrl`` itself). What MuJoCo's position actuator cannot express, and the
caller must do to ``ctrl`` or go without (:func:`servo_model_gaps`): the command's
quantisation, the servo's rate limit ``[servo].max_speed`` (move ``ctrl`` towards the
command by at most ``max_speed * dt`` per step) and the deadband (errors below it give no
torque; MuJoCo's servo always pushes). The file repeats this in a comment. With these
gains the MuJoCo plate is as stiff as the project's model (0.022 rad per N m in tilt at
home and 0.056 in yaw, the plate's weight on the linkage included, to 0.2 %; tests in
``tests/stewart_model/test_mjcf.py`` drive the file in MuJoCo against
:class:`~stewart.dynamics.simulator.Simulator`).

Pinocchio reads geoms with the default ``contype``/``conaffinity`` as both visual and
collision geometry, and the servo hinges' ``armature`` and ``actuatorfrcrange`` as the
model's ``armature`` and ``effortLimit``. The actuators, the loops' ``solref``/``solimp``
(:data:`LOOP_SOLREF`) and the simulation options are for MuJoCo users (checked with MuJoCo
4.2); Pinocchio ignores ``<actuator>``, ``<contact>``, ``<option>`` and the constraints'
softness.

One module, longer than most: the structure, the workarounds and the servo model above are
what the code below writes element by element, and the Pinocchio-to-MuJoCo state functions
(:func:`mujoco_qpos`, :func:`pinocchio_joint_names`) follow that structure; apart, each
reason would sit away from the element it explains.
"""

from __future__ import annotations

import argparse
import math
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from stewart import geometry as geo
from stewart.description.numbers import number, numbers
from stewart.description.urdf import COLORS, servo_frames, universal_joint_frames
from stewart.dynamics.servo import position_loop_gains
from stewart.params import PlatformParams

if TYPE_CHECKING:  # pinocchio is imported only by whoever builds a model
    from stewart.model import StewartModel

#: Suggested file name of the MJCF of the default platform.
MJCF_FILENAME = "stewart_platform.xml"
#: Simulation time step written into ``<option>`` [s].
TIMESTEP = 0.0005
#: MuJoCo ``solref`` (time constant [s], damping ratio) and ``solimp`` of the six loop
#: closures. MuJoCo's equality constraints are soft; with its defaults (0.02 s, 0.9-0.95)
#: the plate's weight sags the loops by millimetres and the mechanism's weakest modes (the
#: universal joints swinging with a plate yaw or sideways shift) buckle under gravity. A
#: 1 ms time constant (twice :data:`TIMESTEP`, MuJoCo's floor) and MuJoCo's largest
#: impedance (0.9999; larger values are clamped to it) keep the loops closed to ~1e-8 m
#: under the plate's and the ball's weight. A softer impedance (0.99-0.999) would leave the
#: loops' own give in the plate's compliance: 5 % more tilt per N m than the servos allow.
LOOP_SOLREF = (0.001, 1.0)
LOOP_SOLIMP = (0.9999, 0.9999, 0.001)
#: Suffixes of the four joints that give the plate and the ball their six degrees of
#: freedom: three slides along the base x, y, z axes and one ball joint.
FREE_BODY_JOINT_SUFFIXES = ("x", "y", "z", "rot")
#: Name of the top-level body that holds the whole model.
ROOT_BODY = "base_link"


def quaternion_wxyz(rotation: np.ndarray) -> np.ndarray:
    """Unit quaternion ``[w, x, y, z]`` (MuJoCo's order, ``w >= 0``) of a rotation matrix.

    Args:
        rotation: a rotation matrix, shape (3, 3).

    Returns:
        The quaternion, shape (4,).
    """
    r = np.asarray(rotation, dtype=float)
    trace = r[0, 0] + r[1, 1] + r[2, 2]
    # Shepperd's method: divide by the largest of the four candidate components.
    candidates = [trace, r[0, 0], r[1, 1], r[2, 2]]
    k = int(np.argmax(candidates))
    if k == 0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = np.array([s / 4, (r[2, 1] - r[1, 2]) / s, (r[0, 2] - r[2, 0]) / s,
                      (r[1, 0] - r[0, 1]) / s])
    elif k == 1:
        s = 2.0 * math.sqrt(1.0 + r[0, 0] - r[1, 1] - r[2, 2])
        q = np.array([(r[2, 1] - r[1, 2]) / s, s / 4, (r[0, 1] + r[1, 0]) / s,
                      (r[0, 2] + r[2, 0]) / s])
    elif k == 2:
        s = 2.0 * math.sqrt(1.0 + r[1, 1] - r[0, 0] - r[2, 2])
        q = np.array([(r[0, 2] - r[2, 0]) / s, (r[0, 1] + r[1, 0]) / s, s / 4,
                      (r[1, 2] + r[2, 1]) / s])
    else:
        s = 2.0 * math.sqrt(1.0 + r[2, 2] - r[0, 0] - r[1, 1])
        q = np.array([(r[1, 0] - r[0, 1]) / s, (r[0, 2] + r[2, 0]) / s,
                      (r[1, 2] + r[2, 1]) / s, s / 4])
    q /= np.linalg.norm(q)
    return -q if q[0] < 0 else q


def free_body_joint_names(body: str) -> tuple[str, str, str, str]:
    """The MJCF joints of a six-degree-of-freedom body: ``(x, y, z slides, ball joint)``."""
    return tuple(f"{body}_{s}" for s in FREE_BODY_JOINT_SUFFIXES)  # type: ignore[return-value]


def pinocchio_joint_names() -> dict[str, str]:
    """Joint names of our URDF model mapped to those of Pinocchio's model of the MJCF.

    The hinges keep their names; the free-flyers ``plate_free`` and ``ball_free`` become
    the composite joints ``Composite_plate_x`` and ``Composite_ball_x`` (same configuration
    layout ``[x, y, z, qx, qy, qz, qw]``, see the module docstring).
    """
    names = {f"servo_{i}": f"servo_{i}" for i in range(1, 7)}
    names.update({f"ujoint_{i}_{s}": f"ujoint_{i}_{s}" for i in range(1, 7) for s in "ab"})
    names["plate_free"] = "Composite_" + free_body_joint_names("plate")[0]
    names["ball_free"] = "Composite_" + free_body_joint_names("ball")[0]
    return names


def mujoco_qpos(stewart: StewartModel, q: np.ndarray) -> np.ndarray:
    """MuJoCo ``qpos`` of the MJCF model for a configuration of our Pinocchio model.

    MuJoCo orders ``qpos`` by the bodies of the file: per leg ``servo_i, ujoint_i_a,
    ujoint_i_b``, then the plate ``[x, y, z, qw, qx, qy, qz]`` and the ball (same layout).
    Pinocchio's model of the MJCF uses the same order with quaternions ``[qx, qy, qz, qw]``.

    Args:
        stewart: our model (:func:`stewart.model.build_model`).
        q: its configuration, shape (nq,) = (32,).

    Returns:
        ``qpos``, shape (32,).
    """
    idx = stewart.index
    parts = []
    for i in range(6):
        parts.append(q[[idx.servo_q[i], idx.ujoint_q[2 * i], idx.ujoint_q[2 * i + 1]]])
    for free_q in (idx.plate_q, idx.ball_q):
        x, y, z, qx, qy, qz, qw = q[free_q]
        parts.append(np.array([x, y, z, qw, qx, qy, qz]))
    return np.concatenate(parts)


def ball_home_position(p: PlatformParams) -> np.ndarray:
    """Centre of the ball resting on the centre of the level plate at home [m], (3,)."""
    home = geo.home_pose(p)
    return home[:3] + np.array([0.0, 0.0, p.plate_surface_height + p.ball_radius])


# ---------------------------------------------------------------------------- elements
def _body(parent: ET.Element, name: str, pos: np.ndarray,
          rotation: np.ndarray | None = None) -> ET.Element:
    attrs = {"name": name, "pos": numbers(pos)}
    if rotation is not None:
        attrs["quat"] = numbers(quaternion_wxyz(rotation))
    return ET.SubElement(parent, "body", attrs)


def _inertial(body: ET.Element, mass: float, inertia: tuple[float, float, float],
              com: np.ndarray) -> None:
    ET.SubElement(body, "inertial", {"pos": numbers(com), "mass": number(mass),
                                     "diaginertia": numbers(inertia)})


def _geom(body: ET.Element, name: str, color: str, kind: str, size: list[float],
          pos: np.ndarray | None = None, rotation: np.ndarray | None = None) -> None:
    attrs = {"name": name, "type": kind, "size": numbers(size)}
    if pos is not None:
        attrs["pos"] = numbers(pos)
    if rotation is not None:
        attrs["quat"] = numbers(quaternion_wxyz(rotation))
    attrs["rgba"] = numbers(COLORS[color])
    ET.SubElement(body, "geom", attrs)


def _hinge(body: ET.Element, name: str, axis: tuple[float, float, float],
           limits: tuple[float, float], **extra: str) -> None:
    ET.SubElement(body, "joint", {"name": name, "type": "hinge", "axis": numbers(axis),
                                  "range": numbers(limits), **extra})


def _six_dof(body: ET.Element, name: str, home_position: np.ndarray) -> None:
    """Three slides (``ref`` = home, so the values are absolute) and a ball joint."""
    x, y, z, rot = free_body_joint_names(name)
    for joint, axis, ref in ((x, (1, 0, 0), home_position[0]), (y, (0, 1, 0), home_position[1]),
                             (z, (0, 0, 1), home_position[2])):
        ET.SubElement(body, "joint", {"name": joint, "type": "slide", "axis": numbers(axis),
                                      "ref": number(ref)})
    ET.SubElement(body, "joint", {"name": rot, "type": "ball"})


def servo_model_gaps(params: PlatformParams) -> list[str]:
    """The parts of the servo model that a MuJoCo position actuator cannot express.

    Each entry names the part, its value and what a caller driving the file does about it;
    :func:`generate_mjcf` writes them into the file's comment on the actuators.
    """
    sm = params.servo_model
    return [f"quantisation {sm.quantisation:g} rad (round the command to it)",
            f"rate limit {params.servo.max_speed:g} rad/s (move ctrl towards the command by "
            "at most the limit times the time step, every step)",
            f"deadband {sm.deadband:g} rad (no equivalent: MuJoCo's servo pushes on every "
            "error, the servo does not push on errors below it)"]


def delay_samples(delay: float, timestep: float = TIMESTEP) -> int:
    """History samples a MuJoCo actuator needs for a ``delay`` [s] at ``timestep`` [s].

    MuJoCo reads a delayed ``ctrl`` from a ring buffer of one sample per time step; a
    delay longer than ``nsample * timestep`` would read before the buffer's start (MuJoCo
    extrapolates silently), so ``nsample = ceil(delay / timestep)``.
    """
    return max(1, math.ceil(delay / timestep - 1e-9))


def generate_mjcf(params: PlatformParams, servo_delay: bool = True) -> str:
    """The MJCF text of a platform (see the module docstring). Deterministic.

    Args:
        params: the platform parameters.
        servo_delay: write the servos' transport delay as the actuators' ``delay`` and
            ``nsample`` (needs MuJoCo >= 3.5, which added actuator delays); False leaves
            it out, for older MuJoCo.

    Returns:
        The XML document as a string, ending with a newline.
    """
    p = params
    root = ET.Element("mujoco", {"model": f"stewart_{p.name}"})
    root.append(ET.Comment(
        " Generated by stewart.description.mjcf from the parameter file; do not edit by hand. SI "
        "units, radians. One top-level body (Pinocchio reads only the first); plate and ball "
        "have 3 slides + 1 ball joint instead of a free joint (MuJoCo allows free joints "
        "only at the top level); the six loops are <connect> between sites. "))
    ET.SubElement(root, "compiler", {"angle": "radian", "autolimits": "true",
                                     "inertiafromgeom": "false"})
    ET.SubElement(root, "option", {"timestep": number(TIMESTEP), "gravity": "0 0 -9.81",
                                   "integrator": "implicitfast"})

    base_points = geo.base_points(p)
    plate_points = geo.plate_points(p)
    r_servo = servo_frames(p)
    r_ujoint = universal_joint_frames(p)
    home = geo.home_pose(p)
    s, sm = p.servo, p.servo_model
    torque_range = (-sm.torque_limit, sm.torque_limit)
    body_size = np.array(s.body_size)
    lim = p.universal_joint_max_angle
    # Geom frames: MuJoCo cylinders run along their local z; the crank runs along its x.
    z_to_x = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [-1.0, 0.0, 0.0]])

    world = ET.SubElement(root, "worldbody")
    ET.SubElement(world, "light", {"name": "top", "pos": "0 0 1", "dir": "0 0 -1",
                                   "directional": "true"})
    base = _body(world, ROOT_BODY, np.zeros(3))
    _inertial(base, 0.0, (0.0, 0.0, 0.0), np.zeros(3))
    _geom(base, "base_plate", "base", "cylinder",
          [p.base_radius + body_size[0] / 2, p.base_thickness / 2],
          pos=np.array([0.0, 0.0, -p.base_axis_height - p.base_thickness / 2]))
    # Servo body and bracket, from the base plate up to the top of the servo case (as URDF).
    block = np.array([body_size[0], body_size[1], p.base_axis_height + body_size[2] / 2])
    block_centre = np.array([0.0, 0.0, (body_size[2] / 2 - p.base_axis_height) / 2])
    for i in range(6):
        _geom(base, f"servo_{i + 1}_body", "servo", "box", list(block / 2),
              pos=base_points[i] + r_servo[i] @ block_centre, rotation=r_servo[i])

    arms, rods = p.arm_lengths_array, p.rod_lengths_array   # per leg (calibrated files)
    for i in range(6):
        n = i + 1
        arm, rod_length = float(arms[i]), float(rods[i])
        crank = _body(base, f"crank_{n}", base_points[i], r_servo[i])
        # Positive q lifts the tip: the axis is u x z = -(z x u), i.e. -y of the servo frame.
        _hinge(crank, f"servo_{n}", (0.0, -1.0, 0.0), (s.angle_min, s.angle_max),
               armature=number(sm.armature), actuatorfrcrange=numbers(torque_range))
        _inertial(crank, p.crank.mass, p.crank.inertia, np.array([arm / 2, 0, 0]))
        _geom(crank, f"crank_{n}", "crank", "cylinder", [p.crank.radius, arm / 2],
              pos=np.array([arm / 2, 0.0, 0.0]), rotation=z_to_x)

        cross = _body(crank, f"cross_{n}", np.array([arm, 0.0, 0.0]),
                      r_servo[i].T @ r_ujoint[i])
        _hinge(cross, f"ujoint_{n}_a", (1.0, 0.0, 0.0), (-lim, lim))
        _inertial(cross, p.cross.mass, p.cross.inertia, np.zeros(3))
        _geom(cross, f"cross_{n}", "cross", "sphere", [p.cross.radius])

        rod = _body(cross, f"rod_{n}", np.zeros(3))
        _hinge(rod, f"ujoint_{n}_b", (0.0, 1.0, 0.0), (-lim, lim))
        _inertial(rod, p.rod.mass, p.rod.inertia, np.array([0.0, 0.0, rod_length / 2]))
        _geom(rod, f"rod_{n}", "rod", "cylinder", [p.rod.radius, rod_length / 2],
              pos=np.array([0.0, 0.0, rod_length / 2]))
        ET.SubElement(rod, "site", {"name": f"rod_{n}_tip",
                                    "pos": numbers([0.0, 0.0, rod_length])})

    plate = _body(base, "plate", home[:3])
    _six_dof(plate, "plate", home[:3])
    plate_com = np.array([0.0, 0.0, p.plate_surface_height - p.plate_thickness / 2])
    _inertial(plate, p.plate_mass, p.plate_inertia, plate_com)
    _geom(plate, "plate", "plate", "box",
          [p.plate_size[0] / 2, p.plate_size[1] / 2, p.plate_thickness / 2], pos=plate_com)
    for i in range(6):
        ET.SubElement(plate, "site", {"name": f"plate_anchor_{i + 1}",
                                      "pos": numbers(plate_points[i])})
    ET.SubElement(plate, "site", {"name": "plate_surface",
                                  "pos": numbers([0.0, 0.0, p.plate_surface_height])})

    ball_centre = ball_home_position(p)
    ball = _body(base, "ball", ball_centre)
    _six_dof(ball, "ball", ball_centre)
    inertia_ball = 0.4 * p.ball_mass * p.ball_radius**2
    _inertial(ball, p.ball_mass, (inertia_ball,) * 3, np.zeros(3))
    _geom(ball, "ball", "ball", "sphere", [p.ball_radius])

    contact = ET.SubElement(root, "contact")
    # MuJoCo does not filter parent-child contacts when the parent is welded to the world,
    # so the cranks must be excluded from the base's servo boxes explicitly.
    for i in range(6):
        ET.SubElement(contact, "exclude", {"name": f"base_crank_{i + 1}", "body1": ROOT_BODY,
                                           "body2": f"crank_{i + 1}"})
    for i in range(6):
        ET.SubElement(contact, "exclude", {"name": f"crank_{i + 1}_rod_{i + 1}",
                                           "body1": f"crank_{i + 1}", "body2": f"rod_{i + 1}"})
    for i in range(6):
        ET.SubElement(contact, "exclude", {"name": f"rod_{i + 1}_plate",
                                           "body1": f"rod_{i + 1}", "body2": "plate"})

    equality = ET.SubElement(root, "equality")
    for i in range(6):
        ET.SubElement(equality, "connect", {"name": f"leg_{i + 1}_closure",
                                            "site1": f"rod_{i + 1}_tip",
                                            "site2": f"plate_anchor_{i + 1}",
                                            "solref": numbers(LOOP_SOLREF),
                                            "solimp": numbers(LOOP_SOLIMP)})

    kp, kv = position_loop_gains(p)
    delayed = servo_delay and sm.transport_delay > 0.0
    root.append(ET.Comment(
        f" Servos ([servo_model], stewart_model/servo.py): ctrl = commanded crank angle [rad]; "
        f"position loop kp = {kp:.6g} N m/rad, kv = {kv:.6g} N m s/rad; armature "
        f"{sm.armature:g} kg m^2 on each servo joint; torque limit {sm.torque_limit:g} N m; "
        + (f"transport delay {sm.transport_delay:g} s (actuator delay/nsample, MuJoCo >= 3.5). "
           if delayed else
           f"transport delay {sm.transport_delay:g} s NOT in this file (delay ctrl yourself). ")
        + "Not expressible in MJCF: " + "; ".join(servo_model_gaps(p)) + ". "))
    actuator = ET.SubElement(root, "actuator")
    for i in range(6):
        attrs = {"name": f"servo_{i + 1}", "joint": f"servo_{i + 1}", "kp": number(kp),
                 "kv": number(kv), "ctrllimited": "true",
                 "ctrlrange": numbers((s.angle_min, s.angle_max)), "forcelimited": "true",
                 "forcerange": numbers(torque_range)}
        if delayed:
            attrs["delay"] = number(sm.transport_delay)
            attrs["nsample"] = str(delay_samples(sm.transport_delay))
        ET.SubElement(actuator, "position", attrs)

    ET.indent(root, space="  ")
    return '<?xml version="1.0"?>\n' + ET.tostring(root, encoding="unicode") + "\n"


def write_mjcf(params: PlatformParams, path: str | Path, servo_delay: bool = True) -> Path:
    """Write the MJCF of a platform to the file ``path`` (folders created); return it.

    ``servo_delay`` as in :func:`generate_mjcf`.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(generate_mjcf(params, servo_delay), encoding="utf-8")
    return path


# ---------------------------------------------------------------------------- CLI
def configure_parser(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``stewart mjcf``: ``--out FILE``, ``--no-delay``.

    ``--params FILE`` is the CLI's shared option (added by :mod:`stewart.cli.app` for
    commands with ``params_option=True``); :func:`run` reads ``args.params`` when present.
    """
    parser.add_argument("--out", default=None, metavar="FILE",
                        help="MJCF file to write (default: print the MJCF to stdout)")
    parser.add_argument("--no-delay", action="store_true",
                        help="leave the servos' transport delay out of the actuators (for "
                             "MuJoCo before 3.5, which has no actuator delay; then delay "
                             "ctrl yourself)")


def run(args: argparse.Namespace) -> int:
    """Run ``stewart mjcf``: write the MJCF (or print it); returns the exit code 0."""
    from stewart.params import load_params

    params = load_params(getattr(args, "params", None))
    servo_delay = not getattr(args, "no_delay", False)
    if args.out is None:
        print(generate_mjcf(params, servo_delay), end="")
        return 0
    print(write_mjcf(params, args.out, servo_delay))
    return 0
