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

Modules: :mod:`~stewart.hil.protocol.crc` (CRC-16/CCITT-FALSE),
:mod:`~stewart.hil.protocol.slip` (framing), :mod:`~stewart.hil.protocol.messages` (the
message dataclasses), :mod:`~stewart.hil.protocol.layout` (:data:`LAYOUT`, the scales),
:mod:`~stewart.hil.protocol.codec` (encoder, decoder, counters),
:mod:`~stewart.hil.protocol.budget` (the line budget) and
:mod:`~stewart.hil.protocol.tables` (the tables of ``hil/PROTOCOL.md``); this package
exports their public names.
"""

from stewart._lazy import lazy_exports

__all__, __getattr__, __dir__ = lazy_exports(__name__, {
    "ANGLE_SCALE": "layout",
    "Acknowledgement": "messages",
    "BallMeasurement": "messages",
    "CRC16_CHECK": "crc",
    "CRC16_INIT": "crc",
    "CRC16_POLY": "crc",
    "CRC16_TABLE": "crc",
    "CRC_SIZE": "layout",
    "Configuration": "messages",
    "Field": "layout",
    "HEADER_SIZE": "layout",
    "LAYOUT": "layout",
    "LineBudget": "budget",
    "MAX_MESSAGE_SIZE": "layout",
    "Message": "messages",
    "MessageDecoder": "codec",
    "MessageEncoder": "codec",
    "MessageSpec": "layout",
    "POSITION_SCALE": "layout",
    "PROTOCOL_VERSION": "messages",
    "ProtocolCounters": "codec",
    "STANDARD_BAUD_RATES": "budget",
    "ServoSetpoints": "messages",
    "SlipDecoder": "slip",
    "Status": "messages",
    "budget_markdown": "tables",
    "check_line_budget": "budget",
    "crc16": "crc",
    "crc16_table_driven": "crc",
    "encode_body": "codec",
    "encode_message": "codec",
    "framed_size": "slip",
    "layout_markdown": "tables",
    "line_budget": "budget",
    "message_size": "layout",
    "spec_for": "layout",
})
