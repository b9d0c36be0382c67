"""The wire layout: one :class:`MessageSpec` per message type, the one place to adapt.

Every message, before SLIP framing: type byte, sequence number, the fields of its row in
:data:`LAYOUT` (little-endian, no padding) and the CRC. The scales that convert SI values at
the API edge to the integers on the wire are :data:`POSITION_SCALE` and :data:`ANGLE_SCALE`;
no float is ever on the wire.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from dataclasses import field as dataclass_field
from dataclasses import fields as dataclass_fields
from enum import IntEnum

from stewart.exceptions import InputError, plain
from stewart.hil.protocol.messages import (
    Acknowledgement,
    BallMeasurement,
    Configuration,
    Message,
    ServoSetpoints,
    Status,
)

#: Ball position on the wire: signed counts of 10 µm [m per count]; int16 spans ±0.327 m.
POSITION_SCALE = 1e-5
#: Servo angle on the wire: signed counts of 0.01 degree [rad per count]; int16 spans ±327°.
ANGLE_SCALE = math.pi / 18000.0

#: Bytes before the payload (type, seq) and after it (the CRC).
HEADER_SIZE = 2
CRC_SIZE = 2


#: The range of each struct code's integer (the wire's integer types).
INT_RANGES = {
    "B": (0, 0xFF),
    "b": (-0x80, 0x7F),
    "H": (0, 0xFFFF),
    "h": (-0x8000, 0x7FFF),
    "I": (0, 0xFFFFFFFF),
    "i": (-0x80000000, 0x7FFFFFFF),
}
#: The C type of each struct code (the documentation's and the firmware's names).
C_TYPES = {"B": "uint8", "b": "int8", "H": "uint16", "h": "int16", "I": "uint32", "i": "int32"}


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
            if f.code not in INT_RANGES:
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

#: The layout by type byte and by message class.
SPEC_BY_TYPE: dict[int, MessageSpec] = {s.type_id: s for s in LAYOUT}
SPEC_BY_CLASS: dict[type, MessageSpec] = {s.cls: s for s in LAYOUT}
if len(SPEC_BY_TYPE) != len(LAYOUT) or len(SPEC_BY_CLASS) != len(LAYOUT):
    raise InputError("LAYOUT: type bytes and classes must be unique")

#: The longest message of the layout [bytes]: the SLIP decoder's payload cap.
MAX_MESSAGE_SIZE = max(s.size for s in LAYOUT)


def spec_for(message: Message | type) -> MessageSpec:
    """The :class:`MessageSpec` of a message (instance or class)."""
    cls = message if isinstance(message, type) else type(message)
    try:
        return SPEC_BY_CLASS[cls]
    except KeyError:
        raise InputError(f"{cls.__name__} is not a message type of the layout") from None


def message_size(message: Message | type) -> int:
    """Size of a message before SLIP framing [bytes]."""
    return spec_for(message).size
