"""Reading episode logs (MCAP), complete or cut short by a killed recorder.

Everything that reads a log (replay, verify, the Rerun view, mocap's log
source, tests) goes through :func:`read_messages` or :class:`LogReader`, so a
truncated file, a file that is not MCAP and a log of another schema version are
handled in one place, each with one clear error.

The reader is sequential (services.recorder.mcap_scan, what mcap's StreamReader reads, faster): a file
without footer or summary is read up to its last complete chunk, which is exactly what a SIGKILL leaves.
"""

from __future__ import annotations

import json
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
from mcap.records import Channel, Message, Metadata, Schema

from services.kernel import messages as m
from services.kernel.errors import InputError
from services.recorder.mcap_scan import MAGIC as MCAP_MAGIC
from services.recorder.mcap_scan import scan


class LogError(InputError):
    """A log cannot be read as asked; the message names the file and what is wrong."""

    def __init__(self, path: str | Path, problem: str) -> None:
        super().__init__(problem, source=str(path))
        self.path = str(path)
        self.problem = problem


class TruncatedLogError(LogError):
    """The log ends without a footer (strict reading only; tolerant reading stops quietly)."""


class SchemaVersionError(LogError):
    """The log was written with another message schema version than this code speaks."""


@dataclass(frozen=True, slots=True)
class LoggedMessage:
    """One message of a log.

    topic: the Zenoh key it travelled on; sender/seq: the publisher and its
    sequence number; log_time_ns: when the recorder received it (host clock);
    publish_time_ns: the header stamp (the time base); data: the raw payload.
    """

    topic: str
    sender: str
    seq: int
    log_time_ns: int
    publish_time_ns: int
    schema_name: str
    data: bytes
    message_encoding: str = "json"


class _HeaderVersion(msgspec.Struct):
    version: int = m.SCHEMA_VERSION


class _VersionProbe(msgspec.Struct):
    """Just the header version of a JSON message (other fields are ignored)."""

    header: _HeaderVersion = msgspec.field(default_factory=_HeaderVersion)


_PROBE = msgspec.json.Decoder(_VersionProbe)


def schema_version_of(schema: Schema) -> int | None:
    """The version in a JSON schema's ``$id`` (".../v<N>"), or None when it has none."""
    if schema.encoding != "jsonschema":
        return None
    try:
        schema_id = json.loads(schema.data).get("$id", "")
    except (ValueError, AttributeError, RecursionError):
        return None
    _, sep, tail = str(schema_id).rpartition("/v")
    return int(tail) if sep and tail.isascii() and tail.isdigit() else None  # "v²" is no int


@dataclass
class LogReader:
    """Sequential reader of one log; after iterating, ``truncated``/``error`` say how it ended.

    tolerant: stop at the first damaged or missing record instead of raising
    (a file cut by SIGKILL). check_version: refuse messages whose schema ``$id``
    or header version is not :data:`services.kernel.messages.SCHEMA_VERSION`.
    """

    path: Path
    tolerant: bool = True
    check_version: bool = True
    schemas: dict[int, Schema] = field(default_factory=dict)
    channels: dict[int, Channel] = field(default_factory=dict)
    metadata: dict[str, dict[str, str]] = field(default_factory=dict)
    complete: bool = False
    truncated: bool = False
    error: str = ""
    message_count: int = 0

    def __post_init__(self) -> None:
        self.path = Path(self.path)
        if not self.path.exists():
            raise LogError(self.path, "no such file")
        if not self.path.is_file():
            raise LogError(self.path, "not a file")
        with self.path.open("rb") as f:
            head = f.read(len(MCAP_MAGIC))
        if not head:
            raise LogError(self.path, "empty file (the recorder was stopped before writing anything)")
        if head != MCAP_MAGIC[: len(head)] or len(head) < len(MCAP_MAGIC):
            raise LogError(self.path, "not an MCAP file (bad magic bytes)")

    def records(self) -> Iterator[Schema | Channel | Message | Metadata]:
        """Schema, Channel, Message and Metadata records in file order (schemas deduplicated)."""
        it = scan(self.path)
        while True:
            try:
                record = next(it)
            except StopIteration:
                self.complete = True
                return
            except Exception as exc:  # any damage ends a tolerant read (lz4, zstd, CRC, struct errors)
                self._stop(exc)
                return
            if isinstance(record, Message):
                self.message_count += 1
                yield record
            elif isinstance(record, Schema):
                if record.id not in self.schemas:
                    self.schemas[record.id] = record
                    yield record
            elif isinstance(record, Channel):
                if record.id not in self.channels:
                    self.channels[record.id] = record
                    yield record
            elif isinstance(record, Metadata):
                self.metadata[record.name] = dict(record.metadata)
                yield record

    def _stop(self, exc: BaseException) -> None:
        name = type(exc).__name__
        detail = str(exc) or name
        self.truncated = True
        self.error = f"log ends early after {self.message_count} messages ({detail})"
        if not self.tolerant:
            raise TruncatedLogError(self.path, self.error) from None

    def messages(self) -> Iterator[LoggedMessage]:
        """Every readable message, in file order."""
        checked: dict[int, bool] = {}
        for record in self.records():
            if not isinstance(record, Message):
                continue
            channel = self.channels.get(record.channel_id)
            if channel is None:
                raise LogError(self.path, f"message on unknown channel {record.channel_id}")
            schema = self.schemas.get(channel.schema_id)
            if self.check_version and channel.id not in checked:
                checked[channel.id] = True
                version = schema_version_of(schema) if schema is not None else None
                if version is not None and version != m.SCHEMA_VERSION:
                    raise SchemaVersionError(
                        self.path, f"channel {channel.topic} has schema {schema.name} v{version}; "
                        f"this tamp reads v{m.SCHEMA_VERSION} (use a matching tamp version)")
            if self.check_version and channel.message_encoding == "json":
                self._check_header_version(channel.topic, record)
            yield LoggedMessage(
                topic=channel.topic,
                sender=channel.metadata.get("sender", ""),
                seq=record.sequence,
                log_time_ns=record.log_time,
                publish_time_ns=record.publish_time,
                schema_name=schema.name if schema is not None else "",
                data=record.data,
                message_encoding=channel.message_encoding,
            )

    def _check_header_version(self, topic: str, record: Message) -> None:
        try:
            version = _PROBE.decode(record.data).header.version
        except (msgspec.DecodeError, msgspec.ValidationError, RecursionError):  # deep nesting: too
            return  # not our concern here: decoding the message itself reports it
        if version != m.SCHEMA_VERSION:
            raise SchemaVersionError(
                self.path, f"message seq {record.sequence} on {topic} has header.version {version}; "
                f"this tamp reads v{m.SCHEMA_VERSION} (use a matching tamp version)")


def read_messages(path: str | Path, tolerant: bool = True, *, check_version: bool = True
                  ) -> Iterator[LoggedMessage]:
    """Every readable message of a log, truncated or not (see :class:`LogReader`)."""
    return LogReader(Path(path), tolerant=tolerant, check_version=check_version).messages()


def decode_logged(msg: LoggedMessage) -> Any:
    """The typed message of a logged JSON message (None for keys with no known topic)."""
    topic = m.topic_for_key(msg.topic)
    if topic is None:
        return None
    return m.decode(msg.data, topic.type)
