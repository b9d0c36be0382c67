"""The crash-surviving log of a run: a writer outside the control loop's thread.

The loop and the plant record into preallocated :class:`~stewart.control.ticklog.TickLog` arrays (no
I/O in the tick). :class:`ChunkedLogWriter` appends the rows recorded since its last chunk
to a ``.tlog`` file (format: :func:`stewart.control.ticklog.read_chunked_log`) every ``interval``:

- **process mode** (all sources in shared memory, ``TickLog(shared=True)``, as ``stewart
  hil`` uses): the writer is another process (``python -m stewart.hil.logwriter``). It never
  takes the loop's GIL, so it cannot hold the loop up (a low-priority thread holding the
  GIL while descheduled would stall a real-time loop for milliseconds), and it outlives
  the loop's process: if that dies, even by ``kill -9``, the writer notices (its stdin
  closes), writes every row recorded up to the end, marks the log and exits.
- **thread mode** (ordinary logs): a thread of this process; after a kill the file is
  readable up to its last chunk.

The writer process also prints the live status line (:class:`StatusLine`), from the same
shared arrays; it can run without a file (``path=None``) for the status alone.
"""

from __future__ import annotations

import json
import os
import select
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path
from typing import TextIO

import numpy as np

from stewart.control.ticklog import CHUNKED_MAGIC, TickLog, rows_block, write_block


