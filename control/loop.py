"""The control loop: reference -> observer -> controller -> plate angles -> IK -> plant.

One loop for the simulated platform and the hardware (DESIGN.md). Each tick: the plant's
measurement arrives, the observer updates its estimate with the input applied since the
last tick, the controller computes plate angles from the estimate and the reference
preview, the corrected analytic IK (eq. 6, validated against Pinocchio to 1e-12 rad) turns
them into servo angles, and the plant applies them. A pose the IK cannot reach is never
sent: the loop keeps the last servo command and logs it.

Every tick is recorded in a :class:`TickLog` (preallocated arrays, no I/O in the tick),
with the wall time of each part (``observer_time``, ``controller_time``, ``ik_time``,
``tick_time``) and the thread's CPU time of the whole tick (``tick_cpu_time``: what the
tick computed, without the time the thread was preempted), saved as NPZ; ``stewart plot
LOG`` turns it into figures. For runs that command hardware, a :class:`TickLog` can live
in shared memory (``shared=True``), from where a writer in another process
(``stewart.hil.logwriter``) appends it in chunks to a ``.tlog`` file: readable after a crash or a
kill, and by :func:`load_log` like an NPZ.

Optional plant hooks (duck typed, for plants that can refuse commands, e.g. the serial
link's fail-safe): a plant with a ``take_restart()`` method that returns True after a
measurement tells the loop that it held or levelled the plate on its own and has just
re-armed; the loop then restarts the observer and the controller from that measurement
and logs it. A plant with a ``controlling()`` method that returns False has taken the
servos from the controller (hold, level, a lost ball): the loop then runs neither the
observer nor the controller (their output would not be sent; an observer predicting a
ball that is gone runs away, and the controller's cost with it), logs the last estimate and
command, and waits for ``take_restart``.
"""

from __future__ import annotations

import json
import math
import struct
import time
import zlib
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from stewart import geometry as geo
from stewart.control.interfaces import Controller, Estimate, Observer, Plant
from stewart.control.references import Reference
from stewart.exceptions import InputError, plain
from stewart.kinematics.analytic import CorrectedIK, analytic_ik
from stewart.params import PlatformParams

#: The per-tick channels of a log, with their widths.
CHANNELS = {
    "t": 1, "measurement": 2, "valid": 1, "estimate": 4, "disturbance": 2, "outlier": 1,
    "reference": 2, "plate_angles": 2, "plate_rates": 2, "servo_angles": 6, "ik_ok": 1,
    "controller_ok": 1, "iterations": 1, "observer_time": 1, "controller_time": 1,
    "ik_time": 1, "tick_time": 1, "tick_cpu_time": 1,
}


class _Statuses(list):
    """The statuses list of a shared :class:`TickLog`: appends are mirrored to its memory."""

    def __init__(self, owner: TickLog) -> None:
        super().__init__()
        self._owner = owner

    def append(self, item: tuple[int, str]) -> None:
        super().append(item)
        self._owner._share_status(item)


