"""`tamp record` as a real process on a real Zenoh router: SIGTERM, SIGKILL + --recover, bad payloads."""

from __future__ import annotations

import signal
import subprocess
import sys

import pytest

from services.bus import viz
from services.bus.session import attachment_for
from services.kernel import messages as m
from services.recorder.episode_writer import RECORDER_METADATA
from services.recorder.logfile import LogReader, read_messages
from tests.recorder.harness import REPO, client_bus, router, start_recorder, stop, wait_until

pytestmark = pytest.mark.integration


def _status(i: int) -> m.EpisodeStatus:
    return m.EpisodeStatus(episode_id="e", state="executing", step_index=i)


def _has_topic(path, key: str) -> bool:
    """The flushed part of a log being written holds a message on ``key``."""
    return any(x.topic == key for x in read_messages(path))


def test_sigterm_gives_a_valid_file_with_counts(tmp_path):
    out = tmp_path / "run.mcap"
    with router() as endpoint, client_bus("alpha", endpoint) as alpha, client_bus("beta", endpoint) as beta:
        proc = start_recorder(endpoint, out, alpha)
        for i in range(20):
            alpha.publish(m.EPISODE_STATUS, _status(i))
            beta.publish(m.EPISODE_STATUS, _status(i))
        beta.publish_raw(m.VIZ_TRANSFORMS_KEY, viz.encode_transforms(3, [("robot", m.Pose((0.0, 0.0, 0.0)))]))
        alpha.next_header(m.EPISODE_STATUS.key)  # a sequence number that is never sent: one gap
        alpha.publish(m.EPISODE_STATUS, _status(99))
        # malformed, unknown key, no attachment: refused
        alpha.session.put(m.ROBOT_STATE.key, b"{not json", attachment=attachment_for(m.Header("alpha", 0, 0)))
        alpha.session.put("tamp/unknown/key", b"{}", attachment=attachment_for(m.Header("alpha", 0, 0)))
        alpha.session.put(m.EPISODE_STATUS.key, m.encode(_status(0)))
        alpha.log("info", "last")
        assert wait_until(lambda: _has_topic(out, "tamp/log/alpha")), "recorder never wrote the last message"
        code, err = stop(proc, signal.SIGTERM)
    assert code == 0, err
    reader = LogReader(out, tolerant=False)
    logged = list(reader.messages())
    assert reader.complete
    by_sender = {}
    for x in logged:
        by_sender.setdefault((x.topic, x.sender), []).append(x.seq)
    assert by_sender[(m.EPISODE_STATUS.key, "alpha")] == [*range(20), 21]
    assert by_sender[(m.EPISODE_STATUS.key, "beta")] == list(range(20))
    assert by_sender[(m.VIZ_TRANSFORMS_KEY, "beta")] == [0]
    assert by_sender[("tamp/log/alpha", "alpha")] == [0]
    meta = reader.metadata[RECORDER_METADATA]
    assert (meta["gaps"], meta["dropped_malformed"], meta["dropped_unknown_key"],
            meta["dropped_no_attachment"]) == ("1", "1", "1", "1")
    assert meta["messages"] == str(len(logged))
    assert "1 sequence gaps" in err and f"gaps on {m.EPISODE_STATUS.key} from alpha: 1" in err


def test_sigkill_then_recover_keeps_everything_it_had_flushed(tmp_path):
    """The recorder closes a chunk at least every 0.5 s: once the old messages are in a closed chunk on disk
    (what the test waits for, while the bus stays busy), a SIGKILL loses none of them."""
    out = tmp_path / "killed.mcap"
    fixed = tmp_path / "fixed.mcap"
    with router() as endpoint, client_bus("alpha", endpoint) as alpha:
        proc = start_recorder(endpoint, out, alpha)
        old = [alpha.publish(m.EPISODE_STATUS, _status(i)).header.seq for i in range(200)]
        newer = 0

        def old_ones_flushed() -> bool:
            nonlocal newer
            alpha.publish(m.EPISODE_STATUS, _status(1000 + newer))  # the bus stays busy up to the kill
            newer += 1
            return sum(1 for _ in LogReader(out).messages()) > len(old)

        assert wait_until(old_ones_flushed, timeout_s=60.0), "the recorder never flushed a chunk"
        proc.send_signal(signal.SIGKILL)
        proc.communicate(timeout=10)
    tolerant = LogReader(out)
    seqs = [x.seq for x in tolerant.messages()]
    assert tolerant.truncated and not tolerant.complete
    assert seqs[: len(old)] == old
    assert seqs == list(range(len(seqs)))  # an in-order prefix, nothing invented
    result = subprocess.run([sys.executable, "-m", "services.cli", "record", "--recover", str(out),
                             "-o", str(fixed)], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    assert "log ends early" in result.stderr
    recovered = LogReader(fixed, tolerant=False)
    assert [x.seq for x in recovered.messages()] == seqs
    assert recovered.complete and "tamp.recovery" in recovered.metadata
    assert [x.data for x in read_messages(fixed)] == [x.data for x in read_messages(out)]


def test_recover_of_missing_file_is_one_line(tmp_path):
    result = subprocess.run([sys.executable, "-m", "services.cli", "record", "--recover",
                             str(tmp_path / "nope.mcap"), "-o", str(tmp_path / "x.mcap")],
                            cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stderr.strip().count("\n") == 0 and "no such file" in result.stderr


def test_default_output_name(tmp_path):
    from datetime import UTC, datetime

    from services.recorder.recorder import default_output

    path = default_output("soup", datetime(2026, 1, 2, 3, 4, 5, tzinfo=UTC), tmp_path / "logs")
    assert path == tmp_path / "logs" / "20260102T030405Z-soup.mcap"


def test_recover_defaults_its_output_next_to_the_broken_file(tmp_path):
    from tests.replay.logs import write_log

    status = m.EpisodeStatus(episode_id="e", state="planning")
    broken = write_log(tmp_path / "run.mcap", [(m.EPISODE_STATUS.key, status, "a", 1, 1)], finish=False)
    result = subprocess.run([sys.executable, "-m", "services.cli", "record", "--recover", str(broken)],
                            cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    fixed = tmp_path / "run.recovered.mcap"
    assert [x.seq for x in read_messages(fixed, tolerant=False)] == [0]
