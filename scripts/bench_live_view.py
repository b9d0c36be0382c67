"""A/B of the live view's cost: ``stewart hil``, ``emulate`` and ``sim`` with and without it.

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

``--target emulate``: the same turns of ``off`` and ``view+page`` for ``stewart emulate
--view`` (its own process, the loop here driving it): the emulator's work per period (physics
step, film reading, the feed's row: its report's ``step_time_us``, p99 per round), its
overruns, and the loop's tick time and latency. ``--target sim``: ``stewart sim``'s run
(``run_simulation``, the full model) unpaced without a view (``off``), paced to real time
without a view (``paced``) and paced with the view and a page (``view+page``): the compute
time of each control tick.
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


def _machine(load_before: tuple[float, ...]) -> dict:
    return {"cpus": os.cpu_count(), "platform": platform.platform(),
            "python": platform.python_version(), "load_before": load_before,
            "load_after": os.getloadavg()}


def _pooled(times: dict[str, list[np.ndarray]]) -> dict:
    """Median, p99 and count per variant of the rounds' times [us], pooled."""
    out = {}
    for v, rounds in times.items():
        if rounds:
            t = np.concatenate(rounds)
            out[v] = {"median_us": float(np.median(t)), "p99_us": float(np.percentile(t, 99)),
                      "n": int(t.size)}
    return out


