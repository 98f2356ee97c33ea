"""The recorder's core: bus samples in, a trustworthy MCAP log out. No Zenoh here.

A sample is written only if its key belongs to a known topic, it carries a valid
sender/seq/stamp attachment and its payload decodes as the topic's type; the rest
is counted by reason, so replay can trust every message of the log. Each
(key, sender) gets its own channel with the topic's schema, and sequence gaps
are counted per channel.
"""

from __future__ import annotations

import itertools
import json
import struct
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import IO, Any

import msgspec
from google.protobuf.message import DecodeError as ProtobufDecodeError
from mcap.opcode import Opcode
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from services.bus import viz
from services.bus.session import parse_attachment
from services.kernel import messages as m

RECORDER_METADATA = "tamp.recorder"
RECORDING_METADATA = "tamp.recording"
CHUNK_SIZE_BYTES = 256 * 1024

DROP_REASONS = ("malformed", "unknown_key", "no_attachment", "backlog")
"""Why a sample is not in the log. backlog: the disk was too slow and the recorder's queue stayed full
(counted by :class:`services.recorder.recorder.Recording`, not here)."""


_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
"""A Message record up to its data: opcode, record length, channel id, sequence, log time, publish time."""


class _PackedMessageIndex(MessageIndex):
    """mcap's MessageIndex, its entries packed in one struct call (mcap writes two 8-byte fields per entry,
    one call each: 60,000 calls per demo-1 log). The same bytes."""

    def write(self, stream: Any) -> None:
        stream.start_record(Opcode.MESSAGE_INDEX)
        stream.write2(self.channel_id)
        stream.write4(len(self.records) * 16)
        stream.write(struct.pack(f"<{2 * len(self.records)}Q", *itertools.chain.from_iterable(self.records)))
        stream.finish_record()


class ChunkedWriter(Writer):
    """mcap's Writer, with a message added to the open chunk in one write.

    mcap's own add_message makes a Message object and writes it field by field (six small writes
    and a seek back for the length); at tens of thousands of messages a second that was most of
    the recorder's time. This does the same bookkeeping (statistics, the chunk's time range and
    message index) and writes the same bytes (tests/recorder/test_episode_writer.py compares the
    files byte for byte). If the mcap in use is laid out differently it is mcap's add_message.
    """

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        chunk = getattr(self, "_Writer__chunk_builder", None)
        self._fast = (chunk is not None and hasattr(self, "_Writer__statistics")
                      and hasattr(self, "_Writer__maybe_finalize_chunk")
                      and hasattr(getattr(chunk, "record_writer", None), "_buffer")
                      and all(hasattr(chunk, a) for a in ("num_messages", "message_indices", "message_start_time",
                                                            "message_end_time")))

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        if not self._fast:
            super().add_message(channel_id=channel_id, log_time=log_time, data=data,
                                publish_time=publish_time, sequence=sequence)
            return
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        stats.message_start_time = log_time if stats.message_count == 0 else min(log_time, stats.message_start_time)
        stats.message_end_time = max(log_time, stats.message_end_time)
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1
        chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
        chunk.message_start_time = log_time if chunk.num_messages == 0 else min(chunk.message_start_time, log_time)
        chunk.message_end_time = max(chunk.message_end_time, log_time)
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = _PackedMessageIndex(channel_id=channel_id, records=[])
        buffer = chunk.record_writer._buffer
        index.records.append((log_time, buffer.tell()))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(Opcode.MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time))
        buffer.write(data)
        self._Writer__maybe_finalize_chunk()  # type: ignore[attr-defined]


@dataclass
class SequenceGaps:
    """Per-publisher sequence bookkeeping of one channel.

    gaps: sequence numbers never seen between two seen ones; restarts: times the
    sequence went backwards (a publisher restarted).
    """

    next_seq: int | None = None
    gaps: int = 0
    restarts: int = 0

    def see(self, seq: int) -> None:
        if self.next_seq is not None:
            if seq > self.next_seq:
                self.gaps += seq - self.next_seq
            elif seq < self.next_seq:
                self.restarts += 1
        self.next_seq = seq + 1


@dataclass(frozen=True)
class _Encoding:
    schema_name: str
    schema_encoding: str
    schema_data: bytes
    message_encoding: str
    validate: Callable[[bytes], Any]


def _json_encoding(topic: m.Topic) -> _Encoding:
    return _Encoding(
        schema_name=m.schema_name(topic.type), schema_encoding="jsonschema",
        schema_data=json.dumps(m.json_schema(topic.type), sort_keys=True).encode(),
        message_encoding="json", validate=lambda data: m.decode(data, topic.type))


def _transforms_encoding() -> _Encoding:
    return _Encoding(
        schema_name=viz.TRANSFORMS_SCHEMA, schema_encoding="protobuf",
        schema_data=viz.file_descriptor_set(), message_encoding="protobuf",
        validate=viz.decode_transforms)


_VALIDATION_ERRORS = (msgspec.ValidationError, msgspec.DecodeError, UnicodeDecodeError, ProtobufDecodeError)


