"""The writer lets samples gather after the first wakes it, but a large backlog or close() takes them at once."""

from __future__ import annotations

import threading
import time

from services.recorder import recorder
from services.recorder.logfile import LogReader
from services.recorder.recorder import Recording
from tests.recorder.test_slow_disk import _sample


def test_a_backlog_past_the_gather_bound_wakes_the_gathering_writer(tmp_path, monkeypatch):
    """With a gather window far longer than block_s, only the backlog bound can wake the writer in time:
    without it the callbacks would wait block_s for room and then drop."""
    monkeypatch.setattr(recorder, "GATHER_S", 60.0)
    rec = Recording(tmp_path / "g.mcap", "unit", max_backlog_bytes=64 * 1024, block_s=10.0)
    started = time.monotonic()
    oks = [rec.enqueue(*_sample(seq, 2000), time.time_ns()) for seq in range(100)]  # about 200 kB
    took = time.monotonic() - started
    rec.close()
    assert all(oks) and rec.dropped_backlog == 0
    assert took < 5.0, f"the callbacks waited {took:.1f} s for a writer left gathering"
    assert [x.seq for x in LogReader(tmp_path / "g.mcap").messages()] == list(range(100))


def test_close_wakes_a_gathering_writer(tmp_path, monkeypatch):
    monkeypatch.setattr(recorder, "GATHER_S", 60.0)
    rec = Recording(tmp_path / "c.mcap", "unit")
    assert rec.enqueue(*_sample(0, 100), time.time_ns())
    closer = threading.Thread(target=rec.close)
    closer.start()
    closer.join(10.0)
    assert not closer.is_alive(), "close() waited for the gather window"
    assert [x.seq for x in LogReader(tmp_path / "c.mcap").messages()] == [0]
