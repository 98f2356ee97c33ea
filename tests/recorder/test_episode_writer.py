"""The recorder core: what gets written, with which schema and channel, and what is refused."""

from __future__ import annotations

import io
import json

import pytest

from services.bus import viz
from services.bus.session import attachment_for
from services.kernel import messages as m
from services.recorder.episode_writer import RECORDER_METADATA, EpisodeWriter
from services.recorder.logfile import LogReader, decode_logged


def _sample(key: str, msg: m.Message, sender: str, seq: int, stamp_ns: int) -> tuple[str, bytes, bytes]:
    msg.header = m.Header(sender=sender, seq=seq, stamp_ns=stamp_ns)
    return key, m.encode(msg), attachment_for(msg.header)


def _write(tmp_path, samples) -> tuple[LogReader, list]:
    path = tmp_path / "log.mcap"
    with path.open("wb") as f:
        writer = EpisodeWriter(f, scene_name="unit")
        results = [writer.add_sample(key, data, att, 1_000 + i) for i, (key, data, att) in enumerate(samples)]
        writer.finish()
    reader = LogReader(path, tolerant=False)
    return reader, results


def test_every_message_is_written_with_its_topic_schema(tmp_path):
    samples = [
        _sample(m.ROBOT_STATE.key, m.RobotState(base=m.BaseState(1.0, 2.0, 0.5), arm=m.ArmState()),
                "bridge", 0, 5),
        _sample(m.log_key("planner"), m.LogRecord(level="info", text="hi"), "planner", 0, 6),
        _sample(m.EPISODE_STATUS.key, m.EpisodeStatus(episode_id="e", state="planning"), "planner", 0, 7),
    ]
    samples.append((m.VIZ_TRANSFORMS_KEY, viz.encode_transforms(8, [("robot", m.Pose((1.0, 2.0, 0.0)))]),
                    attachment_for(m.Header("mocap", 0, 8))))
    reader, results = _write(tmp_path, samples)
    logged = list(reader.messages())
    assert results == ["written"] * 4
    assert [(x.topic, x.sender, x.publish_time_ns) for x in logged] == [
        (m.ROBOT_STATE.key, "bridge", 5), ("tamp/log/planner", "planner", 6),
        (m.EPISODE_STATUS.key, "planner", 7), (m.VIZ_TRANSFORMS_KEY, "mocap", 8)]
    assert [x.data for x in logged] == [s[1] for s in samples]
    for channel in reader.channels.values():
        schema = reader.schemas[channel.schema_id]
        assert schema.data, f"empty schema on {channel.topic}"
        if channel.message_encoding == "json":
            topic = m.topic_for_key(channel.topic)
            assert schema.name == m.schema_name(topic.type)
            assert json.loads(schema.data)["$id"] == f"{schema.name}/v{m.SCHEMA_VERSION}"
        else:
            assert (schema.name, schema.encoding, channel.message_encoding) == (
                "foxglove.FrameTransforms", "protobuf", "protobuf")
    assert decode_logged(logged[0]).base == m.BaseState(1.0, 2.0, 0.5)


def test_one_channel_per_key_and_sender_and_gaps_counted(tmp_path):
    status = m.EpisodeStatus(episode_id="e", state="planning")
    samples = [_sample(m.EPISODE_STATUS.key, status, "a", seq, seq) for seq in (0, 1, 4, 5)]  # 2, 3 missing
    samples += [_sample(m.EPISODE_STATUS.key, status, "b", seq, seq) for seq in (0, 1, 2)]
    reader, _ = _write(tmp_path, samples)
    logged = list(reader.messages())
    channels = sorted((c.topic, c.metadata["sender"]) for c in reader.channels.values())
    assert channels == [(m.EPISODE_STATUS.key, "a"), (m.EPISODE_STATUS.key, "b")]
    assert [x.seq for x in logged if x.sender == "a"] == [0, 1, 4, 5]
    meta = reader.metadata[RECORDER_METADATA]
    assert meta["gaps"] == "2"
    assert meta["messages"] == "7"
    assert json.loads(meta["gaps_by_channel"]) == {f"{m.EPISODE_STATUS.key}|a": 2}


