"""The recorder service: every sample under tamp/** into an MCAP file.

The Zenoh callback only enqueues; one writer thread validates and writes,
closing a chunk at least every :data:`FLUSH_PERIOD_S` so that a SIGKILL loses at
most about a second, and as soon as the bus has been quiet for :data:`QUIET_FLUSH_S`
(the end of a burst is on disk at once). SIGINT/SIGTERM drain the queue and finish the file.

The queue is bounded by bytes (``max_backlog_bytes``) because a disk slower than
the bus would otherwise grow it until the process is OOM-killed and the whole
log is lost. When it is full the callback blocks, which back-pressures Zenoh and
so the publishers (reliable, congestion control BLOCK), but for at most
``block_s`` per sample: a stuck disk must not stall the whole bus, and Zenoh
closes a session that stays blocked too long (``block/wait_before_close``, 5 s by
default). A sample that still finds no room is dropped and counted as
``backlog``: in the MCAP metadata and summary, in the service's drop counters on
``tamp/drops/recorder`` and in a warning at most once a second.
"""

from __future__ import annotations

import argparse
import collections
import logging
import sys
import threading
import time
from collections.abc import Callable
from datetime import UTC, datetime
from pathlib import Path
from typing import IO

import zenoh

from services.bus.service import run_service
from services.bus.session import Bus, DropCounter
from services.kernel import messages as m
from services.recorder.episode_writer import EpisodeWriter, RecorderStats

log = logging.getLogger(__name__)

SERVICE = "recorder"
FLUSH_PERIOD_S = 0.5
QUIET_FLUSH_S = 0.05
"""A chunk in progress is also closed once no sample has come for this long: the end of a burst is on
disk at once instead of up to FLUSH_PERIOD_S later (an episode's bus, with 50 Hz ticks, is never this quiet)."""
GATHER_S = 0.01
"""Woken by a sample, the writer lets this long's samples gather before it takes them (see Recording._take)."""
GATHER_BYTES = 1 << 20
"""...unless they hold this many bytes (or a quarter of the backlog allowed): then it takes them at once."""
LINGER_S = 0.3
"""After SIGINT/SIGTERM, keep receiving this long: what others sent just before the stop."""
RECORD_KEY_EXPR = f"{m.ROOT}/**"
MAX_BACKLOG_BYTES = 256 * 2**20
"""Default bound of the queue between the Zenoh callback and the writer (payload + attachment bytes)."""
BLOCK_S = 1.0
"""Default longest wait of one sample for room in a full queue before it is dropped and counted."""
REPORT_PERIOD_S = 1.0
"""Backlog drops are warned about at most this often, with the running total."""
BACKLOG = "backlog"

_Sample = tuple[str, bytes, bytes | None, int]


class _Nothing:
    """What the writer's wait returns when no sample came in time."""


NOTHING = _Nothing()


def default_output(scene_name: str, now: datetime | None = None, logs_dir: Path = Path("logs")) -> Path:
    """logs/<UTC YYYYmmddTHHMMSSZ>-<scene name>.mcap."""
    now = now or datetime.now(UTC)
    return logs_dir / f"{now.strftime('%Y%m%dT%H%M%SZ')}-{scene_name}.mcap"


def backlog_drop_key(key: str) -> str:
    """The entry of the recorder's bus drop counters for samples of ``key`` lost to a full backlog."""
    return f"{BACKLOG}/{key}"


class _PositionTracker:
    """A write-only stream that knows its position by counting bytes.

    The mcap writer asks ``tell()`` for its index offsets; a pipe or FIFO cannot
    tell, so counting what was written (from the position at open) is what lets
    the recorder write to one as well as to a file.
    """

    def __init__(self, raw: IO[bytes]) -> None:
        self._raw = raw
        try:
            self._pos = raw.tell()
        except OSError:  # a pipe: it starts where we start
            self._pos = 0

    def write(self, data: bytes) -> int:
        view = memoryview(data)
        while view:  # a raw stream may take part of it; the file must get all of it
            n = self._raw.write(view)
            n = len(view) if n is None else n
            self._pos += n
            view = view[n:]
        return len(data)

    def tell(self) -> int:
        return self._pos

    def flush(self) -> None:
        self._raw.flush()

    def close(self) -> None:
        self._raw.close()


