"""The one place that owns a Zenoh session: typed publish/subscribe, health, drops.

A service opens a :class:`Bus`, publishes typed messages (the bus fills the
header: sender, sequence number, stamp from the shared clock) and subscribes
with a callback that receives decoded messages. A payload that fails to decode
is counted per key, logged, and dropped; a callback that raises is logged and
counted too, so a service never dies of someone else's input.
"""

from __future__ import annotations

import contextlib
import logging
import threading
import time
from collections.abc import Callable, Iterator
from typing import Any

import msgspec
import zenoh

from services.bus.clock import Clock, FollowedClock, WallClock
from services.bus.joined import declare_joined
from services.bus.latest import LatestSamples
from services.kernel import messages as m

log = logging.getLogger(__name__)

Callback = Callable[[Any], None]


def attachment_for(header: m.Header) -> bytes:
    """The compact sender/seq attachment every put carries (the recorder reads it)."""
    return f"{header.sender}\x1f{header.seq}\x1f{header.stamp_ns}".encode()


def parse_attachment(raw: bytes | None) -> tuple[str, int, int] | None:
    """(sender, seq, stamp_ns) from an attachment, or None if absent or malformed."""
    if not raw:
        return None
    try:
        sender, seq, stamp = raw.decode().split("\x1f")
        return sender, int(seq), int(stamp)
    except (UnicodeDecodeError, ValueError):
        return None


CLOSE_WAIT_S = 2.0
"""How long Bus.close() waits for puts under way on other threads."""


