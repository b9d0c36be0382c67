"""The platform's meshcat scene: configurations to show, the visualizer, the camera.

:func:`configuration_with_ball` and :func:`sweep_configurations` give what to show;
:func:`create_visualizer` loads the model into a meshcat viewer (live or recording) and
:func:`set_camera` points the camera at the platform (:mod:`stewart.view` has the notes on
meshcat 0.3.2). meshcat and Pinocchio's visualizer are imported inside the functions.
"""

from __future__ import annotations

import math
import warnings
from typing import TYPE_CHECKING, Any

import numpy as np

from stewart.checks import finite_vector
from stewart.exceptions import InputError, UnreachablePoseError, plain

if TYPE_CHECKING:  # pragma: no cover
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import StewartModel

#: Tilt amplitude of the sweep: the circle in (alpha, beta) [rad].
SWEEP_AMPLITUDE = 0.2
#: Frames of one revolution of the sweep.
SWEEP_FRAMES = 80
#: Playback rate of the sweep [frames/s] (one revolution in 4 s by default).
SWEEP_FPS = 20
#: Direction from the orbit target (the platform's middle) to the camera, base frame axes.
CAMERA_DIRECTION = (1.0, 0.4, 0.42)
#: Camera distance from the origin, in units of the platform's horizontal extent.
CAMERA_DISTANCE_FACTOR = 3.0
#: Vertical field of view of the camera [deg] (three.js's unit; meshcat's default is 75).
CAMERA_FOV = 40.0
#: Cell size of the ground grid drawn under the base [m].
GRID_CELL = 0.01
#: Background gradient (top, bottom), RGB in [0, 1].
BACKGROUND = ((0.96, 0.97, 0.99), (0.78, 0.80, 0.85))


def configuration_with_ball(sm: StewartModel, q: np.ndarray) -> np.ndarray:
    """A copy of ``q`` with the ball resting on the plate's top surface at its centre.

    The ball centre is the plate placement applied to
    ``[0, 0, plate_surface_height + ball_radius]`` (plate frame); the ball takes the
    plate's orientation. Only the ball's free-flyer entries ``q[sm.index.ball_q]``
    (x, y, z, quaternion x, y, z, w) change.

    Args:
        sm: the platform model.
        q: a configuration, shape (nq,).

    Returns:
        The new configuration, shape (nq,).
    """
    import pinocchio as pin

    model = sm.model
    q_out = finite_vector("q", q, model.nq, "configuration entries").copy()
    data = model.createData()
    pin.framesForwardKinematics(model, data, q_out)
    plate = data.oMf[sm.frame_ids["plate"]]
    p = sm.params
    centre = plate.act(np.array([0.0, 0.0, p.plate_surface_height + p.ball_radius]))
    ball_world = pin.SE3(plate.rotation, centre)
    jid = model.getJointId("ball_free")
    # The free-flyer's q is the ball's placement relative to its joint frame's parent side.
    parent_side = data.oMi[model.parents[jid]] * model.jointPlacements[jid]
    q_out[sm.index.ball_q] = pin.SE3ToXYZQUAT(parent_side.inverse() * ball_world)
    return q_out


def sweep_configurations(sm: StewartModel, kin: Kinematics | None = None,
                         frames: int = SWEEP_FRAMES, amplitude: float = SWEEP_AMPLITUDE
                         ) -> list[np.ndarray]:
    """Configurations of one revolution of a tilt sweep at home height.

    Frame ``k`` is the home pose with ``alpha = amplitude cos(theta_k)`` and
    ``beta = amplitude sin(theta_k)``, ``theta_k = 2 pi k / frames``; its configuration
    is :meth:`Kinematics.inverse` warm-started from the previous frame's ``q`` (the first
    from home), with the ball resting on the plate (:func:`configuration_with_ball`).

    Args:
        sm: the platform model.
        kin: kinematics of ``sm`` (a new one when ``None``).
        frames: number of frames, 4 to 10000.
        amplitude: tilt amplitude [rad], in [0, 1].

    Returns:
        ``frames`` configurations, each of shape (nq,).

    Raises:
        UnreachablePoseError: a frame's pose is not reachable.
    """
    from stewart import geometry as geo
    from stewart.kinematics.closed_loop import Kinematics

    if not 4 <= int(frames) <= 10_000 or int(frames) != frames:
        raise InputError(f"frames = {plain(frames)}: allowed an integer in [4, 10000]")
    if not (math.isfinite(amplitude) and 0.0 <= amplitude <= 1.0):
        raise InputError(f"amplitude = {plain(amplitude)} rad: allowed [0, 1]")
    kin = kin if kin is not None else Kinematics(sm)
    home = geo.home_pose(sm.params)
    q_prev = sm.q_home
    out = []
    for k in range(int(frames)):
        theta = 2.0 * math.pi * k / frames
        pose = home.copy()
        pose[3] = amplitude * math.cos(theta)
        pose[4] = amplitude * math.sin(theta)
        result = kin.inverse(pose, q_init=q_prev)
        if not result.found:
            raise UnreachablePoseError(
                f"sweep frame {k} (alpha = {pose[3]:+.4f}, beta = {pose[4]:+.4f} rad) is not "
                f"reachable: {result.reason}")
        q_prev = result.q
        out.append(configuration_with_ball(sm, result.q))
    return out


