"""The live view of a run: a browser page with the meshcat scene and live plots.

:class:`LiveView` starts ``python -m stewart.hil.liveview``, a separate process that
attaches to the run's logs in shared memory (:meth:`stewart.control.ticklog.TickLog.attach`,
the memory the log writer reads) and serves one page over HTTP (tornado, which meshcat
brings): meshcat's viewer beside canvas plots (:mod:`stewart.hil.liveview_page`). The loop
never waits on it: the view only reads the shared arrays, runs at a lowered priority in
its own interpreter (no shared GIL) and nothing flows back to the loop.

Every ``1/fps`` the view process takes the newest row of the loop's log and draws it:

- the plate from the commanded servo angles (closed-loop forward kinematics, warm-started
  from the previous frame), the measured ball (the model's ball) where the film saw it;
- the estimated ball (a small blue sphere floating just above the ball's top), the
  reference (a small green marker) and the obstacle MPC's keep-out circle (translucent
  red disc) on the plate;
- and sends the rows since the previous frame to the plots (ball x and y with estimate and
  reference, plate angles, tick time).

The scene is kept as meshcat's server keeps it (:class:`~stewart.view.SceneRecorder`), so
a page opened mid-run gets the whole scene first; then each command is broadcast to all
open pages.
"""

from __future__ import annotations

import json
import math
import os
import select
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np

from stewart.control.ticklog import TickLog
from stewart.exceptions import InputError, plain
from stewart.hil.liveview_page import LOOP_LABELS
from stewart.params import PlatformParams
from stewart.view.recording import SceneRecorder

#: Frames per second of the view (scene and plots).
DEFAULT_FPS = 25
#: Niceness added to the view process: it yields the CPU to the loop.
VIEW_NICENESS = 10
#: Colours (RGB hex) of the estimate, the reference and the keep-out disc.
ESTIMATE_COLOR, REFERENCE_COLOR, KEEP_OUT_COLOR = 0x1F77B4, 0x2CA02C, 0xD62728
#: Radius of the estimate's marker, in ball radii (it floats on top of the ball's place, so
#: that it never hides the measured ball).
ESTIMATE_SIZE = 0.4
#: Most rows one frame sends to the plots (the newest), so that a packet stays small even
#: when a page has just opened on a long run (it then gets the last 2 s).
MAX_ROWS_PER_FRAME = 400


class LiveView:
    """The view process of a run (see the module docstring).

    Args:
        params: the platform (the view builds its own model of it).
        loop_log: the loop's log, in shared memory (``TickLog(shared=True)``).
        port: HTTP port of the page (0: any free port).
        fps: frames per second, 1 to 60.
        keep_out: the keep-out circle ``(x, y, radius)`` in the plate frame [m], or None.
        host: the address the page is served on.
        timeout: seconds to wait for the view process to be ready.
        labels: what the page calls the log's ``measurement`` (the ball drawn), ``estimate``
            and ``reference`` channels, and ``tick``, the title of the ``tick_time`` plot
            (default :data:`LOOP_LABELS`); a channel labelled None has no marker and no
            plot line.
        title: the page's title.

    The log may be a ring (:class:`stewart.hil.live_feed.LiveFeed`): row ``i`` of the run
    is then at index ``i % capacity``, and the view reads only the newest rows.

    Raises:
        InputError: a log not in shared memory, a bad ``fps`` or ``port``.
        OSError: the view process did not start.
    """

    def __init__(self, params: PlatformParams, loop_log: TickLog, port: int = 0,
                 fps: int = DEFAULT_FPS, keep_out: tuple[float, float, float] | None = None,
                 host: str = "127.0.0.1", timeout: float = 120.0,
                 labels: dict[str, str | None] | None = None,
                 title: str = "stewart live view") -> None:
        from stewart.params.writer import dump_params

        if not (isinstance(fps, int) and 1 <= fps <= 60):
            raise InputError(f"fps = {plain(fps)}: allowed an integer in [1, 60]")
        if not (isinstance(port, int) and 0 <= port <= 65535):
            raise InputError(f"port = {plain(port)}: allowed 0 (any) or 1 .. 65535")
        cfg = {"params": dump_params(params), "loop": loop_log.layout(), "port": port,
               "fps": fps, "host": host,
               "keep_out": None if keep_out is None else [float(v) for v in keep_out],
               "labels": {**LOOP_LABELS, **(labels or {})}, "title": str(title)}
        self._proc = subprocess.Popen([sys.executable, "-m", "stewart.hil.liveview"],
                                      stdin=subprocess.PIPE, stdout=subprocess.PIPE)
        self._proc.stdin.write(json.dumps(cfg).encode() + b"\n")  # type: ignore[union-attr]
        self._proc.stdin.flush()  # type: ignore[union-attr]
        ready, _, _ = select.select([self._proc.stdout], [], [], timeout)
        line = self._proc.stdout.readline().decode().split() if ready else []  # type: ignore[union-attr]
        if len(line) != 2 or line[0] != "ready":
            self.close()
            raise OSError("the live view process did not start")
        self.url: str = line[1]
        self.pages = 0

    def wait_for_page(self, timeout: float) -> bool:
        """Wait up to ``timeout`` [s] until a page has opened the view; True if one has."""
        import time

        end = time.monotonic() + timeout
        stdout = self._proc.stdout
        while self.pages == 0:
            left = end - time.monotonic()
            ready, _, _ = select.select([stdout], [], [], max(left, 0.0))
            if not ready:
                return False
            line = stdout.readline()  # type: ignore[union-attr]
            if not line:
                return False
            if line.startswith(b"page"):
                self.pages += 1
        return True

    def close(self) -> None:
        """End the view process (idempotent): its page stops updating."""
        proc = self._proc
        if proc.poll() is None:
            try:
                proc.stdin.close()  # type: ignore[union-attr]
                proc.wait(10.0)
            except (OSError, subprocess.TimeoutExpired):
                proc.kill()
                proc.wait()
        if proc.stdout is not None:
            proc.stdout.close()