class DropCounter:
    """Thread-safe counts of dropped payloads by key."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self.by_key: dict[str, int] = {}

    def count(self, key: str) -> None:
        with self._lock:
            self.by_key[key] = self.by_key.get(key, 0) + 1

    @property
    def total(self) -> int:
        with self._lock:
            return sum(self.by_key.values())

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self.by_key)


class Bus:
    """A service's connection to the bus.

    ``service`` names the sender of every message and the liveliness token
    ``tamp/health/<service>``.
    """

    def __init__(self, service: str, config: zenoh.Config, clock: Clock | None = None) -> None:
        self.service = service
        self.session = zenoh.open(config)
        self.clock: Clock = clock or WallClock()
        self.drops = DropCounter()
        self._seq: dict[str, int] = {}
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._subscribers: list[Any] = []
        self._lock = threading.Lock()
        self._token: Any = None
        self._closed = False
        self._puts = threading.Condition()
        self._in_flight = 0
        """Puts under way: close() waits for them (a publisher undeclared during its put raised "Already
        borrowed" from the binding, and the service exited with a traceback)."""
        self._latest = LatestSamples(self.session)
        self._batches = threading.local()
        """Per thread: the puts held by an open :meth:`batch` block (absent or None: put at once)."""
        self._stamp_clocks: dict[str, FollowedClock] = {}
        """Key -> a clock every message subscribed on that key advances to its header's stamp."""
        self._subscribed: set[str] = set()

    # -- publishing ---------------------------------------------------------

    def _publisher(self, key: str, reliable: bool = True,
                   encoding: zenoh.Encoding = zenoh.Encoding.APPLICATION_JSON) -> zenoh.Publisher:
        pub = self._publishers.get(key)
        if pub is None:
            pub = self.session.declare_publisher(
                key,
                congestion_control=zenoh.CongestionControl.BLOCK if reliable else zenoh.CongestionControl.DROP,
                reliability=zenoh.Reliability.RELIABLE if reliable else zenoh.Reliability.BEST_EFFORT,
                encoding=encoding,
            )
            self._publishers[key] = pub
        return pub

    def next_header(self, key: str, stamp_ns: int | None = None) -> m.Header:
        """The header of the next message on ``key`` (sequence numbers are per key)."""
        with self._lock:
            seq = self._seq.get(key, 0)
            self._seq[key] = seq + 1
        return m.Header(sender=self.service, seq=seq,
                        stamp_ns=self.clock.now_ns() if stamp_ns is None else stamp_ns)

    def publish(self, topic: m.Topic, msg: m.Message, *, key: str | None = None,
                stamp_ns: int | None = None) -> m.Message:
        """Fill msg's header and put it on the topic's key (or ``key`` for wildcard topics)."""
        key = key or topic.key
        header = self.next_header(key, stamp_ns)
        msg.header = header
        self._put(key, lambda: self._publisher(key, topic.reliable), m.encode(msg), attachment_for(header),
                  latest=topic.latest)
        return msg

    @contextlib.contextmanager
    def batch(self) -> Iterator[None]:
        """Puts this thread makes inside the block go out at its end, back to back, in the order made.

        Why: a put costs each process it passes through (this one, the router, every subscriber) a
        wake-up of its network and callback threads, and at the bridge's and mocap's rates the wake-ups,
        not the bytes, were most of that cost. Puts made microseconds apart share a Zenoh batch and a
        wake-up: in benchmarks/bench_bus.py a subscriber spends several times less CPU per message on
        bursts of five than on the same messages one at a time. The bridge's tick (clock, robot state,
        truth) and mocap's output for one truth sample are such bursts, but the work between their puts
        spread them out. Held, they cut a demo-1 episode's CPU by about a tenth (mocap, the recorder and the
        router spend less; measured with /proc over six runs of each, alternating).

        Headers, sequence numbers and stamps are given when publish() is called, as without the block.
        Other threads' puts go out at once, so a key that two threads publish on keeps its order only if
        both publish under one lock that the block is inside of (the bridge's and mocap's are). A block
        opened inside another belongs to the outer one.
        """
        if getattr(self._batches, "puts", None) is not None:
            yield
            return
        held: list[tuple[str, Callable[[], zenoh.Publisher], bytes, bytes, bool]] = []
        self._batches.puts = held
        try:
            yield
        finally:
            self._batches.puts = None
            self._send_all(held)

    def _put(self, key: str, publisher: Callable[[], zenoh.Publisher], payload: bytes, attachment: bytes, *,
             latest: bool = False) -> None:
        held = getattr(self._batches, "puts", None)
        if held is not None:
            held.append((key, publisher, payload, attachment, latest))
        else:
            self._send(key, publisher, payload, attachment, latest)

    def _send(self, key: str, publisher: Callable[[], zenoh.Publisher], payload: bytes, attachment: bytes,
              latest: bool) -> None:
        self._send_all([(key, publisher, payload, attachment, latest)])

    def _send_all(self, puts: list[tuple[str, Callable[[], zenoh.Publisher], bytes, bytes, bool]]) -> None:
        """Put each in order, counted as one put under way: a burst is sent whole or, once the bus is closing,
        not at all (each of its puts a drop on ``closed/<key>``). Counting the burst once, not each put, cut
        the Python time of publishing mocap's frames by a fifth (cProfile, 10,000 frames in bursts of five:
        0.47 -> 0.38 s; the lock and the notify of each put were a quarter of it)."""
        if not puts or not self._begin_put([put[0] for put in puts]):
            return
        try:
            for key, publisher, payload, attachment, latest in puts:
                publisher().put(payload, attachment=attachment)
                if latest:  # answered to a late joiner's get (services.bus.latest)
                    self._latest.keep(key, payload, attachment, str(zenoh.Encoding.APPLICATION_JSON))
        finally:
            self._end_put()

    def _begin_put(self, keys: list[str]) -> bool:
        """Count a put as under way; False (and a drop counted on ``closed/<key>`` for each key) once the bus
        is closing."""
        with self._puts:
            if self._closed:
                for key in keys:
                    self.drops.count(f"closed/{key}")
                return False
            self._in_flight += 1
            return True

    def _end_put(self) -> None:
        with self._puts:
            self._in_flight -= 1
            if not self._in_flight and self._closed:  # only close() waits for it
                self._puts.notify_all()

    def publish_raw(self, key: str, payload: bytes, *, encoding: str = "application/protobuf",
                    stamp_ns: int | None = None) -> m.Header:
        """Put an already-encoded payload (e.g. Foxglove protobuf) with a header attachment."""
        header = self.next_header(key, stamp_ns)
        self._put(key, lambda: self._publisher(key, encoding=zenoh.Encoding(encoding)), payload,
                  attachment_for(header))
        return header

    def log(self, level: str, text: str) -> None:
        """Log a line locally and on tamp/log/<service>."""
        getattr(log, level, log.info)(text)
        try:
            self.publish(m.LOG, m.LogRecord(level=level, text=text), key=m.log_key(self.service))
        except zenoh.ZError:
            pass  # the session is closing; the local log has it

    def publish_drops(self) -> None:
        """Publish the drop counters on tamp/drops/<service>."""
        snap = self.drops.snapshot()
        self.publish(m.DROPS, m.DropReport(dropped=snap, total=sum(snap.values())),
                     key=m.drops_key(self.service))

    # -- subscribing ----------------------------------------------------------

    def follow_stamps(self, topic: m.Topic, clock: FollowedClock) -> None:
        """Advance ``clock`` to the stamp of every message the service subscribes to on ``topic``.

        Why: a service that hears the bridge's robot state every tick has the simulator's time in its stamps
        (the tick's clock message and robot state carry the same time), and taking it from there spares it a
        second message per tick on tamp/sim/clock. Subscribe to the topic before the clock is needed;
        :meth:`unheard_stamps` names a followed topic nobody subscribed to.
        """
        self._stamp_clocks[topic.key] = clock

    def unheard_stamps(self) -> list[str]:
        """The keys :meth:`follow_stamps` was given that no subscription hears (their clock would stand still)."""
        return sorted(set(self._stamp_clocks) - self._subscribed)

    def subscribe(self, topic: m.Topic, callback: Callback, *, key: str | None = None) -> None:
        """Call ``callback(msg)`` for every valid message on the topic; drop and count the rest."""
        key_expr = key or topic.key
        msg_type = topic.type
        stamps = self._stamp_clocks.get(key_expr)
        self._subscribed.add(key_expr)

        def on_sample(sample: zenoh.Sample) -> None:
            skey = str(sample.key_expr)
            try:
                msg = m.decode(sample.payload.to_bytes(), msg_type)
            except (msgspec.ValidationError, msgspec.DecodeError, UnicodeDecodeError) as exc:
                self.drops.count(skey)
                log.warning("dropped malformed payload on %s: %s", skey, exc)
                return
            if stamps is not None:  # before the handler: what it publishes is stamped at this message or later
                stamps.update(msg.header.stamp_ns)
            try:
                callback(msg)
            except Exception:  # a bug in our handler must not kill the subscriber thread
                self.drops.count(skey)
                log.exception("handler for %s failed", skey)

        self._subscribers.append(declare_joined(lambda: self.session.declare_subscriber(key_expr, on_sample)))

    def subscribe_raw(self, key_expr: str, callback: Callable[[zenoh.Sample], None]) -> None:
        """Raw samples (the recorder and test probes use this)."""
        self._subscribers.append(declare_joined(lambda: self.session.declare_subscriber(key_expr, callback)))

    # -- health -------------------------------------------------------------

    def watch_health(self, callback: Callable[[str, bool], None], *, history: bool = False) -> None:
        """Call ``callback(service, alive)`` as services' health tokens appear and vanish (``history``:
        also for the tokens already there). Undeclared with the bus's other subscribers."""

        def on_token(sample: zenoh.Sample) -> None:
            callback(str(sample.key_expr).rsplit("/", 1)[-1], sample.kind == zenoh.SampleKind.PUT)

        self._subscribers.append(declare_joined(lambda: self.session.liveliness().declare_subscriber(
            f"{m.HEALTH_PREFIX}/*", on_token, history=history)))

    def declare_health(self) -> None:
        """Declare the liveliness token tamp/health/<service>."""
        self._token = self.session.liveliness().declare_token(m.health_key(self.service))

    def alive_services(self, timeout_s: float = 1.0) -> set[str]:
        """Names of the services whose liveliness token is present."""
        names: set[str] = set()
        for reply in self.session.liveliness().get(f"{m.HEALTH_PREFIX}/*", timeout=timeout_s):
            if reply.ok is not None:
                names.add(str(reply.ok.key_expr).rsplit("/", 1)[-1])
        return names

    def wait_for_services(self, services: set[str], timeout_s: float,
                          stop: threading.Event | None = None) -> set[str]:
        """Wait until every named service is alive (or ``stop`` is set); returns those still missing."""
        deadline = time.monotonic() + timeout_s
        missing = set(services)
        stop = stop or threading.Event()
        while missing and time.monotonic() < deadline and not stop.is_set():
            try:
                missing -= self.alive_services(timeout_s=0.5)
            except zenoh.ZError:  # the session closed under us: the service is stopping
                break
            if missing:
                stop.wait(0.05)
        return missing

    def close(self) -> None:
        """Undeclare everything and close the session (idempotent).

        Puts from other threads (a reply finishing as the service stops) are let finish first, up to
        CLOSE_WAIT_S (a put that blocks on a congested link may take longer: its publisher is then left to
        the session's close); later ones are not sent and are counted as drops (``closed/<key>``)."""
        with self._puts:
            if self._closed:
                return
            self._closed = True
            self._puts.wait_for(lambda: not self._in_flight, timeout=CLOSE_WAIT_S)
            busy = self._in_flight > 0
        try:
            if self._token is not None:
                self._token.undeclare()
            self._latest.close()
            for sub in self._subscribers:
                sub.undeclare()
            if not busy:
                for pub in self._publishers.values():
                    pub.undeclare()
            self.session.close()
        except zenoh.ZError:
            pass

    def __enter__(self) -> Bus:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
