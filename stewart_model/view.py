"""Show the platform in meshcat: a live viewer, or a self-contained HTML file.

``stewart view`` displays one configuration of the mechanism (a plate pose through inverse
kinematics, or six servo angles through forward kinematics; default: the home pose), with
the ball resting on the plate centre. ``--sweep`` animates a circle of plate tilt. With
``--html FILE`` the scene is written as one HTML file that needs no server (meshcat's
viewer JavaScript, the scene and, with ``--sweep``, a ``meshcat.animation.Animation`` are
all inside); without it a meshcat server is started and its URL printed.

The functions are public for other code (the validation report):
:func:`configuration_with_ball`, :func:`sweep_configurations`, :func:`create_visualizer`,
:func:`scene_offset`, :func:`set_camera`, :func:`scene_html` and :func:`write_html`.

Notes on the stack (Pinocchio 4.1, meshcat 0.3.2):

* Pinocchio's ``MeshcatVisualizer`` camera helpers call ``set_cam_pos``/``set_cam_target``,
  which meshcat 0.3.2 does not have: :func:`set_camera` sets the camera nodes directly.
  meshcat 0.3.2's orbit controls always turn about, and look at, the viewer's origin: the
  scene root ``/meshcat`` is lowered by :func:`scene_offset` so that the origin is the
  platform's middle, and only the camera position (and field of view) is chosen.
* ``Visualizer.static_html()`` asks a meshcat server for its scene. For HTML files no
  server is started: :class:`_SceneRecorder` stands in for meshcat's ``ViewerWindow`` and
  keeps the scene tree in memory the way the server does, then packs it with the viewer's
  ``main.min.js`` into the same page the server would return.
* The URDF material colours reach meshcat: Pinocchio copies them into each visual
  ``GeometryObject.meshColor`` and its visualizer turns that into the Phong material.

meshcat and Pinocchio's visualizer are imported inside the functions, so importing this
module (the CLI does for every command) stays cheap. SI units and radians throughout;
degrees only at the command line with ``--deg``.
"""

from __future__ import annotations

import base64
import itertools
import math
import subprocess
import sys
import time
import warnings
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stewart.checks import finite_vector
from stewart.exceptions import InputError, UnreachablePoseError, plain

if TYPE_CHECKING:  # pragma: no cover
    import argparse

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


# ---------------------------------------------------------------------------- configurations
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


# ---------------------------------------------------------------------------- the scene
def _import_meshcat() -> Any:
    """Import meshcat, silencing the pyzmq deprecation warning its server module raises."""
    with warnings.catch_warnings():
        warnings.filterwarnings("ignore", category=DeprecationWarning, module="meshcat")
        warnings.filterwarnings("ignore", message=".*zmq.eventloop.ioloop is deprecated.*")
        import meshcat
        import meshcat.animation
        import meshcat.servers.tree

    return meshcat


class _SceneRecorder:
    """In-memory stand-in for meshcat's ``ViewerWindow``: no server, no sockets.

    Keeps the scene tree exactly as meshcat's ZMQ server does (objects, properties,
    transforms and animations per path) and answers :meth:`get_scene` with the same
    self-contained page, so ``meshcat.Visualizer(window=_SceneRecorder()).static_html()``
    works without a server.
    """

    web_url: str | None = None
    zmq_url: str | None = None
    server_proc: Any = None

    def __init__(self) -> None:
        _import_meshcat()
        from meshcat.servers.tree import SceneTree

        self._new_tree = SceneTree
        self.tree = SceneTree()

    def send(self, command: Any) -> None:
        import umsgpack
        from meshcat.servers.tree import find_node

        lowered = command.lower()
        kind = lowered["type"]
        path = [p for p in lowered["path"].split("/") if p]
        data = umsgpack.packb(lowered)
        if kind == "set_transform":
            find_node(self.tree, path).transform = data
        elif kind == "set_object":
            node = find_node(self.tree, path)
            node.object = data
            node.properties = []
        elif kind == "set_property":
            find_node(self.tree, path).properties.append(data)
        elif kind == "set_animation":
            find_node(self.tree, path).animation = data
        elif kind == "delete":
            if path:
                parent = find_node(self.tree, path[:-1])
                parent.pop(path[-1], None)
            else:
                self.tree = self._new_tree()
        else:
            raise ValueError(f"meshcat command {plain(kind)} needs a live viewer")

    def open(self) -> _SceneRecorder:
        return self

    def get_scene(self) -> str:
        """The scene as one HTML page (meshcat's viewer JavaScript inlined)."""
        import meshcat
        from meshcat.servers.tree import walk

        commands = []
        for node in walk(self.tree):
            blobs = [node.object, *node.properties, node.transform, node.animation]
            commands.extend(_js_command(b) for b in blobs if b is not None)
        main_js = (Path(meshcat.__file__).parent / "viewer" / "dist" / "main.min.js"
                   ).read_text(encoding="utf-8")
        return _PAGE.format(mainminjs=main_js, commands="".join(commands))


