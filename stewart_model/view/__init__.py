"""Show the platform in meshcat: a live viewer, or a self-contained HTML file.

``stewart view`` displays one configuration of the mechanism (a plate pose through inverse
kinematics, or six servo angles through forward kinematics; default: the home pose), with
the ball resting on the plate centre. ``--sweep`` animates a circle of plate tilt. With
``--html FILE`` the scene is written as one HTML file that needs no server (meshcat's
viewer JavaScript, the scene and, with ``--sweep``, a ``meshcat.animation.Animation`` are
all inside); without it a meshcat server is started and its URL printed.

The package: :mod:`~stewart.view.scene` (what to show, the visualizer, the camera),
:mod:`~stewart.view.recording` (the HTML page without a server) and
:mod:`~stewart.view.live` (the command and its live viewer). The functions are public for
other code (the validation report): :func:`configuration_with_ball`,
:func:`sweep_configurations`, :func:`create_visualizer`, :func:`scene_offset`,
:func:`set_camera`, :func:`scene_html` and :func:`write_html`.

Notes on the stack (Pinocchio 4.1, meshcat 0.3.2):

* Pinocchio's ``MeshcatVisualizer`` camera helpers call ``set_cam_pos``/``set_cam_target``,
  which meshcat 0.3.2 does not have: :func:`set_camera` sets the camera nodes directly.
  meshcat 0.3.2's orbit controls always turn about, and look at, the viewer's origin: the
  scene root ``/meshcat`` is lowered by :func:`scene_offset` so that the origin is the
  platform's middle, and only the camera position (and field of view) is chosen.
* ``Visualizer.static_html()`` asks a meshcat server for its scene. For HTML files no
  server is started: :class:`~stewart.view.recording.SceneRecorder` stands in for
  meshcat's ``ViewerWindow`` and keeps the scene tree in memory the way the server does,
  then packs it with the viewer's ``main.min.js`` into the same page the server would
  return.
* The URDF material colours reach meshcat: Pinocchio copies them into each visual
  ``GeometryObject.meshColor`` and its visualizer turns that into the Phong material.

meshcat and Pinocchio's visualizer are imported inside the functions, so importing this
package (the CLI does for every command) stays cheap. SI units and radians throughout;
degrees only at the command line with ``--deg``.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "BACKGROUND": "scene",
    "CAMERA_DIRECTION": "scene",
    "CAMERA_DISTANCE_FACTOR": "scene",
    "CAMERA_FOV": "scene",
    "GRID_CELL": "scene",
    "SWEEP_AMPLITUDE": "scene",
    "SWEEP_FPS": "scene",
    "SWEEP_FRAMES": "scene",
    "SceneRecorder": "recording",
    "configuration_with_ball": "scene",
    "create_visualizer": "scene",
    "run": "live",
    "scene_html": "recording",
    "scene_offset": "scene",
    "set_camera": "scene",
    "sweep_configurations": "scene",
    "write_html": "recording",
})
