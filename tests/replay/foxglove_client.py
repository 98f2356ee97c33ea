"""A small client of Foxglove's WebSocket protocol, as the Foxglove app speaks it.

Written from the protocol's specification with the `websockets` package, not with
foxglove-sdk, so the test checks what the server puts on the wire: the serverInfo and
advertise text messages, a subscribe request, and binary message data frames
(opcode 0x01, subscription id u32 LE, log time u64 LE, payload). The client offers the
protocol's names old and new: foxglove-sdk 0.30 answers with ``foxglove.sdk.v1`` (the
framing of ``foxglove.websocket.v1``, which older servers and the app also speak).
"""

from __future__ import annotations

import json
import struct
import time
from dataclasses import dataclass, field

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import ClientConnection, connect

SUBPROTOCOLS = ("foxglove.sdk.v1", "foxglove.websocket.v1")
MESSAGE_DATA = 0x01
TIME = 0x02


@dataclass
class FoxgloveSession:
    """What one connection saw: the server's info, the advertised channels by topic, messages by subscription."""

    ws: ClientConnection
    server_info: dict = field(default_factory=dict)
    channels: dict[str, dict] = field(default_factory=dict)
    messages: dict[int, list[tuple[int, bytes]]] = field(default_factory=dict)
    times: list[int] = field(default_factory=list)

    def pump(self, timeout_s: float) -> None:
        """Read frames for up to ``timeout_s`` (or until the server closes)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            try:
                frame = self.ws.recv(timeout=max(0.01, deadline - time.monotonic()))
            except (TimeoutError, ConnectionClosed):
                return
            self._take(frame)

    def _take(self, frame: str | bytes) -> None:
        if isinstance(frame, str):
            msg = json.loads(frame)
            if msg.get("op") == "serverInfo":
                self.server_info = msg
            elif msg.get("op") == "advertise":
                for channel in msg["channels"]:
                    self.channels[channel["topic"]] = channel
            elif msg.get("op") == "unadvertise":
                gone = set(msg["channelIds"])
                self.channels = {t: c for t, c in self.channels.items() if c["id"] not in gone}
            return
        if frame[0] == MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", frame, 1)
            self.messages.setdefault(sub_id, []).append((log_time, bytes(frame[13:])))
        elif frame[0] == TIME:
            self.times.append(struct.unpack_from("<Q", frame, 1)[0])

    def subscribe(self, topics: dict[int, str]) -> None:
        """Subscribe with the given subscription ids to the channels of these topics."""
        subs = [{"id": sub_id, "channelId": self.channels[topic]["id"]} for sub_id, topic in topics.items()]
        self.ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))

    def wait_for(self, condition, timeout_s: float, what: str) -> None:
        deadline = time.monotonic() + timeout_s
        while not condition():
            if time.monotonic() > deadline:
                raise AssertionError(f"timed out after {timeout_s:.0f} s waiting for {what}; "
                                     f"channels {sorted(self.channels)}")
            self.pump(0.2)


def open_session(url: str, timeout_s: float = 10.0) -> FoxgloveSession:
    """Connect with the protocol's subprotocol and read until the server advertised its channels."""
    ws = connect(url, subprotocols=list(SUBPROTOCOLS), open_timeout=timeout_s, max_size=None)
    assert ws.subprotocol in SUBPROTOCOLS, ws.subprotocol
    session = FoxgloveSession(ws)
    session.wait_for(lambda: session.server_info and session.channels, timeout_s, "serverInfo and advertise")
    return session
