"""Turn a log cut short by a killed recorder into a valid MCAP file.

Every complete message (and its schema, channel and any metadata) is copied into
a new file with a summary and footer; the damaged tail is left behind. Sequence
gaps are recounted from what survived, since the recorder never wrote its own
counts.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from mcap.records import Channel, Message, Metadata, Schema
from mcap.writer import CompressionType, Writer

from services.recorder.episode_writer import RECORDER_METADATA, SequenceGaps
from services.recorder.logfile import LogError, LogReader

RECOVERY_METADATA = "tamp.recovery"


@dataclass(frozen=True)
class RecoveryReport:
    """What was saved: messages copied, whether the source was cut short, and where it ended."""

    messages: int
    channels: int
    gaps: int
    truncated: bool
    error: str


def recover(broken: str | Path, fixed: str | Path) -> RecoveryReport:
    """Copy every complete message of ``broken`` into a new valid log ``fixed``."""
    broken, fixed = Path(broken), Path(fixed)
    if broken.resolve() == fixed.resolve():
        raise LogError(fixed, "the recovered file must not overwrite the broken one")
    reader = LogReader(broken, tolerant=True, check_version=False)
    fixed.parent.mkdir(parents=True, exist_ok=True)
    schema_ids: dict[int, int] = {}
    channel_ids: dict[int, int] = {}
    gaps: dict[int, SequenceGaps] = {}
    metadata: list[Metadata] = []
    count = 0
    with fixed.open("wb") as f:
        writer = Writer(f, compression=CompressionType.LZ4)
        writer.start(profile="", library="tamp-recorder-recover")
        for record in reader.records():
            if isinstance(record, Schema):
                schema_ids[record.id] = writer.register_schema(record.name, record.encoding, record.data)
            elif isinstance(record, Channel):
                channel_ids[record.id] = writer.register_channel(
                    record.topic, record.message_encoding, schema_ids.get(record.schema_id, 0),
                    metadata=dict(record.metadata))
                gaps[record.id] = SequenceGaps()
            elif isinstance(record, Message):
                if record.channel_id not in channel_ids:
                    continue  # a message whose channel record was lost cannot be described
                gaps[record.channel_id].see(record.sequence)
                writer.add_message(channel_ids[record.channel_id], record.log_time, record.data,
                                   record.publish_time, record.sequence)
                count += 1
            elif isinstance(record, Metadata):
                metadata.append(record)
        for meta in metadata:
            writer.add_metadata(meta.name, dict(meta.metadata))
        total_gaps = sum(g.gaps for g in gaps.values())
        report = RecoveryReport(messages=count, channels=len(channel_ids), gaps=total_gaps,
                                truncated=reader.truncated, error=reader.error)
        if not any(meta.name == RECORDER_METADATA for meta in metadata):
            writer.add_metadata(RECORDER_METADATA, {"messages": str(count), "gaps": str(total_gaps),
                                                    "channels": str(len(channel_ids)), "recovered": "true"})
        writer.add_metadata(RECOVERY_METADATA, {
            "source": str(broken), "messages": str(count), "truncated": str(reader.truncated).lower(),
            "error": reader.error})
        writer.finish()
    return report
