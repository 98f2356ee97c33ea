"""The real OptiTrack source: Motive's NatNet stream through the third-party ``natnet`` client.

natnet 0.3.0 (python-natnet-client) decodes NatNet 2.x-4.x frames and model
definitions. Its receive threads die on the first packet they cannot parse, so
this source drives it synchronously (``update_sync`` after ``select`` says a
socket is readable) and counts a packet that fails to parse as truncated
instead of losing the stream. NatNet frames name bodies only by id; names come
from the model definitions, then ``--map BODY=OBJECT`` renames them to scene
objects (unmapped names pass through unchanged).
"""

from __future__ import annotations

import json
import logging
import select
import struct
import threading
import time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import natnet
import natnet.nat_net_client as natnet_client_module
from natnet.packet_buffer import PacketBuffer

from services.kernel import messages as m
from services.kernel.errors import InputError
from services.kernel.pose import y_up_to_z_up
from services.mocap import natnet_protocol as proto
from services.mocap.frame_filter import NO_MODEL_DEFINITION, TRUNCATED_PACKET, DropCounts
from services.mocap.frames import Frame

log = logging.getLogger(__name__)

PARSE_ERRORS = (struct.error, natnet.NatNetError, UnicodeDecodeError, ValueError, TypeError, IndexError,
                AssertionError)
"""What natnet raises on a packet it cannot parse (a short buffer is a struct.error)."""



class BoundedPacketBuffer(PacketBuffer):
    """natnet's PacketBuffer, refusing to read past the end of the datagram.

    natnet's own ``read_string`` returns "" past the end and ``read_float32_array`` builds a
    struct format of ``count`` characters before reading, so one corrupt count (4e9 marker
    names, 4e9 device samples) makes the parser loop or allocate for minutes. Here such a
    packet fails at once with struct.error, which the source counts as a truncated packet.
    """

    def read_string(self, max_length: int | None = None, static_length: bool = False) -> str:
        if self.pointer >= len(self.data):
            raise struct.error(f"string at byte {self.pointer} is past the end of the packet")
        return super().read_string(max_length, static_length)

    def read_float32_array(self, count: int) -> tuple[float, ...]:
        if count * 4 > len(self.data) - self.pointer:
            raise struct.error(f"{count} floats at byte {self.pointer} run past the end of the packet")
        return super().read_float32_array(count)


natnet_client_module.PacketBuffer = BoundedPacketBuffer  # what NatNetClient wraps each datagram in

RESTART_JUMP_S = 1.0
"""A Motive timestamp this far backwards means Motive restarted: re-anchor rather than drop forever."""


UP_AXES = ("z", "y")
"""The up axes Motive can stream; poses are always published Z-up."""

SILENCE_RECONNECT_S = 3.0
"""With no packet for this long the server is presumed gone (Motive restarted): connect again."""

MODELDEF_RETRY_NS = 500_000_000
"""How often to ask again for model definitions while frames name unknown ids."""


class MappingError(InputError):
    """A --map item or mapping file is wrong; the message says which and why."""


def parse_map_items(items: Iterable[str]) -> dict[str, str]:
    """{"Ladle_RB": "ladle"} from ["Ladle_RB=ladle"]."""
    mapping = {}
    for item in items:
        body, sep, obj = item.partition("=")
        if not sep or not body.strip() or not obj.strip():
            raise MappingError(f"--map {item!r}: expected BODY=OBJECT")
        mapping[body.strip()] = obj.strip()
    return mapping


def load_map_file(path: str | Path) -> dict[str, str]:
    """A JSON mapping file: {"map": {"BODY": "OBJECT", ...}} or the bare object."""
    try:
        data = json.loads(Path(path).read_text())
    except OSError as exc:
        raise MappingError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except json.JSONDecodeError as exc:
        raise MappingError(f"{path}: not JSON: {exc}") from None
    if isinstance(data, dict) and isinstance(data.get("map"), dict):
        data = data["map"]
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, str)
                                             for k, v in data.items()):
        raise MappingError(f"{path}: $.map: expected an object of BODY: OBJECT strings")
    return dict(data)


@dataclass
class NatNetOptions:
    """Where Motive is and how it streams. mapping: Motive body name -> scene object name."""

    server: str = "127.0.0.1"
    local: str = "127.0.0.1"
    multicast: bool = False
    multicast_group: str = proto.DEFAULT_MULTICAST_GROUP
    command_port: int = proto.DEFAULT_COMMAND_PORT
    data_port: int = proto.DEFAULT_DATA_PORT
    mapping: dict[str, str] = field(default_factory=dict)
    connect_timeout_s: float = 2.0
    up_axis: str = "z"
    """"y" when Motive streams its default Y-up frame rather than Z-up."""


