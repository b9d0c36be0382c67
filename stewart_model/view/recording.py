"""The scene as one self-contained HTML page, recorded without a meshcat server.

``Visualizer.static_html()`` asks a meshcat server for its scene; :class:`SceneRecorder`
stands in for meshcat's ``ViewerWindow`` and keeps the scene tree in memory the way the
server does, then packs it with the viewer's ``main.min.js`` into the page the server
would return. :func:`write_html` writes that page, with a tilt sweep as a
``meshcat.animation.Animation`` on request.
"""

from __future__ import annotations

import base64
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.view.scene import (
    SWEEP_AMPLITUDE,
    SWEEP_FPS,
    SWEEP_FRAMES,
    configuration_with_ball,
    create_visualizer,
    import_meshcat,
    sweep_configurations,
)

if TYPE_CHECKING:  # pragma: no cover
    from stewart.kinematics.closed_loop import Kinematics
    from stewart.model import StewartModel


class SceneRecorder:
    """In-memory stand-in for meshcat's ``ViewerWindow``: no server, no sockets.

    Keeps the scene tree exactly as meshcat's ZMQ server does (objects, properties,
    transforms and animations per path) and answers :meth:`get_scene` with the same
    self-contained page, so ``meshcat.Visualizer(window=SceneRecorder()).static_html()``
    works without a server.
    """

    web_url: str | None = None
    zmq_url: str | None = None
    server_proc: Any = None

    def __init__(self) -> None:
        import_meshcat()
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

    def open(self) -> SceneRecorder:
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
    return ('\npending.push(fetch("data:application/octet-binary;base64,{}")\n'
            "    .then(res => res.arrayBuffer())\n"
            "    .then(buffer => viewer.handle_command_bytearray(new Uint8Array(buffer))));\n"
            ).format(base64.b64encode(data).decode("ascii"))


# The page meshcat 0.3.2's server returns for "get_scene", and one addition: the page's
# address may end in ``#t=SECONDS`` (``replay.html#t=1.5``), which opens an animation paused
# at that time once every command has been handled (to look at one instant, or to take a
# screenshot of it that does not depend on how fast the browser loaded the page).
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
            var pending = [];
            {commands}
            Promise.all(pending).then(() => {{
                const at = /(?:^#|&)t=([0-9]*[.]?[0-9]+)/.exec(window.location.hash);
                if (at) {{
                    viewer.animator.pause();
                    viewer.animator.seek(parseFloat(at[1]));
                }}
            }});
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
    meshcat = import_meshcat()
    viewer = meshcat.Visualizer(window=SceneRecorder())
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
