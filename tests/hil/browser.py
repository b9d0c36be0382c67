"""Helpers of the live view's browser tests: headless Chromium over the DevTools protocol
(a websocket, with tornado's client; no Playwright needed), and where the scene's ball
node should be.
"""

from __future__ import annotations

import asyncio
import json
import re
import subprocess
import time
import urllib.request

import numpy as np

from stewart.hil.replay import ball_configuration

CHROMIUM_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader", "--disable-background-networking",
    "--disable-component-update", "--disable-sync", "--no-first-run",
    "--window-size=1000,600",
]
BALL_NODE = ["meshcat", "pinocchio", "visuals", "ball_0"]


def expected_ball(sm, kin, servo: np.ndarray, ball: tuple[float, float]) -> np.ndarray:
    """Where the scene's ball node should be: its visual placement in the base frame."""
    import pinocchio as pin

    fk = kin.forward(servo, check_limits=False)
    q = ball_configuration(sm, fk.q, np.array(ball))
    data, gdata = sm.model.createData(), sm.visual_model.createData()
    pin.forwardKinematics(sm.model, data, q)
    pin.updateGeometryPlacements(sm.model, data, sm.visual_model, gdata)
    gid = sm.visual_model.getGeometryId("ball_0")
    return gdata.oMg[gid].translation.copy()


class DevTools:
    """A minimal DevTools-protocol client of one Chromium page."""

    def __init__(self, ws) -> None:
        self.ws, self.next_id = ws, 0

    async def call(self, method: str, **params) -> dict:
        self.next_id += 1
        await self.ws.write_message(json.dumps({"id": self.next_id, "method": method,
                                                "params": params}))
        while True:
            reply = json.loads(await asyncio.wait_for(self.ws.read_message(), 60))
            if reply.get("id") == self.next_id:
                if "error" in reply:
                    raise AssertionError(f"{method}: {reply['error']}")
                return reply["result"]

    async def evaluate(self, expression: str):
        result = await self.call("Runtime.evaluate", expression=expression,
                                 returnByValue=True)
        return result["result"].get("value")

    async def wait_for(self, expression: str, timeout: float = 60.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            value = await self.evaluate(expression)
            if value:
                return value
            await asyncio.sleep(0.2)
        raise AssertionError(f"timed out waiting for {expression}")


def start_chromium(chromium, profile) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([chromium, *CHROMIUM_FLAGS, f"--user-data-dir={profile}",
                             "--remote-debugging-port=0", "about:blank"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline:
        line = proc.stderr.readline()
        found = re.search(r"DevTools listening on ws://([^/]+)/", line)
        if found:
            return proc, found.group(1)
        if not line and proc.poll() is not None:
            break
    proc.kill()
    raise AssertionError("chromium did not start its DevTools server")


def page_target(address: str) -> dict:
    """The DevTools target of the browser's first page."""
    pages = json.loads(urllib.request.urlopen(f"http://{address}/json/list", timeout=10).read())
    return next(p for p in pages if p["type"] == "page")


def scene_pixels(png: bytes) -> tuple[int, int]:
    """Strongly coloured pixels in the scene's half of a screenshot: (plate green, ball red)."""
    import io

    from matplotlib.colors import rgb_to_hsv
    from PIL import Image

    rgb = np.asarray(Image.open(io.BytesIO(png)).convert("RGB"), dtype=float) / 255.0
    hsv = rgb_to_hsv(rgb[:, : rgb.shape[1] // 2])
    hue, strong = hsv[..., 0] * 360.0, (hsv[..., 1] > 0.5) & (hsv[..., 2] > 0.25)
    return (int(np.sum(strong & (hue > 110) & (hue < 165))),
            int(np.sum(strong & ((hue < 12) | (hue > 348)))))
