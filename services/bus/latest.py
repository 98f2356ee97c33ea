"""The last message on each state-like key, answered to a Zenoh get: how a late joiner catches up.

A viewer that connects in the middle of an episode has missed the scene (published once),
the current plan (published at each replan), the world state (published on change) and the
episode status. The publisher of such a key (a topic with ``latest=True`` in
services.kernel.messages) keeps the last sample it put there and answers a query on the key
with it: a one-sample Zenoh storage of its own output, living in the process that owns the
data, so there is no extra service to run, nothing to go stale when a publisher dies (its
queryable goes with it), and a restarted publisher answers with what it published since.

A late joiner first subscribes, then calls :func:`fetch_latest` (``get tamp/**``): every
publisher answers for its own keys with the payload and header attachment of its put, so the
joiner treats a reply like a sample and can drop the ones its subscriber already delivered
(same sender, a sequence number not newer). Why not Zenoh's advanced publisher cache: it is
marked unstable in zenoh-python 1.x, and its ``@adv`` liveliness and queryable keys would need
their own rules in the secure profile's ACL; this needs only ``declare_queryable``/``reply``
on keys a service may already write, and ``query`` to read them.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass

import zenoh

from services.bus.joined import declare_joined
from services.kernel import messages as m

FETCH_TIMEOUT_S = 2.0
"""How long a late joiner waits for the publishers' answers (they answer from memory, at once)."""


@dataclass(frozen=True)
class LatestSample:
    """A publisher's last put on a key: the payload, its header attachment and its encoding."""

    key: str
    payload: bytes
    attachment: bytes | None
    encoding: str


class LatestSamples:
    """The last sample of each key this process put, and one queryable per key answering with it."""

    def __init__(self, session: zenoh.Session) -> None:
        self._session = session
        self._lock = threading.Lock()
        self._samples: dict[str, LatestSample] = {}
        self._queryables: dict[str, zenoh.Queryable] = {}

    def keep(self, key: str, payload: bytes, attachment: bytes | None, encoding: str) -> None:
        """Remember the sample just put on ``key``; the first one declares the key's queryable."""
        with self._lock:
            self._samples[key] = LatestSample(key, payload, attachment, encoding)
            if key in self._queryables:
                return
        queryable = declare_joined(lambda: self._session.declare_queryable(key, lambda query: self._answer(key, query)))
        with self._lock:
            self._queryables[key] = queryable

    def _answer(self, key: str, query: zenoh.Query) -> None:
        with self._lock:
            sample = self._samples.get(key)
        if sample is not None:
            query.reply(key, sample.payload, encoding=zenoh.Encoding(sample.encoding), attachment=sample.attachment)

    def close(self) -> None:
        """Undeclare the queryables (idempotent; the session's close would too, this is explicit)."""
        with self._lock:
            queryables, self._queryables = list(self._queryables.values()), {}
        for queryable in queryables:
            try:
                queryable.undeclare()
            except zenoh.ZError:
                pass  # the session is already closed


def fetch_latest(session: zenoh.Session, key_expr: str = f"{m.ROOT}/**",
                 timeout_s: float = FETCH_TIMEOUT_S) -> list[LatestSample]:
    """Every publisher's last sample on the keys matching ``key_expr`` (several per key if several answer)."""
    replies = session.get(key_expr, target=zenoh.QueryTarget.ALL, consolidation=zenoh.ConsolidationMode.NONE,
                          timeout=timeout_s)
    out: list[LatestSample] = []
    for reply in replies:
        sample = reply.ok
        if sample is None:
            continue
        attachment = sample.attachment
        out.append(LatestSample(str(sample.key_expr), sample.payload.to_bytes(),
                                attachment.to_bytes() if attachment is not None else None, str(sample.encoding)))
    return out
