"""A slow disk never makes the recorder lose a message silently: it blocks within a bound or counts the loss.

The core is driven with a file whose writes crawl (a slow disk that can be told to catch up); the
process test gives `tamp record` a FIFO that the test reads slowly, which is a slow disk from the
recorder's side: its writes block until the reader takes the bytes.
"""

from __future__ import annotations

import io
import json
import logging
import os
import re
import secrets
import signal
import threading
import time
from pathlib import Path
from types import SimpleNamespace

import pytest

from services.bus.session import DropCounter, attachment_for
from services.kernel import messages as m
from services.recorder.episode_writer import RECORDER_METADATA
from services.recorder.logfile import LogReader, read_messages
from services.recorder.recorder import Recording, backlog_drop_key
from tests.recorder.harness import client_bus, router, start_recorder, stop, wait_until

KEY = m.EPISODE_STATUS.key


class SlowFile:
    """A disk that takes ``bytes_per_s`` until :meth:`catch_up`; it cannot seek or tell, like a pipe."""

    def __init__(self, path: Path, bytes_per_s: float) -> None:
        self._file = path.open("wb")
        self._rate = bytes_per_s
        self._fast = threading.Event()
        self.written = 0

    def write(self, data: bytes) -> int:
        data = bytes(data)
        for i in range(0, len(data), 1024):
            piece = data[i:i + 1024]
            self._fast.wait(len(piece) / self._rate)  # returns at once after catch_up()
            self._file.write(piece)
            self.written += len(piece)
        return len(data)

    def tell(self) -> int:
        raise io.UnsupportedOperation("a slow pipe cannot tell")

    def flush(self) -> None:
        self._file.flush()

    def close(self) -> None:
        self._file.close()

    def catch_up(self) -> None:
        self._fast.set()