def _plot(panels: list[tuple[str, dict[str, list[np.ndarray]]]], title: str,
          path: Path) -> Path:
    """Quantile curves (50 .. 99.9 %) per variant, one panel per quantity [us]; a PNG."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    q = np.array([50, 60, 70, 80, 90, 95, 97, 98, 99, 99.5, 99.9])
    fig, axes = plt.subplots(1, len(panels), figsize=(max(7.5, 5 * len(panels)), 3.6),
                             constrained_layout=True, squeeze=False)
    for ax, (label, times) in zip(axes[0], panels, strict=True):
        for v, rounds in times.items():
            if rounds:
                ax.plot(np.arange(q.size), np.percentile(np.concatenate(rounds), q) / 1e3,
                        marker="o", label=v)
        ax.set_xticks(np.arange(q.size), [f"{v:g}" for v in q], fontsize=7)
        ax.set_yscale("log")
        ax.set_xlabel("percentile")
        ax.set_ylabel(f"{label} [ms]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=9)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return path


def _bench_emulate(args: argparse.Namespace) -> None:
    from stewart.hil.bench import start_emulator, stop_emulator
    from stewart.hil.runner import RunSettings, run_hil
    from stewart.params import load_params

    params = load_params()
    variants = ("off", "view+page")
    step_p99: dict[str, list[float]] = {v: [] for v in variants}
    overruns: dict[str, list[int]] = {v: [] for v in variants}
    tick: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    latency: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    load_before = os.getloadavg()
    for r in range(args.rounds):
        for v in variants:
            port = _free_port() if v != "off" else None
            proc, path, report_path = start_emulator(
                extra=["--view", str(port)] if port else None, timeout=120.0)
            client = _Client(port) if port else None
            try:
                result = run_hil(params, RunSettings(port=path, reference="square",
                                                     duration=args.duration, log=None))
            finally:
                if client is not None:
                    client.close()
                report = stop_emulator(proc, report_path)
            step = report.get("step_time_us", {})
            lat = np.asarray(result.link["latency"], float)
            lat = lat[np.isfinite(lat) & (np.asarray(result.link["timeout"]) < 0.5)] * 1e6
            t = np.asarray(result.loop["tick_time"], float)
            tick[v].append(t[np.isfinite(t)] * 1e6)
            latency[v].append(lat)
            step_p99[v].append(step.get("p99", float("nan")))
            overruns[v].append(report.get("counts", {}).get("overruns", -1))
            print(f"round {r} {v:10s} {result.reason}: emulator step p99 "
                  f"{step.get('p99', float('nan')):6.0f} us (median "
                  f"{step.get('median', float('nan')):.0f} us), overruns {overruns[v][-1]}, "
                  f"loop tick p99 {np.percentile(tick[v][-1], 99):6.0f} us, latency p99 "
                  f"{np.percentile(lat, 99):6.0f} us", flush=True)
    machine = _machine(load_before)
    figure = _plot([("loop tick time", tick), ("measurement -> setpoint", latency)],
                   f"stewart hil on stewart emulate with and without --view: {args.rounds} x "
                   f"{args.duration:g} s, load {machine['load_before'][0]:.1f} -> "
                   f"{machine['load_after'][0]:.1f} on {machine['cpus']} CPUs",
                   Path(args.out) / "live_view_cost_emulate.png")
    result = {"machine": machine, "duration_s": args.duration,
              "rounds": args.rounds, "emulator_step_p99_us": step_p99,
              "emulator_overruns": overruns, "loop_tick": _pooled(tick),
              "latency": _pooled(latency), "figure": str(figure)}
    print(json.dumps(result, indent=2))


class _PacedOnly:
    """A feed that records nothing: the run is paced to real time as with a view."""

    def record(self, **values: object) -> None:
        pass


def _bench_sim(args: argparse.Namespace) -> None:
    from stewart.cli.live_view import open_live_view
    from stewart.cli.sim import parse_plate_motion, run_simulation
    from stewart.model import build_model
    from stewart.params import load_params

    params = load_params()
    sm = build_model(params)
    channels = parse_plate_motion("alpha=sin:0.03@0.5,beta=sin:0.03@0.7")
    variants = ("off", "paced", "view+page")
    tick: dict[str, list[np.ndarray]] = {v: [] for v in variants}
    load_before = os.getloadavg()
    for r in range(args.rounds):
        for v in variants:
            feed, client = None, None
            if v == "paced":
                feed = _PacedOnly()
            elif v == "view+page":
                port = _free_port()
                feed = open_live_view(params, port=port, labels={
                    "measurement": "simulated ball", "estimate": None, "reference": None})
                client = _Client(port)
                feed.wait_for_page(60.0)
            began = time.perf_counter()
            try:
                run = run_simulation(sm, channels, args.duration, (0.02, 0.0), feed=feed)
            finally:
                if client is not None:
                    client.close()
                if hasattr(feed, "close"):
                    feed.close()
            wall = time.perf_counter() - began
            t = run.tick_time[1:] * 1e6
            tick[v].append(t)
            print(f"round {r} {v:10s} tick median {np.median(t):6.0f} us, p99 "
                  f"{np.percentile(t, 99):6.0f} us, max {t.max():6.0f} us; "
                  f"{args.duration:g} s simulated in {wall:.2f} s", flush=True)
    machine = _machine(load_before)
    figure = _plot([("compute time per control tick", tick)],
                   f"stewart sim with and without --view: {args.rounds} x {args.duration:g} s "
                   f"simulated, load {machine['load_before'][0]:.1f} -> "
                   f"{machine['load_after'][0]:.1f} on {machine['cpus']} CPUs",
                   Path(args.out) / "live_view_cost_sim.png")
    result = {"machine": machine, "duration_s": args.duration,
              "rounds": args.rounds, "sim_tick": _pooled(tick), "figure": str(figure)}
    print(json.dumps(result, indent=2))


def main() -> None:
    from stewart.hil.bench import bench_hil
    from stewart.params import load_params

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--target", choices=("hil", "emulate", "sim"), default="hil",
                        help="whose view: the loop's (default), the emulator's, the simulator's")
    parser.add_argument("--duration", type=float, default=20.0, help="seconds per round")
    parser.add_argument("--rounds", type=int, default=2)
    parser.add_argument("--out", default="reports/bench_live_view")
    args = parser.parse_args()
    if args.target != "hil":
        (_bench_emulate if args.target == "emulate" else _bench_sim)(args)
        return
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
    result = {"machine": _machine(load_before), "duration_s": args.duration,
              "rounds": args.rounds}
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
