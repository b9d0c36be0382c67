"""``stewart bench hil``: latency of the hardware loop against the emulator over a pty.

The emulator runs as its own process (``stewart emulate --pty``, as on a second machine
it would be the firmware); ``stewart hil``'s loop runs here. Reported: the time from a
measurement received (the read that completed it) to its setpoint written (median, p99,
max), the ticks later than the deadline, timeouts and stale measurements, and the
emulator's own view (measurement written -> answering setpoint received, and measurements
left unanswered until the next one). Writes ``latency.png`` and ``summary.json``.
"""

from __future__ import annotations

import json
import os
import platform
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from stewart.exceptions import InputError, plain
from stewart.hil.runner import RunSettings, run_hil
from stewart.params import PlatformParams


def start_emulator(params_path: str | None = None, extra: list[str] | None = None,
                   timeout: float = 30.0) -> tuple[subprocess.Popen, str, Path]:
    """Start ``stewart emulate --pty`` as a subprocess; returns (process, pty path, report)."""
    report = Path(tempfile.mkdtemp(prefix="stewart-emu-")) / "report.json"
    cmd = [sys.executable, "-m", "stewart.cli.app", "emulate", "--pty", "--report",
           str(report), *(["--params", params_path] if params_path else []), *(extra or [])]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + timeout
    line = ""
    while time.monotonic() < deadline:
        line = proc.stdout.readline()  # type: ignore[union-attr]
        if line.startswith("PTY ") or not line:
            break
    if not line.startswith("PTY "):
        proc.kill()
        raise InputError(f"the emulator did not start: {proc.stderr.read()[-500:]}")  # type: ignore[union-attr]
    return proc, line.split(None, 1)[1].strip(), report


def stop_emulator(proc: subprocess.Popen, report: Path, timeout: float = 10.0) -> dict:
    """SIGTERM the emulator, wait, return its report (empty dict if none)."""
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
    try:
        proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait()
    try:
        return json.loads(report.read_text())
    except (OSError, ValueError):
        return {}


def _figure(latency_us: np.ndarray, deadline_us: float, path: Path, title: str) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(8, 4.5), constrained_layout=True)
    top = max(float(latency_us.max()), deadline_us) * 1.05
    ax.hist(latency_us, bins=np.linspace(0, top, 200), histtype="stepfilled", alpha=0.7)
    for q, style in ((50, "-"), (99, "--")):
        v = float(np.percentile(latency_us, q))
        ax.axvline(v, color="k", ls=style, lw=1, label=f"p{q} {v:.0f} us")
    ax.axvline(deadline_us, color="r", lw=1, label=f"deadline {deadline_us:.0f} us")
    ax.set_yscale("log")
    ax.set_xlabel("measurement received -> setpoint written [us]")
    ax.set_ylabel("ticks")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=8)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=100)
    plt.close(fig)
    return path


def bench_hil(params: PlatformParams, params_path: str | None = None, duration: float = 60.0,
              controller: str = "offset-free-mpc", reference: str = "square",
              delay_compensation: bool = False, model: str = "reduced",
              out: Path = Path("reports/bench_hil"), deadline: float = 0.004,
              realtime: int = 0, busy_wait: bool = False, observer: str = "kf",
              view: int | None = None) -> dict:
    """Run the benchmark (see the module docstring); returns the summary (also written).

    ``view``: serve the live view on this port during the run (0: any free port).
    """
    if not 1.0 <= duration <= 3600.0:
        raise InputError(f"duration = {plain(duration)} s: allowed [1, 3600] s")
    load_before = list(os.getloadavg())  # a busy machine shows in the tail latencies
    extra = ["--model", model] + (["--realtime", str(realtime)] if realtime else [])
    proc, path, report_path = start_emulator(params_path, extra)
    try:
        result = run_hil(params, RunSettings(
            port=path, controller=controller, observer=observer, reference=reference,
            duration=duration,
            delay_compensation=delay_compensation, log=out / "bench.tlog", deadline=deadline,
            realtime=realtime, busy_wait=busy_wait, view=view),
            progress=True)
    finally:
        emu = stop_emulator(proc, report_path)
    lat = result.link["latency"]
    ok = np.isfinite(lat) & (result.link["timeout"] < 0.5)
    us = lat[ok] * 1e6
    period = np.diff(result.link["arrival"][ok]) * 1e3
    summary = {
        "duration_s": duration, "controller": controller, "observer": observer,
        "reference": reference,
        "delay_compensation": delay_compensation, "emulator_model": model,
        "ticks": int(ok.sum()), "deadline_ms": deadline * 1e3,
        "latency": result.summary["latency"], "stale": result.summary["stale"],
        "reason": result.reason, "realtime": result.summary["realtime"],
        "busy_wait": busy_wait, "view": view is not None,
        "arrival_period_ms": {"median": float(np.median(period)),
                              "p99": float(np.percentile(period, 99)),
                              "max": float(period.max())} if period.size else {},
        "loop_tick_us": {k: float(np.percentile(result.loop["tick_time"] * 1e6, q))
                         for k, q in (("median", 50), ("p99", 99), ("max", 100))},
        "emulator_answer_time_us": emu.get("answer_time_us", {}),
        "emulator_unanswered": emu.get("counts", {}).get("unanswered"),
        "emulator_overruns": emu.get("counts", {}).get("overruns"),
        "unsafe_total": emu.get("unsafe_total"),
        "machine": {"python": platform.python_version(), "cpus": os.cpu_count(),
                    "platform": platform.platform(), "load_before": load_before,
                    "load_after": list(os.getloadavg())},
    }
    summary["figure"] = str(_figure(us, deadline * 1e6, out / "latency.png",
                                    f"stewart hil vs emulator over a pty, {duration:g} s, "
                                    f"{controller}, {observer}"
                                    + (", delay compensation" if delay_compensation else "")
                                    + (f", SCHED_FIFO {realtime}" if realtime else "")
                                    + (", busy wait" if busy_wait else "")))
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary
