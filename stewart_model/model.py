"""The Pinocchio model of the platform: open tree, loop closures, geometry and index maps.

:func:`build_model` turns a parameter set (or a URDF file with ``<loop>`` elements) into a
:class:`StewartModel`: the Pinocchio ``Model`` of the open tree, one
``PointAnchorConstraintModel`` per loop closure, the collision and visual
``GeometryModel`` (coal primitives), and the index maps of actuated and passive joints,
kept apart in q-space and v-space (the free-flyers make ``nq != nv``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pinocchio as pin

from stewart import geometry as geo
from stewart.description.urdf import LoopClosure, generate_urdf, parse_loops
from stewart.exceptions import InputError, UrdfError
from stewart.params import PlatformParams, load_params


@dataclass(frozen=True)
class IndexMaps:
    """Where each part of the mechanism lives in ``q`` (size nq) and ``v`` (size nv).

    All arrays are integer index arrays. Servo ``i`` is entry ``i - 1``.

    Attributes:
        servo_q, servo_v: the six actuated crank joints, shape (6,).
        ujoint_q, ujoint_v: the twelve passive universal-joint angles, shape (12,), ordered
            leg by leg (a, b).
        plate_q: the plate free-flyer (x, y, z, quaternion xyzw), shape (7,).
        plate_v: the plate free-flyer velocity (linear, angular, local frame), shape (6,).
        ball_q, ball_v: the ball free-flyer, shapes (7,) and (6,).
        mechanism_v: every velocity index of the platform (no ball), shape (24,).
        fk_unknowns_v: what forward kinematics solves for (universal joints and plate),
            shape (18,).
        ik_unknowns_v: what inverse kinematics solves for (servos and universal joints),
            shape (18,).
    """

    servo_q: np.ndarray
    servo_v: np.ndarray
    ujoint_q: np.ndarray
    ujoint_v: np.ndarray
    plate_q: np.ndarray
    plate_v: np.ndarray
    ball_q: np.ndarray
    ball_v: np.ndarray
    mechanism_v: np.ndarray
    fk_unknowns_v: np.ndarray
    ik_unknowns_v: np.ndarray


@dataclass
class StewartModel:
    """Everything Pinocchio needs for the platform. Build it with :func:`build_model`.

    Attributes:
        params: the parameter set the model was generated from.
        urdf_text: the URDF (with ``<loop>`` elements) the model was parsed from.
        model: Pinocchio model of the open tree (base fixed to the universe).
        collision_model, visual_model: coal-primitive geometry.
        loops: the loop-closure declarations read from the URDF.
        constraint_models: one ``PointAnchorConstraintModel`` per loop (3 rows each).
        index: index maps (see :class:`IndexMaps`).
        q_home: configuration of the home pose (ball resting on the plate centre), (nq,).
        frame_ids: Pinocchio frame ids by name for the frames the project uses.
    """

    params: PlatformParams
    urdf_text: str
    model: pin.Model
    collision_model: pin.GeometryModel
    visual_model: pin.GeometryModel
    loops: list[LoopClosure]
    constraint_models: list[pin.PointAnchorConstraintModel]
    index: IndexMaps
    q_home: np.ndarray
    frame_ids: dict[str, int] = field(default_factory=dict)

    def create_data(self) -> tuple[pin.Data, list[pin.PointAnchorConstraintData]]:
        """A fresh Pinocchio ``Data`` and one constraint data per loop."""
        return self.model.createData(), [cm.createData() for cm in self.constraint_models]

    @property
    def n_constraints(self) -> int:
        """Number of scalar loop-closure equations (18)."""
        return 3 * len(self.constraint_models)

    def plate_pose(self, q: np.ndarray) -> np.ndarray:
        """Plate pose ``[x, y, z, alpha, beta, gamma]`` in the base frame from ``q`` (nq,)."""
        x, y, z, qx, qy, qz, qw = q[self.index.plate_q].tolist()
        norm = math.sqrt(qx * qx + qy * qy + qz * qz + qw * qw)
        qx, qy, qz, qw = qx / norm, qy / norm, qz / norm, qw / norm
        # Entries of the rotation matrix of the unit quaternion, then eq. 3's angles.
        r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
        r10 = 2.0 * (qx * qy + qw * qz)
        r20 = 2.0 * (qx * qz - qw * qy)
        r21 = 2.0 * (qy * qz + qw * qx)
        r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
        beta = -math.asin(max(-1.0, min(1.0, r20)))
        return np.array([x, y, z, math.atan2(r21, r22), beta, math.atan2(r10, r00)])

    def set_plate_pose(self, q: np.ndarray, pose: np.ndarray) -> None:
        """Write a plate pose (6,) into the plate free-flyer entries of ``q`` in place."""
        rot_plate_in_base = geo.rotation_matrix(pose[3], pose[4], pose[5])
        quat = pin.Quaternion(rot_plate_in_base)
        q[self.index.plate_q] = np.concatenate([pose[:3], quat.coeffs()])

    def servo_angles(self, q: np.ndarray) -> np.ndarray:
        """The six crank angles from ``q`` (nq,) [rad], shape (6,)."""
        return q[self.index.servo_q].copy()


def _joint_indices(model: pin.Model, name: str) -> tuple[np.ndarray, np.ndarray]:
    if not model.existJointName(name):
        raise UrdfError(f"the URDF has no joint {name!r}; joints are: "
                        f"{', '.join(model.names[1:])}")
    jid = model.getJointId(name)
    j = model.joints[jid]
    return (np.arange(j.idx_q, j.idx_q + j.nq), np.arange(j.idx_v, j.idx_v + j.nv))


def _frame_id(model: pin.Model, name: str) -> int:
    if not model.existFrame(name):
        raise UrdfError(f"the URDF has no link or frame {name!r}")
    return model.getFrameId(name)


def _constraint(model: pin.Model, loop: LoopClosure) -> pin.PointAnchorConstraintModel:
    placements = []
    for link, xyz in ((loop.link1, loop.p_in_link1), (loop.link2, loop.p_in_link2)):
        frame = model.frames[_frame_id(model, link)]
        placement_point_in_joint = frame.placement * pin.SE3(np.eye(3), np.array(xyz))
        placements.append((frame.parentJoint, placement_point_in_joint))
    (j1, m1), (j2, m2) = placements
    cm = pin.PointAnchorConstraintModel(model, j1, m1, j2, m2)
    cm.name = loop.name
    return cm


def build_model(params: PlatformParams | None = None, urdf_path: str | Path | None = None
                ) -> StewartModel:
    """Build the platform model from parameters (default platform if both are ``None``).

    Args:
        params: a parameter set; its URDF is generated in memory.
        urdf_path: alternatively, a URDF file with ``<loop>`` elements; ``params`` must then
            describe the same platform (it gives the home pose and the limits).
    """
    if params is None:
        params = load_params()
    if urdf_path is not None:
        try:
            urdf_text = Path(urdf_path).read_text(encoding="utf-8")
        except OSError as exc:
            raise InputError(f"cannot read URDF {urdf_path}: {exc.strerror}") from None
    else:
        urdf_text = generate_urdf(params)
    loops = parse_loops(urdf_text)
    if len(loops) != 6:
        raise UrdfError(f"the URDF declares {len(loops)} <loop> closures; the platform has 6")
    model = pin.buildModelFromXML(urdf_text)
    collision_model = pin.buildGeomFromUrdfString(model, urdf_text, pin.GeometryType.COLLISION)
    visual_model = pin.buildGeomFromUrdfString(model, urdf_text, pin.GeometryType.VISUAL)
    constraint_models = [_constraint(model, loop) for loop in loops]

    servo = [_joint_indices(model, f"servo_{i}") for i in range(1, 7)]
    ujoint = [_joint_indices(model, f"ujoint_{i}_{s}") for i in range(1, 7) for s in "ab"]
    plate_q, plate_v = _joint_indices(model, "plate_free")
    ball_q, ball_v = _joint_indices(model, "ball_free")
    servo_v = np.concatenate([v for _, v in servo])
    ujoint_v = np.concatenate([v for _, v in ujoint])
    index = IndexMaps(
        servo_q=np.concatenate([q for q, _ in servo]), servo_v=servo_v,
        ujoint_q=np.concatenate([q for q, _ in ujoint]), ujoint_v=ujoint_v,
        plate_q=plate_q, plate_v=plate_v, ball_q=ball_q, ball_v=ball_v,
        mechanism_v=np.sort(np.concatenate([servo_v, ujoint_v, plate_v])),
        fk_unknowns_v=np.concatenate([ujoint_v, plate_v]),
        ik_unknowns_v=np.concatenate([servo_v, ujoint_v]),
    )
    names = (["plate", "plate_surface", "ball", "base_link"]
             + [f"rod_{i}_tip" for i in range(1, 7)] + [f"plate_anchor_{i}" for i in range(1, 7)]
             + [f"crank_{i}" for i in range(1, 7)] + [f"rod_{i}" for i in range(1, 7)])
    frame_ids = {n: _frame_id(model, n) for n in names}

    sm = StewartModel(params=params, urdf_text=urdf_text, model=model,
                      collision_model=collision_model, visual_model=visual_model, loops=loops,
                      constraint_models=constraint_models, index=index,
                      q_home=pin.neutral(model), frame_ids=frame_ids)
    home = geo.home_pose(params)
    sm.set_plate_pose(sm.q_home, home)
    ball_centre = home[:3] + np.array([0, 0, params.plate_surface_height + params.ball_radius])
    sm.q_home[ball_q[:3]] = ball_centre
    return sm