# -- the view process ---------------------------------------------------------------------
def _finite(values: np.ndarray) -> list:
    """A JSON-ready list: NaN and infinities become None."""
    return [float(v) if math.isfinite(v) else None for v in np.asarray(values, float)]


class LiveScene:
    """The scene and the plot packets of the view process, from the loop's log.

    Args:
        sm: the platform model.
        log: the loop's log (attached).
        window: the meshcat window the scene is drawn into (records and broadcasts).
        keep_out: ``(x, y, radius)`` in the plate frame [m], or None.
        labels: as :class:`LiveView`'s (a channel labelled None is not drawn).
    """

    def __init__(self, sm: Any, log: TickLog, window: Any,
                 keep_out: tuple[float, float, float] | None = None,
                 labels: dict[str, str | None] | None = None) -> None:
        import meshcat.geometry as g
        import pinocchio as pin

        from stewart.kinematics.closed_loop import Kinematics
        from stewart.view.scene import create_visualizer, import_meshcat

        meshcat = import_meshcat()
        self.sm, self.log, self.pin = sm, log, pin
        self.kin = Kinematics(sm)
        self.viewer = meshcat.Visualizer(window=window)
        self.viz = create_visualizer(sm, self.viewer)
        self.data = sm.model.createData()
        self.q = sm.q_home.copy()
        self.ball = np.zeros(2)
        self.keep_out = keep_out
        self.seen, self.shown = 0, -1
        labels = {**LOOP_LABELS, **(labels or {})}
        self.estimate, self.reference = (labels["estimate"] is not None,
                                         labels["reference"] is not None)
        r = sm.params.ball_radius
        if self.estimate:
            self.viewer["/meshcat/live/estimate"].set_object(
                g.Sphere(ESTIMATE_SIZE * r), g.MeshLambertMaterial(color=ESTIMATE_COLOR))
        if self.reference:
            self.viewer["/meshcat/live/reference"].set_object(
                g.Sphere(0.25 * r), g.MeshLambertMaterial(color=REFERENCE_COLOR))
        if keep_out is not None:
            # meshcat's cylinders stand along y: the disc's axis is turned onto the normal.
            self.viewer["/meshcat/live/keep_out/disc"].set_object(
                g.Cylinder(0.001, keep_out[2]),
                g.MeshLambertMaterial(color=KEEP_OUT_COLOR, opacity=0.35, transparent=True))
            turn = np.eye(4)
            turn[1:3, 1:3] = [[0.0, -1.0], [1.0, 0.0]]
            self.viewer["/meshcat/live/keep_out/disc"].set_transform(turn)
        self.viz.display(self.q)

    def _on_plate(self, plate: Any, xy: np.ndarray, lift: float) -> np.ndarray:
        """The homogeneous placement of a point ``xy`` on the plate, ``lift`` above it."""
        p = self.sm.params
        out = plate.homogeneous.copy()
        out[:3, 3] = plate.act(np.array([xy[0], xy[1], p.plate_surface_height + lift]))
        return out

    def frame(self, draw: bool = True) -> dict | None:
        """Draw the newest row; returns the plot packet of the rows since the last call.

        None when no row is new, or with ``draw=False`` (no page open: the rows are only
        counted as seen, nothing is computed).
        """
        from stewart.hil.replay import ball_configuration

        log, n = self.log, self.log.n
        if n <= self.seen:
            return None
        if not draw:
            self.seen = n
            return None
        # A ring's row i is at i % capacity (a full log's n never exceeds its capacity).
        k = (n - 1) % log.capacity
        d = log.data
        servo = d["servo_angles"][k]
        if np.all(np.isfinite(servo)):
            fk = self.kin.forward(servo, q_init=self.q, check_limits=False)
            if fk.found:
                self.q = fk.q
        if np.all(np.isfinite(d["measurement"][k])):
            self.ball = d["measurement"][k].copy()
        q = ball_configuration(self.sm, self.q, self.ball, self.data)
        self.viz.display(q)
        self.pin.framesForwardKinematics(self.sm.model, self.data, q)
        plate = self.data.oMf[self.sm.frame_ids["plate"]]
        r = self.sm.params.ball_radius
        estimate = d["estimate"][k]
        if self.estimate and np.all(np.isfinite(estimate[[0, 2]])):
            self.viewer["/meshcat/live/estimate"].set_transform(
                self._on_plate(plate, estimate[[0, 2]], (2.0 + ESTIMATE_SIZE) * r))
        if self.reference and np.all(np.isfinite(d["reference"][k])):
            self.viewer["/meshcat/live/reference"].set_transform(
                self._on_plate(plate, d["reference"][k], 0.25 * r))
        if self.keep_out is not None:
            self.viewer["/meshcat/live/keep_out"].set_transform(
                self._on_plate(plate, np.array(self.keep_out[:2]), 0.0005))
        rows = np.arange(max(self.seen, n - MAX_ROWS_PER_FRAME), n) % log.capacity
        self.seen, self.shown = n, n - 1
        est = d["estimate"][rows]
        packet = {"k": n - 1, "ball": _finite(self.ball), "rows": {
            "t": _finite(d["t"][rows, 0]),
            "mx": _finite(d["measurement"][rows, 0]), "my": _finite(d["measurement"][rows, 1]),
            "ex": _finite(est[:, 0]), "ey": _finite(est[:, 2]),
            "rx": _finite(d["reference"][rows, 0]), "ry": _finite(d["reference"][rows, 1]),
            "alpha": _finite(d["plate_angles"][rows, 0]),
            "beta": _finite(d["plate_angles"][rows, 1]),
            "tick": _finite(d["tick_time"][rows, 0])}}
        return packet