def _pad(n_bytes: int) -> str:
    """Fresh random text: LZ4 can hardly shrink it, so the (slow) disk gets about what was sent."""
    return secrets.token_hex(n_bytes // 2)


def _sample(seq: int, pad_bytes: int) -> tuple[str, bytes, bytes]:
    """An EpisodeStatus of about ``pad_bytes`` bytes that hardly compresses."""
    msg = m.EpisodeStatus(episode_id=_pad(pad_bytes), state="executing", step_index=seq)
    msg.header = m.Header(sender="pub", seq=seq, stamp_ns=1_000 + seq)
    return KEY, m.encode(msg), attachment_for(msg.header)


def _timed_enqueue(rec: Recording, seq: int, pad_bytes: int) -> tuple[bool, float]:
    key, payload, att = _sample(seq, pad_bytes)
    t0 = time.monotonic()
    ok = rec.enqueue(key, payload, att, time.time_ns())
    return ok, time.monotonic() - t0


def test_a_big_enough_backlog_blocks_the_callback_and_loses_nothing(tmp_path):
    path = tmp_path / "slow.mcap"
    disk = SlowFile(path, bytes_per_s=500_000)  # about 1 s for all of it
    rec = Recording(disk, "unit", max_backlog_bytes=16 * 1024, block_s=10.0)
    results = [_timed_enqueue(rec, seq, 400) for seq in range(1500)]
    stats = rec.close()
    waits = [w for _, w in results]
    assert all(ok for ok, _ in results)
    assert max(waits) > 0.05, "the disk was never slower than the callback: nothing was tested"
    assert max(waits) < rec.block_s + 5.0  # generous: the bound is block_s
    assert rec.peak_backlog_bytes <= 16 * 1024
    reader = LogReader(path, tolerant=False)
    assert [x.seq for x in reader.messages()] == list(range(1500))
    assert reader.complete
    meta = reader.metadata[RECORDER_METADATA]
    assert (meta["messages"], meta["dropped_backlog"]) == ("1500", "0")
    assert stats.dropped["backlog"] == 0 and rec.dropped_backlog == 0


def test_a_stuck_disk_drops_within_the_bound_and_counts_every_drop(tmp_path, caplog):
    path = tmp_path / "stuck.mcap"
    disk = SlowFile(path, bytes_per_s=4_000)  # a 256 KiB chunk takes about a minute
    rec = Recording(disk, "unit", max_backlog_bytes=4096, block_s=0.05)
    bus = SimpleNamespace(drops=DropCounter(), logged=[])
    bus.log = lambda level, text: bus.logged.append((level, text))
    rec.attach(bus)
    results: list[tuple[bool, float]] = []
    deadline = time.monotonic() + 15.0
    while rec.dropped_backlog == 0 and time.monotonic() < deadline:
        results.append(_timed_enqueue(rec, len(results), 300))
    results += [_timed_enqueue(rec, len(results) + i, 300) for i in range(300)]  # while it stays stuck
    assert wait_until(lambda: bus.logged, timeout_s=10.0), "no warning while the drops happen"
    disk.catch_up()
    with caplog.at_level(logging.WARNING, logger="services.recorder.recorder"):
        stats = rec.close()
    sent = len(results)
    kept = [seq for seq, (ok, _) in enumerate(results) if ok]
    dropped = sent - len(kept)
    assert dropped > 0 and kept
    assert max(w for _, w in results) < rec.block_s + 2.0  # the disk was stuck far longer than this
    assert rec.peak_backlog_bytes <= 4096
    reader = LogReader(path, tolerant=False)
    assert [x.seq for x in reader.messages()] == kept  # every sample not counted is there, in order
    assert reader.complete
    meta = reader.metadata[RECORDER_METADATA]
    assert int(meta["messages"]) + int(meta["dropped_backlog"]) == sent
    assert int(meta["dropped_backlog"]) == dropped == stats.dropped["backlog"] == rec.dropped_backlog
    assert json.loads(meta["dropped_by_key"]) == {KEY: dropped}
    assert f"backlog {dropped}" in stats.summary_line()
    assert bus.drops.snapshot() == {backlog_drop_key(KEY): dropped}
    # warned on the bus while it happened, at most once a second, with the running total; the rest at close
    totals = [int(re.search(r"\((\d+) in all\) with the backlog full \(4096 bytes\)", text)[1])
              for level, text in bus.logged if level == "warning"]
    assert len(totals) == len(bus.logged) and totals == sorted(totals) and 0 < totals[-1] <= dropped
    assert len(totals) <= 1 + (time.monotonic() - (deadline - 15.0)) / 1.0
    assert totals[-1] == dropped or f"({dropped} in all)" in caplog.text, caplog.text


def test_close_lets_a_sample_waiting_for_room_finish_before_the_file_ends(tmp_path):
    path = tmp_path / "closing.mcap"
    disk = SlowFile(path, bytes_per_s=4_000)
    rec = Recording(disk, "unit", max_backlog_bytes=4096, block_s=10.0)
    results: list[bool] = []
    done = threading.Event()

    def produce() -> None:
        while not done.is_set():
            results.append(rec.enqueue(*_sample(len(results), 300), time.time_ns()))

    producer = threading.Thread(target=produce, daemon=True)
    producer.start()
    # white-box: the producer is inside enqueue() and the queue is full (one more sample would not fit),
    # so it waits for room
    size = sum(len(part) for part in _sample(0, 300)[1:])
    assert wait_until(lambda: rec._waiting == 1 and rec._backlog > 4096 - size, timeout_s=15.0)
    threading.Timer(0.5, disk.catch_up).start()  # room comes while close() is under way
    stats = rec.close()
    done.set()
    producer.join(timeout=10)
    kept = [seq for seq, ok in enumerate(results) if ok]
    assert [x.seq for x in read_messages(path, tolerant=False)] == kept  # a True is a promise
    assert stats.dropped["backlog"] == 0 and results.count(False) == rec.late > 0


def test_without_a_bus_the_drops_are_warned_in_the_local_log(tmp_path, caplog):
    disk = SlowFile(tmp_path / "local.mcap", bytes_per_s=1_000)
    rec = Recording(disk, "unit", max_backlog_bytes=1024, block_s=0.0)
    seq = 0
    deadline = time.monotonic() + 15.0
    while rec.dropped_backlog == 0 and time.monotonic() < deadline:
        rec.enqueue(*_sample(seq, 300), time.time_ns())
        seq += 1
    disk.catch_up()
    with caplog.at_level(logging.WARNING, logger="services.recorder.recorder"):
        stats = rec.close()
    assert stats.dropped["backlog"] == rec.dropped_backlog > 0
    assert any(f"({rec.dropped_backlog} in all)" in r.getMessage() for r in caplog.records), caplog.text


def test_on_sample_is_a_thin_wrapper_and_a_sample_larger_than_the_bound_still_goes_in(tmp_path):
    path = tmp_path / "big.mcap"
    rec = Recording(path, "unit", max_backlog_bytes=100, block_s=0.0)
    key, payload, att = _sample(0, 1000)

    class Bytes:
        def __init__(self, data: bytes) -> None:
            self._data = data

        def to_bytes(self) -> bytes:
            return self._data

    rec.on_sample(SimpleNamespace(key_expr=key, payload=Bytes(payload), attachment=Bytes(att)))
    stats = rec.close()
    assert [x.data for x in read_messages(path, tolerant=False)] == [payload]
    assert stats.dropped["backlog"] == 0


def test_cli_flags_default_to_the_recorders_bounds_and_refuse_bad_ones(capsys):
    import pytest

    from services.cli import build_parser
    from services.recorder.recorder import BLOCK_S, MAX_BACKLOG_BYTES

    parser = build_parser()
    args = parser.parse_args(["record"])
    assert (args.max_backlog_mb * 2**20, args.block_s) == (MAX_BACKLOG_BYTES, BLOCK_S)
    args = parser.parse_args(["record", "--max-backlog-mb", "0.5", "--block-s", "0"])
    assert (args.max_backlog_mb, args.block_s) == (0.5, 0.0)
    for bad in (["--max-backlog-mb", "0"], ["--max-backlog-mb", "nan"], ["--block-s", "-1"], ["--block-s", "x"]):
        with pytest.raises(SystemExit):
            parser.parse_args(["record", *bad])
    assert "--block-s" in capsys.readouterr().err


class SlowReader(threading.Thread):
    """Reads the recorder's FIFO at ``bytes_per_s`` (a slow disk) until told to drain, then as fast as it can."""

    def __init__(self, fifo: Path, out: Path, bytes_per_s: float) -> None:
        super().__init__(name="slow-reader", daemon=True)
        self.fifo, self.out, self.rate = fifo, out, bytes_per_s
        self.fast = threading.Event()
        self.opened = threading.Event()

    def run(self) -> None:
        with self.fifo.open("rb", buffering=0) as src, self.out.open("wb") as dst:
            self.opened.set()
            while True:
                data = src.read(65536 if self.fast.is_set() else 1024)
                if not data:
                    return  # the recorder closed the file
                dst.write(data)
                dst.flush()
                if not self.fast.is_set():
                    self.fast.wait(len(data) / self.rate)

    def release(self) -> None:
        """Unblock a reader still waiting for a writer to open the FIFO (the recorder never started)."""
        self.fast.set()
        if not self.opened.is_set():
            try:
                os.close(os.open(self.fifo, os.O_WRONLY | os.O_NONBLOCK))
            except OSError:
                pass


@pytest.mark.integration
def test_recorder_process_on_a_slow_fifo_counts_every_message_it_could_not_write(tmp_path):
    fifo = tmp_path / "slow.fifo"
    os.mkfifo(fifo)
    out = tmp_path / "drained.mcap"
    reader_thread = SlowReader(fifo, out, bytes_per_s=8_000)
    reader_thread.start()
    n = 2000
    # ~1 KB a message of fresh random text: the first 256 KiB chunk alone takes the slow reader half a minute
    lock = threading.Lock()
    reports: list[dict[str, int]] = []
    warnings: list[str] = []

    def on_drops(msg: m.DropReport) -> None:
        if msg.header.sender == "recorder":
            with lock:
                reports.append(dict(msg.dropped))

    def on_log(msg: m.LogRecord) -> None:
        if msg.level == "warning":
            with lock:
                warnings.append(msg.text)

    def reported() -> int:
        with lock:
            return reports[-1].get(backlog_drop_key(KEY), 0) if reports else 0

    proc = None
    try:
        with router() as endpoint, client_bus("pub", endpoint) as pub, client_bus("probe", endpoint) as probe:
            probe.subscribe(m.DROPS, on_drops, key=m.drops_key("recorder"))
            probe.subscribe(m.LOG, on_log, key=m.log_key("recorder"))
            proc = start_recorder(endpoint, fifo, probe, "--max-backlog-mb", "0.02", "--block-s", "0.05")
            t0 = time.monotonic()
            for i in range(n):
                pub.publish(m.EPISODE_STATUS, m.EpisodeStatus(episode_id=_pad(1000), state="executing",
                                                              step_index=i))
            publish_s = time.monotonic() - t0
            assert publish_s < 60.0, "the publisher hung on a slow recorder"
            assert wait_until(lambda: reported() > 0, timeout_s=10.0), "no backlog drops on tamp/drops/recorder"
            reader_thread.fast.set()  # the disk catches up

            def marker_written() -> bool:
                pub.log("info", "marker")  # may itself be dropped while the backlog is still full: resend
                return wait_until(lambda: any(x.topic == m.log_key("pub") for x in read_messages(out)),
                                  timeout_s=1.0)

            assert wait_until(marker_written, timeout_s=20.0, period_s=0.0), "the recorder never caught up"
            # everything published before the marker has been written or dropped by now
            in_file = sum(1 for x in read_messages(out) if x.topic == KEY)
            assert wait_until(lambda: reported() == n - in_file, timeout_s=10.0), (reported(), n, in_file)
            code, err = stop(proc, signal.SIGINT)
    finally:
        if proc is not None and proc.poll() is None:
            proc.kill()
            proc.communicate()
        reader_thread.release()
        reader_thread.join(timeout=10)
    assert code == 0, err
    assert not reader_thread.is_alive()
    log = LogReader(out, tolerant=False)
    seqs = [x.seq for x in log.messages() if x.topic == KEY]
    assert log.complete
    meta = log.metadata[RECORDER_METADATA]
    dropped = json.loads(meta["dropped_by_key"]).get(KEY, 0)
    assert dropped > 0 and seqs
    assert len(seqs) + dropped == n  # nothing lost silently
    assert len(set(seqs)) == len(seqs) and set(seqs) <= set(range(n))
    assert reported() == dropped
    assert int(meta["dropped_backlog"]) >= dropped  # + the recorder's own warnings and reports, if dropped
    assert any("samples dropped" in text for text in warnings), warnings
    assert f"backlog {meta['dropped_backlog']}" in err.splitlines()[-1]