def _js_command(data: bytes) -> str:
    """One recorded command as the JavaScript meshcat's server writes into its page."""
    return ('\nfetch("data:application/octet-binary;base64,{}")\n'
            "    .then(res => res.arrayBuffer())\n"
            "    .then(buffer => viewer.handle_command_bytearray(new Uint8Array(buffer)));\n"
            ).format(base64.b64encode(data).decode("ascii"))


# The page meshcat 0.3.2's server returns for "get_scene".
_PAGE = """<!DOCTYPE html>
<html>
    <head> <meta charset=utf-8> <title>MeshCat</title> </head>
    <body>
        <div id="meshcat-pane">
        </div>
        <script>
            {mainminjs}
        </script>
        <script>
            var viewer = new MeshCat.Viewer(document.getElementById("meshcat-pane"));
            {commands}
        </script>
        <style>
            body {{margin: 0; }}
            #meshcat-pane {{
                width: 100vw;
                height: 100vh;
                overflow: hidden;
            }}
        </style>
        <script id="embedded-json"></script>
    </body>
</html>
"""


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
    _import_meshcat()
    from pinocchio.visualize import MeshcatVisualizer

    viz = MeshcatVisualizer(sm.model, sm.collision_model, sm.visual_model)
    viz.initViewer(viewer=viewer, open=False)
    viz.loadViewerModel()
    set_camera(viz.viewer, sm)
    return viz


def _sweep_animation(viz: Any, configurations: list[np.ndarray], fps: int) -> Any:
    """A ``meshcat.animation.Animation`` of the moving visual geometry over the frames."""
    import pinocchio as pin
    from meshcat.animation import Animation

    animation = Animation(default_framerate=fps)
    moving = [(i, g) for i, g in enumerate(viz.visual_model.geometryObjects)
              if g.parentJoint != 0]
    for k, q in enumerate(configurations):
        pin.forwardKinematics(viz.model, viz.data, q)
        pin.updateGeometryPlacements(viz.model, viz.data, viz.visual_model, viz.visual_data)
        with animation.at_frame(viz.viewer, k) as frame:
            for i, g in moving:
                name = viz.getViewerNodeName(g, pin.GeometryType.VISUAL)
                frame[name].set_transform(viz.visual_data.oMg[i].homogeneous)
    return animation


def scene_html(sm: StewartModel, q: np.ndarray | None = None, sweep: bool | list = False,
               *, place_ball: bool = True, kin: Kinematics | None = None,
               frames: int = SWEEP_FRAMES, amplitude: float = SWEEP_AMPLITUDE,
               fps: int = SWEEP_FPS) -> str:
    """The self-contained HTML page of the scene (see :func:`write_html`)."""
    meshcat = _import_meshcat()
    viewer = meshcat.Visualizer(window=_SceneRecorder())
    viz = create_visualizer(sm, viewer)
    if sweep is not False and sweep is not None:
        configurations = (list(sweep) if not isinstance(sweep, bool)
                          else sweep_configurations(sm, kin, frames=frames,
                                                    amplitude=amplitude))
        if not configurations:
            raise InputError("the sweep has no configurations")
        viz.display(configurations[0])
        viewer.set_animation(_sweep_animation(viz, configurations, fps), play=True,
                             repetitions=1_000_000)
    else:
        q_show = sm.q_home if q is None else np.asarray(q, dtype=float)
        if place_ball or q is None:
            q_show = configuration_with_ball(sm, q_show)
        viz.display(q_show)
    return viewer.static_html()


