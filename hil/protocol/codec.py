"""Messages to bytes and back: the encoder, and the never-raising decoder with its counters.

:func:`encode_body` checks every value against its wire field (the guard before the wire)
and appends the CRC; :func:`encode_message` frames it (SLIP). :class:`MessageDecoder` takes
the bytes from the serial port and gives the valid messages, counting every frame it
rejects (CRC, type, length, value) and the messages the sequence numbers say were lost.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from dataclasses import fields as dataclass_fields

from stewart.exceptions import InputError, plain
from stewart.hil.protocol.crc import crc16
from stewart.hil.protocol.layout import (
    C_TYPES,
    CRC_SIZE,
    HEADER_SIZE,
    INT_RANGES,
    MAX_MESSAGE_SIZE,
    SPEC_BY_TYPE,
    Field,
    MessageSpec,
    spec_for,
)
from stewart.hil.protocol.messages import Message
from stewart.hil.protocol.slip import SlipDecoder, encode


def _wire_int(value: object, code: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            as_int = int(value)  # type: ignore[call-overload]
        except (TypeError, ValueError):
            raise InputError(f"{what} = {plain(value)} is not an integer") from None
        if as_int != value:
            raise InputError(f"{what} = {plain(value)} is not an integer")
        value = as_int
    lo, hi = INT_RANGES[code]
    if not lo <= value <= hi:
        raise InputError(f"{what} = {value} is outside the {C_TYPES[code]} range [{lo}, {hi}]")
    return value


def _wire_scaled(value: object, f: Field, what: str) -> int:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{what} = {plain(value)} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{what} = {v} is not finite")
    counts = round(v / f.scale)  # type: ignore[operator]
    lo, hi = INT_RANGES[f.code]
    if not lo <= counts <= hi:
        raise InputError(f"{what} = {v:.6g} {f.unit} is outside the wire range "
                         f"[{lo * f.scale:.6g}, {hi * f.scale:.6g}] {f.unit}")  # type: ignore[operator]
    return counts


def encode_body(message: Message) -> bytes:
    """The message before SLIP framing: type, seq, payload and CRC (high byte first).

    Raises:
        InputError: a value is not finite or does not fit its wire field (this is the
            sender's own data: the guard before the wire).
    """
    spec = spec_for(message)
    name = spec.name
    values: list[int] = [spec.type_id, _wire_int(message.seq, "B", f"{name}.seq")]
    for f in spec.fields:
        what = f"{name}.{f.name}"
        if f.bits:
            flags = 0
            for bit, attr in enumerate(f.bits):
                if getattr(message, attr):
                    flags |= 1 << bit
            values.append(flags)
            continue
        raw = getattr(message, f.name)
        items = raw if f.count > 1 else (raw,)
        for i, item in enumerate(items):
            w = f"{what}[{i}]" if f.count > 1 else what
            if f.scale is not None:
                values.append(_wire_scaled(item, f, w))
            else:
                values.append(_wire_int(item, f.code, w))
    body = spec.packer.pack(*values)
    return body + crc16(body).to_bytes(2, "big")


def encode_message(message: Message) -> bytes:
    """The SLIP-framed message, ready for the wire (``END ... END``)."""
    return encode(encode_body(message))


class MessageEncoder:
    """Stamps outgoing messages with consecutive sequence numbers and frames them.

    Attributes:
        next_seq: the sequence number the next message gets.
    """

    def __init__(self, first_seq: int = 0) -> None:
        self.next_seq = first_seq & 0xFF

    def encode(self, message: Message) -> bytes:
        """SLIP frame of ``message`` with its ``seq`` replaced by the next number."""
        stamped = replace(message, seq=self.next_seq)
        self.next_seq = (self.next_seq + 1) & 0xFF
        return encode_message(stamped)


@dataclass
class ProtocolCounters:
    """What a :class:`MessageDecoder` has seen (SLIP-level counts are in its ``slip``).

    Attributes:
        messages: valid messages delivered.
        crc_errors: frames whose CRC did not match.
        unknown_type: frames with a valid CRC and a type byte not in the layout.
        bad_length: frames too short for header and CRC, or with a valid CRC and a length
            that is not their type's.
        bad_value: valid-CRC frames of the right length with a reserved flag bit set or a
            status byte outside :class:`Status`.
        missing: messages skipped by the sender's sequence numbers (lost on the way),
            counted for jumps of 1 .. 127.
        seq_jumps: sequence jumps of 128 .. 255 (a duplicate, reordering or a restart of
            the sender); not counted in ``missing``.
    """

    messages: int = 0
    crc_errors: int = 0
    unknown_type: int = 0
    bad_length: int = 0
    bad_value: int = 0
    missing: int = 0
    seq_jumps: int = 0


class MessageDecoder:
    """Bytes from the serial port in, validated messages out; never raises on bad input.

    Args:
        max_payload: SLIP payload cap [bytes]; default: the longest message of the layout,
            so that anything longer is dropped (as oversize) while it arrives.

    Attributes:
        slip: the :class:`~stewart.hil.protocol.slip.SlipDecoder` (framing counters).
        counters: a :class:`ProtocolCounters`.
    """

    def __init__(self, max_payload: int = MAX_MESSAGE_SIZE) -> None:
        self.slip = SlipDecoder(max_payload)
        self.counters = ProtocolCounters()
        self._last_seq: int | None = None

    def feed(self, data: bytes | bytearray | memoryview) -> list[Message]:
        """Consume received bytes; return the valid messages they completed, in order."""
        out: list[Message] = []
        for frame in self.slip.feed(data):
            message = self.decode_frame(frame)
            if message is not None:
                out.append(message)
        return out

    def decode_frame(self, frame: bytes) -> Message | None:
        """Validate and decode one SLIP payload; ``None`` (and a counter) if it is bad."""
        c = self.counters
        n = len(frame)
        if n < HEADER_SIZE + CRC_SIZE:
            c.bad_length += 1
            return None
        if crc16(frame) != 0:  # the CRC over data and its own big-endian CRC is 0
            c.crc_errors += 1
            return None
        spec = SPEC_BY_TYPE.get(frame[0])
        if spec is None:
            c.unknown_type += 1
            return None
        if n != spec.size:
            c.bad_length += 1
            return None
        message = _unpack(spec, frame)
        if message is None:
            c.bad_value += 1
            return None
        c.messages += 1
        seq = frame[1]
        if self._last_seq is not None:
            gap = (seq - self._last_seq - 1) & 0xFF
            if gap >= 128:
                c.seq_jumps += 1
            else:
                c.missing += gap
        self._last_seq = seq
        return message

    def summary(self) -> dict[str, int]:
        """All counters, framing and messages, as one flat dict (for logs and status)."""
        s, c = self.slip.counters, self.counters
        return {
            "frames": s.frames,
            "dropped_bad_escape": s.dropped_bad_escape,
            "dropped_oversize": s.dropped_oversize,
            "bytes_discarded": s.bytes_discarded,
            **{f.name: getattr(c, f.name) for f in dataclass_fields(c)},
        }


def _unpack(spec: MessageSpec, frame: bytes) -> Message | None:
    values = spec.packer.unpack_from(frame)
    kwargs: dict[str, object] = {"seq": values[1]}
    i = 2
    for f in spec.fields:
        if f.bits:
            flags = values[i]
            i += 1
            if flags >> len(f.bits):
                return None
            for bit, attr in enumerate(f.bits):
                kwargs[attr] = bool(flags >> bit & 1)
            continue
        if f.count > 1:
            raw: object = values[i : i + f.count]
            if f.scale is not None:
                raw = tuple(v * f.scale for v in values[i : i + f.count])
            i += f.count
        else:
            raw = values[i]
            i += 1
            if f.scale is not None:
                raw = raw * f.scale  # type: ignore[operator]
            elif f.enum is not None:
                try:
                    raw = f.enum(raw)
                except ValueError:
                    return None
        kwargs[f.name] = raw
    return spec.cls(**kwargs)  # type: ignore[no-any-return]
