"""Bus samples as logged messages, in arrival order, for viewers that join an episode at any moment.

The live Rerun view and the Foxglove bridge read the bus the way the log view reads a log:
as :class:`LoggedMessage` records (key, sender, seq, stamp, payload). A :class:`LiveFeed`
subscribes first, then asks the publishers for what it missed (services.bus.latest: the
scene, task, plan, world state and episode status), and queues both for one consumer thread.
A caught-up message is dropped when the subscriber already delivered that publisher's message
on the key, or a newer one, so nothing is drawn twice and nothing older overwrites newer.

It declares one subscriber on tamp/** and keeps the keys it wants, as the recorder does: Zenoh
runs each subscriber's callbacks on its own thread, so a subscriber per key would let a status
overtake the (much larger) plan it follows, and the view would not draw what the log holds.
"""

from __future__ import annotations

import queue
import threading
import time
from collections.abc import Iterable

import zenoh

from services.bus import viz
from services.bus.latest import LatestSample, fetch_latest
from services.bus.session import Bus, parse_attachment
from services.kernel import messages as m
from services.recorder.logfile import LoggedMessage


def logged_message(key: str, payload: bytes, attachment: bytes | None, encoding: str,
                   receive_ns: int) -> LoggedMessage | None:
    """What the recorder would have logged for this sample (None for a key outside the message table)."""
    header = parse_attachment(attachment)
    sender, seq, stamp_ns = header if header is not None else ("", 0, receive_ns)
    if key == m.VIZ_TRANSFORMS_KEY:
        return LoggedMessage(topic=key, sender=sender, seq=seq, log_time_ns=receive_ns, publish_time_ns=stamp_ns,
                             schema_name=viz.TRANSFORMS_SCHEMA, data=payload, message_encoding="protobuf")
    topic = m.topic_for_key(key)
    if topic is None:
        return None
    encoding_name = "protobuf" if "protobuf" in encoding else "json"
    return LoggedMessage(topic=key, sender=sender, seq=seq, log_time_ns=receive_ns, publish_time_ns=stamp_ns,
                         schema_name=m.schema_name(topic.type), data=payload, message_encoding=encoding_name)


class LiveFeed:
    """Samples of some keys, then the publishers' latest ones, queued as logged messages for one consumer."""

    def __init__(self, bus: Bus, key_exprs: Iterable[str]) -> None:
        self.bus = bus
        self.key_exprs = tuple(key_exprs)
        self.messages: queue.SimpleQueue[LoggedMessage] = queue.SimpleQueue()
        self.caught_up = 0
        """Messages the publishers' latest answers added (those the subscriber had not delivered)."""
        self._lock = threading.Lock()
        self._delivered: dict[tuple[str, str], int] = {}  # (key, sender) -> newest seq the subscriber delivered
        self._caught: set[tuple[str, str, int]] = set()  # what catching up queued, in case it is also in flight
        self._wanted_keys: dict[str, bool] = {}

    def start(self) -> None:
        """Subscribe, then catch up: the subscriber is live before the question, so no gap between them."""
        self.bus.subscribe_raw(f"{m.ROOT}/**", self._on_sample)  # one callback thread: the bus's order
        self.catch_up(fetch_latest(self.bus.session, f"{m.ROOT}/**"))

    def _on_sample(self, sample: zenoh.Sample) -> None:
        key = str(sample.key_expr)
        if not self._wanted(key):
            return
        attachment = sample.attachment
        logged = logged_message(key, sample.payload.to_bytes(),
                                attachment.to_bytes() if attachment is not None else None, str(sample.encoding),
                                time.time_ns())
        if logged is None:
            return
        with self._lock:
            slot = (logged.topic, logged.sender)
            self._delivered[slot] = max(self._delivered.get(slot, -1), logged.seq)
            if (*slot, logged.seq) in self._caught:
                return  # caught up on it already: it was still on its way to the subscriber
        self.messages.put(logged)

    def catch_up(self, samples: list[LatestSample]) -> None:
        """Queue the publishers' latest samples the subscriber has not delivered: the scene first, then by stamp."""
        now = time.time_ns()
        found = [logged for s in samples if self._wanted(s.key)
                 if (logged := logged_message(s.key, s.payload, s.attachment, s.encoding, now)) is not None]
        found.sort(key=lambda x: (x.topic != m.SCENE.key, x.publish_time_ns))
        for logged in found:
            with self._lock:
                if self._delivered.get((logged.topic, logged.sender), -1) >= logged.seq \
                        or (logged.topic, logged.sender, logged.seq) in self._caught:
                    continue  # the subscriber (or an earlier catching up) delivered it, or something newer
                self._caught.add((logged.topic, logged.sender, logged.seq))
            self.caught_up += 1
            self.messages.put(logged)

    def _wanted(self, key: str) -> bool:
        wanted = self._wanted_keys.get(key)
        if wanted is None:
            wanted = self._wanted_keys[key] = any(zenoh.KeyExpr(expr).intersects(zenoh.KeyExpr(key))
                                                  for expr in self.key_exprs)
        return wanted
