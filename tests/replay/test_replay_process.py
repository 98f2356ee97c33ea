"""`tamp replay` as a real process over a real router: timing by rate, topic filter, original headers."""

from __future__ import annotations

import signal
import threading
import time

import pytest

from services.bus.session import parse_attachment
from services.kernel import messages as m
from services.recorder.logfile import LogReader, read_messages
from tests.recorder.harness import client_bus, router, start_recorder, stop, tamp, wait_until
from tests.replay.logs import SEC, write_log

pytestmark = pytest.mark.integration

N = 9
SPAN_S = 0.8


def _log(tmp_path, flush_every: int = 0):
    entries = []
    for i in range(N):
        t = int(i * SPAN_S / (N - 1) * SEC)
        status = m.EpisodeStatus(episode_id="e", state="executing", step_index=i)
        entries.append((m.EPISODE_STATUS.key, status, "planner", 5 * SEC + t, 77 + t))
        entries.append((m.log_key("planner"), m.LogRecord(level="info", text=str(i)), "planner",
                        5 * SEC + t + 1, 78 + t))
    return write_log(tmp_path / "ep.mcap", entries, flush_every=flush_every)


def _replay(endpoint: str, log, *extra: str) -> list[tuple[float, str, tuple[str, int, int]]]:
    """Run `tamp replay` and return (receive time, key, attachment) of what a subscriber got."""
    got: list[tuple[float, str, tuple[str, int, int]]] = []
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            att = parse_attachment(sample.attachment.to_bytes())
            got.append((time.monotonic(), str(sample.key_expr), att))

    with client_bus("probe", endpoint) as probe:
        probe.subscribe_raw("tamp/**", on_sample)
        proc = tamp("replay", str(log), "-e", endpoint, "-q", *extra)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        expected = sum(1 for _ in range(N)) * (1 if "--topics" in extra else 2)
        assert wait_until(lambda: len(got) >= expected, timeout_s=10), (len(got), err)
    return got


def _span(got) -> float:
    return got[-1][0] - got[0][0]


def test_rate_scales_the_logged_timing_and_headers_survive(tmp_path):
    """The process paces what it publishes: at --rate 1 and 2 the log's 0.8 s do not arrive sooner.

    Only lower bounds: a loaded machine can deliver late, never early. How the schedule follows the log
    (and that --rate 0 never waits) is tests/replay/test_playback.py's, against a fake clock. The span is
    taken from the third message on (0.7 s of the log's time): the first ones may wait for the routes.
    """
    log = _log(tmp_path)
    with router() as endpoint:
        real = _replay(endpoint, log, "--rate", "1")
        double = _replay(endpoint, log, "--rate", "2")
    scheduled_s = SPAN_S * (N - 2) / (N - 1)
    assert _span(real[2:]) >= 0.9 * scheduled_s
    assert _span(double[2:]) >= 0.9 * scheduled_s / 2
    statuses = [att for _, key, att in real if key == m.EPISODE_STATUS.key]
    assert statuses == [("planner", i, 77 + int(i * SPAN_S / (N - 1) * SEC)) for i in range(N)]


def test_topic_filter_and_start(tmp_path):
    log = _log(tmp_path)
    with router() as endpoint:
        got = _replay(endpoint, log, "--rate", "0", "--topics", "tamp/log/*")
        assert {key for _, key, _ in got} == {"tamp/log/planner"}
        assert [att[1] for _, _, att in got] == list(range(N))


def test_sigint_stops_a_looping_replay_cleanly(tmp_path):
    log = _log(tmp_path)
    got: list[str] = []
    with router() as endpoint, client_bus("probe", endpoint) as probe:
        probe.subscribe_raw("tamp/**", lambda sample: got.append(str(sample.key_expr)))
        proc = tamp("replay", str(log), "-e", endpoint, "--loop", "--rate", "4")
        assert wait_until(lambda: len(got) > 2 * N, timeout_s=30), "the loop never came round"
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=30)
    assert proc.returncode in (0, 130), err
    assert "Traceback" not in err and "stopped" in err


def _last_chunk_start(data: bytes) -> int:
    """Offset of the last Chunk record of a log."""
    import io

    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    stream = io.BytesIO(data)
    pos, last = 8, None
    for record in StreamReader(stream, emit_chunks=True).records:
        if isinstance(record, Chunk):
            last = pos
        pos = stream.tell()
    assert last is not None
    return last


def test_truncated_log_plays_what_is_readable_and_says_so(tmp_path):
    whole = _log(tmp_path, flush_every=2)
    reader = LogReader(whole)
    assert len(list(reader.messages())) == 2 * N
    data = whole.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: _last_chunk_start(data) + 40])  # into the last chunk, as a SIGKILL would
    got: list[str] = []
    with router() as endpoint, client_bus("probe", endpoint) as probe:
        probe.subscribe_raw("tamp/**", lambda sample: got.append(str(sample.key_expr)))
        proc = tamp("replay", str(cut), "-e", endpoint, "--rate", "0", "-q")
        _, err = proc.communicate(timeout=60)
        assert wait_until(lambda: f"sent {len(got)} messages" in err, timeout_s=10), (len(got), err)
    assert proc.returncode == 2
    assert 0 < len(got) < 2 * N
    assert "ends early" in err and "using what was readable" in err and "Traceback" not in err


def test_recording_a_replay_gives_the_same_messages(tmp_path):
    log = _log(tmp_path)
    again = tmp_path / "again.mcap"
    with router() as endpoint, client_bus("probe", endpoint) as probe:
        recorder = start_recorder(endpoint, again, probe)
        proc = tamp("replay", str(log), "-e", endpoint, "--rate", "0", "-q")
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == 0, err
        assert wait_until(lambda: sum(1 for _ in read_messages(again)) >= 2 * N, timeout_s=10)
        code, err = stop(recorder)
    assert code == 0, err

    def essence(path):
        return [(x.topic, x.sender, x.seq, x.publish_time_ns, x.data)
                for x in read_messages(path, tolerant=False) if x.sender != "recorder"]  # its own drop report

    assert essence(again) == essence(log)