@dataclass
class RecorderStats:
    """What the recorder wrote and what it refused."""

    messages: int = 0
    dropped: dict[str, int] = field(default_factory=lambda: dict.fromkeys(DROP_REASONS, 0))
    dropped_keys: dict[str, int] = field(default_factory=dict)
    channels: dict[tuple[str, str], SequenceGaps] = field(default_factory=dict)

    def add_dropped(self, reason: str, key: str, n: int = 1) -> None:
        """Count ``n`` samples of ``key`` not written, for ``reason`` (one of :data:`DROP_REASONS`)."""
        self.dropped[reason] += n
        self.dropped_keys[key] = self.dropped_keys.get(key, 0) + n

    @property
    def gaps(self) -> int:
        return sum(c.gaps for c in self.channels.values())

    @property
    def restarts(self) -> int:
        return sum(c.restarts for c in self.channels.values())

    def as_metadata(self) -> dict[str, str]:
        """The "tamp.recorder" MCAP metadata (MCAP metadata values are strings)."""
        data = {
            "messages": str(self.messages),
            "gaps": str(self.gaps),
            "restarts": str(self.restarts),
            "channels": str(len(self.channels)),
            "schema_version": str(m.SCHEMA_VERSION),
        }
        for reason in DROP_REASONS:
            data[f"dropped_{reason}"] = str(self.dropped[reason])
        data["gaps_by_channel"] = json.dumps(
            {f"{k}|{s}": c.gaps for (k, s), c in sorted(self.channels.items()) if c.gaps}, sort_keys=True)
        data["dropped_by_key"] = json.dumps(dict(sorted(self.dropped_keys.items())))
        return data

    def summary_line(self) -> str:
        dropped = ", ".join(f"{r} {self.dropped[r]}" for r in DROP_REASONS)
        line = (f"{self.messages} messages on {len(self.channels)} channels, {self.gaps} sequence gaps, "
                f"{self.restarts} restarts; dropped: {dropped}")
        gappy = [f"{key} from {sender}: {c.gaps}"
                 for (key, sender), c in sorted(self.channels.items()) if c.gaps]
        return line + (f" (gaps on {'; '.join(gappy)})" if gappy else "")


class EpisodeWriter:
    """Writes bus samples into an MCAP stream; ``flush()`` closes the chunk so a kill loses little."""

    def __init__(self, output: IO[bytes], *, scene_name: str = "episode",
                 chunk_size: int = CHUNK_SIZE_BYTES, started_utc: str = "") -> None:
        self._stream = output
        self._writer = ChunkedWriter(output, chunk_size=chunk_size, compression=CompressionType.LZ4)
        self._writer.start(profile="", library="tamp-recorder")
        self._writer.add_metadata(RECORDING_METADATA, {
            "scene_name": scene_name, "started_utc": started_utc, "schema_version": str(m.SCHEMA_VERSION)})
        self._writer.flush()
        self.stats = RecorderStats()
        self._encodings: dict[str, _Encoding | None] = {}
        self._schema_ids: dict[str, int] = {}
        self._channel_ids: dict[tuple[str, str], int] = {}
        self._finished = False

    def _encoding(self, key: str) -> _Encoding | None:
        if key not in self._encodings:
            if key == m.VIZ_TRANSFORMS_KEY:
                enc: _Encoding | None = _transforms_encoding()
            else:
                topic = m.topic_for_key(key)
                enc = _json_encoding(topic) if topic is not None else None
            self._encodings[key] = enc
        return self._encodings[key]

    def _drop(self, reason: str, key: str) -> str:
        self.stats.add_dropped(reason, key)
        return reason

    def add_sample(self, key: str, payload: bytes, attachment: bytes | None, receive_ns: int) -> str:
        """Write one sample; returns "written" or the reason it was dropped."""
        enc = self._encoding(key)
        if enc is None:
            return self._drop("unknown_key", key)
        parsed = parse_attachment(attachment)
        if parsed is None or not (0 <= parsed[1] < 2**32 and 0 <= parsed[2] < 2**64):
            # MCAP stores seq as uint32 and the stamp as uint64: out of range is as unusable as absent
            return self._drop("no_attachment", key)
        sender, seq, stamp_ns = parsed
        try:
            enc.validate(payload)
        except _VALIDATION_ERRORS:
            return self._drop("malformed", key)
        channel_id = self._channel(key, sender, enc)
        self.stats.channels[(key, sender)].see(seq)
        self._writer.add_message(channel_id=channel_id, log_time=receive_ns, data=payload,
                                 publish_time=stamp_ns, sequence=seq)
        self.stats.messages += 1
        return "written"

    def _channel(self, key: str, sender: str, enc: _Encoding) -> int:
        channel_id = self._channel_ids.get((key, sender))
        if channel_id is None:
            schema_id = self._schema_ids.get(enc.schema_name)
            if schema_id is None:
                schema_id = self._writer.register_schema(
                    enc.schema_name, enc.schema_encoding, enc.schema_data)
                self._schema_ids[enc.schema_name] = schema_id
            channel_id = self._writer.register_channel(key, enc.message_encoding, schema_id,
                                                       metadata={"sender": sender})
            self._channel_ids[(key, sender)] = channel_id
            self.stats.channels[(key, sender)] = SequenceGaps()
        return channel_id

    def flush(self) -> None:
        """Close the chunk in progress and push it to the file (what survives a SIGKILL)."""
        if not self._finished:
            self._writer.flush()

    def finish(self) -> None:
        """Write the statistics metadata, summary and footer (idempotent)."""
        if self._finished:
            return
        self._finished = True
        self._writer.add_metadata(RECORDER_METADATA, self.stats.as_metadata())
        self._writer.finish()
        self._stream.flush()
