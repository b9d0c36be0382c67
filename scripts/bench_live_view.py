"""A/B of the live view's cost to the loop: ``stewart bench hil`` with and without ``--view``.

Three variants, run in turns in one invocation (so that each meets the same machine load):

- ``off``: no view;
- ``view``: the view process serves its page, no browser attached (it still reads the log,
  computes the plate's forward kinematics and records the scene 25 times a second);
- ``view+page``: the view with a page open that renders nothing (a websocket client that
  reads every message): the view computes and sends every frame;
- ``view+browser``: the same with headless Chromium showing the page (it renders the scene
  with swiftshader on the CPU, as a browser on the same machine would), at niceness 19.

Each round is one ``bench_hil`` run (the emulator over a pty, the loop here). The script
prints, per variant, the loop's tick time (observer + controller + IK: the ``tick_time``
channel) and the measurement-to-setpoint latency, median and p99 pooled over the rounds,
and the machine with its load. ``python scripts/bench_live_view.py --duration 20 --rounds 2``;
docs/live_view.md has the numbers.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
import urllib.request
from pathlib import Path

import numpy as np

FLAGS = ["--headless", "--no-sandbox", "--disable-gpu", "--use-angle=swiftshader",
         "--enable-unsafe-swiftshader", "--disable-background-networking",
         "--disable-component-update", "--disable-sync", "--no-first-run",
         "--window-size=1000,600"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class _Browser(threading.Thread):
    """Headless Chromium, started before the run (its start-up burst of CPU is not the
    view's cost); opens the page in a new tab (DevTools ``/json/new``) once its port answers.
    """

    def __init__(self, port: int) -> None:
        super().__init__(daemon=True)
        self.port, self.stop = port, threading.Event()
        profile = tempfile.mkdtemp(prefix="stewart-view-browser-")
        self.proc = subprocess.Popen([shutil.which("chromium") or "chromium", *FLAGS,
                                      f"--user-data-dir={profile}",
                                      "--remote-debugging-port=0", "about:blank"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                     text=True, preexec_fn=lambda: os.nice(19))
        self.devtools = ""
        while not self.devtools:
            line = self.proc.stderr.readline()  # type: ignore[union-attr]
            if not line:
                raise OSError("chromium did not start")
            found = re.search(r"DevTools listening on ws://([^/]+)/", line)
            self.devtools = found.group(1) if found else ""
        time.sleep(3.0)

    def run(self) -> None:
        while not self.stop.is_set():
            try:
                with socket.create_connection(("127.0.0.1", self.port), timeout=0.2):
                    break
            except OSError:
                time.sleep(0.2)
        if not self.stop.is_set():
            url = f"http://{self.devtools}/json/new?http://127.0.0.1:{self.port}/"
            urllib.request.urlopen(urllib.request.Request(url, method="PUT"), timeout=30)

    def close(self) -> None:
        self.stop.set()
        self.join(5)
        self.proc.kill()
        self.proc.wait()


#: A page without a browser: reads every message of the view's websocket (the view then
#: draws and sends every frame, as for a browser, but nothing renders them).
_CLIENT = """
import asyncio, socket, sys, time
from tornado.websocket import websocket_connect
port = int(sys.argv[1])
while True:
    try:
        socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
        break
    except OSError:
        time.sleep(0.2)
async def read():
    ws = await websocket_connect(f"ws://127.0.0.1:{port}/ws")
    while await ws.read_message() is not None:
        pass
asyncio.run(read())
"""


class _Client:
    """:data:`_CLIENT` in a process of its own."""

    def __init__(self, port: int) -> None:
        self.proc = subprocess.Popen([sys.executable, "-c", _CLIENT, str(port)])

    def start(self) -> None:
        pass

    def close(self) -> None:
        self.proc.kill()
        self.proc.wait()


def main() -> None:
    from stewart.hil.bench import bench_hil
    from stewart.params import load_params

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per round")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default="reports/bench_live_view")
    args = parser.parse_args()
    params = load_params()
    variants = ["off", "view", "view+page"] + (["view+browser"] if shutil.which("chromium")
                                                else [])
    tick = {v: [] for v in variants}
    latency = {v: [] for v in variants}
    load_before = os.getloadavg()
    for r in range(args.rounds):
        for v in variants:
            port = _free_port() if v != "off" else None
            browser = (_Browser(port) if v == "view+browser" else _Client(port)
                       if v == "view+page" else None)
            if browser is not None:
                browser.start()
            try:
                out = Path(args.out) / f"{v.replace('+', '_')}_{r}"
                summary = bench_hil(params, duration=args.duration, out=out, view=port)
            finally:
                if browser is not None:
                    browser.close()
            if summary["reason"] != "end of run":
                print(f"round {r} {v}: {summary['reason']}", flush=True)
                continue
            data = np.load(out / "bench.npz")
            t = data["tick_time"][np.isfinite(data["tick_time"])] * 1e6
            lat = data["link_latency"]
            lat = lat[np.isfinite(lat) & (data["link_timeout"] < 0.5)] * 1e6
            tick[v].append(t)
            latency[v].append(lat)
            print(f"round {r} {v:13s} tick p99 {np.percentile(t, 99):6.0f} us, latency p99 "
                  f"{np.percentile(lat, 99):6.0f} us, misses {summary['latency']['misses']}",
                  flush=True)
    result = {"machine": {"cpus": os.cpu_count(), "platform": platform.platform(),
                          "python": platform.python_version(), "load_before": load_before,
                          "load_after": os.getloadavg()},
              "duration_s": args.duration, "rounds": args.rounds}
    for v in variants:
        if not tick[v]:
            continue
        t, lat = np.concatenate(tick[v]), np.concatenate(latency[v])
        result[v] = {"tick_median_us": float(np.median(t)),
                     "tick_p99_us": float(np.percentile(t, 99)),
                     "latency_median_us": float(np.median(lat)),
                     "latency_p99_us": float(np.percentile(lat, 99)), "ticks": int(t.size)}
    print(json.dumps(result, indent=2))


if __name__ == "__main__":
    main()