class BroadcastWindow(SceneRecorder):
    """A meshcat window that keeps the scene for new pages and sends it to the open ones.

    ``clients`` are the open pages' websocket handlers. ``set_transform``, 30 of them a
    frame, is packed here (msgpack of the same map, the matrix as 16 doubles) rather than
    by the pure-Python ``umsgpack``: a frame costs about 2 ms of CPU instead of 8. A
    transform equal to the one the node has is not sent again (the base and the servos'
    bodies stand still).
    """

    def __init__(self) -> None:
        super().__init__()
        self.clients: set = set()
        self._heads: dict[str, bytes] = {}

    def _transform(self, path: str, matrix: np.ndarray) -> bytes:
        import umsgpack

        head = self._heads.get(path)
        if head is None:
            head = (b"\x83" + umsgpack.packb("type") + umsgpack.packb("set_transform")
                    + umsgpack.packb("path") + umsgpack.packb(path) + umsgpack.packb("matrix")
                    + b"\xdc\x00\x10")
            self._heads[path] = head
        body = np.empty(16, dtype=[("tag", "u1"), ("value", ">f8")])
        body["tag"] = 0xCB
        body["value"] = np.asarray(matrix, dtype=float).T.ravel()
        return head + body.tobytes()

    def send(self, command: Any) -> None:
        from meshcat.commands import SetTransform
        from meshcat.servers.tree import find_node

        if isinstance(command, SetTransform):
            path = command.path.lower()
            data = self._transform(path, command.matrix)
            node = find_node(self.tree, [p for p in path.split("/") if p])
            if node.transform == data:  # the base and the servos' bodies never move
                return
            node.transform = data
        else:
            import umsgpack

            super().send(command)
            data = umsgpack.packb(command.lower())
        broadcast(self.clients, data, binary=True)