def write_html(sm: StewartModel, path: str | Path, q: np.ndarray | None = None,
               sweep: bool | list = False, *, place_ball: bool = True,
               kin: Kinematics | None = None, frames: int = SWEEP_FRAMES,
               amplitude: float = SWEEP_AMPLITUDE, fps: int = SWEEP_FPS) -> Path:
    """Write the scene as a self-contained HTML file (no server needed to view it).

    Args:
        sm: the platform model.
        path: the file to write (its folder is created).
        q: configuration to show, shape (nq,); default the home configuration.
        sweep: ``True`` for an animated tilt sweep (:func:`sweep_configurations` with
            ``kin``, ``frames`` and ``amplitude``), or a list of configurations (nq,) to
            animate as given; ``q`` is then ignored.
        place_ball: rest the ball on the plate centre (:func:`configuration_with_ball`);
            ``False`` shows ``q``'s own ball placement.
        kin, frames, amplitude: the sweep's kinematics, frame count and tilt [rad].
        fps: playback rate of the sweep [frames/s].

    Returns:
        The path written.
    """
    html = scene_html(sm, q, sweep, place_ball=place_ball, kin=kin, frames=frames,
                      amplitude=amplitude, fps=fps)
    out = Path(path)
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(html, encoding="utf-8")
    except OSError as exc:
        raise InputError(f"cannot write {out}: {exc.strerror}") from None
    return out


# ---------------------------------------------------------------------------- the command
def _configuration(args: argparse.Namespace, sm: StewartModel, kin: Kinematics) -> np.ndarray:
    """The configuration ``stewart view`` shows, ball on the plate; raises if unreachable."""
    from stewart import geometry as geo

    if args.servos is not None:
        servos = np.array(args.servos, dtype=float)
        if args.deg:
            servos = np.radians(servos)
        fk = kin.forward(servos)   # the same reachability rule as inverse kinematics
        if not fk.found:
            raise UnreachablePoseError(f"servo angles {np.round(servos, 6).tolist()} rad: "
                                       f"{fk.reason}")
        return configuration_with_ball(sm, fk.q)
    if args.pose is not None:
        pose = np.array(args.pose, dtype=float)
        if args.deg:
            pose[3:] = np.radians(pose[3:])
    else:
        pose = geo.home_pose(sm.params)
    ik = kin.inverse(pose)
    if not ik.found:
        raise UnreachablePoseError(f"pose {np.round(pose, 6).tolist()} (m, rad): {ik.reason}")
    return configuration_with_ball(sm, ik.q)


def _hold(seconds: float | None, step: Any = None, period: float = 1.0 / SWEEP_FPS) -> None:
    """Wait ``seconds`` (forever when ``None``), calling ``step()`` every ``period``."""
    deadline = None if seconds is None else time.monotonic() + seconds
    while deadline is None or time.monotonic() < deadline:
        if step is not None:
            step()
        wait = period if step is not None else 0.5
        if deadline is not None:
            wait = min(wait, deadline - time.monotonic())
        if wait > 0:
            time.sleep(wait)


def run(args: argparse.Namespace) -> int:
    """Run ``stewart view``; returns the exit code (0).

    Raises:
        UnreachablePoseError: the pose, the servo angles or a sweep frame is unreachable.
        InputError: malformed numbers or ``--hold`` negative.
    """
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import build_model
    from stewart.params import load_params

    hold = args.hold
    if hold is not None and not (math.isfinite(hold) and hold >= 0):
        raise InputError(f"--hold = {plain(hold)} s: allowed a finite number >= 0")
    sm = build_model(load_params(args.params))
    kin = Kinematics(sm)
    if args.sweep:
        if args.pose is not None or args.servos is not None:
            print("stewart view: --sweep shows the tilt sweep around home; --pose/--servos "
                  "ignored", file=sys.stderr)
        configurations = sweep_configurations(sm, kin)
        q = configurations[0]
    else:
        configurations = None
        q = _configuration(args, sm, kin)

    if args.html:
        path = write_html(sm, args.html, q=q, sweep=configurations or False,
                          place_ball=False)
        print(path)
        return 0

    viz = create_visualizer(sm)
    try:
        viz.display(q)
        print(f"meshcat viewer: {viz.viewer.url()}")
        print("press Ctrl-C to quit" if hold is None else f"holding for {hold:g} s")
        sys.stdout.flush()
        step = None
        if configurations:
            frames = itertools.cycle(configurations)

            def step() -> None:
                viz.display(next(frames))

        try:
            _hold(hold, step)
        except KeyboardInterrupt:
            print()
    finally:
        proc = getattr(viz.viewer.window, "server_proc", None)
        if proc is not None and proc.poll() is None:
            proc.terminate()
            try:
                proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                proc.kill()
                proc.wait()
    return 0