class Recording:
    """A writer thread draining a byte-bounded queue of samples into an :class:`EpisodeWriter`.

    output: a path to create, or an already-open binary stream (closed by :meth:`close`).
    max_backlog_bytes: room for queued payload + attachment bytes; a sample larger than
    all of it is still taken when the queue is empty (else it could never be written).
    block_s: how long one sample may wait for room, from its arrival. Once one sample
    has waited that long in vain, the next ones are dropped without waiting until one
    fits again: a stuck disk then costs the bus one wait, not one per sample.
    """

    def __init__(self, output: Path | IO[bytes], scene_name: str, *,
                 max_backlog_bytes: int = MAX_BACKLOG_BYTES, block_s: float = BLOCK_S) -> None:
        if max_backlog_bytes <= 0 or block_s < 0:
            raise ValueError("max_backlog_bytes must be > 0 and block_s >= 0")
        if isinstance(output, Path):
            output.parent.mkdir(parents=True, exist_ok=True)
            raw: IO[bytes] = output.open("wb")
        else:
            raw = output
        self._file = _PositionTracker(raw)
        self.max_backlog_bytes = max_backlog_bytes
        self.block_s = block_s
        self._lock = threading.Lock()
        self._not_empty = threading.Condition(self._lock)
        self._not_full = threading.Condition(self._lock)
        self._items: collections.deque[_Sample | None] = collections.deque()
        self._backlog = 0
        self._peak_backlog = 0
        self._shedding = False
        self._closing = False
        self._waiting = 0  # callbacks in enqueue(); close() waits for them
        self._writer_waits = False  # the writer waits for a sample: the next one must wake it
        self._gathering = False  # the writer lets samples gather: only a large backlog (or close) wakes it
        self._gather_bytes = min(GATHER_BYTES, max_backlog_bytes // 4)
        self._idle = threading.Condition(self._lock)
        self._late = 0
        self._dropped: dict[str, int] = {}  # backlog drops by key, merged into the stats at the end
        self._dropped_total = 0
        self._reported = 0  # the total of the last warning (reporter thread, then close)
        self._drops: DropCounter | None = None
        self._warn: Callable[[str], None] = log.warning
        self._writer = EpisodeWriter(self._file, scene_name=scene_name,
                                     started_utc=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        self._stop_reports = threading.Event()
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()
        self._reporter = threading.Thread(target=self._report_loop, name="recorder-report", daemon=True)
        self._reporter.start()

    @property
    def stats(self) -> RecorderStats:
        """The counts; backlog drops are merged in when the file is finished (after :meth:`close`)."""
        return self._writer.stats

    @property
    def dropped_backlog(self) -> int:
        """Samples dropped so far because the queue stayed full."""
        with self._lock:
            return self._dropped_total

    @property
    def late(self) -> int:
        """Samples refused because they came after close() began (they are logged, not in the file)."""
        with self._lock:
            return self._late

    @property
    def peak_backlog_bytes(self) -> int:
        """The most bytes ever queued (at most the bound, or one sample larger than it)."""
        with self._lock:
            return self._peak_backlog

    def attach(self, bus: Bus) -> None:
        """Report backlog drops on the service's bus: its drop counters and its log (tamp/log/recorder)."""
        self._drops = bus.drops
        self._warn = lambda text: bus.log("warning", text)

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: copy out the bytes and enqueue (blocking at most ``block_s``)."""
        arrived = time.monotonic()
        attachment = sample.attachment
        self.enqueue(str(sample.key_expr), sample.payload.to_bytes(),
                     attachment.to_bytes() if attachment is not None else None, time.time_ns(), arrived_s=arrived)

    def enqueue(self, key: str, payload: bytes, attachment: bytes | None, receive_ns: int, *,
                arrived_s: float | None = None) -> bool:
        """Queue one sample for writing; False if it was dropped (and counted) for want of room.

        arrived_s: when the sample arrived (time.monotonic()); the wait is bounded from then.
        """
        size = len(payload) + (len(attachment) if attachment is not None else 0)
        deadline = (time.monotonic() if arrived_s is None else arrived_s) + self.block_s
        drops: DropCounter | None = None
        with self._lock:
            if self._closing:  # close() has begun: the file is being finished, it cannot take this
                self._late += 1
                return False
            self._waiting += 1
            try:
                while not self._has_room(size):
                    remaining = deadline - time.monotonic()
                    if self._shedding or remaining <= 0:
                        self._shedding = True
                        self._dropped[key] = self._dropped.get(key, 0) + 1
                        self._dropped_total += 1
                        drops = self._drops
                        break
                    self._not_full.wait(remaining)
                else:
                    self._shedding = False
                    self._items.append((key, payload, attachment, receive_ns))
                    self._backlog += size
                    self._peak_backlog = max(self._peak_backlog, self._backlog)
                    if self._writer_waits or (self._gathering and self._backlog >= self._gather_bytes):
                        self._not_empty.notify()  # else it is writing (or gathering) and takes this with the rest
                    return True
            finally:
                self._waiting -= 1
                if not self._waiting and self._closing:  # only close() waits for the callbacks
                    self._idle.notify_all()
        if drops is not None:  # outside our lock: the counter has its own
            drops.count(backlog_drop_key(key))
        return False

    def _has_room(self, size: int) -> bool:
        """Room for ``size`` more bytes (an empty queue takes any one sample, however large)."""
        return not self._backlog or self._backlog + size <= self.max_backlog_bytes

    def _take(self, timeout_s: float) -> list[_Sample | None] | _Nothing:
        """Every item queued now (None last: close), or NOTHING if none came within ``timeout_s``.

        All at once, so the writer and the callbacks meet on the lock once per batch instead of
        once per sample (at tens of thousands of samples a second the handovers were most of the
        cost). Their bytes still count against the backlog until :meth:`_written` releases them.
        """
        with self._lock:
            if not self._items:
                self._writer_waits = True
                try:
                    self._not_empty.wait(timeout_s)
                finally:
                    self._writer_waits = False
                if not self._items:
                    return NOTHING
                if self._items[-1] is not None and self._backlog < self._gather_bytes:
                    # Woken by the first sample of a burst: let the rest of it and the next ones arrive
                    # and take them together, so the writer wakes once per GATHER_S, not once per burst
                    # (each wake-up is a thread switch on both sides of the lock)
                    self._gathering = True
                    try:
                        self._not_empty.wait(GATHER_S)
                    finally:
                        self._gathering = False
            batch = list(self._items)
            self._items.clear()
            return batch

    def _written(self, batch: list[_Sample | None]) -> None:
        """A taken batch is in the file's buffers: its bytes leave the backlog, callbacks may go on."""
        size = sum(len(item[1]) + (len(item[2]) if item[2] is not None else 0) for item in batch if item is not None)
        with self._lock:
            self._backlog -= size
            self._not_full.notify_all()

    def _run(self) -> None:
        next_flush = time.monotonic() + FLUSH_PERIOD_S
        dirty = False
        closing = False
        while not closing:
            wait_s = max(0.0, next_flush - time.monotonic())
            batch = self._take(min(wait_s, QUIET_FLUSH_S) if dirty else wait_s)
            if isinstance(batch, _Nothing) and dirty:  # the bus went quiet: close the chunk now
                self._writer.flush()
                dirty = False
            elif not isinstance(batch, _Nothing):
                for item in batch:
                    if item is None:  # close(): everything before it has been written
                        closing = True
                        break
                    self._write(item)
                    dirty = True
                self._written(batch)
            if not closing and time.monotonic() >= next_flush:
                if dirty:
                    self._writer.flush()
                    dirty = False
                next_flush = time.monotonic() + FLUSH_PERIOD_S
        with self._lock:  # closed: no more drops can happen, the counts are final
            for key, n in self._dropped.items():
                self._writer.stats.add_dropped(BACKLOG, key, n)
        self._writer.finish()
        self._file.close()

    def _write(self, item: _Sample) -> None:
        try:
            self._writer.add_sample(*item)
        except Exception:  # a bug here must not end the recording; the sample is counted
            log.exception("could not write a sample on %s", item[0])
            self._writer.stats.dropped["malformed"] += 1

    def _report_loop(self) -> None:
        while not self._stop_reports.wait(REPORT_PERIOD_S):
            self._report(self._warn)

    def _report(self, warn: Callable[[str], None]) -> None:
        """Warn if samples were dropped since the last report."""
        total = self.dropped_backlog
        reported, self._reported = self._reported, total
        if total != reported:
            try:  # through the bus, the warning may itself wait for room, or be dropped and counted
                warn(f"recorder: the disk is too slow, {total - reported} samples dropped since the last "
                     f"report ({total} in all) with the backlog full ({self.max_backlog_bytes} bytes)")
            except Exception:  # reporting must never stop the recording
                log.exception("could not report backlog drops")

    def close(self) -> RecorderStats:
        """Let the samples waiting for room finish (within block_s), drain the queue, finish the file.

        Returns the counts. A sample arriving after close() began is not written; it is only logged.
        """
        self._stop_reports.set()
        self._reporter.join()
        with self._lock:
            if not self._closing:
                self._closing = True
                while self._waiting:  # each gets room or is dropped and counted, within block_s
                    self._idle.wait()
                self._items.append(None)  # not bounded: close must never wait for room or drop
                self._not_empty.notify()
        self._report(log.warning)  # the last drops: locally (the bus is gone or going, the file is closing)
        self._thread.join()
        if self._late:
            log.warning("recorder: %d samples arrived after the file was closed and are not in it", self._late)
        return self._writer.stats


def run_record(args: argparse.Namespace) -> int:
    """`tamp record`: record until SIGINT/SIGTERM; prints the counts at exit."""
    out = Path(args.output) if args.output else default_output(args.scene_name)
    try:
        recording = Recording(out, args.scene_name, max_backlog_bytes=max(1, int(args.max_backlog_mb * 2**20)),
                              block_s=args.block_s)
    except OSError as exc:
        print(f"tamp record: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2

    def setup(bus: Bus, stop: threading.Event) -> None:
        recording.attach(bus)
        # run_service declares the health token after this returns: the subscriber is live by then.
        bus.subscribe_raw(RECORD_KEY_EXPR, recording.on_sample)

    print(f"tamp record: writing {out}", file=sys.stderr)
    try:
        code = run_service(SERVICE, args, setup, follow_sim_clock=False, linger_s=LINGER_S)
    finally:
        stats = recording.close()
    print(f"tamp record: {out}: {stats.summary_line()}", file=sys.stderr)
    return code