class TickLog:
    """Preallocated per-tick arrays (see :data:`CHANNELS`); statuses kept as text.

    Args:
        ticks: capacity [rows].
        channels: channel name -> width (default :data:`CHANNELS`).
        shared: allocate the arrays (and a copy of the statuses, up to
            :attr:`STATUS_SLOTS` of :attr:`STATUS_BYTES`) in shared memory, so that another
            process can read them while the loop runs (:meth:`layout`, :meth:`attach`);
            :meth:`release` frees it.

    A row is complete before ``n`` counts it, so another thread or process may copy rows
    ``< n``. Rows beyond the capacity are not stored; ``dropped`` counts them.
    """

    STATUS_SLOTS = 4096
    STATUS_BYTES = 192

    def __init__(self, ticks: int, channels: dict[str, int] | None = None,
                 shared: bool = False, _attach: str | None = None) -> None:
        self.capacity = int(ticks)
        self.channels = dict(channels or CHANNELS)
        self._shm = None
        if not (shared or _attach):
            self._count = np.zeros(3, np.int64)  # n, dropped, statuses
            self.data = {k: np.full((ticks, w), np.nan) for k, w in self.channels.items()}
            self.statuses: list[tuple[int, str]] = []
            return
        from multiprocessing import shared_memory

        size = 24 + 8 * self.capacity * sum(self.channels.values()) \
            + self.STATUS_SLOTS * self.STATUS_BYTES
        if _attach:
            self._shm = shared_memory.SharedMemory(name=_attach)
            # Python < 3.13 tracks attached segments too, and the reader's own tracker
            # would unlink this one when the reader exits: the creator owns it.
            try:
                from multiprocessing import resource_tracker

                resource_tracker.unregister(self._shm._name,  # type: ignore[attr-defined]
                                            "shared_memory")
            except (ImportError, AttributeError, KeyError):
                pass
        else:
            self._shm = shared_memory.SharedMemory(create=True, size=size)
        buf = self._shm.buf
        self._count = np.ndarray((3,), np.int64, buf, 0)
        offset, self.data = 24, {}
        for k, w in self.channels.items():
            self.data[k] = np.ndarray((self.capacity, w), np.float64, buf, offset)
            offset += 8 * self.capacity * w
        self._status_area = np.ndarray((self.STATUS_SLOTS, self.STATUS_BYTES), np.uint8, buf,
                                       offset)
        if not _attach:
            self._count[:] = 0
            for v in self.data.values():
                v.fill(np.nan)
        self.statuses = _Statuses(self)

    @property
    def n(self) -> int:
        """Rows recorded."""
        return int(self._count[0])

    @n.setter
    def n(self, value: int) -> None:
        self._count[0] = value

    @property
    def dropped(self) -> int:
        """Rows that did not fit."""
        return int(self._count[1])

    def record(self, **values: object) -> None:
        k = int(self._count[0])
        if k >= self.capacity:
            self._count[1] += 1
            return
        for key, value in values.items():
            self.data[key][k] = value
        self._count[0] = k + 1

    # -- shared memory ------------------------------------------------------------------------
    def _share_status(self, item: tuple[int, str]) -> None:
        i = int(self._count[2])
        if i >= self.STATUS_SLOTS:
            return
        text = str(item[1]).encode()[: self.STATUS_BYTES - 10]
        slot = self._status_area[i]
        slot[:8] = np.frombuffer(np.int64(item[0]).tobytes(), np.uint8)
        slot[8:10] = np.frombuffer(np.uint16(len(text)).tobytes(), np.uint8)
        slot[10:10 + len(text)] = np.frombuffer(text, np.uint8)
        self._count[2] = i + 1

    def shared_statuses(self, start: int = 0) -> list[tuple[int, str]]:
        """The statuses recorded in shared memory from index ``start`` on."""
        out = []
        for i in range(start, min(int(self._count[2]), self.STATUS_SLOTS)):
            slot = self._status_area[i].tobytes()
            length = int.from_bytes(slot[8:10], "little")
            out.append((int.from_bytes(slot[:8], "little", signed=True),
                        slot[10:10 + length].decode(errors="replace")))
        return out

    @property
    def status_count(self) -> int:
        """Statuses recorded (in shared memory: also those another process appended)."""
        return int(self._count[2]) if self._shm is not None else len(self.statuses)

    def layout(self) -> dict:
        """What :meth:`attach` needs (picklable); only for a shared log."""
        if self._shm is None:
            raise InputError("TickLog.layout: this log is not in shared memory")
        return {"name": self._shm.name, "ticks": self.capacity, "channels": self.channels}

    @classmethod
    def attach(cls, layout: dict) -> TickLog:
        """The shared log of another process (read it, do not record into it).

        Meant for a process that is not a ``multiprocessing`` child of the creator (it has
        its own resource tracker); the creator unlinks the memory (its tracker does if it
        dies).
        """
        return cls(layout["ticks"], layout["channels"], _attach=layout["name"])

    def release(self, unlink: bool = True) -> None:
        """Copy the arrays out of shared memory and free it (idempotent)."""
        if self._shm is None:
            return
        self.data = {k: v.copy() for k, v in self.data.items()}
        self._count = self._count.copy()
        self._status_area = None
        shm, self._shm = self._shm, None
        shm.close()
        if unlink:
            try:
                shm.unlink()
            except FileNotFoundError:
                pass

    def arrays(self) -> dict[str, np.ndarray]:
        """The recorded ticks, (n, width) per channel (width-1 channels flattened)."""
        return {k: (v[: self.n, 0] if v.shape[1] == 1 else v[: self.n])
                for k, v in self.data.items()}

    def save(self, path: str | Path, meta: dict | None = None) -> Path:
        """Write an NPZ log (channels, statuses, metadata as JSON text)."""
        import json

        path = Path(path)
        path.parent.mkdir(parents=True, exist_ok=True)
        np.savez(path, **self.arrays(),
                 statuses=np.array([f"{k}:{s}" for k, s in self.statuses]),
                 meta=np.array(json.dumps(meta or {})))
        return path


#: First bytes of a chunked log (:func:`read_chunked_log`).
CHUNKED_MAGIC = b"STEWART-TLOG1\n"
_BLOCK_HEAD = struct.Struct("<II")  # block length [bytes], CRC-32 of the block


