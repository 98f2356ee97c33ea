"""The recorder service: every sample under tamp/** into an MCAP file.

The Zenoh callback only enqueues (so a burst never stalls the network thread
or loses a message); one writer thread validates and writes, closing a chunk
at least every :data:`FLUSH_PERIOD_S` so that a SIGKILL loses at most about a
second. SIGINT/SIGTERM drain the queue and finish the file.
"""

from __future__ import annotations

import argparse
import logging
import queue
import sys
import threading
import time
from datetime import UTC, datetime
from pathlib import Path

import zenoh

from services.bus import messages as m
from services.bus.service import run_service
from services.bus.session import Bus
from services.recorder.episode_writer import EpisodeWriter, RecorderStats

log = logging.getLogger(__name__)

SERVICE = "recorder"
FLUSH_PERIOD_S = 0.5
LINGER_S = 0.3
"""After SIGINT/SIGTERM, keep receiving this long: what others sent just before the stop."""
RECORD_KEY_EXPR = f"{m.ROOT}/**"

_Sample = tuple[str, bytes, bytes | None, int]


def default_output(scene_name: str, now: datetime | None = None, logs_dir: Path = Path("logs")) -> Path:
    """logs/<UTC YYYYmmddTHHMMSSZ>-<scene name>.mcap."""
    now = now or datetime.now(UTC)
    return logs_dir / f"{now.strftime('%Y%m%dT%H%M%SZ')}-{scene_name}.mcap"


class Recording:
    """A writer thread draining a queue of samples into an :class:`EpisodeWriter`."""

    def __init__(self, path: Path, scene_name: str) -> None:
        path.parent.mkdir(parents=True, exist_ok=True)
        self.path = path
        self._file = path.open("wb")
        self._writer = EpisodeWriter(self._file, scene_name=scene_name,
                                     started_utc=datetime.now(UTC).strftime("%Y-%m-%dT%H:%M:%SZ"))
        self._queue: queue.SimpleQueue[_Sample | None] = queue.SimpleQueue()
        self._thread = threading.Thread(target=self._run, name="recorder-writer", daemon=True)
        self._thread.start()

    @property
    def stats(self) -> RecorderStats:
        return self._writer.stats

    def on_sample(self, sample: zenoh.Sample) -> None:
        """Zenoh callback: copy out the bytes and enqueue, nothing more."""
        attachment = sample.attachment
        self._queue.put((str(sample.key_expr), sample.payload.to_bytes(),
                         attachment.to_bytes() if attachment is not None else None, time.time_ns()))

    def _run(self) -> None:
        next_flush = time.monotonic() + FLUSH_PERIOD_S
        dirty = False
        while True:
            try:
                item = self._queue.get(timeout=max(0.0, next_flush - time.monotonic()))
                if item is None:  # close(): everything before it has been written
                    break
                self._write(item)
                dirty = True
            except queue.Empty:
                pass
            if time.monotonic() >= next_flush:
                if dirty:
                    self._writer.flush()
                    dirty = False
                next_flush = time.monotonic() + FLUSH_PERIOD_S
        self._writer.finish()
        self._file.close()

    def _write(self, item: _Sample) -> None:
        try:
            self._writer.add_sample(*item)
        except Exception:  # a bug here must not end the recording; the sample is counted
            log.exception("could not write a sample on %s", item[0])
            self._writer.stats.dropped["malformed"] += 1

    def close(self) -> RecorderStats:
        """Drain what is queued, finish the file and return the counts."""
        self._queue.put(None)
        self._thread.join()
        return self._writer.stats


def run_record(args: argparse.Namespace) -> int:
    """`tamp record`: record until SIGINT/SIGTERM; prints the counts at exit."""
    out = Path(args.output) if args.output else default_output(args.scene_name)
    try:
        recording = Recording(out, args.scene_name)
    except OSError as exc:
        print(f"tamp record: cannot write {out}: {exc.strerror or exc}", file=sys.stderr)
        return 2

    def setup(bus: Bus, stop: threading.Event) -> None:
        # run_service declares the health token after this returns: the subscriber is live by then.
        bus.subscribe_raw(RECORD_KEY_EXPR, recording.on_sample)

    print(f"tamp record: writing {out}", file=sys.stderr)
    try:
        code = run_service(SERVICE, args, setup, follow_sim_clock=False, linger_s=LINGER_S)
    except zenoh.ZError as exc:
        print(f"tamp record: cannot open the bus: {exc}", file=sys.stderr)
        code = 2
    finally:
        stats = recording.close()
    print(f"tamp record: {out}: {stats.summary_line()}", file=sys.stderr)
    return code
