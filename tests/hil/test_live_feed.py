"""Tests of the live view of runs without a loop log (stewart.hil.live_feed): the feed's
ring, ``stewart emulate --view`` and ``stewart sim --view``, the last two in headless
Chromium (the scene's ball node where the run says the ball is, and a screenshot of it).
"""

from __future__ import annotations

import asyncio
import base64
import csv
import json
import re
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from browser import BALL_NODE, DevTools, expected_ball, page_target, scene_pixels, start_chromium

from stewart import geometry as geo
from stewart.exceptions import InputError
from stewart.hil.live_feed import LiveFeed
from stewart.kinematics.analytic import analytic_ik


async def _packet(url: str, after: int = -1) -> dict:
    """The first plot packet the view sends a new client (with ``k > after``)."""
    from tornado.websocket import websocket_connect

    ws = await asyncio.wait_for(websocket_connect(url.replace("http", "ws") + "ws"), 10)
    deadline = time.monotonic() + 30
    try:
        while time.monotonic() < deadline:
            message = await asyncio.wait_for(ws.read_message(), 10)
            if isinstance(message, str) and json.loads(message)["k"] > after:
                return json.loads(message)
    finally:
        ws.close()
    raise AssertionError("no plot packet")


def test_a_feed_is_a_ring_and_its_page_names_its_lines(params):
    with pytest.raises(InputError, match="rows"):
        LiveFeed(params, rows=10)
    feed = LiveFeed(params, rows=1000, title="a ring",
                    labels={"measurement": "true ball", "estimate": None, "reference": None})
    try:
        home = analytic_ik(params, geo.home_pose(params)[None]).servo_angles[0]
        for i in range(1500):  # half as many again as the ring holds
            feed.record(t=i * 0.005, measurement=[1e-5 * i, -0.01], servo_angles=home,
                        plate_angles=[0.0, 0.0], tick_time=1e-4)
        page = urllib.request.urlopen(feed.url, timeout=10).read().decode()
        packet = asyncio.run(_packet(feed.url))
    finally:
        feed.close()
    assert "<title>a ring</title>" in page
    assert '"measurement": "true ball", "estimate": null' in page
    assert packet["k"] == 1499 and packet["ball"] == pytest.approx([0.01499, -0.01])
    t = np.array(packet["rows"]["t"])
    np.testing.assert_allclose(t, np.arange(1100, 1500) * 0.005)  # the newest rows, in order
    assert packet["rows"]["ex"] == [None] * 400  # a channel not recorded: no values


def test_emulate_checks_its_view_port(capsys):
    from stewart.cli import main

    assert main(["emulate", "--pty", "--view", "70000", "--duration", "0.1"]) == 2
    assert "--view = 70000" in capsys.readouterr().err


def _lines(proc: subprocess.Popen, count: int, timeout: float = 120.0) -> list[str]:
    """The first ``count`` lines of a process's standard output (read by a thread: a
    buffered reader may hold several lines that ``select`` no longer sees)."""
    import queue
    import threading

    lines: queue.Queue = queue.Queue()
    threading.Thread(target=lambda: [lines.put(line) for line in iter(
        proc.stdout.readline, "")], daemon=True).start()
    out, deadline = [], time.monotonic() + timeout
    while len(out) < count and time.monotonic() < deadline:
        try:
            out.append(lines.get(timeout=1.0))
        except queue.Empty:
            if proc.poll() is not None:
                break
    return out


def _view_url(lines: list[str]) -> str:
    found = [re.search(r"live view: (http://\S+)", line) for line in lines]
    urls = [f.group(1) for f in found if f]
    assert urls, lines
    return urls[0]


async def _show(target: dict, url: str, done: str) -> tuple[dict, list, bytes]:
    """Open ``url`` in the page; once ``done`` holds, the last packet, ball node, screenshot."""
    from tornado.websocket import websocket_connect

    tools = DevTools(await websocket_connect(target["webSocketDebuggerUrl"],
                                             max_message_size=1 << 26))
    await tools.call("Page.enable")
    await tools.call("Page.navigate", url=url)
    await tools.wait_for("window.liveView && window.liveView.packets > 0")
    await tools.wait_for(done, 90)
    await asyncio.sleep(0.5)
    last = await tools.evaluate("window.liveView.last")
    node = await tools.evaluate(f"window.liveView.node({json.dumps(BALL_NODE)})")
    shot = await tools.call("Page.captureScreenshot", format="png")
    return last, node, base64.b64decode(shot["data"])


