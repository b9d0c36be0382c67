"""The messages between the PC and the platform's firmware, inside SLIP frames.

Every message, before SLIP framing (:mod:`stewart.hil.protocol.slip`)::

    offset  size  type      meaning
    0       1     uint8     message type (the ``type_id`` of its row in :data:`LAYOUT`)
    1       1     uint8     sequence number: the sender's counter, +1 per message sent in
                            that direction (all types share it), wrapping 255 -> 0
    2       n     ...       payload: the fields of the row, little-endian, no padding
    2 + n   2     uint16    CRC-16/CCITT-FALSE of bytes 0 .. 1 + n, high byte first

The CRC is CRC-16/CCITT-FALSE (also called CRC-16/IBM-3740): polynomial 0x1021, initial
value 0xFFFF, no reflection of input or output, final XOR 0x0000, check value 0x29B1 for
the ASCII bytes ``123456789``. Sent high byte first, it has the property that the CRC of a
whole intact message (payload and CRC) is 0, which is how :class:`MessageDecoder` checks it.

The layout lives in one place, :data:`LAYOUT`: one :class:`MessageSpec` per message type
with its fields (struct code, count, scale, meaning). The scales that convert SI values at
the API edge to the integers on the wire are the constants :data:`POSITION_SCALE` and
:data:`ANGLE_SCALE`. To adapt the protocol to another firmware, edit those (and, for new
fields, the message dataclasses), bump :data:`PROTOCOL_VERSION`, and regenerate the byte
tables of ``hil/PROTOCOL.md`` with ``python -m stewart.hil.protocol``. No float is ever on the wire.

The line budget (:func:`check_line_budget`) refuses a baud rate that cannot carry one
measurement and one setpoint message per tick at 200 Hz.
"""

from __future__ import annotations

import binascii
import math
import struct
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, replace
from dataclasses import field as dataclass_field
from dataclasses import fields as dataclass_fields
from enum import IntEnum

from stewart.exceptions import InputError, plain
from stewart.hil.protocol.slip import SlipDecoder, encode, framed_size

#: Version of the layout below; sent in :class:`Configuration` and :class:`Acknowledgement`.
PROTOCOL_VERSION = 2

# --- Scales: the one place where SI values become wire integers ------------------------------
#: Ball position on the wire: signed counts of 10 µm [m per count]; int16 spans ±0.327 m.
POSITION_SCALE = 1e-5
#: Servo angle on the wire: signed counts of 0.01 degree [rad per count]; int16 spans ±327°.
ANGLE_SCALE = math.pi / 18000.0

HEADER_SIZE = 2
CRC_SIZE = 2


# --- CRC-16/CCITT-FALSE -------------------------------------------------------------------------
CRC16_POLY = 0x1021
CRC16_INIT = 0xFFFF
CRC16_CHECK = 0x29B1  # CRC of b"123456789"


def _crc16_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ CRC16_POLY) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return tuple(table)


#: The 256-entry table of the table-driven CRC (entry i: CRC register for byte i << 8).
CRC16_TABLE = _crc16_table()


