"""The NatNet 4.x wire format, as a server writes it (the emulator's encoder).

Layout per OptiTrack's NatNet SDK for Motive 3.x; every integer little-endian:

* header: uint16 message id, uint16 payload size in bytes;
* server info: name (256 bytes), server version (4 x uint8), NatNet version
  (4 x uint8), then high-resolution clock frequency (uint64), data port
  (uint16), multicast flag (uint8), multicast group (4 bytes);
* model definitions: dataset count, then per dataset its type (1: rigid body),
  in 4.1 its size in bytes, and the description (name, id, parent id, offset,
  markers with positions, active labels and names);
* frame of data: frame number; marker sets, unlabeled markers, rigid bodies,
  skeletons, assets (4.1), labeled markers, force plates, devices, each a count
  (plus, in 4.1, a size in bytes) and its items; then the suffix: timecode,
  sub-timecode, timestamp (double, s), three uint64 hardware stamps, in 4.1 the
  precision timestamp (uint32 s, uint32 fraction), a uint16 flags word and the
  end-of-data tag.

NatNet 4.0 is what Motive 3.0 streams; 4.1 is Motive 3.1 and later.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass

NAT_CONNECT = 0
NAT_SERVERINFO = 1
NAT_REQUEST = 2
NAT_RESPONSE = 3
NAT_REQUEST_MODELDEF = 4
NAT_MODELDEF = 5
NAT_REQUEST_FRAMEOFDATA = 6
NAT_FRAMEOFDATA = 7
NAT_MESSAGESTRING = 8
NAT_DISCONNECT = 9
NAT_KEEPALIVE = 10
NAT_UNRECOGNIZED_REQUEST = 100

DATASET_RIGID_BODY = 1

SUPPORTED_VERSIONS: tuple[tuple[int, int], ...] = ((4, 0), (4, 1))
DEFAULT_VERSION = (4, 1)
DEFAULT_COMMAND_PORT = 1510
DEFAULT_DATA_PORT = 1511
DEFAULT_MULTICAST_GROUP = "239.255.42.99"
SERVER_NAME = "tamp NatNet emulator"
SERVER_VERSION = (3, 1, 0, 0)
HIGH_RES_CLOCK_HZ = 1_000_000_000

TRACKING_VALID = 0x01


@dataclass(frozen=True)
class BodySample:
    """One rigid body in one frame: NatNet id, position (m), quaternion (x, y, z, w), tracked."""

    id: int
    position: tuple[float, float, float]
    orientation: tuple[float, float, float, float]
    tracked: bool = True
    error_m: float = 0.0


@dataclass(frozen=True)
class BodyDescription:
    """A rigid body as Motive describes it: streaming name and id."""

    name: str
    id: int
    parent_id: int = -1


def _cstring(text: str) -> bytes:
    return text.encode("utf-8") + b"\0"


def packet(message_id: int, payload: bytes) -> bytes:
    """A whole datagram: the 4-byte header, then the payload."""
    if len(payload) > 0xFFFF:
        raise ValueError(f"NatNet payload of {len(payload)} bytes does not fit the uint16 size field")
    return struct.pack("<HH", message_id, len(payload)) + payload


def is_41(version: tuple[int, int]) -> bool:
    """Whether the version has 4.1's size fields, assets and precision timestamp."""
    return version >= (4, 1)


def server_info(version: tuple[int, int], data_port: int, multicast: bool,
                multicast_group: str = DEFAULT_MULTICAST_GROUP) -> bytes:
    """The NAT_SERVERINFO reply to a client's NAT_CONNECT."""
    name = SERVER_NAME.encode().ljust(256, b"\0")
    group = bytes(int(x) for x in multicast_group.split("."))
    payload = (name + bytes(SERVER_VERSION) + bytes((*version, 0, 0))
               + struct.pack("<QHB", HIGH_RES_CLOCK_HZ, data_port, 1 if multicast else 0) + group)
    return packet(NAT_SERVERINFO, payload)


def rigid_body_description(body: BodyDescription) -> bytes:
    """One rigid-body description (no markers: Motive 3 may stream them, clients need not)."""
    return _cstring(body.name) + struct.pack("<Iifff", body.id, body.parent_id, 0.0, 0.0, 0.0) + struct.pack(
        "<I", 0)


def model_definitions(bodies: Sequence[BodyDescription], version: tuple[int, int]) -> bytes:
    """The NAT_MODELDEF reply: one rigid-body dataset per body."""
    out = struct.pack("<I", len(bodies))
    for body in bodies:
        desc = rigid_body_description(body)
        out += struct.pack("<I", DATASET_RIGID_BODY)
        if is_41(version):
            out += struct.pack("<I", len(desc))
        out += desc
    return packet(NAT_MODELDEF, out)


def _section(count: int, items: bytes, version: tuple[int, int]) -> bytes:
    head = struct.pack("<I", count)
    if is_41(version):
        head += struct.pack("<I", len(items))
    return head + items


def rigid_body_sample(body: BodySample) -> bytes:
    """One rigid body of a frame: id, position, orientation, mean marker error, tracking flags."""
    flags = TRACKING_VALID if body.tracked else 0
    return struct.pack("<I3f4ffH", body.id, *body.position, *body.orientation, body.error_m, flags)


def frame_of_data(frame_number: int, bodies: Sequence[BodySample], timestamp_s: float,
                  version: tuple[int, int], stamp_ticks: int = 0) -> bytes:
    """A NAT_FRAMEOFDATA datagram with the rigid bodies (no markers, skeletons or devices)."""
    out = struct.pack("<I", frame_number)
    out += _section(0, b"", version)  # marker sets
    out += _section(0, b"", version)  # unlabeled markers
    out += _section(len(bodies), b"".join(rigid_body_sample(b) for b in bodies), version)
    out += _section(0, b"", version)  # skeletons
    if is_41(version):
        out += _section(0, b"", version)  # assets
    out += _section(0, b"", version)  # labeled markers
    out += _section(0, b"", version)  # force plates
    out += _section(0, b"", version)  # devices
    timecode = 0
    out += struct.pack("<IId", timecode, 0, timestamp_s)
    out += struct.pack("<QQQ", stamp_ticks, stamp_ticks, stamp_ticks)
    if is_41(version):
        seconds = int(timestamp_s)
        out += struct.pack("<II", seconds, int((timestamp_s - seconds) * 2**32) & 0xFFFFFFFF)
    out += struct.pack("<H", 0)  # flags: not recording, models unchanged
    out += struct.pack("<I", 0)  # end-of-data tag
    return packet(NAT_FRAMEOFDATA, out)


def response(code: int) -> bytes:
    """A NAT_RESPONSE to a string command: an int32 result (0: done)."""
    return packet(NAT_RESPONSE, struct.pack("<i", code))


def unrecognized() -> bytes:
    """The reply to a request the server does not know."""
    return packet(NAT_UNRECOGNIZED_REQUEST, b"")


def parse_request(datagram: bytes) -> tuple[int, str] | None:
    """(message id, string argument) of a client request, or None if it is malformed."""
    if len(datagram) < 4:
        return None
    message_id, size = struct.unpack_from("<HH", datagram)
    body = datagram[4 : 4 + size]
    return message_id, body.split(b"\0", 1)[0].decode("utf-8", errors="replace")
