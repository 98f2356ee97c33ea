"""The log source reads poses back from MCAP files written here with mcap's own Writer."""

from __future__ import annotations

import json

import pytest
from mcap.writer import Writer

from services.kernel import messages as m
from services.mocap.frame_filter import DropCounts
from services.mocap.frames import ContentsObservation, Frame
from services.mocap.log_source import MALFORMED_LOG_MESSAGE, LogSourceError, read_log
from tests.mocap.helpers import MS, body


def write_log(path, messages: list[tuple[m.Topic, m.Message]], extra: list[tuple[m.Topic, bytes]] = (),
              chunk_size: int = 1024 * 1024):
    """An MCAP file with one JSON channel per topic, as the recorder writes them."""
    with path.open("wb") as stream:
        writer = Writer(stream, chunk_size=chunk_size)
        writer.start()
        channels = {}
        for topic in {t.key: t for t, _ in [*messages, *extra]}.values():
            schema = writer.register_schema(name=m.schema_name(topic.type), encoding="jsonschema",
                                            data=json.dumps(m.json_schema(topic.type)).encode())
            channels[topic.key] = writer.register_channel(topic=topic.key, message_encoding="json",
                                                          schema_id=schema)
        for seq, (topic, msg) in enumerate(messages):
            writer.add_message(channels[topic.key], log_time=msg.header.stamp_ns, data=m.encode(msg),
                               publish_time=msg.header.stamp_ns, sequence=seq)
        for topic, raw in extra:
            writer.add_message(channels[topic.key], log_time=0, data=raw, publish_time=0)
        writer.finish()


def mocap_frame(number: int, stamp_ns: int, x: float) -> m.MocapFrame:
    msg = m.MocapFrame(frame=number, bodies=[body("stretch", (x, 0.0, 0.0), id=1),
                                              body("ladle", (1.0, x, 0.75), id=2)])
    msg.header = m.Header(sender="mocap", seq=number, stamp_ns=stamp_ns)
    return msg


def test_mocap_frames_read_back_equal(tmp_path):
    sent = [mocap_frame(i, 1000 * MS + i * 4 * MS, 0.01 * i) for i in range(20)]
    path = tmp_path / "episode.mcap"
    write_log(path, [(m.MOCAP_FRAME, f) for f in sent])
    got = list(read_log(path))
    assert all(isinstance(g, Frame) for g in got)
    expected = [(s.frame, s.header.stamp_ns, s.bodies) for s in sent]
    assert [(g.number, g.stamp_ns, g.bodies) for g in got] == expected


def test_truth_only_log_is_upsampled_with_contents(tmp_path):
    truths = []
    for k in range(11):  # 0.2 s at 50 Hz
        t = m.SimTruth(robot=m.Pose(position=(0.1 * k, 0.0, 0.0)),
                       bodies=[m.TruthBody(name="pot", pose=m.Pose(position=(1.0, 0.5, 0.75)),
                                           has=["liquid"])])
        t.header = m.Header(sender="bridge", seq=k, stamp_ns=k * 20 * MS)
        truths.append(t)
    path = tmp_path / "truth.mcap"
    write_log(path, [(m.SIM_TRUTH, t) for t in truths])
    items = list(read_log(path))
    frames = [i for i in items if isinstance(i, Frame)]
    contents = [i for i in items if isinstance(i, ContentsObservation)]
    assert len(frames) == 49  # 0 .. 0.2 s on the 240 Hz grid
    assert len(contents) == 11 and contents[-1].has == {"pot": ["liquid"]}


def test_malformed_message_is_counted_and_skipped(tmp_path):
    path = tmp_path / "bad.mcap"
    write_log(path, [(m.MOCAP_FRAME, mocap_frame(0, 4 * MS, 0.0))],
              extra=[(m.MOCAP_FRAME, b'{"frame": "not a number"}')])
    drops = DropCounts()
    got = list(read_log(path, drops))
    assert len(got) == 1
    assert drops.snapshot() == {MALFORMED_LOG_MESSAGE: 1}


@pytest.mark.parametrize("content, problem", [(None, "no such file"), (b"hello", "not an MCAP file")])
def test_unusable_file_is_one_clear_error(tmp_path, content, problem):
    path = tmp_path / "x.mcap"
    if content is not None:
        path.write_bytes(content)
    with pytest.raises(LogSourceError, match=problem):
        list(read_log(path))


def test_log_without_pose_channels_says_so(tmp_path):
    path = tmp_path / "empty.mcap"
    status = m.LogRecord(level="info", text="hi")
    status.header = m.Header(sender="x", seq=0, stamp_ns=1)
    write_log(path, [(m.LOG, status)])
    with pytest.raises(LogSourceError, match="no tamp/mocap/frame or tamp/sim/truth"):
        list(read_log(path))


def test_cut_short_log_yields_what_it_has(tmp_path):
    sent = [mocap_frame(i, (i + 1) * 4 * MS, 0.0) for i in range(200)]
    path = tmp_path / "full.mcap"
    write_log(path, [(m.MOCAP_FRAME, f) for f in sent], chunk_size=4096)
    raw = path.read_bytes()
    short = tmp_path / "short.mcap"
    short.write_bytes(raw[: len(raw) * 2 // 3])
    got = list(read_log(short))
    assert 0 < len(got) < 200
    assert [g.number for g in got] == list(range(len(got)))
