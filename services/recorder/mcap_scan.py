"""An MCAP file's Schema, Channel, Message and Metadata records, read fast, in file order.

mcap's StreamReader reads field by field through a stream wrapper that checksums every read; reading a
demo-1 log (30,000 messages) took it 0.20 CPU-s, a large part of every `tamp view`, `tamp audit` and test
that reads a log back. This reads the file's bytes at once and the records with ``struct.unpack_from``:
0.115 CPU-s for the same records, most of it making mcap's Message objects (LogReader.messages: 0.307 ->
0.217 CPU-s, benchmarks/results/issue21/session19.txt). (Not mmap: a file cut shorter
while mapped kills the reader with SIGBUS, where a read just ends.)

It yields what StreamReader(validate_crcs=True).records yields of those four kinds (mcap's own record
types, equal field by field: tests/recorder/test_mcap_scan.py) and checks what it checks: the magic at
both ends, the record length limit, each chunk's CRC and the data section's CRC at DataEnd. Where the
file is damaged or cut short it raises :class:`McapDamage` (or a decompressor's error) at the first
record it cannot read, after yielding everything before it. Records are delimited by their length, as
the MCAP specification says; a field running past its record's end is damage.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema

MAGIC = b"\x89MCAP0\r\n"
RECORD_SIZE_LIMIT = 4 * 2**30
"""StreamReader's default bound on a record's length (4 GiB): a larger one is damage."""

FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, METADATA, DATA_END = 0x02, 0x03, 0x04, 0x05, 0x06, 0x0C, 0x0F
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_CHUNK_HEAD = struct.Struct("<QQQI")  # message start and end time, uncompressed size, uncompressed CRC


class McapDamage(ValueError):
    """A record that cannot be read: cut short, past its record, or failing its CRC."""


class _Fields:
    """Reads fields from buf[pos:end], refusing to read past end."""

    __slots__ = ("buf", "pos", "end")

    def __init__(self, buf: bytes | memoryview, pos: int, end: int) -> None:
        self.buf, self.pos, self.end = buf, pos, end

    def take(self, n: int) -> int:
        start = self.pos
        if n < 0 or start + n > self.end:
            raise McapDamage(f"a field of {n} bytes runs past its record (at byte {start})")
        self.pos = start + n
        return start

    def u16(self) -> int:
        return struct.unpack_from("<H", self.buf, self.take(2))[0]

    def u32(self) -> int:
        return struct.unpack_from("<I", self.buf, self.take(4))[0]

    def u64(self) -> int:
        return struct.unpack_from("<Q", self.buf, self.take(8))[0]

    def raw(self, n: int) -> bytes:
        start = self.take(n)
        return bytes(self.buf[start:start + n])

    def string(self) -> str:
        return self.raw(self.u32()).decode("utf-8")

    def string_map(self) -> dict[str, str]:
        size = self.u32()
        inner = _Fields(self.buf, self.take(size), self.pos)
        out = {}
        while inner.pos < inner.end:
            key = inner.string()
            out[key] = inner.string()
        return out


def _schema(f: _Fields) -> Schema:
    schema_id, name, encoding = f.u16(), f.string(), f.string()
    return Schema(id=schema_id, name=name, encoding=encoding, data=f.raw(f.u32()))


def _channel(f: _Fields) -> Channel:
    channel_id, schema_id, topic, encoding = f.u16(), f.u16(), f.string(), f.string()
    return Channel(id=channel_id, schema_id=schema_id, topic=topic, message_encoding=encoding,
                   metadata=f.string_map())


def _message(buf: bytes | memoryview, start: int, end: int) -> Message:
    if end - start < _MESSAGE_HEAD.size:
        raise McapDamage(f"a message record of {end - start} bytes (at byte {start})")
    channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(buf, start)
    return Message(channel_id=channel_id, sequence=sequence, log_time=log_time, publish_time=publish_time,
                   data=bytes(buf[start + _MESSAGE_HEAD.size:end]))


def _chunk_records(f: _Fields) -> Iterator[Schema | Channel | Message]:
    """The Schema, Channel and Message records of a chunk (decompressed, its CRC checked)."""
    _, _, size, crc = _CHUNK_HEAD.unpack_from(f.buf, f.take(_CHUNK_HEAD.size))
    compression = f.string()
    data = f.raw(f.u64())
    if compression == "lz4":
        import lz4.frame

        data = lz4.frame.decompress(data)
    elif compression == "zstd":
        import zstandard

        data = zstandard.decompress(data, size)
    if crc != 0 and zlib.crc32(data) != crc:
        raise McapDamage("a chunk fails its CRC")
    pos, n = 0, len(data)
    while pos < n:
        if pos + 9 > n:
            raise McapDamage("a chunk ends inside a record's opcode and length")
        op = data[pos]
        (length,) = struct.unpack_from("<Q", data, pos + 1)
        start, end = pos + 9, pos + 9 + length
        if end > n:
            raise McapDamage("a record runs past the end of its chunk")
        if op == MESSAGE:
            yield _message(data, start, end)
        elif op == SCHEMA:
            yield _schema(_Fields(data, start, end))
        elif op == CHANNEL:
            yield _channel(_Fields(data, start, end))
        pos = end


def scan(path: str | Path) -> Iterator[Schema | Channel | Message | Metadata]:
    """The file's Schema, Channel, Message and Metadata records in file order (chunks opened), up to its
    Footer; McapDamage at the first record that cannot be read."""
    buf = memoryview(Path(path).read_bytes())  # the whole file; not mmap (see the module docstring)
    n = len(buf)
    if bytes(buf[:len(MAGIC)]) != MAGIC:
        raise McapDamage("no MCAP magic at the start")
    pos = len(MAGIC)
    while True:
        if pos + 9 > n:
            raise McapDamage(f"the file ends at byte {n}, inside or before a record")
        op = buf[pos]
        (length,) = struct.unpack_from("<Q", buf, pos + 1)
        if length > RECORD_SIZE_LIMIT:
            raise McapDamage(f"a record of {length} bytes, more than the {RECORD_SIZE_LIMIT} allowed")
        start, end = pos + 9, pos + 9 + length
        if end > n:
            raise McapDamage(f"the file ends at byte {n}, inside a record of {length} bytes")
        fields = _Fields(buf, start, end)
        if op == CHUNK:
            yield from _chunk_records(fields)
        elif op == MESSAGE:
            yield _message(buf, start, end)
        elif op == SCHEMA:
            yield _schema(fields)
        elif op == CHANNEL:
            yield _channel(fields)
        elif op == METADATA:
            yield Metadata(name=fields.string(), metadata=fields.string_map())
        elif op == DATA_END:
            crc = fields.u32()
            if crc != 0 and zlib.crc32(buf[:pos]) != crc:
                raise McapDamage("the data section fails its CRC")
        elif op == FOOTER:
            if bytes(buf[end:end + len(MAGIC)]) != MAGIC:
                raise McapDamage("no MCAP magic after the footer")
            return
        pos = end
