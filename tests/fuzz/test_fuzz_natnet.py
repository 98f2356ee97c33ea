"""Issue 8, NatNet packets: random, truncated and bit-flipped datagrams give a frame or a counted drop.

Each datagram goes through exactly what :class:`NatNetSource` does with one received packet:
natnet's client parses it (in the buffer the source installs), a parse error is counted as a
truncated packet, every parsed frame goes through :class:`NatNetDecoder` and then the mocap
pipeline (filter, world state) on a FakeBus. Nothing else may escape: in the real source an
exception other than the parse errors would end the receive thread and so the stream.
"""

from __future__ import annotations

import math
import struct
from pathlib import Path

import natnet
import natnet.nat_net_client as natnet_client_module
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.mocap import natnet_protocol as proto
from services.mocap.frame_filter import TRUNCATED_PACKET
from services.mocap.natnet_source import PARSE_ERRORS, BoundedPacketBuffer, NatNetDecoder
from services.mocap.pipeline import MocapPipeline
from tests.fakebus import FakeBus
from tests.fuzz.guard import no_hang
from tests.tiers import examples

SCENE = load_scene(Path(__file__).resolve().parents[2] / "scenes" / "soup_demo1.json")
NAMES = sorted(o.name for o in SCENE.objects) + ["stretch"]
DESCRIPTIONS = [proto.BodyDescription(name, i + 1) for i, name in enumerate(NAMES)]
SETTINGS = settings(max_examples=examples(150), deadline=None, suppress_health_check=[HealthCheck.too_slow])
HANG_S = 5.0


class Receiver:
    """One NatNet source's parsing state, without sockets."""

    def __init__(self, version: tuple[int, int]) -> None:
        self.client = natnet.NatNetClient()
        self.client._NatNetClient__current_protocol_version = natnet.Version(*version)
        self.frames: list[natnet.DataFrame] = []
        self.decoder = NatNetDecoder()
        self.pipeline = MocapPipeline(FakeBus("mocap"), SCENE)
        self.client.on_data_frame_received_event.handlers.append(self.frames.append)
        self.client.on_data_description_received_event.handlers.append(self.decoder.on_descriptions)
        self.host_ns = 1_000_000_000

    def receive(self, datagram: bytes) -> None:
        """What NatNetSource._receive does with one datagram (parse, count, decode, hand on)."""
        try:
            self.client._NatNetClient__process_message(natnet_client_module.PacketBuffer(datagram))
        except PARSE_ERRORS:
            self.decoder.drops.count(TRUNCATED_PACKET)
        frames, self.frames[:] = list(self.frames), []
        for data in frames:
            self.host_ns += 4_166_667
            frame, _stale = self.decoder.frame(data, self.host_ns)
            if frame is not None:
                self.pipeline.on_frame(frame)


def _valid_frame(version: tuple[int, int], number: int, positions: list[tuple[float, float, float]],
                 timestamp_s: float) -> bytes:
    samples = [proto.BodySample(i + 1, pos, (0.0, 0.0, 0.0, 1.0)) for i, pos in enumerate(positions)]
    return proto.frame_of_data(number, samples, timestamp_s, version)


versions = st.sampled_from(proto.SUPPORTED_VERSIONS)
finite = st.floats(-5.0, 5.0, allow_nan=False)
positions = st.lists(st.tuples(finite, finite, finite), min_size=0, max_size=len(NAMES))
floats32 = st.floats(width=32)  # NaN, inf and subnormals included: the filter must drop them


@st.composite
def valid_datagrams(draw: st.DrawFn) -> tuple[tuple[int, int], bytes]:
    version = draw(versions)
    if draw(st.booleans()):
        return version, proto.model_definitions(DESCRIPTIONS, version)
    return version, _valid_frame(version, draw(st.integers(0, 2**32 - 1)), draw(positions),
                                 draw(st.floats(0.0, 1e6)))


def _receiver_with_models(version: tuple[int, int]) -> Receiver:
    receiver = Receiver(version)
    receiver.receive(proto.model_definitions(DESCRIPTIONS, version))
    assert receiver.decoder.names, "valid model definitions must be understood"
    return receiver


def _feed(receiver: Receiver, datagram: bytes) -> None:
    with no_hang(HANG_S, f"a {len(datagram)}-byte datagram"):
        receiver.receive(datagram)


@SETTINGS
@given(version=versions, data=st.binary(max_size=4096))
def test_random_bytes(version, data):
    receiver = _receiver_with_models(version)
    _feed(receiver, data)


@SETTINGS
@given(version=versions, message_id=st.sampled_from([proto.NAT_FRAMEOFDATA, proto.NAT_MODELDEF, 1, 3, 8]),
       payload=st.binary(max_size=4096))
def test_random_payload_behind_a_valid_header(version, message_id, payload):
    """A correct header gets random bytes past the first check, into the frame/model parsers."""
    receiver = _receiver_with_models(version)
    _feed(receiver, struct.pack("<HH", message_id, len(payload)) + payload)


@SETTINGS
@given(valid=valid_datagrams(), cut=st.integers(0, 10_000))
def test_truncated_valid_packets(valid, cut):
    version, datagram = valid
    receiver = _receiver_with_models(version)
    _feed(receiver, datagram[: cut % (len(datagram) + 1)])


@SETTINGS
@given(valid=valid_datagrams(), flips=st.lists(st.tuples(st.integers(0, 10_000), st.integers(0, 7)),
                                               min_size=1, max_size=8))
def test_bit_flipped_valid_packets(valid, flips):
    version, datagram = valid
    mutated = bytearray(datagram)
    for index, bit in flips:
        mutated[index % len(mutated)] ^= 1 << bit
    receiver = _receiver_with_models(version)
    _feed(receiver, bytes(mutated))


@SETTINGS
@given(version=versions, values=st.lists(st.tuples(floats32, floats32, floats32), min_size=1,
                                         max_size=len(NAMES)))
def test_non_finite_positions_are_dropped_by_the_filter(version, values):
    receiver = _receiver_with_models(version)
    before = receiver.pipeline.frames_published
    _feed(receiver, _valid_frame(version, 1, values, 1.0))
    published = receiver.pipeline.frames_published - before
    assert published in (0, 1)
    if published:
        frame = receiver.pipeline.bus.of(m.MOCAP_FRAME)[-1]
        for b in frame.bodies:
            assert all(math.isfinite(v) for v in b.pose.position), frame


@pytest.mark.parametrize("version", proto.SUPPORTED_VERSIONS, ids=lambda v: f"natnet{v[0]}.{v[1]}")
def test_a_huge_count_is_a_counted_drop_not_a_hang(version):
    """Regression: natnet's own buffer reads "" past the end, so 4e9 marker names looped for hours."""
    assert natnet_client_module.PacketBuffer is BoundedPacketBuffer
    dataset = b"ms\0" + struct.pack("<I", 4_000_000_000)
    head = struct.pack("<II", 1, 0) + (struct.pack("<I", len(dataset)) if proto.is_41(version) else b"")
    receiver = _receiver_with_models(version)
    _feed(receiver, proto.packet(proto.NAT_MODELDEF, head + dataset))
    assert receiver.decoder.drops.snapshot().get(TRUNCATED_PACKET) == 1
    assert receiver.decoder.names, "a bad packet must not erase the model definitions"