def import_meshcat() -> Any:
    """Import meshcat, silencing the pyzmq deprecation warning its server module raises."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="meshcat")
        warnings.filterwarnings("ignore", message=".*zmq.eventloop.ioloop is deprecated.*")
        import meshcat
        import meshcat.animation
        import meshcat.servers.tree

    return meshcat


def scene_offset(sm: StewartModel) -> float:
    """How far the scene root ``/meshcat`` is lowered in the viewer [m].

    meshcat 0.3.2's orbit controls always turn about, and look at, the viewer's origin.
    Lowering the scene by the height of the platform's middle (half-way between the bottom
    of the base plate and the top of the ball at home) puts that middle at the origin.
    Everything drawn under ``/meshcat`` (all of Pinocchio's nodes) keeps base-frame
    coordinates relative to that root.
    """
    from stewart import geometry as geo

    p = sm.params
    bottom = -p.base_axis_height - p.base_thickness
    top = geo.home_pose(p)[2] + p.plate_surface_height + 2.0 * p.ball_radius
    return 0.5 * (bottom + top)


def set_camera(viewer: Any, sm: StewartModel) -> None:
    """Point meshcat's default camera at the platform and tidy the scene around it.

    Sets the nodes directly (Pinocchio 4.1's camera helpers fail with meshcat 0.3.2): the
    ``/Cameras/default`` transform (identity) and the position of
    ``/Cameras/default/rotated/<object>``, which is expressed in three.js's y-up frame
    (``[x, z, -y]`` of a base-frame vector). The camera looks at the viewer's origin
    (meshcat 0.3.2's fixed orbit target), where :func:`scene_offset` puts the platform's
    middle, from :data:`CAMERA_DIRECTION`, at a distance that scales with the platform's
    horizontal extent. The grid is shrunk to 1 cm cells under the base plate, the 0.5 m
    axes (longer than the platform) are hidden and the background is made light.

    Args:
        viewer: a ``meshcat.Visualizer`` (live or recording).
        sm: the platform model (its parameters give the scale).
    """
    p = sm.params
    body = np.asarray(p.servo.body_size, dtype=float)
    offset = scene_offset(sm)
    root = np.eye(4)
    root[2, 3] = -offset
    viewer["/meshcat"].set_transform(root)
    extent = max(p.base_radius + body[0], math.hypot(*p.plate_size) / 2.0)
    direction = np.asarray(CAMERA_DIRECTION, dtype=float)
    position = CAMERA_DISTANCE_FACTOR * extent * direction / np.linalg.norm(direction)
    viewer["/Cameras/default"].set_transform(np.eye(4))
    camera = viewer["/Cameras/default/rotated/<object>"]
    camera.set_property("position", [float(position[0]), float(position[2]),
                                     float(-position[1])])
    camera.set_property("fov", CAMERA_FOV)
    # meshcat's grid is 20 m wide with 40 cells: scale it to GRID_CELL cells.
    grid = np.diag([GRID_CELL / 0.5] * 3 + [1.0])
    grid[2, 3] = -p.base_axis_height - p.base_thickness - offset
    viewer["/Grid"].set_transform(grid)
    viewer["/Axes"].set_property("visible", False)
    top, bottom = BACKGROUND
    viewer["/Background"].set_property("top_color", list(top))
    viewer["/Background"].set_property("bottom_color", list(bottom))


def create_visualizer(sm: StewartModel, viewer: Any = None) -> Any:
    """A Pinocchio ``MeshcatVisualizer`` of the platform, model loaded, camera set.

    Args:
        sm: the platform model.
        viewer: a ``meshcat.Visualizer`` to draw into; ``None`` starts a meshcat server
            (its URL is then ``visualizer.viewer.url()``).

    Returns:
        The ``pinocchio.visualize.MeshcatVisualizer``; colours are the URDF materials
        (``GeometryObject.meshColor``).
    """
    import_meshcat()
    from pinocchio.visualize import MeshcatVisualizer

    viz = MeshcatVisualizer(sm.model, sm.collision_model, sm.visual_model)
    viz.initViewer(viewer=viewer, open=False)
    viz.loadViewerModel()
    set_camera(viz.viewer, sm)
    return viz