def write_block(file, header: dict, body: bytes = b"") -> None:
    """Append one block of the chunked log format (see :func:`read_chunked_log`)."""
    data = json.dumps(header).encode() + b"\n" + body
    file.write(_BLOCK_HEAD.pack(len(data), zlib.crc32(data)) + data)


def rows_block(name: str, log: TickLog, start: int, stop: int) -> tuple[dict, bytes]:
    """Header and body of a block with rows ``start:stop`` of ``log``'s channels."""
    body = b"".join(np.ascontiguousarray(log.data[k][start:stop]).tobytes()
                    for k in log.channels)
    return ({"source": name, "start": start, "rows": stop - start,
             "channels": [[k, w] for k, w in log.channels.items()]}, body)


def read_chunked_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a chunked log (``.tlog``) up to its last complete block.

    File layout: :data:`CHUNKED_MAGIC`, then blocks, each ``uint32 length, uint32 crc32``
    (little-endian) and ``length`` bytes: a JSON header line (``{"source", "start", "rows",
    "channels": [[name, width], ...]}``, or ``{"statuses": [[source, tick, text], ...]}``,
    or ``{"meta": {...}}``) followed, for row blocks, by the float64 rows of each channel
    in turn (C order). Reading stops at the first incomplete or corrupt block, so a run
    that was killed loses at most the block being written (``stewart.hil.logwriter`` writes them).

    Returns:
        The same keys as an NPZ log (channels, ``statuses``, ``meta`` as JSON text), plus
        ``<source>_<channel>`` for sources other than "loop" and ``complete`` (1 if the
        file ends on a block boundary, 0 if its tail was cut).
    """
    raw = Path(path).read_bytes()
    if not raw.startswith(CHUNKED_MAGIC):
        raise InputError(f"{path} is not a chunked log (no {plain(CHUNKED_MAGIC)} header)")
    pos, parts, statuses, meta = len(CHUNKED_MAGIC), {}, [], {}
    complete = 1
    while pos < len(raw):
        if pos + _BLOCK_HEAD.size > len(raw):
            complete = 0
            break
        length, crc = _BLOCK_HEAD.unpack_from(raw, pos)
        data = raw[pos + _BLOCK_HEAD.size: pos + _BLOCK_HEAD.size + length]
        if len(data) < length or zlib.crc32(data) != crc:
            complete = 0
            break
        pos += _BLOCK_HEAD.size + length
        line, _, body = data.partition(b"\n")
        head = json.loads(line)
        if "meta" in head:
            meta.update(head["meta"])
        elif "statuses" in head:
            statuses.extend(head["statuses"])
        else:
            rows, offset = head["rows"], 0
            for name, width in head["channels"]:
                size = rows * width * 8
                arr = np.frombuffer(body, np.float64, rows * width, offset).reshape(rows, width)
                offset += size
                key = name if head["source"] == "loop" else f"{head['source']}_{name}"
                parts.setdefault(key, []).append(arr[:, 0] if width == 1 else arr)
    out = {k: np.concatenate(v) for k, v in parts.items()}
    out["statuses"] = np.array([f"{k}:{t}" if s == "loop" else f"{s}:{k}:{t}"
                                for s, k, t in statuses])
    out["meta"] = np.array(json.dumps(meta))
    out["complete"] = np.array(complete)
    return out


def load_log(path: str | Path) -> dict[str, np.ndarray]:
    """Read a log written by :meth:`TickLog.save` (NPZ) or a chunked log (``.tlog``)."""
    try:
        with open(path, "rb") as f:
            head = f.read(len(CHUNKED_MAGIC))
    except OSError as exc:
        raise InputError(f"cannot read log {path}: {exc}") from None
    if head == CHUNKED_MAGIC:
        return read_chunked_log(path)
    try:
        with np.load(path, allow_pickle=False) as f:
            return {k: f[k] for k in f.files}
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read log {path}: {exc}") from None


@dataclass(frozen=True)
class LoopSettings:
    """Settings of :class:`ControlLoop`.

    Attributes:
        horizon: reference preview length N (the preview has N + 1 samples).
        control_dt: tick period [s].
    """

    horizon: int = 20
    control_dt: float = 0.005


class ControlLoop:
    """Runs a plant with an observer and a controller for a number of ticks."""

    def __init__(self, params: PlatformParams, plant: Plant, observer: Observer,
                 controller: Controller, reference: Reference,
                 settings: LoopSettings | None = None) -> None:
        self.params = params
        self.plant = plant
        self.observer = observer
        self.controller = controller
        self.reference = reference
        self.settings = settings or LoopSettings()
        self.home = geo.home_pose(params)
        self._ik = CorrectedIK(params)

    def servo_angles(self, plate_angles: np.ndarray) -> tuple[np.ndarray | None, str]:
        """Servo angles for plate angles ``[beta, alpha]`` at the home height, or None."""
        beta, alpha = float(plate_angles[0]), float(plate_angles[1])
        pose = self.home.copy()
        pose[3], pose[4] = alpha, beta
        if math.isfinite(alpha) and math.isfinite(beta):   # (not finite: analytic_ik says)
            angles = self._ik.servo_angles(pose)     # the fast single-pose path
            if angles is not None:
                return angles, ""
        result = analytic_ik(self.params, pose)     # unreachable (or bad): say why
        if not result.found[0]:
            return None, result.reasons(self.params)[0]
        return result.servo_angles[0], ""

    def run(self, duration: float, ball: tuple[float, float] = (0.0, 0.0), *,
            log: TickLog | None = None, stop: Callable[[], bool] | None = None) -> TickLog:
        """Run for ``duration`` seconds; returns the log.

        Args:
            duration: run length [s] (ticks = duration / control_dt).
            ball: the ball's start position for a simulated plant [m], (2,).
            log: a preallocated log to fill (its capacity caps the ticks), e.g. one that a
                :class:`ChunkedLogWriter` watches; default a new one.
            stop: polled once per tick; the run ends early when it returns True.
        """
        s = self.settings
        ticks = round(duration / s.control_dt)
        if not 1 <= ticks <= 10_000_000:
            raise InputError(f"duration = {plain(duration)} s: allowed one tick to 10^7 ticks")
        if log is None:
            log = TickLog(ticks)
        ticks = min(ticks, log.capacity)
        restart = getattr(self.plant, "take_restart", None)
        controlling = getattr(self.plant, "controlling", None)
        paused = False
        measurement = self.plant.reset(ball)
        estimate: Estimate = self.observer.reset(measurement)
        self.controller.reset()
        angles = np.zeros(2)
        rates = np.zeros(2)
        servo, _ = self.servo_angles(angles)
        for k in range(ticks):
            if stop is not None and stop():
                log.statuses.append((k, "stopped"))
                break
            t0, c0 = time.perf_counter(), time.thread_time()
            t = k * s.control_dt
            if k > 0 and restart is not None and restart():
                estimate = self.observer.reset(measurement)
                self.controller.reset()
                angles, rates = np.zeros(2), np.zeros(2)
                servo, _ = self.servo_angles(angles)
                log.statuses.append((k, "plant re-armed: observer and controller restarted"))
            elif k > 0 and controlling is not None and not controlling():
                if not paused:
                    log.statuses.append((k, "plant took the servos: observer and controller "
                                            "paused"))
                paused = True
                preview = self.reference.preview(t, s.horizon, s.control_dt)
                t3, c3 = time.perf_counter(), time.thread_time()
                log.record(t=t, measurement=measurement.ball, valid=measurement.valid,
                           estimate=estimate.x, disturbance=estimate.d,
                           outlier=estimate.outlier, reference=preview[0],
                           plate_angles=angles, plate_rates=rates, servo_angles=servo,
                           ik_ok=True, controller_ok=False, iterations=0,
                           observer_time=0.0, controller_time=0.0, ik_time=0.0,
                           tick_time=t3 - t0, tick_cpu_time=c3 - c0)
                measurement = self.plant.apply(servo)
                continue
            elif k > 0:
                estimate = self.observer.update(measurement, angles, rates)
            paused = False
            t1 = time.perf_counter()
            preview = self.reference.preview(t, s.horizon, s.control_dt)
            out = self.controller.compute(estimate, preview, angles)
            t2 = time.perf_counter()
            candidate, why = self.servo_angles(out.plate_angles)
            t3, c3 = time.perf_counter(), time.thread_time()
            if candidate is not None:
                servo = candidate
                angles, rates = out.plate_angles, out.plate_rates
            else:
                log.statuses.append((k, f"ik: {why}; last command kept"))
            if out.status != "ok":
                log.statuses.append((k, out.status))
            log.record(t=t, measurement=measurement.ball, valid=measurement.valid,
                       estimate=estimate.x, disturbance=estimate.d, outlier=estimate.outlier,
                       reference=preview[0], plate_angles=angles, plate_rates=rates,
                       servo_angles=servo, ik_ok=candidate is not None,
                       controller_ok=out.status == "ok", iterations=out.iterations,
                       observer_time=t1 - t0, controller_time=t2 - t1, ik_time=t3 - t2,
                       tick_time=t3 - t0, tick_cpu_time=c3 - c0)
            measurement = self.plant.apply(servo)
        return log
