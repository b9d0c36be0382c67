"""CRC-16/CCITT-FALSE, the checksum at the end of every message.

Polynomial 0x1021, initial value 0xFFFF, no reflection of input or output, final XOR
0x0000, check value 0x29B1 for the ASCII bytes ``123456789`` (also called
CRC-16/IBM-3740). :func:`crc16` computes it in C (``binascii``);
:func:`crc16_table_driven` is the firmware's way, kept as the reference for firmware
authors.
"""

from __future__ import annotations

import binascii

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
