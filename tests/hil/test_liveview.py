"""Tests of the live view (stewart.hil.liveview): its process, its page, and what a browser shows.

The browser test drives headless Chromium over the DevTools protocol (a websocket, with
tornado's client): it opens the page, reads the scene's ball node back through the page's
JavaScript and compares it with the ball the log describes, then moves the ball in the log
and checks that the scene follows.
"""

from __future__ import annotations

import asyncio
import base64
import json
import re
import time
import urllib.request

import numpy as np
import pytest
from browser import BALL_NODE, DevTools, expected_ball, page_target, scene_pixels, start_chromium

from stewart import geometry as geo
from stewart.control.ticklog import TickLog
from stewart.exceptions import InputError
from stewart.hil.liveview import LiveView
from stewart.kinematics.analytic import analytic_ik


def _record(log: TickLog, servo: np.ndarray, ball: tuple[float, float], rows: int) -> None:
    for _ in range(rows):
        k = log.n
        log.record(t=k * 0.005, measurement=ball, valid=1.0,
                   estimate=[ball[0] + 0.002, 0.0, ball[1], 0.0], reference=[0.0, 0.0],
                   plate_angles=[0.1, 0.0], servo_angles=servo, tick_time=3e-4)


@pytest.fixture
def tilted(params):
    pose = geo.home_pose(params).copy()
    pose[3] = 0.1
    return analytic_ik(params, pose[None]).servo_angles[0]


@pytest.fixture
def view(params, tilted):
    log = TickLog(4000, shared=True)
    _record(log, tilted, (0.03, -0.02), 50)
    live = LiveView(params, log, keep_out=(0.0, 0.0, 0.05))
    yield live, log
    live.close()
    log.release()


# ---------------------------------------------------------------------------- no browser
def test_bad_settings_are_refused(params):
    log = TickLog(10, shared=True)
    try:
        with pytest.raises(InputError, match="fps"):
            LiveView(params, log, fps=0)
        with pytest.raises(InputError, match="port"):
            LiveView(params, log, port=70000)
    finally:
        log.release()
    with pytest.raises(InputError, match="shared memory"):
        LiveView(params, TickLog(10))


def test_view_serves_the_page_the_script_and_the_scene(view):
    live, _ = view
    html = urllib.request.urlopen(live.url, timeout=10).read().decode()
    assert "new MeshCat.Viewer" in html and 'src="main.min.js"' in html
    js = urllib.request.urlopen(live.url + "main.min.js", timeout=10).read()
    assert len(js) > 500_000

    async def read() -> tuple[int, dict]:
        from tornado.websocket import websocket_connect

        ws = await asyncio.wait_for(websocket_connect(live.url.replace("http", "ws") + "ws"),
                                    10)
        binary, deadline = 0, time.monotonic() + 20
        while time.monotonic() < deadline:
            message = await asyncio.wait_for(ws.read_message(), 10)
            if isinstance(message, bytes):
                binary += 1
            else:
                ws.close()
                return binary, json.loads(message)
        raise AssertionError("no plot packet")

    binary, packet = asyncio.run(read())
    assert binary > 20  # the whole scene first, then the frame
    assert packet["k"] == 49
    assert packet["ball"] == [0.03, -0.02]
    assert len(packet["rows"]["t"]) == 50
    assert packet["rows"]["ex"][0] == pytest.approx(0.032)


# ---------------------------------------------------------------------------- browser
@pytest.mark.browser
def test_browser_shows_the_ball_where_the_log_says(view, stewart, kin, tilted, tmp_path,
                                                   chromium):
    live, log = view
    browser, address = start_chromium(chromium, tmp_path / "profile")
    try:
        target = page_target(address)

        async def drive() -> tuple[list, list, bytes]:
            from tornado.websocket import websocket_connect

            tools = DevTools(await websocket_connect(target["webSocketDebuggerUrl"],
                                                     max_message_size=1 << 26))
            await tools.call("Page.enable")
            await tools.call("Page.navigate", url=live.url)
            await tools.wait_for("window.liveView && window.liveView.packets > 0")
            node = json.dumps(BALL_NODE)
            first = await tools.wait_for(f"window.liveView.node({node})")
            _record(log, tilted, (-0.04, 0.035), 20)   # the ball moves in the log
            await tools.wait_for("window.liveView.last.k >= 69")
            await asyncio.sleep(0.5)
            second = await tools.evaluate(f"window.liveView.node({node})")
            shot = await tools.call("Page.captureScreenshot", format="png")
            return first, second, base64.b64decode(shot["data"])

        first, second, png = asyncio.run(drive())
    finally:
        browser.kill()
        browser.wait()
    # three.js matrices are column-major: the translation is entries 12..14.
    np.testing.assert_allclose(first[12:15], expected_ball(stewart, kin, tilted, (0.03, -0.02)),
                               atol=1e-5)
    np.testing.assert_allclose(second[12:15],
                               expected_ball(stewart, kin, tilted, (-0.04, 0.035)), atol=1e-5)
    (tmp_path / "live.png").write_bytes(png)
    plate, ball = scene_pixels(png)
    assert plate > 5000  # the plate is drawn
    assert ball > 300   # and the ball


def test_run_settings_and_cli_check_the_view_port(capsys):
    from stewart.cli import main
    from stewart.hil.runner import RunSettings

    with pytest.raises(InputError, match="view"):
        RunSettings(port="x", view=70000)
    assert RunSettings(port="x", view=0).view == 0
    assert main(["hil", "--port", "loop://", "--view", "70000", "--no-log"]) == 2
    assert "view = 70000" in capsys.readouterr().err


def test_hil_run_with_the_view_on_the_emulator(params, capsys):
    """A short `stewart hil` run with the view: the page is served during the run."""
    import threading

    from stewart.hil.bench import start_emulator, stop_emulator
    from stewart.hil.runner import RunSettings, run_hil

    proc, path, report = start_emulator()
    pages: list[str] = []

    def fetch() -> None:  # reads the URL the run prints, then the page, while it runs
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and not pages:
            found = re.search(r"live view: (http://\S+)", capsys.readouterr().err)
            if found:
                pages.append(urllib.request.urlopen(found.group(1), timeout=10).read().decode())
            time.sleep(0.1)

    try:
        import sys

        reader = threading.Thread(target=fetch, daemon=True)
        reader.start()
        result = run_hil(params, RunSettings(port=path, duration=3.0, log=None, view=0),
                         status=sys.stderr)
        reader.join(10)
    finally:
        stop_emulator(proc, report)
    assert result.ok, result.reason
    assert pages and "new MeshCat.Viewer" in pages[0]


def test_a_page_that_has_gone_is_dropped_not_an_error():
    from concurrent.futures import Future

    from tornado.websocket import WebSocketClosedError

    from stewart.hil.liveview import broadcast

    class Page:
        def __init__(self, gone: bool) -> None:
            self.gone, self.got = gone, []

        def write_message(self, message, binary=False):
            if self.gone:
                raise WebSocketClosedError()
            self.got.append(message)
            sent = Future()
            sent.set_exception(WebSocketClosedError())  # it went while the frame was sent
            return sent

    here, gone = Page(False), Page(True)
    clients = {here, gone}
    broadcast(clients, "rows")
    assert clients == {here} and here.got == ["rows"]
