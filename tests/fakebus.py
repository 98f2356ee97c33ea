"""An in-process stand-in for services.bus.session.Bus, for unit tests of service logic only."""

from __future__ import annotations

import contextlib
import threading
from collections import defaultdict
from collections.abc import Callable, Iterator
from typing import Any

from services.bus.clock import ManualClock
from services.kernel import messages as m


class FakeBus:
    """Same publish/subscribe surface as Bus; delivers synchronously and records what was sent."""

    def __init__(self, service: str = "fake", clock: Any = None) -> None:
        self.service = service
        self.clock = clock or ManualClock()
        self.sent: list[tuple[str, m.Message]] = []
        self.raw: list[tuple[str, bytes]] = []
        self.logs: list[tuple[str, str]] = []
        self.bursts: list[list[str]] = []
        """The keys each Bus.batch block sent, in order, one list per block."""
        self._subs: dict[str, list] = defaultdict(list)
        self._seq: dict[str, int] = defaultdict(int)
        self._held = threading.local()

    def publish(self, topic: m.Topic, msg: m.Message, *, key: str | None = None,
                stamp_ns: int | None = None) -> m.Message:
        key = key or topic.key
        msg.header = m.Header(sender=self.service, seq=self._seq[key],
                              stamp_ns=self.clock.now_ns() if stamp_ns is None else stamp_ns)
        self._seq[key] += 1
        # round-trip through the wire form so tests catch unserialisable messages
        msg = m.decode(m.encode(msg), type(msg))
        self._deliver(key, lambda: self._send(key, topic, msg))
        return msg

    def _send(self, key: str, topic: m.Topic, msg: m.Message) -> None:
        self.sent.append((key, msg))
        for cb in list(self._subs.get(topic.key, [])):
            cb(msg)

    def _deliver(self, key: str, send: Callable[[], None]) -> None:
        held = getattr(self._held, "sends", None)
        if held is None:
            send()
        else:
            held.append((key, send))

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Bus.batch: this thread's puts inside the block are sent (recorded, delivered) at its end."""
        if getattr(self._held, "sends", None) is not None:
            yield
            return
        sends: list[tuple[str, Callable[[], None]]] = []
        self._held.sends = sends
        try:
            yield
        finally:
            self._held.sends = None
            for _, send in sends:
                send()
            self.bursts.append([key for key, _ in sends])

    def publish_raw(self, key: str, payload: bytes, *, encoding: str = "application/protobuf",
                    stamp_ns: int | None = None) -> m.Header:
        """Record an already-encoded payload (e.g. Foxglove protobuf) in ``raw``."""
        header = m.Header(sender=self.service, seq=self._seq[key],
                          stamp_ns=self.clock.now_ns() if stamp_ns is None else stamp_ns)
        self._seq[key] += 1
        self._deliver(key, lambda: self.raw.append((key, payload)))
        return header

    def subscribe(self, topic: m.Topic, callback, *, key: str | None = None) -> None:
        self._subs[key or topic.key].append(callback)

    def log(self, level: str, text: str) -> None:
        self.logs.append((level, text))

    def declare_health(self) -> None:
        pass

    def of(self, topic: m.Topic) -> list[m.Message]:
        """Messages sent on a topic, in order."""
        return [msg for key, msg in self.sent if m.topic_for_key(key) == topic]

    def close(self) -> None:
        pass