def test_emulate_view_shows_the_true_ball_and_what_it_sends_during_a_run(params):
    """``stewart hil`` balances the ball on ``stewart emulate --view``: the page's rows move
    with the true ball, and without noise the measurement sent is the true ball."""
    import threading

    from stewart.hil.bench import start_emulator, stop_emulator
    from stewart.hil.runner import RunSettings, run_hil

    proc, path, report_path = start_emulator(extra=["--view", "--ball", "0.03,-0.02"],
                                             timeout=120.0)
    results = []
    try:
        url = _view_url(_lines(proc, 1))
        loop = threading.Thread(target=lambda: results.append(run_hil(
            params, RunSettings(port=path, duration=4.0, log=None))))
        loop.start()
        time.sleep(3.0)
        packet = asyncio.run(_packet(url))
        loop.join(60)
    finally:
        report = stop_emulator(proc, report_path)
    assert results and results[0].ok, results
    rows = packet["rows"]
    true = np.array([rows["mx"], rows["my"]], dtype=float).T
    sent = np.array([rows["ex"], rows["ey"]], dtype=float).T
    both = np.isfinite(true).all(axis=1) & np.isfinite(sent).all(axis=1)
    assert both.sum() > 200
    np.testing.assert_allclose(sent[both], true[both], atol=1e-12)
    assert np.ptp(true[both, 0]) > 1e-3  # the ball moved towards the centre meanwhile
    assert rows["rx"] == [None] * len(rows["rx"])  # the emulator knows no reference
    assert report["step_time_us"]["n"] > 600


@pytest.mark.browser
def test_emulate_view_shows_the_true_ball(stewart, kin, params, tmp_path, chromium):
    """Nobody drives the emulator: the plate rests at home and a hand holds the ball."""
    emulate = subprocess.Popen(
        [sys.executable, "-m", "stewart", "emulate", "--pty", "--view", "--ball", "0.03,-0.02",
         "--duration", "120", "--report", str(tmp_path / "report.json")],
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    browser = None
    try:
        url = _view_url(_lines(emulate, 2))
        browser, address = start_chromium(chromium, tmp_path / "profile")
        last, node, png = asyncio.run(_show(page_target(address), url,
                                            "window.liveView.last.k > 50"))
    finally:
        if browser is not None:
            browser.kill()
            browser.wait()
        emulate.terminate()
        emulate.wait(30)
    report = json.loads((tmp_path / "report.json").read_text())
    assert last["ball"] == pytest.approx([0.03, -0.02], abs=1e-12) == report["ball"]
    home = analytic_ik(params, geo.home_pose(params)[None]).servo_angles[0]
    np.testing.assert_allclose(node[12:15], expected_ball(stewart, kin, home, (0.03, -0.02)),
                               atol=1e-5)
    (tmp_path / "emulate.png").write_bytes(png)
    plate, ball = scene_pixels(png)
    assert plate > 5000 and ball > 300
    assert report["step_time_us"]["n"] > 50


@pytest.mark.browser
def test_sim_view_shows_the_simulated_ball_paced_to_real_time(stewart, kin, tmp_path,
                                                              chromium):
    out = tmp_path / "run.csv"
    sim = subprocess.Popen(
        [sys.executable, "-m", "stewart", "sim", "--plate-motion", "beta=sin:0.03@1", "--ball",
         "0.02,0.01", "--duration", "1.5", "--out", str(out), "--plot",
         str(tmp_path / "ball.png"), "--html", str(tmp_path / "replay.html"), "--view",
         "--view-wait", "120"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    browser = None
    try:
        url = _view_url(_lines(sim, 2))
        browser, address = start_chromium(chromium, tmp_path / "profile")
        opened = time.monotonic()
        last, node, png = asyncio.run(_show(
            page_target(address), url,
            "document.getElementById('status').textContent.indexOf('ended') >= 0"))
        shown = time.monotonic() - opened
        sim.wait(120)
        stderr = sim.stderr.read()
    finally:
        if browser is not None:
            browser.kill()
            browser.wait()
        if sim.poll() is None:
            sim.kill()
    assert sim.returncode == 0, stderr
    assert shown >= 1.5  # paced: the 1.5 s run took at least 1.5 s on the page
    with out.open() as f:
        rows = list(csv.DictReader(line for line in f if not line.startswith("#")))
    row = rows[last["k"]]  # the frame the page shows last
    servo = np.array([float(row[f"servo_{i}"]) for i in range(1, 7)])
    ball = (float(row["ball_x"]), float(row["ball_y"]))
    assert last["ball"] == pytest.approx(ball, abs=1e-12)
    assert last["k"] > 0.8 * (len(rows) - 1)  # the page followed the run to near its end
    assert abs(ball[0] - 0.02) > 5e-4  # the ball rolled on the rocking plate
    np.testing.assert_allclose(node[12:15], expected_ball(stewart, kin, servo, ball), atol=1e-5)
    (tmp_path / "sim.png").write_bytes(png)
    plate, red = scene_pixels(png)
    assert plate > 5000 and red > 300
