"""`tamp replay`: put a log back on the bus with its original timing, or verify it.

Messages go out raw, with their original sender/seq/stamp attachment, so a
recorder of the second run sees the same publishers and sequence numbers.
"""

from __future__ import annotations

import argparse
import signal
import sys
import threading
import time
from pathlib import Path

import zenoh

from services.bus.config import BusConfigError, zenoh_reason
from services.bus.latest import LatestSamples
from services.bus.service import open_bus
from services.bus.session import Bus, attachment_for
from services.kernel.messages import Header, topic_for_key
from services.recorder.logfile import LogError, LoggedMessage, LogReader
from services.replay.playback import PlaybackProgress, play, select_messages

SERVICE = "replay"
MAX_DIFFS_SHOWN = 10

_ENCODINGS = {"json": zenoh.Encoding.APPLICATION_JSON, "protobuf": zenoh.Encoding("application/protobuf")}


def load_log(path: str, *, prog: str) -> tuple[list[LoggedMessage], LogReader] | None:
    """Every readable message of the log, or None after printing one line on what is wrong."""
    try:
        reader = LogReader(Path(path), tolerant=True)
        messages = list(reader.messages())
    except LogError as exc:
        print(f"{prog}: {exc}", file=sys.stderr)
        return None
    if reader.truncated:
        print(f"{prog}: {path}: {reader.error}; using what was readable", file=sys.stderr)
    return messages, reader


class LogPublisher:
    """One Zenoh publisher per logged key, putting payloads with their original header attachment.

    Like the services it stands in for, it answers a late joiner's get with the last message it
    played on each state-like key (services.bus.latest), so `tamp view --live` can join a replay.
    """

    def __init__(self, bus: Bus, messages: list[LoggedMessage]) -> None:
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._encodings: dict[str, zenoh.Encoding] = {}
        self._latest = LatestSamples(bus.session)
        self._latest_keys: set[str] = set()
        for msg in messages:
            if msg.topic not in self._publishers:
                encoding = _ENCODINGS.get(msg.message_encoding, zenoh.Encoding.APPLICATION_OCTET_STREAM)
                self._encodings[msg.topic] = encoding
                self._publishers[msg.topic] = bus.session.declare_publisher(
                    msg.topic, congestion_control=zenoh.CongestionControl.BLOCK,
                    reliability=zenoh.Reliability.RELIABLE, encoding=encoding)
                topic = topic_for_key(msg.topic)
                if topic is not None and topic.latest:
                    self._latest_keys.add(msg.topic)

    def wait_for_subscribers(self, timeout_s: float, stop: threading.Event) -> bool:
        """Wait until some subscriber matches one of the keys (a recorder, a planner...)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not stop.is_set():
            if any(pub.matching_status for pub in self._publishers.values()):
                return True
            stop.wait(0.02)
        return False

    def publish(self, msg: LoggedMessage) -> None:
        header = Header(sender=msg.sender, seq=msg.seq, stamp_ns=msg.publish_time_ns)
        attachment = attachment_for(header)
        self._publishers[msg.topic].put(msg.data, attachment=attachment)
        if msg.topic in self._latest_keys:
            self._latest.keep(msg.topic, msg.data, attachment, str(self._encodings[msg.topic]))

    def close(self) -> None:
        self._latest.close()
        for pub in self._publishers.values():
            pub.undeclare()


class StatusLine:
    """Progress on stderr: a line rewritten ten times a second on a terminal, a line every 5 s otherwise."""

    def __init__(self, enabled: bool, tty: bool) -> None:
        self.enabled = enabled
        self.tty = tty
        self._period_s = 0.1 if tty else 5.0
        self._last = time.monotonic()

    def __call__(self, progress: PlaybackProgress) -> None:
        now = time.monotonic()
        if not self.enabled or now - self._last < self._period_s:
            return
        self._last = now
        loop = f" loop {progress.loop + 1}" if progress.loop else ""
        done = (progress.sent - 1) % progress.total + 1
        text = (f"tamp replay: {done}/{progress.total} messages{loop}, "
                f"sim time {progress.sim_time_ns / 1e9:.3f} s")
        sys.stderr.write(f"\r{text}   " if self.tty else f"{text}\n")
        sys.stderr.flush()

    def end(self) -> None:
        if self.enabled and self.tty:
            sys.stderr.write("\n")


def run_replay(args: argparse.Namespace) -> int:
    """Publish the log (or --verify it); exit 0 ok, 1 verify differences, 2 bad log, 130 SIGINT."""
    if args.verify:
        return run_verify(args)
    if args.rate < 0:
        print(f"tamp replay: --rate {args.rate}: must be >= 0", file=sys.stderr)
        return 2
    loaded = load_log(args.log, prog="tamp replay")
    if loaded is None:
        return 2
    messages, reader = loaded
    selected = select_messages(messages, start_s=args.start, topics=args.topics or ())
    if not selected:
        print(f"tamp replay: {args.log}: no messages to play (start {args.start} s, topics "
              f"{args.topics or 'all'})", file=sys.stderr)
        return 2 if reader.truncated else 0
    try:
        bus = open_bus(SERVICE, args, follow_sim_clock=False)
    except (BusConfigError, zenoh.ZError) as exc:
        print(f"tamp replay: cannot open the bus: {zenoh_reason(exc)}", file=sys.stderr)
        return 2
    stop = threading.Event()
    if threading.current_thread() is threading.main_thread():
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: stop.set())
    status = StatusLine(enabled=not args.quiet, tty=sys.stderr.isatty())
    try:
        publisher = LogPublisher(bus, selected)
        if args.wait_subscribers > 0 and not publisher.wait_for_subscribers(args.wait_subscribers, stop):
            print(f"tamp replay: nobody subscribes to the logged keys after {args.wait_subscribers} s; "
                  "playing anyway", file=sys.stderr)
        sent = play(selected, publisher.publish, rate=args.rate, now_s=time.monotonic, wait_s=stop.wait,
                    loop=args.loop, on_progress=status)
        publisher.close()
    finally:
        bus.close()
    status.end()
    print(f"tamp replay: sent {sent} messages"
          f"{' (stopped)' if stop.is_set() else ''}", file=sys.stderr)
    if stop.is_set():
        return 130
    return 2 if reader.truncated else 0


def run_verify(args: argparse.Namespace) -> int:
    """`tamp replay LOG --verify`: recompute the logged outputs and compare them message by message."""
    loaded = load_log(args.log, prog="tamp replay --verify")
    if loaded is None:
        return 2
    messages, _ = loaded
    # imported here: the verifiers bring the motion planner (FCL, scipy's qhull), 0.3 CPU-s that `tamp view`
    # and a replay onto the bus, which load logs with this module too, do not need
    from services.replay.verify import verify_messages

    report = verify_messages(select_messages(messages, start_s=args.start, topics=args.topics or ()))
    for diff in report.differences[:MAX_DIFFS_SHOWN]:
        print(f"DIFFERENT {diff.describe()}")
    if report.different > MAX_DIFFS_SHOWN:
        print(f"... and {report.different - MAX_DIFFS_SHOWN} more different messages")
    print(f"tamp replay --verify: {report.summary_line()}")
    if report.compared == 0:
        print("tamp replay --verify: nothing in this log has a verifier (no outputs to recompute)")
    return 0 if report.passed else 1
