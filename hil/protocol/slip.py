"""SLIP framing (RFC 1055): an encoder and an incremental, never-raising decoder.

Wire format
-----------
Four byte values are special::

    END     0xC0   frame delimiter
    ESC     0xDB   escape introducer
    ESC_END 0xDC   ESC ESC_END in a frame stands for a payload byte 0xC0
    ESC_ESC 0xDD   ESC ESC_ESC in a frame stands for a payload byte 0xDB

A payload of ``n`` bytes is sent as ``END, escaped payload, END``: every ``0xC0`` of the
payload becomes ``DB DC`` and every ``0xDB`` becomes ``DB DD``; all other bytes pass
unchanged. A framed payload therefore takes between ``n + 2`` and ``2 n + 2`` bytes on the
wire. The leading END is the "alternative" of RFC 1055: it flushes line noise that
arrived since the previous frame into an empty or junk frame of its own, so that noise
never merges with the next real frame.

Receiver rules (:class:`SlipDecoder`)
-------------------------------------
- Everything before the first END is discarded (the receiver may have been switched on in
  the middle of a frame); the decoder is *synchronised* from the first END on.
- Every END closes the current frame. Empty frames (two ENDs in a row, which is how two
  frames sent back to back look) are ignored silently.
- A frame with a bad escape (ESC followed by anything but ESC_END or ESC_ESC, or ESC as its
  last byte) is counted in ``dropped_bad_escape`` and dropped. An END always ends a frame,
  even right after an ESC.
- A frame whose decoded payload would exceed ``max_payload`` bytes is counted in
  ``dropped_oversize`` and dropped; the decoder stops buffering it as soon as its escaped
  length passes ``2 * max_payload`` (memory stays bounded whatever arrives).
- Nothing is ever raised for bad input: the caller's loop sees frames and counters only.

SLIP cannot tell a truncated frame from a short one: a frame that lost bytes comes out
shorter, and the message layer (length and CRC, :mod:`stewart.hil.protocol`) rejects it.
"""

from __future__ import annotations

from dataclasses import dataclass

from stewart.exceptions import InputError, plain

END = b"\xc0"
ESC = b"\xdb"
ESC_END = b"\xdc"
ESC_ESC = b"\xdd"

# Membership tests use the int values: ``0xC0 in data`` is a memchr, while ``b"\xc0" in
# data`` goes through the substring search and costs about 8 times as much per call here.
_END_BYTE = END[0]
_ESC_BYTE = ESC[0]
_ESCAPED_END = ESC + ESC_END
_ESCAPED_ESC = ESC + ESC_ESC

#: The largest payload RFC 1055 suggests a receiver should accept [bytes].
DEFAULT_MAX_PAYLOAD = 1006


def encode(payload: bytes) -> bytes:
    """SLIP-frame ``payload``: ``END + escaped payload + END``.

    Args:
        payload: any bytes (bytes, bytearray or memoryview).

    Returns:
        The frame as sent on the wire, ``len(payload) + 2`` to ``2 * len(payload) + 2`` bytes.
    """
    body = bytes(payload)
    # ESC first: escaping END afterwards introduces ESC bytes that must not be escaped again.
    if _ESC_BYTE in body:
        body = body.replace(ESC, _ESCAPED_ESC)
    if _END_BYTE in body:
        body = body.replace(END, _ESCAPED_END)
    return END + body + END


