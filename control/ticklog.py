"""The control loop's log: one row per tick, in memory, shared memory, NPZ or a chunked file.

A :class:`TickLog` holds preallocated arrays (no I/O in the tick), one per channel of
:data:`CHANNELS`, and the status texts; :meth:`TickLog.save` writes it as NPZ. For runs that
command hardware it can live in shared memory (``shared=True``), from where a writer in
another process (``stewart.hil.logwriter``) appends it in blocks (:func:`write_block`,
:func:`rows_block`) to a ``.tlog`` file, readable after a crash or a kill
(:func:`read_chunked_log`). :func:`load_log` reads either format.
"""

from __future__ import annotations

import json
import struct
import zlib
from pathlib import Path

import numpy as np

from stewart.exceptions import InputError, plain

#: The per-tick channels of a log, with their widths. ``prepare_time`` and
#: ``prepare_cpu_time``: the controller's preparation after the command went out
#: (:mod:`stewart.control.loop`; 0 without one). Logs written before they existed have
#: neither: :func:`load_log` gives them as zeros there (no preparation ran apart).
CHANNELS = {
    "t": 1, "measurement": 2, "valid": 1, "estimate": 4, "disturbance": 2, "outlier": 1,
    "reference": 2, "plate_angles": 2, "plate_rates": 2, "servo_angles": 6, "ik_ok": 1,
    "controller_ok": 1, "iterations": 1, "observer_time": 1, "controller_time": 1,
    "ik_time": 1, "tick_time": 1, "tick_cpu_time": 1, "prepare_time": 1,
    "prepare_cpu_time": 1,
}
#: Channels added after the first logs were written (name -> the value they stand for).
LATER_CHANNELS = {"prepare_time": 0.0, "prepare_cpu_time": 0.0}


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
        return _with_later_channels(read_chunked_log(path))
    try:
        with np.load(path, allow_pickle=False) as f:
            return _with_later_channels({k: f[k] for k in f.files})
    except (OSError, ValueError) as exc:
        raise InputError(f"cannot read log {path}: {exc}") from None


def _with_later_channels(data: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """A loop log from before :data:`LATER_CHANNELS`: the missing ones filled in."""
    if "tick_time" not in data:             # (not a loop log: the link's or a feed's)
        return data
    rows = len(data["tick_time"])
    for name, value in LATER_CHANNELS.items():
        if name not in data:
            data[name] = np.full(rows, value)
    return data
