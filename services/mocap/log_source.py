"""The log source: poses read back from an episode log (MCAP).

Frames come from the log's tamp/mocap/frame channel when it has one; a log with
only ground truth (tamp/sim/truth) is turned into 240 Hz frames the way the
live sim source does. A message that does not decode is counted and skipped;
a file cut short is read up to where it ends.
"""

from __future__ import annotations

import logging
import struct
from collections.abc import Iterator
from pathlib import Path

import msgspec
from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader

from services.kernel import messages as m
from services.kernel.errors import InputError
from services.mocap.frame_filter import DropCounts
from services.mocap.frames import ContentsObservation, Frame
from services.mocap.sim_source import SimMocap, SimMocapOptions

log = logging.getLogger(__name__)

MALFORMED_LOG_MESSAGE = "malformed_log_message"


class LogSourceError(InputError):
    """The log cannot be used as a pose source; the message names the file and why."""


def _decoded(records: Iterator, topic: m.Topic, drops: DropCounts) -> Iterator[m.Message]:
    for _schema, _channel, message in records:
        try:
            yield m.decode(message.data, topic.type)
        except (msgspec.ValidationError, msgspec.DecodeError):
            drops.count(MALFORMED_LOG_MESSAGE)


def _messages(path: Path, topic: m.Topic, drops: DropCounts) -> Iterator[m.Message]:
    """The topic's messages; a file without a readable summary (cut short) is read sequentially."""
    yielded = 0
    try:
        with path.open("rb") as stream:
            for msg in _decoded(make_reader(stream).iter_messages(topics=[topic.key]), topic, drops):
                yielded += 1
                yield msg
        return
    except OSError as exc:
        raise LogSourceError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except (McapError, EOFError, ValueError, struct.error) as exc:
        if yielded:
            log.warning("%s: log ends early (%s); using the messages before that", path, exc)
            return
    try:
        with path.open("rb") as stream:
            yield from _decoded(NonSeekingReader(stream).iter_messages(
                topics=[topic.key], log_time_order=False), topic, drops)
    except (McapError, EOFError, ValueError, struct.error) as exc:
        log.warning("%s: log ends early (%s); using the messages before that", path, exc)


def read_log(path: str | Path, drops: DropCounts | None = None,
             sim_options: SimMocapOptions | None = None) -> Iterator[Frame | ContentsObservation]:
    """Frames (and, from truth, contents observations) in log order.

    Recorded mocap frames are used when the log has them, else frames made from the truth.
    """
    path = Path(path)
    drops = drops or DropCounts()
    if not path.is_file():
        raise LogSourceError(f"{path}: no such file")
    with path.open("rb") as stream:
        if stream.read(8) != b"\x89MCAP0\r\n":
            raise LogSourceError(f"{path}: not an MCAP file")
    found = False
    for msg in _messages(path, m.MOCAP_FRAME, drops):
        found = True
        yield Frame.from_message(msg)
    if found:
        return
    sim = SimMocap(sim_options, drops)
    for truth in _messages(path, m.SIM_TRUTH, drops):
        found = True
        frames, contents = sim.push(truth)
        yield from frames
        if contents is not None:
            yield contents
    if not found:
        raise LogSourceError(f"{path}: no {m.MOCAP_FRAME.key} or {m.SIM_TRUTH.key} messages")