class StatusLine:
    """The live status of a run from its logs: rate, tick time, misses, ball, offset, state.

    Args:
        loop_log: the loop's log; link_log: the link's (``stewart.hil.plant.LINK_CHANNELS``).
        deadline: a tick later than this is a miss [s].
        stream: where to print (a terminal gets one line rewritten in place).
    """

    def __init__(self, loop_log: TickLog, link_log: TickLog, deadline: float,
                 stream: TextIO, interval: float = 0.5) -> None:
        self.loop_log, self.link_log, self.deadline = loop_log, link_log, deadline
        self.stream, self.interval = stream, interval
        self.tty = bool(getattr(stream, "isatty", lambda: False)())
        self._seen, self._last = 0, time.perf_counter()
        self.misses = self.timeouts = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()

    def line(self) -> str:
        """The status over the rows since the last call."""
        from stewart.hil.failsafe import State

        link = self.link_log
        n, now = link.n, time.perf_counter()
        rate = (n - self._seen) / max(now - self._last, 1e-9)
        window = slice(self._seen, n)
        self._seen, self._last = n, now
        lat = link.data["latency"][window, 0]
        lat = lat[np.isfinite(lat)] * 1e6
        self.misses += int(np.sum(lat > self.deadline * 1e6))
        self.timeouts += int(np.nansum(link.data["timeout"][window, 0]))
        k = self.loop_log.n - 1
        ball = self.loop_log.data["measurement"][k] * 1e3 if k >= 0 else np.zeros(2)
        dist = self.loop_log.data["disturbance"][k] if k >= 0 else np.zeros(2)
        code = link.data["state"][n - 1, 0] if n else 0
        state = State(int(code)).name if np.isfinite(code) else "-"
        tick = f"{np.median(lat):5.0f}/{lat.max():5.0f} us" if lat.size else "    -/    - us"
        return (f"{rate:5.0f} Hz  tick med/max {tick}  misses {self.misses} timeouts "
                f"{self.timeouts}  ball ({ball[0]:+6.1f}, {ball[1]:+6.1f}) mm  offset "
                f"({np.degrees(dist[0]):+5.2f}, {np.degrees(dist[1]):+5.2f}) deg  {state}")

    def emit(self) -> None:
        text = self.line()
        self.stream.write(("\r" + text + "\x1b[K") if self.tty else text + "\n")
        self.stream.flush()

    def start(self) -> StatusLine:
        """Print from a thread of this process (when there is no writer process)."""
        def run() -> None:
            while not self._stop.wait(self.interval):
                self.emit()

        self._thread = threading.Thread(target=run, name="hil-status", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(2.0)
        if self.tty:
            self.stream.write("\n")


class _ChunkFile:
    """The ``.tlog`` file and how far each source has been written (None: no file)."""

    def __init__(self, path: Path | None, sources: dict[str, TickLog], meta: dict) -> None:
        self.sources = sources
        self.rows = {name: 0 for name in sources}
        self.statuses = {name: 0 for name in sources}
        self.chunks = 0
        self.file = None
        if path is None:
            return
        path.parent.mkdir(parents=True, exist_ok=True)
        self.file = open(path, "wb")
        self.file.write(CHUNKED_MAGIC)
        write_block(self.file, {"meta": meta})
        self.file.flush()

    def flush(self) -> None:
        if self.file is None:
            return
        for name, log in self.sources.items():
            n, start = log.n, self.rows[name]
            if n > start:
                write_block(self.file, *rows_block(name, log, start, n))
                self.rows[name] = n
                self.chunks += 1
            count = log.status_count
            if count > self.statuses[name]:
                new = (log.shared_statuses(self.statuses[name]) if log._shm is not None
                       else log.statuses[self.statuses[name]:count])
                write_block(self.file, {"statuses": [[name, int(k), str(t)] for k, t in new]})
                self.statuses[name] = count
        self.file.flush()

    def finish(self, meta: dict | None) -> None:
        if self.file is None or self.file.closed:
            return
        self.flush()
        if meta:
            write_block(self.file, {"meta": meta})
        self.file.flush()
        os.fsync(self.file.fileno())
        self.file.close()


_DIED = {"ended": "the run's process died; rows up to its last tick are kept"}


def _child_main() -> None:
    """The writer process (``python -m stewart.hil.logwriter``), driven over its stdin and stdout.

    stdin: one JSON line with the configuration, later one with ``{"close": meta}``; end of
    file means the run's process died. stdout: ``ready`` and ``done`` lines.
    """
    # Ctrl-C reaches the whole process group: the run handles it, and this process ends
    # after the run has told it to (or has died), with the log complete.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_IGN)
    stdin = sys.stdin.buffer.raw  # type: ignore[attr-defined]
    buf = b""
    while b"\n" not in buf:
        chunk = os.read(stdin.fileno(), 1 << 16)
        if not chunk:
            return
        buf += chunk
    line, _, buf = buf.partition(b"\n")
    cfg = json.loads(line)
    sources = {name: TickLog.attach(layout) for name, layout in cfg["layouts"].items()}
    out = _ChunkFile(Path(cfg["path"]) if cfg["path"] else None, sources, cfg["meta"])
    status = (StatusLine(sources["loop"], sources["link"], cfg["status"], sys.stderr)
              if cfg["status"] is not None else None)
    bar = None
    if cfg["progress"]:
        from tqdm import tqdm

        bar = tqdm(total=cfg["progress"], unit="tick", desc="hil", leave=False)
    sys.stdout.write("ready\n")
    sys.stdout.flush()
    final: dict | None = None
    next_status = time.perf_counter() + 0.5
    while final is None:
        if status is not None and time.perf_counter() >= next_status:
            status.emit()
            next_status += 0.5
        if bar is not None:
            bar.update(sources["loop"].n - bar.n)
        if b"\n" not in buf:
            ready, _, _ = select.select([stdin.fileno()], [], [], cfg["interval"])
            if ready:
                chunk = os.read(stdin.fileno(), 1 << 16)
                if not chunk:
                    final = _DIED
                buf += chunk
        if b"\n" in buf:
            final = json.loads(buf.partition(b"\n")[0])["close"] or {}
        out.flush()
    out.finish(final)
    if bar is not None:
        bar.close()
    if status is not None and status.tty:
        sys.stderr.write("\n")
    for log in sources.values():
        log.release(unlink=False)
    try:
        sys.stdout.write("done\n")
        sys.stdout.flush()
    except OSError:
        pass


class ChunkedLogWriter:
    """Appends :class:`TickLog` rows to a ``.tlog`` file while a run goes on.

    Args:
        path: the file (parents created).
        sources: name -> log; "loop"'s channels keep their names in the file, the others
            read back as ``<source>_<channel>``. All in shared memory: process mode.
        meta: JSON-serialisable run description, written first.
        interval: seconds between chunks.
        status: print the live status line to stderr from the writer process, with this
            deadline [s] (process mode only; the sources must be "loop" and "link").
        progress: show a tqdm bar of the "loop" source's rows up to this total.
    """

    def __init__(self, path: str | Path | None, sources: dict[str, TickLog],
                 meta: dict | None = None, interval: float = 0.25,
                 status: float | None = None, progress: int | None = None) -> None:
        self.path = Path(path) if path is not None else None
        self.sources = dict(sources)
        self.process_mode = all(log._shm is not None for log in self.sources.values())
        self._closed = False
        if self.process_mode:
            # A plain subprocess, not multiprocessing: nothing of the caller's main module
            # is imported again, and it outlives a kill -9 of this process.
            self._proc = subprocess.Popen([sys.executable, "-m", "stewart.hil.logwriter"],
                                          stdin=subprocess.PIPE, stdout=subprocess.PIPE)
            cfg = {"path": str(self.path) if self.path else None,
                   "layouts": {k: v.layout() for k, v in self.sources.items()},
                   "meta": meta or {}, "interval": interval, "status": status,
                   "progress": progress}
            self._proc.stdin.write(json.dumps(cfg).encode() + b"\n")  # type: ignore[union-attr]
            self._proc.stdin.flush()  # type: ignore[union-attr]
            ready, _, _ = select.select([self._proc.stdout], [], [], 30.0)
            if not ready or self._proc.stdout.readline().strip() != b"ready":  # type: ignore[union-attr]
                self._proc.kill()
                raise OSError(f"the log writer process for {self.path} did not start")
        else:
            if self.path is None:
                raise ValueError("ChunkedLogWriter: a path is needed without shared logs")
            self._file = _ChunkFile(self.path, self.sources, meta or {})
            self._lock = threading.Lock()
            self._stop = threading.Event()
            self.interval = interval
            self._thread = threading.Thread(target=self._run, name="tlog-writer",
                                            daemon=True)
            self._thread.start()

    def _run(self) -> None:
        while not self._stop.wait(self.interval):
            with self._lock:
                self._file.flush()

    def close(self, meta: dict | None = None) -> Path | None:
        """Write the last rows and ``meta``, fsync, close; returns the path (idempotent)."""
        if self._closed:
            return self.path
        self._closed = True
        if self.process_mode:
            try:
                self._proc.stdin.write(json.dumps({"close": meta or {}}).encode() + b"\n")  # type: ignore[union-attr]
                self._proc.stdin.close()  # type: ignore[union-attr]
                self._proc.wait(30.0)
            except (OSError, ValueError, subprocess.TimeoutExpired):
                self._proc.kill()
            finally:
                if self._proc.stdout is not None:
                    self._proc.stdout.close()
        else:
            self._stop.set()
            self._thread.join(5.0)
            with self._lock:
                self._file.finish(meta)
        return self.path


if __name__ == "__main__":
    _child_main()