def broadcast(clients: set, message: bytes | str, binary: bool = False) -> None:
    """Send ``message`` to every open page; a page that has gone is dropped, not an error."""
    from tornado.websocket import WebSocketClosedError

    for client in list(clients):
        try:
            sent = client.write_message(message, binary=binary)
        except WebSocketClosedError:
            clients.discard(client)
            continue
        # a page that goes while the message is on its way fails the send's future:
        # retrieve that, so that it is not reported as an error never looked at
        sent.add_done_callback(lambda done: done.cancelled() or done.exception())


def _serve(cfg: dict) -> None:
    """Run the view process's server until its stdin closes."""
    import tempfile

    import tornado.ioloop
    import tornado.web
    import tornado.websocket

    from stewart.hil.liveview_page import page_html
    from stewart.model import build_model
    from stewart.params import load_params
    from stewart.view.scene import import_meshcat

    meshcat = import_meshcat()
    from meshcat.servers.tree import walk

    window = BroadcastWindow()
    clients = window.clients

    class Socket(tornado.websocket.WebSocketHandler):
        def open(self) -> None:
            for node in walk(window.tree):
                for blob in (node.object, *node.properties, node.transform, node.animation):
                    if blob is not None:
                        self.write_message(blob, binary=True)
            clients.add(self)
            scene.seen = 0  # the next frame redraws and sends the recent rows
            try:  # the run may wait for a first page (LiveView.wait_for_page)
                sys.stdout.write("page\n")
                sys.stdout.flush()
            except OSError:
                pass

        def on_close(self) -> None:
            clients.discard(self)

        def on_message(self, message: Any) -> None:  # the page sends nothing
            pass

    class Page(tornado.web.RequestHandler):
        def get(self) -> None:
            self.set_header("Content-Type", "text/html; charset=utf-8")
            self.write(page_html(cfg["labels"], cfg["title"]))

    with tempfile.TemporaryDirectory(prefix="stewart-view-") as tmp:
        path = Path(tmp) / "params.toml"
        path.write_text(cfg["params"], encoding="utf-8")
        sm = build_model(load_params(path))
    log = TickLog.attach(cfg["loop"])
    keep_out = tuple(cfg["keep_out"]) if cfg["keep_out"] else None
    scene = LiveScene(sm, log, window, keep_out, cfg["labels"])

    dist = Path(meshcat.__file__).parent / "viewer" / "dist"
    app = tornado.web.Application([
        (r"/", Page), (r"/ws", Socket),
        (r"/(main\.min\.js)", tornado.web.StaticFileHandler, {"path": str(dist)}),
    ])
    server = app.listen(cfg["port"], address=cfg["host"])
    port = next(iter(server._sockets.values())).getsockname()[1]
    loop = tornado.ioloop.IOLoop.current()

    def tick() -> None:
        packet = scene.frame(draw=bool(clients))
        if packet is not None and clients:
            text = json.dumps(packet)
            broadcast(clients, text)

    timer = tornado.ioloop.PeriodicCallback(tick, 1000.0 / cfg["fps"])
    timer.start()
    stdin = sys.stdin.buffer.raw  # type: ignore[attr-defined]

    def on_stdin(fd: int, events: int) -> None:
        if not os.read(fd, 1 << 16):
            loop.stop()

    loop.add_handler(stdin.fileno(), on_stdin, tornado.ioloop.IOLoop.READ)
    sys.stdout.write(f"ready http://{cfg['host']}:{port}/\n")
    sys.stdout.flush()
    loop.start()
    timer.stop()
    log.release(unlink=False)


def _child_main() -> None:
    """The view process: one JSON configuration line on stdin; ends when stdin closes."""
    import signal

    # Ctrl-C reaches the process group: the run ends this process by closing its stdin.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    try:
        os.nice(VIEW_NICENESS)
    except OSError:
        pass
    line = sys.stdin.buffer.readline()
    if not line:
        return
    _serve(json.loads(line))


if __name__ == "__main__":
    _child_main()