def framed_size(n: int, escaping: str = "worst") -> int:
    """Bytes on the wire for an ``n``-byte payload, with both ENDs.

    Args:
        n: payload length [bytes].
        escaping: ``"worst"`` (every byte escaped: ``2 n + 2``), ``"typical"`` (uniformly
            random bytes, 2 of 256 values escaped: ``n + 2 + ceil(n / 128)``) or ``"none"``
            (``n + 2``).
    """
    if escaping == "worst":
        return 2 * n + 2
    if escaping == "typical":
        return n + 2 + -(-n // 128)
    if escaping == "none":
        return n + 2
    raise InputError(f"escaping must be 'worst', 'typical' or 'none'; got {plain(escaping)}")


@dataclass
class SlipCounters:
    """What a :class:`SlipDecoder` has seen (all counts since creation or ``reset_counters``).

    Attributes:
        frames: frames delivered to the caller.
        dropped_bad_escape: frames dropped for a bad escape sequence.
        dropped_oversize: frames dropped for exceeding the payload cap.
        bytes_discarded: non-END bytes that reached no delivered frame: the bytes before the
            first END plus the escaped bytes of every dropped frame.
    """

    frames: int = 0
    dropped_bad_escape: int = 0
    dropped_oversize: int = 0
    bytes_discarded: int = 0


class SlipDecoder:
    """Incremental SLIP decoder: feed it arbitrary chunks, get whole payloads back.

    Feeding one byte at a time costs one method call and a few comparisons per byte (no
    per-byte copy of the pending frame, no regular expression): the work per frame is done
    once, with C-level ``bytes`` methods, when its END arrives.

    Args:
        max_payload: the largest decoded payload accepted [bytes]; longer frames are dropped
            and counted.

    Attributes:
        max_payload: as given.
        counters: a :class:`SlipCounters`; its fields are also readable as attributes of the
            decoder (``decoder.frames`` ...).
    """

    def __init__(self, max_payload: int = DEFAULT_MAX_PAYLOAD) -> None:
        if max_payload < 1:
            raise InputError(f"max_payload must be at least 1 byte; got {max_payload}")
        self.max_payload = int(max_payload)
        self._raw_cap = 2 * self.max_payload  # escaped bytes that can still decode in the cap
        self.counters = SlipCounters()
        self._synced = False
        self._buf = bytearray()
        self._overflow = False
        self._streaming = False  # synced and not discarding an oversize frame

    # -- counters as attributes --------------------------------------------------------------
    @property
    def frames(self) -> int:
        return self.counters.frames

    @property
    def dropped_bad_escape(self) -> int:
        return self.counters.dropped_bad_escape

    @property
    def dropped_oversize(self) -> int:
        return self.counters.dropped_oversize

    @property
    def bytes_discarded(self) -> int:
        return self.counters.bytes_discarded

    @property
    def synced(self) -> bool:
        """True once the first END has been seen."""
        return self._synced

    @property
    def pending(self) -> int:
        """Escaped bytes of the frame in progress (0 while discarding an oversize frame)."""
        return len(self._buf)

    def reset(self) -> None:
        """Drop the frame in progress and wait for an END again (e.g. after a port reopen).

        The dropped bytes are counted in ``bytes_discarded``.
        """
        self.counters.bytes_discarded += len(self._buf)
        self._synced = False
        self._buf = bytearray()
        self._overflow = False
        self._streaming = False

    def reset_counters(self) -> None:
        self.counters = SlipCounters()

    # -- decoding ----------------------------------------------------------------------------
    def feed(self, data: bytes | bytearray | memoryview) -> list[bytes]:
        """Consume a chunk of received bytes; return the payloads of the frames it completed.

        Never raises on any content of ``data``; bad frames are counted and dropped.
        """
        if type(data) is not bytes:
            data = bytes(data)
        if self._streaming and _END_BYTE not in data:
            # The hot path when fed byte by byte: the frame in progress grows.
            buf = self._buf
            buf += data
            if len(buf) > self._raw_cap:
                self._start_overflow()
            return []
        return self._feed_slow(data)

    def _feed_slow(self, data: bytes) -> list[bytes]:
        c = self.counters
        if not self._synced:
            first = data.find(END)
            if first < 0:
                c.bytes_discarded += len(data)
                return []
            c.bytes_discarded += first
            self._synced = True
            self._streaming = not self._overflow
            data = data[first + 1 :]
        if _END_BYTE not in data:
            if self._overflow:
                c.bytes_discarded += len(data)
            else:
                buf = self._buf
                buf += data
                if len(buf) > self._raw_cap:
                    self._start_overflow()
            return []
        parts = data.split(END)
        out: list[bytes] = []
        # parts[0] ends the frame in progress; parts[1:-1] are whole frames; parts[-1] starts
        # the next frame.
        head = parts[0]
        if self._overflow:
            c.bytes_discarded += len(head)
            self._overflow = False
            self._streaming = True
        else:
            buf = self._buf
            if buf:
                buf += head
                self._finish(bytes(buf), out)
                self._buf = bytearray()
            elif head:
                self._finish(head, out)
        for raw in parts[1:-1]:
            if raw:
                self._finish(raw, out)
        tail = parts[-1]
        if tail:
            self._buf = bytearray(tail)
            if len(tail) > self._raw_cap:
                self._start_overflow()
        return out

    def _start_overflow(self) -> None:
        c = self.counters
        c.dropped_oversize += 1
        c.bytes_discarded += len(self._buf)
        self._buf = bytearray()
        self._overflow = True
        self._streaming = False

    def _finish(self, raw: bytes, out: list[bytes]) -> None:
        """Unescape one complete frame ``raw`` (between two ENDs) and deliver or drop it."""
        c = self.counters
        if len(raw) > self._raw_cap:
            c.dropped_oversize += 1
            c.bytes_discarded += len(raw)
            return
        if _ESC_BYTE in raw:
            # ESC never appears as the second byte of a valid pair, so the frame is valid iff
            # every ESC starts an ESC_END or ESC_ESC pair (the pairs cannot overlap).
            n_esc = raw.count(ESC)
            n_end = raw.count(_ESCAPED_END)
            if n_esc != n_end + raw.count(_ESCAPED_ESC):
                c.dropped_bad_escape += 1
                c.bytes_discarded += len(raw)
                return
            # ESC_END first: unescaping ESC_ESC first would create ESC bytes that could pair
            # with a following ESC_END byte.
            payload = raw.replace(_ESCAPED_END, END) if n_end else raw
            payload = payload.replace(_ESCAPED_ESC, ESC)
        else:
            payload = raw
        if len(payload) > self.max_payload:
            c.dropped_oversize += 1
            c.bytes_discarded += len(raw)
            return
        c.frames += 1
        out.append(payload)