def crc16_table_driven(data: bytes, crc: int = CRC16_INIT) -> int:
    """CRC-16/CCITT-FALSE of ``data``, table-driven, one byte per step (the firmware's way).

    ``crc = (crc << 8) ^ TABLE[(crc >> 8) ^ byte]`` per byte, starting at 0xFFFF; no
    reflection, no final XOR. Pure Python, kept as the reference for firmware authors;
    :func:`crc16` computes the same value in C.
    """
    table = CRC16_TABLE
    for byte in data:
        crc = ((crc << 8) & 0xFFFF) ^ table[(crc >> 8) ^ byte]
    return crc


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE of ``data`` (``binascii.crc_hqx`` with initial value 0xFFFF)."""
    return binascii.crc_hqx(data, CRC16_INIT)


# --- Messages (SI at the API edge) -------------------------------------------------------------
class Status(IntEnum):
    """The status byte of an :class:`Acknowledgement`."""

    OK = 0  #: the acknowledged message was applied
    BAD_VERSION = 1  #: the configuration's protocol version is not the firmware's
    BAD_VALUE = 2  #: a value was out of the firmware's range; nothing was applied
    NOT_READY = 3  #: the firmware cannot act on it yet (e.g. servos still powering up)
    FAULT = 4  #: the firmware is in a fault state (servo power, film, watchdog)


@dataclass(frozen=True, kw_only=True)
class BallMeasurement:
    """One touch-film reading, platform -> PC, one per tick (type 0x4D 'M', 15 bytes).

    Payload (offsets from the start of the message)::

        2  uint32  timestamp_us    firmware clock at sampling [µs], wraps every 71.6 min
        6  int16   x               ball x in the plate frame [10 µm counts]
        8  int16   y               ball y in the plate frame [10 µm counts]
        10 uint16  pressure        raw film pressure reading (firmware units; 0 = none)
        12 uint8   flags           bit 0 contact, bit 1 servos_enabled, others 0

    Attributes:
        timestamp_us: firmware time stamp of the sample [µs], 0 .. 2**32 - 1.
        x: ball position along the plate's x axis [m] (multiple of :data:`POSITION_SCALE`).
        y: ball position along the plate's y axis [m].
        contact: the film reports enough pressure for a valid position.
        pressure: the film's raw pressure reading, 0 .. 65535 (firmware units).
        servos_enabled: the firmware is driving the servos.
        seq: sequence number, 0 .. 255.
    """

    timestamp_us: int
    x: float
    y: float
    contact: bool
    pressure: int = 0
    servos_enabled: bool = False
    seq: int = 0


@dataclass(frozen=True, kw_only=True)
class ServoSetpoints:
    """Six servo angle commands, PC -> platform, one per tick (type 0x53 'S', 18 bytes).

    Payload::

        2  uint8     reply_to   seq of the measurement this command answers (if ``reply``)
        3  uint8     flags      bit 0 reply, others 0
        4  int16[6]  angles     servo 1..6 angles in the firmware's convention [0.01° counts]

    Attributes:
        angles: six angles [rad], servos 1-6 in Table II order, in the firmware's own sign
            and zero (the calibration maps our physical crank angles to these).
        reply_to: sequence number of the measurement that started the tick, 0 .. 255 (lets
            the firmware or the emulator measure the PC's latency); meaningful only when
            ``reply`` is set, sent as 0 otherwise.
        reply: this setpoint answers the measurement ``reply_to`` (a control tick); False for
            setpoints that answer no measurement (the enable setpoint, hold repeats of the
            PC's watchdog, the exit ramp), whose ``reply_to`` must be ignored.
        seq: sequence number, 0 .. 255.
    """

    angles: tuple[float, ...]
    reply_to: int = 0
    reply: bool = False
    seq: int = 0

    def __post_init__(self) -> None:
        angles = tuple(float(a) for a in self.angles)
        if len(angles) != 6:
            raise InputError(f"ServoSetpoints needs 6 angles; got {len(angles)}")
        object.__setattr__(self, "angles", angles)


@dataclass(frozen=True, kw_only=True)
class Configuration:
    """Firmware settings, PC -> platform, on demand (type 0x43 'C', 17 bytes).

    The firmware answers with an :class:`Acknowledgement`. Payload::

        2  uint8   version                 PROTOCOL_VERSION
        3  uint8   flags                   bit 0 servos_enabled, bit 1 streaming, others 0
        4  uint16  measurement_rate_hz     measurement messages per second
        6  uint16  servo_rate_hz           servo pulse (update) rate
        8  uint8   film_oversampling       ADC samples averaged per axis per measurement
        9  uint16  film_contact_threshold  raw pressure at or above which contact = 1
        11 uint16  film_settle_us          settling time after switching film axes [µs]
        13 uint16  watchdog_ms             the firmware's own watchdog: no setpoint for this
                                           long while enabled -> level, disable, FAULT [ms]

    Attributes:
        version: protocol version of the sender.
        servos_enabled: power the servos and follow setpoints (False: servos limp/held).
        streaming: send :class:`BallMeasurement` messages.
        measurement_rate_hz: measurement rate [Hz], 1 .. 65535 (200 for the thesis's loop).
        servo_rate_hz: servo pulse rate [Hz], e.g. 50 (analog) to 333 (digital servos).
        film_oversampling: touch-film ADC samples averaged per axis, 1 .. 255.
        film_contact_threshold: raw pressure for contact, 0 .. 65535 (firmware units).
        film_settle_us: touch-film settling time per axis switch [µs], 0 .. 65535.
        watchdog_ms: the firmware's own watchdog [ms]: with the servos enabled and no
            valid :class:`ServoSetpoints` for this long, the firmware slews to its safe pose,
            disables the servos and reports FAULT (``hil/PROTOCOL.md``, section 9.7).
        seq: sequence number, 0 .. 255.
    """

    version: int = PROTOCOL_VERSION
    servos_enabled: bool = False
    streaming: bool = True
    measurement_rate_hz: int = 200
    servo_rate_hz: int = 200
    film_oversampling: int = 4
    film_contact_threshold: int = 200
    film_settle_us: int = 200
    watchdog_ms: int = 250
    seq: int = 0


@dataclass(frozen=True, kw_only=True)
class Acknowledgement:
    """Answer to a configuration, or an unsolicited status (type 0x41 'A', 15 bytes).

    Payload::

        2  uint8   version       firmware's PROTOCOL_VERSION
        3  uint8   acked_type    type byte of the acknowledged message (0: unsolicited)
        4  uint8   acked_seq     seq of the acknowledged message
        5  uint8   status        a :class:`Status` value
        6  uint8   flags         bit 0 servos_enabled, bit 1 streaming, others 0
        7  uint16  rx_errors     frames the firmware rejected so far (saturates at 65535)
        9  uint32  timestamp_us  firmware clock [µs]

    Attributes:
        acked_type: type byte of the acknowledged message, 0 for a status report.
        acked_seq: its sequence number.
        status: the outcome.
        version: the firmware's protocol version.
        servos_enabled, streaming: the firmware's state after applying the message.
        rx_errors: the firmware's count of bad frames received (CRC, length, escape).
        timestamp_us: firmware clock [µs], 0 .. 2**32 - 1.
        seq: sequence number, 0 .. 255.
    """

    acked_type: int
    acked_seq: int
    status: Status = Status.OK
    version: int = PROTOCOL_VERSION
    servos_enabled: bool = False
    streaming: bool = False
    rx_errors: int = 0
    timestamp_us: int = 0
    seq: int = 0


Message = BallMeasurement | ServoSetpoints | Configuration | Acknowledgement


# --- The layout table --------------------------------------------------------------------------
_INT_RANGES = {
    "B": (0, 0xFF),
    "b": (-0x80, 0x7F),
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "I": (0, 0xFFFFFFFF),
    "i": (-0x80000000, 0x7FFFFFFF),
}
_C_TYPES = {"B": "uint8", "b": "int8", "H": "uint16", "h": "int16", "I": "uint32", "i": "int32"}


@dataclass(frozen=True)
class Field:
    """One field of a message payload.

    Attributes:
        name: the message attribute (or, for a flags byte, a label; see ``bits``).
        code: struct code of one element: B b H h I i (little-endian, unaligned).
        meaning: a line of documentation.
        unit: unit of the attribute at the API edge ("m", "rad", "µs", "" ...).
        scale: SI value of one count for a scaled field (the attribute is a float and is
            rounded to the nearest count); ``None`` for a plain integer.
        count: number of elements (the attribute is then a tuple).
        bits: for a flags byte, the boolean attributes of bits 0, 1, ...; the other bits
            are sent as 0 and a received message with any of them set is rejected.
        enum: an IntEnum the received integer must belong to.
        scale_doc: how the scale reads in the documentation.
    """

    name: str
    code: str
    meaning: str
    unit: str = ""
    scale: float | None = None
    count: int = 1
    bits: tuple[str, ...] = ()
    enum: type[IntEnum] | None = None
    scale_doc: str = ""

    @property
    def size(self) -> int:
        return struct.calcsize("<" + self.code) * self.count

    @property
    def attributes(self) -> tuple[str, ...]:
        return self.bits if self.bits else (self.name,)


@dataclass(frozen=True)
class MessageSpec:
    """One message type: its type byte, dataclass, direction and payload fields."""

    type_id: int
    cls: type
    direction: str  # "platform->pc" or "pc->platform"
    per_tick: bool  # sent once per control tick (counts in the line budget)
    fields: tuple[Field, ...]
    #: The struct of header and payload (little-endian), built from ``fields``.
    packer: struct.Struct = dataclass_field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not 0 <= self.type_id <= 0xFF:
            raise InputError(f"type byte {self.type_id} is not a uint8")
        for f in self.fields:
            if f.code not in _INT_RANGES:
                raise InputError(f"{self.cls.__name__}.{f.name}: code {plain(f.code)} is not an "
                                 f"integer code (no floats on the wire)")
            if f.bits and (f.code != "B" or f.count != 1 or len(f.bits) > 8):
                raise InputError(f"{self.cls.__name__}.{f.name}: flags are one uint8")
        covered = [a for f in self.fields for a in f.attributes] + ["seq"]
        declared = [f.name for f in dataclass_fields(self.cls)]
        if sorted(covered) != sorted(declared):
            raise InputError(f"{self.cls.__name__}: layout fields {sorted(covered)} do not "
                             f"match the dataclass fields {sorted(declared)}")
        fmt = "<BB" + "".join(f.code * f.count for f in self.fields)
        object.__setattr__(self, "packer", struct.Struct(fmt))

    @property
    def name(self) -> str:
        return self.cls.__name__

    @property
    def size(self) -> int:
        """Message size before SLIP framing: header, payload and CRC [bytes]."""
        return self.packer.size + CRC_SIZE


_FLAGS_DOC = "flags; unlisted bits are 0"

#: The wire layout, the one place to adapt to another firmware.
LAYOUT: tuple[MessageSpec, ...] = (
    MessageSpec(0x4D, BallMeasurement, "platform->pc", True, (
        Field("timestamp_us", "I", "firmware clock when the film was sampled; wraps", "µs",
              scale_doc="1 count = 1 µs"),
        Field("x", "h", "ball x in the plate frame", "m", POSITION_SCALE,
              scale_doc="1 count = 10 µm (±0.327 m)"),
        Field("y", "h", "ball y in the plate frame", "m", POSITION_SCALE,
              scale_doc="1 count = 10 µm (±0.327 m)"),
        Field("pressure", "H", "raw film pressure reading, 0 = none", "",
              scale_doc="firmware units"),
        Field("flags", "B", _FLAGS_DOC, bits=("contact", "servos_enabled")),
    )),
    MessageSpec(0x53, ServoSetpoints, "pc->platform", True, (
        Field("reply_to", "B",
              "seq of the measurement this command answers (0 unless `reply`)"),
        Field("flags", "B", _FLAGS_DOC, bits=("reply",)),
        Field("angles", "h", "servo angles 1..6, the firmware's sign and zero", "rad",
              ANGLE_SCALE, count=6, scale_doc="1 count = 0.01° (π/18000 rad)"),
    )),
    MessageSpec(0x43, Configuration, "pc->platform", False, (
        Field("version", "B", "protocol version of the sender"),
        Field("flags", "B", _FLAGS_DOC, bits=("servos_enabled", "streaming")),
        Field("measurement_rate_hz", "H", "measurement messages per second", "Hz"),
        Field("servo_rate_hz", "H", "servo pulse (update) rate", "Hz"),
        Field("film_oversampling", "B", "ADC samples averaged per axis", "samples"),
        Field("film_contact_threshold", "H", "raw pressure at or above which contact = 1", "",
              scale_doc="firmware units"),
        Field("film_settle_us", "H", "settling time after switching film axes", "µs"),
        Field("watchdog_ms", "H", "no setpoint this long while enabled: level, disable, FAULT",
              "ms"),
    )),
    MessageSpec(0x41, Acknowledgement, "platform->pc", False, (
        Field("version", "B", "protocol version of the firmware"),
        Field("acked_type", "B", "type byte of the acknowledged message (0: status)"),
        Field("acked_seq", "B", "seq of the acknowledged message"),
        Field("status", "B", "0 OK, 1 BAD_VERSION, 2 BAD_VALUE, 3 NOT_READY, 4 FAULT",
              enum=Status),
        Field("flags", "B", _FLAGS_DOC, bits=("servos_enabled", "streaming")),
        Field("rx_errors", "H", "bad frames received by the firmware (saturates)"),
        Field("timestamp_us", "I", "firmware clock; wraps", "µs", scale_doc="1 count = 1 µs"),
    )),
)

_BY_TYPE: dict[int, MessageSpec] = {s.type_id: s for s in LAYOUT}
_BY_CLASS: dict[type, MessageSpec] = {s.cls: s for s in LAYOUT}
if len(_BY_TYPE) != len(LAYOUT) or len(_BY_CLASS) != len(LAYOUT):
    raise InputError("LAYOUT: type bytes and classes must be unique")

#: The longest message of the layout [bytes]: the SLIP decoder's payload cap.
MAX_MESSAGE_SIZE = max(s.size for s in LAYOUT)


def spec_for(message: Message | type) -> MessageSpec:
    """The :class:`MessageSpec` of a message (instance or class)."""
    cls = message if isinstance(message, type) else type(message)
    try:
        return _BY_CLASS[cls]
    except KeyError:
        raise InputError(f"{cls.__name__} is not a message type of the layout") from None


def message_size(message: Message | type) -> int:
    """Size of a message before SLIP framing [bytes]."""
    return spec_for(message).size


# --- Encoding ----------------------------------------------------------------------------------
def _wire_int(value: object, code: str, what: str) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        try:
            as_int = int(value)  # type: ignore[call-overload]
        except (TypeError, ValueError):
            raise InputError(f"{what} = {plain(value)} is not an integer") from None
        if as_int != value:
            raise InputError(f"{what} = {plain(value)} is not an integer")
        value = as_int
    lo, hi = _INT_RANGES[code]
    if not lo <= value <= hi:
        raise InputError(f"{what} = {value} is outside the {_C_TYPES[code]} range [{lo}, {hi}]")
    return value


def _wire_scaled(value: object, f: Field, what: str) -> int:
    try:
        v = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        raise InputError(f"{what} = {plain(value)} is not a number") from None
    if not math.isfinite(v):
        raise InputError(f"{what} = {v} is not finite")
    counts = round(v / f.scale)  # type: ignore[operator]
    lo, hi = _INT_RANGES[f.code]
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


# --- Decoding ----------------------------------------------------------------------------------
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
        spec = _BY_TYPE.get(frame[0])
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


# --- Line budget -------------------------------------------------------------------------------
#: Rates a PC serial port or USB-serial adapter commonly offers [baud].
STANDARD_BAUD_RATES = (115200, 230400, 460800, 500000, 921600, 1000000, 1500000, 2000000)


@dataclass(frozen=True)
class LineBudget:
    """Line time per control tick, both directions, for one serial configuration.

    The tick's chain is: the film is sampled, the measurement frame crosses the line
    (``from_platform_time``), the PC computes (``reserve``), the setpoint frame crosses the
    line (``to_platform_time``); for the thesis's constant one-period delay the whole chain
    must end before the next sample, so ``line_time + reserve <= period``. (Each direction
    alone being below the period is necessary for throughput, and implied.)

    Attributes:
        baud: line rate [bit/s].
        rate_hz: tick rate [Hz].
        escaping: SLIP escaping assumed: "worst", "typical" or "none".
        to_platform_bytes: framed bytes per tick, PC -> platform.
        from_platform_bytes: framed bytes per tick, platform -> PC.
        reserve: time the PC needs inside the tick for computation [s].
        bits_per_byte: 10 for 8N1 (start bit, 8 data bits, stop bit).
    """

    baud: int
    rate_hz: float
    escaping: str
    to_platform_bytes: int
    from_platform_bytes: int
    reserve: float = 0.0
    bits_per_byte: int = 10

    @property
    def period(self) -> float:
        """Tick period [s]."""
        return 1.0 / self.rate_hz

    @property
    def byte_time(self) -> float:
        """Time of one byte on the line [s]."""
        return self.bits_per_byte / self.baud

    @property
    def to_platform_time(self) -> float:
        return self.to_platform_bytes * self.byte_time

    @property
    def from_platform_time(self) -> float:
        return self.from_platform_bytes * self.byte_time

    @property
    def line_time(self) -> float:
        """Both directions' line time per tick [s]."""
        return self.to_platform_time + self.from_platform_time

    @property
    def spare(self) -> float:
        """What is left of the period after line time and reserve [s] (negative: too much)."""
        return self.period - self.line_time - self.reserve

    @property
    def fits(self) -> bool:
        return self.spare >= 0.0

    @property
    def min_baud(self) -> float:
        """The lowest baud rate at which this traffic fits [bit/s] (inf if none)."""
        room = self.period - self.reserve
        if room <= 0:
            return math.inf
        return (self.to_platform_bytes + self.from_platform_bytes) * self.bits_per_byte / room

    def describe(self) -> str:
        """The numbers, on one line."""
        return (f"{self.baud} baud ({self.bits_per_byte} bits/byte, "
                f"{self.byte_time * 1e6:.1f} us/byte), {self.rate_hz:g} Hz "
                f"({self.period * 1e3:.3f} ms per tick), {self.escaping} SLIP escaping: "
                f"platform->PC {self.from_platform_bytes} B = "
                f"{self.from_platform_time * 1e3:.3f} ms, PC->platform "
                f"{self.to_platform_bytes} B = {self.to_platform_time * 1e3:.3f} ms, "
                f"line {self.line_time * 1e3:.3f} ms + reserve {self.reserve * 1e3:.3f} ms "
                f"= {(self.line_time + self.reserve) * 1e3:.3f} ms, spare "
                f"{self.spare * 1e3:.3f} ms")


def _per_tick_sizes(direction: str) -> tuple[int, ...]:
    return tuple(s.size for s in LAYOUT if s.per_tick and s.direction == direction)


def line_budget(baud: int, *, to_platform: Iterable[int] | None = None,
                from_platform: Iterable[int] | None = None, rate_hz: float = 200.0,
                escaping: str = "worst", reserve: float = 0.0,
                bits_per_byte: int = 10) -> LineBudget:
    """Compute the line time per tick (no check; see :func:`check_line_budget`).

    Args:
        baud: line rate [bit/s].
        to_platform: sizes [bytes] of the messages sent each tick PC -> platform, before
            SLIP framing; default: the layout's per-tick messages (one ServoSetpoints).
        from_platform: the same platform -> PC; default: one BallMeasurement.
        rate_hz: tick rate [Hz].
        escaping: "worst" (every byte escaped), "typical" (random bytes) or "none".
        reserve: computation time the tick needs besides the line [s].
        bits_per_byte: bits on the line per byte (10 for 8N1).
    """
    if not (isinstance(baud, int) and baud > 0):
        raise InputError(f"baud must be a positive integer; got {plain(baud)}")
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise InputError(f"rate_hz must be positive; got {plain(rate_hz)}")
    if not (math.isfinite(reserve) and reserve >= 0):
        raise InputError(f"reserve must be >= 0 s; got {plain(reserve)}")
    if bits_per_byte < 8:
        raise InputError(f"bits_per_byte must be at least 8; got {plain(bits_per_byte)}")
    down = _per_tick_sizes("pc->platform") if to_platform is None else tuple(to_platform)
    up = _per_tick_sizes("platform->pc") if from_platform is None else tuple(from_platform)
    for n in (*down, *up):
        if not (isinstance(n, int) and n >= 0):
            raise InputError(f"message sizes must be non-negative integers; got {plain(n)}")
    return LineBudget(
        baud=baud, rate_hz=float(rate_hz), escaping=escaping,
        to_platform_bytes=sum(framed_size(n, escaping) for n in down),
        from_platform_bytes=sum(framed_size(n, escaping) for n in up),
        reserve=float(reserve), bits_per_byte=bits_per_byte)


def check_line_budget(baud: int, *, to_platform: Iterable[int] | None = None,
                      from_platform: Iterable[int] | None = None, rate_hz: float = 200.0,
                      escaping: str = "worst", reserve: float = 0.0,
                      bits_per_byte: int = 10) -> LineBudget:
    """:func:`line_budget`, refusing a configuration that cannot keep the tick rate.

    Returns:
        The :class:`LineBudget` when it fits.

    Raises:
        InputError: the line time plus ``reserve`` exceeds the period; the message has the
            numbers and the lowest standard baud rate that would fit.
    """
    budget = line_budget(baud, to_platform=to_platform, from_platform=from_platform,
                         rate_hz=rate_hz, escaping=escaping, reserve=reserve,
                         bits_per_byte=bits_per_byte)
    if budget.fits:
        return budget
    need = budget.min_baud
    better = next((b for b in STANDARD_BAUD_RATES if b >= need), None)
    hint = (f"needs at least {need:.0f} baud" + (f" (e.g. {better})" if better else "")
            if math.isfinite(need) else "the reserve alone exceeds the period")
    raise InputError(f"the serial line cannot keep {rate_hz:g} Hz: {budget.describe()}; "
                     f"{hint}")


# --- Documentation tables (hil/PROTOCOL.md is generated from these) ---------------------------
def _format_scale(f: Field) -> str:
    if f.bits:
        return "; ".join(f"bit {i}: `{name}`" for i, name in enumerate(f.bits))
    if f.scale_doc:
        return f"{f.unit + ', ' if f.unit and f.scale is not None else ''}{f.scale_doc}"
    return f.unit or "-"


def layout_markdown() -> str:
    """The byte table of every message type, as Markdown."""
    lines: list[str] = []
    for spec in LAYOUT:
        lines.append(f"### 0x{spec.type_id:02X} `{spec.name}` ({spec.direction}, "
                     f"{spec.size} bytes{', every tick' if spec.per_tick else ''})")
        lines.append("")
        lines.append("| offset | size | type | field | meaning | units / scale |")
        lines.append("|---:|---:|---|---|---|---|")
        lines.append(f"| 0 | 1 | uint8 | type | message type, 0x{spec.type_id:02X} | - |")
        lines.append("| 1 | 1 | uint8 | seq | sender's sequence number, wraps 255 -> 0 | - |")
        offset = HEADER_SIZE
        for f in spec.fields:
            ctype = _C_TYPES[f.code] + (f"[{f.count}]" if f.count > 1 else "")
            lines.append(f"| {offset} | {f.size} | {ctype} | {f.name} | {f.meaning} | "
                         f"{_format_scale(f)} |")
            offset += f.size
        lines.append(f"| {offset} | 2 | uint16 BE | crc | CRC-16/CCITT-FALSE of bytes "
                     f"0..{offset - 1}, high byte first | - |")
        lines.append("")
    return "\n".join(lines)


def budget_markdown(bauds: Sequence[int] = (115200, 230400, 500000, 1000000),
                    rate_hz: float = 200.0) -> str:
    """The line budget table (bytes per message, time at each baud rate), as Markdown."""
    head = "| message | bytes | framed typical | framed worst | " + " | ".join(
        f"{b} baud: typical / worst [ms]" for b in bauds) + " |"
    lines = [head, "|---|---:|---:|---:|" + "---:|" * len(bauds)]

    def row(label: str, n_typ: int, n_worst: int, n: str) -> str:
        cells = [f"{n_typ * 10 / b * 1e3:.3f} / {n_worst * 10 / b * 1e3:.3f}" for b in bauds]
        return f"| {label} | {n} | {n_typ} | {n_worst} | " + " | ".join(cells) + " |"

    for spec in LAYOUT:
        lines.append(row(f"`{spec.name}` ({spec.direction})", framed_size(spec.size, "typical"),
                         framed_size(spec.size, "worst"), str(spec.size)))
    typ = line_budget(bauds[0], rate_hz=rate_hz, escaping="typical")
    worst = line_budget(bauds[0], rate_hz=rate_hz, escaping="worst")
    total_typ = typ.to_platform_bytes + typ.from_platform_bytes
    total_worst = worst.to_platform_bytes + worst.from_platform_bytes
    lines.append(row("**per tick, both ways**", total_typ, total_worst, "-"))
    period = 1e3 / rate_hz
    lines.append("")
    lines.append(f"Tick period at {rate_hz:g} Hz: {period:.3f} ms. Spare time per tick "
                 f"(period - line time, typical / worst): " + ", ".join(
                     f"{b} baud {period - total_typ * 1e4 / b:.3f} / "
                     f"{period - total_worst * 1e4 / b:.3f} ms" for b in bauds) + ".")
    return "\n".join(lines)


if __name__ == "__main__":  # pragma: no cover - documentation helper
    print(layout_markdown())
    print(budget_markdown())
