"""The emulated boards' side of stretch_body's serial framing: COBS with a Modbus CRC-16.

stretch_body frames every transport packet as COBS(payload + CRC-16/MODBUS big-endian) + 0x00
(``stretch_body.cobbs_framing``, after PacketSerial's COBS.h). The emulated firmware decodes what
stretch_body sends and frames its replies with this module, written from the same spec and not
with stretch_body's class: a second implementation, so a framing bug on either side fails the
transport instead of cancelling out, and a table CRC, so the emulator does not double the
bit-by-bit CRC that stretch_body's pure-Python class spends most of a test's time in.
"""

from __future__ import annotations


def _crc_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xA001 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


_TABLE = _crc_table()


def crc16_modbus(data: bytes) -> int:
    """CRC-16/MODBUS (reflected polynomial 0xA001, initial value 0xFFFF) of ``data``."""
    crc = 0xFFFF
    for byte in data:
        crc = (crc >> 8) ^ _TABLE[(crc ^ byte) & 0xFF]
    return crc


def cobs_encode(data: bytes) -> bytes:
    """COBS: every zero byte becomes the distance to the next one; a block holds at most 254 bytes."""
    out = bytearray()
    for run in data.split(b"\x00"):
        while len(run) >= 254:
            out.append(0xFF)
            out += run[:254]
            run = run[254:]
        out.append(len(run) + 1)
        out += run
    return bytes(out)


def cobs_decode(data: bytes) -> bytes:
    """The inverse of :func:`cobs_encode`; ValueError if a block runs past the end or a code is 0."""
    out = bytearray()
    i, n = 0, len(data)
    while i < n:
        code = data[i]
        if code == 0 or (i + code > n and code != 1):
            raise ValueError(f"COBS block of {code} at byte {i} of {n}")
        out += data[i + 1:i + code]
        i += code
        if code != 0xFF and i != n:
            out.append(0)
    return bytes(out)


def frame(payload: bytes) -> bytes:
    """A packet as it goes on the wire: COBS(payload + CRC, big-endian) and the 0x00 delimiter."""
    crc = crc16_modbus(payload)
    return cobs_encode(payload + bytes([crc >> 8, crc & 0xFF])) + b"\x00"


def unframe(encoded: bytes) -> bytes:
    """The payload of one wire packet without its delimiter; ValueError on a bad block or CRC."""
    decoded = cobs_decode(encoded)
    if len(decoded) < 2:
        raise ValueError(f"a frame of {len(decoded)} bytes has no CRC")
    payload, crc = decoded[:-2], (decoded[-2] << 8) | decoded[-1]
    if crc16_modbus(payload) != crc:
        raise ValueError(f"CRC {crc:#06x} does not match the payload's {crc16_modbus(payload):#06x}")
    return payload