@pytest.mark.parametrize(("key", "payload", "attachment", "reason"), [
    (m.ROBOT_STATE.key, b'{"base": "not a base"}', attachment_for(m.Header("x", 0, 0)), "malformed"),
    (m.ROBOT_STATE.key, b"\xff\xfe", attachment_for(m.Header("x", 0, 0)), "malformed"),
    (m.VIZ_TRANSFORMS_KEY, b"\xff\xff\xff", attachment_for(m.Header("x", 0, 0)), "malformed"),
    ("tamp/not/a/topic", b"{}", attachment_for(m.Header("x", 0, 0)), "unknown_key"),
    (m.LOG.key.replace("*", "a/b"), b"{}", attachment_for(m.Header("x", 0, 0)), "unknown_key"),
    (m.ROBOT_STATE.key, m.encode(m.RobotState(base=m.BaseState(0, 0, 0), arm=m.ArmState())), None,
     "no_attachment"),
    (m.ROBOT_STATE.key, m.encode(m.RobotState(base=m.BaseState(0, 0, 0), arm=m.ArmState())), b"x\x1fnan",
     "no_attachment"),
])
def test_refused_samples_are_counted_by_reason_and_not_written(tmp_path, key, payload, attachment, reason):
    good = _sample(m.log_key("a"), m.LogRecord(level="info", text="ok"), "a", 0, 1)
    reader, results = _write(tmp_path, [good, (key, payload, attachment)])
    assert results == ["written", reason]
    assert [x.topic for x in reader.messages()] == [m.log_key("a")]
    meta = reader.metadata[RECORDER_METADATA]
    assert meta[f"dropped_{reason}"] == "1"
    assert meta["messages"] == "1"


def test_old_header_version_is_refused_by_the_recorder(tmp_path):
    old = m.LogRecord(level="info", text="old")
    old.header = m.Header(sender="a", seq=0, stamp_ns=0, version=m.SCHEMA_VERSION + 1)
    reader, results = _write(tmp_path, [(m.log_key("a"), m.encode(old), attachment_for(old.header))])
    assert results == ["malformed"]


def test_flush_makes_messages_readable_before_finish(tmp_path):
    buf = io.BytesIO()
    writer = EpisodeWriter(buf)
    key, data, att = _sample(m.log_key("a"), m.LogRecord(level="info", text="x"), "a", 0, 1)
    writer.add_sample(key, data, att, 1)
    writer.flush()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(buf.getvalue())
    reader = LogReader(cut)
    assert [x.data for x in reader.messages()] == [data]
    assert reader.truncated and not reader.complete


@pytest.mark.parametrize("chunk_size", [200, 4096, 1 << 20])
def test_the_chunked_writer_writes_the_bytes_of_mcaps_writer(chunk_size):
    """ChunkedWriter's one-write add_message: the same file as mcap's Writer, chunk by chunk, byte for byte."""
    import random

    from mcap.writer import CompressionType, Writer

    from services.recorder.episode_writer import ChunkedWriter

    rng = random.Random(7)
    files = []
    for cls in (Writer, ChunkedWriter):
        out = io.BytesIO()
        writer = cls(out, chunk_size=chunk_size, compression=CompressionType.LZ4)
        writer.start(profile="", library="test")
        schema = writer.register_schema("s", "jsonschema", b"{}")
        channels = [writer.register_channel(f"tamp/c{i}", "json", schema, {"sender": "x"}) for i in range(3)]
        rng.seed(7)
        for i in range(500):
            if i == 250:
                writer.flush()  # closes the chunk in progress
            writer.add_message(channel_id=rng.choice(channels), log_time=rng.randrange(10**9, 2 * 10**9),
                               data=bytes(rng.randrange(256) for _ in range(rng.randrange(0, 80))),
                               publish_time=rng.randrange(2**63), sequence=rng.randrange(2**32))
        writer.finish()
        files.append(out.getvalue())
    assert files[0] == files[1]