class NatNetDecoder:
    """Turns natnet's decoded frames into named :class:`Frame` objects (pure: no sockets, no clock)."""

    def __init__(self, mapping: dict[str, str] | None = None, drops: DropCounts | None = None,
                 up_axis: str = "z") -> None:
        if up_axis not in UP_AXES:
            raise ValueError(f"up axis {up_axis!r}: expected one of {', '.join(UP_AXES)}")
        self.mapping = dict(mapping or {})
        self.up_axis = up_axis
        self.drops = drops or DropCounts()
        self.names: dict[int, str] = {}
        self._anchor: tuple[float, int] | None = None
        self._last_ts: float | None = None
        self._last_number: int | None = None
        self.suffix_flags_valid = True
        """natnet 0.3 does not read NatNet 4.1's precision timestamp, so from 4.1 on the frame
        suffix's flags word it returns is really timestamp bits: then it must not be believed."""

    def on_descriptions(self, desc: natnet.DataDescriptions) -> None:
        """Learn the id -> name table from Motive's model definitions."""
        self.names = {rb.id_num: self.mapping.get(rb.name, rb.name) for rb in desc.rigid_bodies if rb.name}

    def stamp_ns(self, timestamp_s: float, host_now_ns: int) -> int:
        """The time base stamp of a Motive timestamp: host time at the first frame plus Motive's elapsed."""
        restarted = self._last_ts is not None and timestamp_s < self._last_ts - RESTART_JUMP_S
        if self._anchor is None or restarted:
            self._anchor = (timestamp_s, host_now_ns)
        self._last_ts = timestamp_s
        ts0, host0 = self._anchor
        return host0 + round((timestamp_s - ts0) * 1e9)

    def frame(self, data: natnet.DataFrame, host_now_ns: int) -> tuple[Frame | None, bool]:
        """(the frame, whether model definitions must be requested again).

        A frame number going backwards means Motive restarted (or another take began):
        its ids may name other bodies now, so frames wait for fresh model definitions.
        """
        number = data.prefix.frame_number
        if self._last_number is not None and number < self._last_number:
            self.names = {}
            self._anchor = None
        self._last_number = number
        if not self.names:
            self.drops.count(NO_MODEL_DEFINITION)
            return None, True
        stale = False
        bodies = []
        for rb in data.rigid_bodies or ():
            name = self.names.get(rb.id_num)
            if name is None:  # a body added in Motive after our model definitions
                self.drops.count(NO_MODEL_DEFINITION)
                stale = True
                continue
            position = tuple(float(v) for v in rb.pos)
            orientation = tuple(float(v) for v in rb.rot)
            if self.up_axis == "y":
                position, orientation = y_up_to_z_up(position, orientation)
            bodies.append(m.RigidBody(
                name=name, id=rb.id_num,
                pose=m.Pose(position=position, orientation=orientation),  # type: ignore[arg-type]
                tracked=bool(rb.tracking_valid) if rb.tracking_valid is not None else True,
                error_m=float(rb.marker_error or 0.0)))
        stale = stale or (self.suffix_flags_valid and bool(data.suffix.tracked_models_changed))
        stamp = self.stamp_ns(float(data.suffix.timestamp), host_now_ns)
        return Frame(stamp_ns=stamp, number=number, bodies=bodies), stale


class NatNetSource:
    """Receives Motive's stream until stopped, reconnecting when the server goes away."""

    def __init__(self, options: NatNetOptions, drops: DropCounts | None = None) -> None:
        self.options = options
        self.drops = drops or DropCounts()
        self.decoder = NatNetDecoder(options.mapping, self.drops, options.up_axis)
        self.connected = threading.Event()

    def _client(self) -> natnet.NatNetClient:
        o = self.options
        return natnet.NatNetClient(server_ip_address=o.server, local_ip_address=o.local,
                                   multicast_address=o.multicast_group, command_port=o.command_port,
                                   data_port=o.data_port, use_multicast=o.multicast)

    def run(self, on_frame: Callable[[Frame], None], stop: threading.Event,
            now_ns: Callable[[], int]) -> None:
        """Call ``on_frame`` for every decoded frame until ``stop`` is set."""
        while not stop.is_set():
            client = self._client()
            pending: list[natnet.DataFrame] = []
            client.on_data_frame_received_event.handlers.append(pending.append)
            client.on_data_description_received_event.handlers.append(self.decoder.on_descriptions)
            try:
                client.connect(timeout=self.options.connect_timeout_s)
            except (TimeoutError, natnet.NatNetError, OSError) as exc:
                log.warning("natnet: no server at %s:%d (%s); retrying", self.options.server,
                            self.options.command_port, exc or "timeout")
                client.shutdown()
                stop.wait(1.0)
                continue
            version = client.protocol_version
            self.decoder.suffix_flags_valid = version is not None and version < natnet.Version(4, 1)
            self.connected.set()
            try:
                client.request_modeldef()
                self._receive(client, pending, on_frame, stop, now_ns)
            finally:
                self.connected.clear()
                client.shutdown()

    def _receive(self, client: natnet.NatNetClient, pending: list, on_frame: Callable[[Frame], None],
                 stop: threading.Event, now_ns: Callable[[], int]) -> None:
        # natnet keeps its sockets private; select on them so an idle stream costs no CPU
        sockets = [s for s in (getattr(client, "_NatNetClient__data_socket", None),
                               getattr(client, "_NatNetClient__command_socket", None)) if s is not None]
        last_request_ns = now_ns()
        last_packet_s = time.monotonic()
        while not stop.is_set():
            if sockets:
                readable, _, _ = select.select(sockets, [], [], 0.1)
            else:
                readable = sockets
                stop.wait(0.002)
            if readable:
                last_packet_s = time.monotonic()
            elif time.monotonic() - last_packet_s > SILENCE_RECONNECT_S:
                log.warning("natnet: no packets for %.0f s; reconnecting", SILENCE_RECONNECT_S)
                return
            try:
                client.update_sync()
            except PARSE_ERRORS as exc:
                self.drops.count(TRUNCATED_PACKET)
                log.debug("natnet: dropped a packet it could not parse: %s", exc)
            frames, pending[:] = list(pending), []
            for data in frames:
                host_ns = now_ns()
                frame, stale = self.decoder.frame(data, host_ns)
                if stale and host_ns - last_request_ns >= MODELDEF_RETRY_NS:
                    client.request_modeldef()
                    last_request_ns = host_ns
                if frame is not None:
                    try:
                        on_frame(frame)
                    except Exception:  # our consumer's bug must not end the stream
                        log.exception("natnet: frame handler failed")
