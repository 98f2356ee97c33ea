"""Playing a log back with its original timing: which messages, and when each is due.

Pure: the clock, the wait and the publish are passed in, so the schedule is
tested without Zenoh or real time. Timing follows the recorder's log_time
deltas (when the messages arrived), scaled by the rate like ``ros2 bag play
--rate``: 2 plays twice as fast, 0 as fast as possible.
"""

from __future__ import annotations

import fnmatch
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from services.recorder.logfile import LoggedMessage

NS_PER_S = 1_000_000_000


def select_messages(messages: Sequence[LoggedMessage], *, start_s: float = 0.0,
                    topics: Sequence[str] = ()) -> list[LoggedMessage]:
    """Messages from ``start_s`` into the log on, whose key matches one of the globs (all if none)."""
    if not messages:
        return []
    first_ns = min(msg.log_time_ns for msg in messages)
    start_ns = first_ns + int(round(start_s * NS_PER_S))
    return [msg for msg in messages if msg.log_time_ns >= start_ns
            and (not topics or any(fnmatch.fnmatchcase(msg.topic, glob) for glob in topics))]


def due_offsets_s(messages: Sequence[LoggedMessage], rate: float) -> list[float]:
    """Seconds after playback start at which each message is due (all 0 when rate is 0)."""
    if rate < 0:
        raise ValueError(f"rate {rate}: must be >= 0")
    if not messages or rate == 0:
        return [0.0] * len(messages)
    first_ns = messages[0].log_time_ns
    return [max(0.0, (msg.log_time_ns - first_ns) / NS_PER_S / rate) for msg in messages]


@dataclass
class PlaybackProgress:
    """Where playback is: messages sent of total, and the sim time (publish stamp) of the last one."""

    sent: int
    total: int
    sim_time_ns: int
    loop: int


def play(messages: Sequence[LoggedMessage], publish: Callable[[LoggedMessage], None], *, rate: float,
         now_s: Callable[[], float], wait_s: Callable[[float], bool], loop: bool = False,
         on_progress: Callable[[PlaybackProgress], None] | None = None) -> int:
    """Publish every message at its due time; returns how many were sent.

    ``wait_s(seconds)`` waits and returns True when playback must stop (SIGINT);
    ``loop`` starts over after the last message until stopped.
    """
    offsets = due_offsets_s(messages, rate)
    sent = 0
    iteration = 0
    while messages:
        start = now_s()
        for msg, due in zip(messages, offsets, strict=True):
            delay = start + due - now_s()
            if (delay > 0 and wait_s(delay)) or (delay <= 0 and wait_s(0.0)):
                return sent
            publish(msg)
            sent += 1
            if on_progress is not None:
                on_progress(PlaybackProgress(sent=sent, total=len(messages), sim_time_ns=msg.publish_time_ns,
                                             loop=iteration))
        iteration += 1
        if not loop:
            break
    return sent
