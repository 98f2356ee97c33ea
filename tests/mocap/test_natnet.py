"""NatNet: the emulator's packets decoded by the third-party natnet client, and the source on top of it."""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import natnet
import pytest

from services.kernel import messages as m
from services.mocap import natnet_protocol as proto
from services.mocap.frame_filter import TRUNCATED_PACKET
from services.mocap.natnet_emulator import (
    EmulatorOptions,
    NatNetEmulator,
    PoseScriptError,
    ScriptBody,
    ScriptFile,
    ScriptFrame,
    load_pose_script,
    script_from_struct,
)
from services.mocap.natnet_source import (
    MappingError,
    NatNetOptions,
    NatNetSource,
    load_map_file,
    parse_map_items,
)
from services.mocap.pipeline import MocapPipeline
from tests.fakebus import FakeBus
from tests.mocap.scenes import demo2
from tests.netutil import holds_within

TIMEOUT_S = 30.0  # generous: a loaded 2-core CI machine; passing tests never wait it out
YAW = math.radians(30)
LADLE_Q = (0.0, 0.0, math.sin(YAW / 2), math.cos(YAW / 2))

SCRIPT = ScriptFile(frames=[
    ScriptFrame(t_s=0.0, bodies={"Ladle_RB": ScriptBody(position=(0.95, 0.5, 0.8), orientation=LADLE_Q),
                                 "stretch": ScriptBody(position=(0.1, -0.2, 0.0)),
                                 "Pot_RB": ScriptBody(position=(1.0, 0.5, 0.75)),
                                 "Bowl_RB": ScriptBody(position=(0.0, 0.0, 0.0), tracked=False)}),
])


def wait_until(predicate, timeout_s: float = TIMEOUT_S) -> bool:
    """Poll ``predicate`` until true or timeout (events come from sockets, not from us)."""
    return holds_within(predicate, timeout_s, poll_s=0.01)


def emulator(version=(4, 1), rate_hz=240.0, **kw) -> NatNetEmulator:
    return NatNetEmulator(script_from_struct(SCRIPT), EmulatorOptions(command_port=0, version=version,
                                                                      rate_hz=rate_hz, **kw))


@pytest.mark.parametrize("version", proto.SUPPORTED_VERSIONS, ids=lambda v: f"natnet{v[0]}.{v[1]}")
def test_third_party_client_decodes_emulator(version):
    with emulator(version) as server:
        frames, descriptions = [], []
        client = natnet.NatNetClient(server_ip_address="127.0.0.1", local_ip_address="127.0.0.1",
                                     command_port=server.command_port, use_multicast=False)
        client.on_data_frame_received_event.handlers.append(frames.append)
        client.on_data_description_received_event.handlers.append(descriptions.append)
        with client:
            assert client.server_info.nat_net_protocol_version == natnet.Version(*version, 0, 0)
            client.request_modeldef()

            def enough() -> bool:
                client.update_sync()
                return len(frames) >= 10 and bool(descriptions)

            assert wait_until(enough)
    names = {rb.id_num: rb.name for rb in descriptions[0].rigid_bodies}
    assert sorted(names.values()) == ["Bowl_RB", "Ladle_RB", "Pot_RB", "stretch"]
    numbers = [f.prefix.frame_number for f in frames]
    assert numbers == sorted(numbers) and len(set(numbers)) == len(numbers)
    last = frames[-1]
    assert last.suffix.timestamp == pytest.approx(last.prefix.frame_number / 240.0)
    bodies = {names[rb.id_num]: rb for rb in last.rigid_bodies}
    assert bodies["Ladle_RB"].pos == pytest.approx((0.95, 0.5, 0.8), abs=1e-6)
    assert bodies["Ladle_RB"].rot == pytest.approx(LADLE_Q, abs=1e-6)
    assert bodies["Ladle_RB"].tracking_valid is True
    assert bodies["Bowl_RB"].tracking_valid is False


def run_source(options: NatNetOptions, sink, stop: threading.Event) -> tuple[NatNetSource, threading.Thread]:
    source = NatNetSource(options)
    thread = threading.Thread(target=source.run, args=(sink, stop, time.monotonic_ns), daemon=True)
    thread.start()
    return source, thread


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("multicast", [False, True], ids=["unicast", "multicast"])
def test_source_names_bodies_by_model_definition_and_map(multicast):
    frames = []
    stop = threading.Event()
    data_port = free_udp_port()
    with emulator(multicast=multicast, data_port=data_port) as server:
        options = NatNetOptions(command_port=server.command_port, data_port=data_port, multicast=multicast,
                                mapping=parse_map_items(["Ladle_RB=ladle", "Pot_RB=pot", "Bowl_RB=bowl"]))
        _, thread = run_source(options, frames.append, stop)
        try:
            assert wait_until(lambda: len(frames) >= 20)
        finally:
            stop.set()
            thread.join(5)
    last = {b.name: b for b in frames[-1].bodies}
    assert sorted(last) == ["bowl", "ladle", "pot", "stretch"]
    assert last["ladle"].pose.position == pytest.approx((0.95, 0.5, 0.8), abs=1e-6)
    assert last["ladle"].pose.orientation == pytest.approx(LADLE_Q, abs=1e-6)
    assert last["bowl"].tracked is False
    gaps = [b.stamp_ns - a.stamp_ns for a, b in zip(frames, frames[1:], strict=False)]
    assert all(g > 0 for g in gaps)


def test_truncated_packets_are_counted_and_the_stream_goes_on():
    frames = []
    stop = threading.Event()
    with emulator(rate_hz=100.0) as server:
        source, thread = run_source(NatNetOptions(command_port=server.command_port), frames.append, stop)
        try:
            assert wait_until(lambda: len(frames) >= 5)
            whole = proto.frame_of_data(7, [proto.BodySample(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))], 0.1,
                                        (4, 1))
            for cut in (6, 20, 40, len(whole) - 30):
                # a consistent header over a short payload, as a cut datagram would look
                server.send_raw(struct.pack("<HH", proto.NAT_FRAMEOFDATA, cut - 4) + whole[4:cut])
            assert wait_until(lambda: source.drops.snapshot().get(TRUNCATED_PACKET, 0) == 4)
            seen = len(frames)
            assert wait_until(lambda: len(frames) >= seen + 5)
        finally:
            stop.set()
            thread.join(5)


def test_source_reconnects_when_the_server_restarts():
    frames = []
    stop = threading.Event()
    first = emulator().start()
    port = first.command_port
    source, thread = run_source(NatNetOptions(command_port=port), frames.append, stop)
    try:
        assert wait_until(lambda: len(frames) >= 5)
        first.stop()
        there = {"Ladle_RB": ScriptBody(position=(2.0, 2.0, 2.0))}
        moved = ScriptFile(frames=[ScriptFrame(t_s=0.0, bodies=there)])
        with NatNetEmulator(script_from_struct(moved), EmulatorOptions(command_port=port)):
            # the new server numbers its bodies differently (Ladle_RB is id 1, was 2): names must follow
            assert wait_until(lambda: frames[-1].bodies[0].pose.position == (2.0, 2.0, 2.0), timeout_s=15)
        named = {b.name for f in frames for b in f.bodies if b.pose.position == (2.0, 2.0, 2.0)}
        assert named == {"Ladle_RB"}
    finally:
        stop.set()
        thread.join(5)
        first.stop()


def test_frames_before_model_definitions_are_dropped_until_they_arrive():
    frames = []
    stop = threading.Event()
    with emulator() as server:
        source, thread = run_source(NatNetOptions(command_port=server.command_port), frames.append, stop)
        try:
            assert wait_until(lambda: len(frames) >= 3)
        finally:
            stop.set()
            thread.join(5)
        # the source asked for model definitions; frames racing ahead of them are counted, never misnamed
        assert server.requests.get(proto.NAT_REQUEST_MODELDEF, 0) >= 1
    assert all(b.name in {"Ladle_RB", "Pot_RB", "Bowl_RB", "stretch"} for f in frames for b in f.bodies)


def test_mocap_pipeline_publishes_natnet_poses_under_scene_names():
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, demo2(), gripper=None)
    stop = threading.Event()
    with emulator() as server:
        options = NatNetOptions(command_port=server.command_port,
                                mapping={"Ladle_RB": "ladle", "Pot_RB": "pot", "Bowl_RB": "bowl"})
        _, thread = run_source(options, pipeline.on_frame, stop)
        try:
            assert wait_until(lambda: len(bus.of(m.MOCAP_FRAME)) >= 10 and bus.of(m.WORLD_STATE))
        finally:
            stop.set()
            thread.join(5)
    frame = bus.of(m.MOCAP_FRAME)[-1]
    tracked = sorted((b.name, *b.pose.position) for b in frame.bodies if b.tracked)
    expected = [("ladle", 0.95, 0.5, 0.8), ("pot", 1.0, 0.5, 0.75), ("stretch", 0.1, -0.2, 0.0)]
    assert [t[0] for t in tracked] == [e[0] for e in expected]
    for got, want in zip(tracked, expected, strict=True):
        assert got[1:] == pytest.approx(want[1:], abs=1e-6)
    state = bus.of(m.WORLD_STATE)[-1]
    assert state.robot.x == pytest.approx(0.1, abs=1e-6) and state.robot.y == pytest.approx(-0.2, abs=1e-6)
    assert "inside(ladle,pot)" in state.facts and "has_liquid(ladle)" in state.facts


def test_mapping_and_script_errors_name_what_is_wrong(tmp_path):
    with pytest.raises(MappingError, match="expected BODY=OBJECT"):
        parse_map_items(["Ladle_RB"])
    bad_map = tmp_path / "map.json"
    bad_map.write_text('{"map": {"Ladle_RB": 3}}')
    with pytest.raises(MappingError, match=r"\$\.map"):
        load_map_file(bad_map)
    good_map = tmp_path / "good.json"
    good_map.write_text('{"map": {"Ladle_RB": "ladle"}}')
    assert load_map_file(good_map) == {"Ladle_RB": "ladle"}
    script = tmp_path / "poses.json"
    script.write_text('{"frames": [{"t_s": 0, "bodies": {"ladle": {"position": [1, 2]}}}]}')
    with pytest.raises(PoseScriptError, match=r"poses.json.*\$\.frames\[0\]\.bodies\.ladle\.position"):
        load_pose_script(script)


@pytest.mark.parametrize("version", proto.SUPPORTED_VERSIONS, ids=lambda v: f"natnet{v[0]}.{v[1]}")
def test_decoder_does_not_believe_misread_suffix_flags(version):
    """At 4.1 natnet reads the precision timestamp as the flags word: 2.5 s looks like 'models changed'."""
    from natnet.packet_buffer import PacketBuffer

    from services.mocap.natnet_source import NatNetDecoder

    sample = proto.BodySample(1, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0, 1.0))
    datagram = proto.frame_of_data(600, [sample], 2.5, version)
    data = natnet.DataFrame.read_from_buffer(PacketBuffer(datagram[4:]), natnet.Version(*version))
    assert data.suffix.tracked_models_changed is (version >= (4, 1))  # the misreading, as it is
    decoder = NatNetDecoder({"Ladle_RB": "ladle"})
    decoder.on_descriptions(natnet.DataDescriptions([], [natnet.RigidBodyDescription(
        "Ladle_RB", 1, -1, (0.0, 0.0, 0.0), None, ())], [], [], [], [], []))
    decoder.suffix_flags_valid = version < (4, 1)
    frame, stale = decoder.frame(data, host_now_ns=10**9)
    assert stale is False
    assert frame.bodies[0].name == "ladle" and frame.bodies[0].pose.position == (1.0, 2.0, 3.0)
    assert frame.number == 600


def test_y_up_stream_is_published_z_up():
    from natnet.packet_buffer import PacketBuffer

    from services.kernel.pose import rotation_matrix
    from services.mocap.natnet_source import NatNetDecoder

    # in Motive's Y-up frame: 2 m along x, 0.75 m up, 1 m toward the viewer (+z); yawed 30 deg about up (+y)
    half = math.radians(30) / 2
    sample = proto.BodySample(1, (2.0, 0.75, 1.0), (0.0, math.sin(half), 0.0, math.cos(half)))
    datagram = proto.frame_of_data(1, [sample], 0.0, (4, 0))
    data = natnet.DataFrame.read_from_buffer(PacketBuffer(datagram[4:]), natnet.Version(4, 0))
    decoder = NatNetDecoder(up_axis="y")
    decoder.on_descriptions(natnet.DataDescriptions([], [natnet.RigidBodyDescription(
        "pot", 1, -1, (0.0, 0.0, 0.0), None, ())], [], [], [], [], []))
    frame, _ = decoder.frame(data, host_now_ns=0)
    pose = frame.bodies[0].pose
    assert pose.position == pytest.approx((2.0, -1.0, 0.75), abs=1e-6)  # Z-up: y = -z_motive, z = y_motive
    # the body's own up axis points up in the Z-up world, and its heading is the same 30 deg yaw
    r = rotation_matrix(pose.orientation)
    assert r @ [0.0, 0.0, 1.0] == pytest.approx([0.0, 0.0, 1.0], abs=1e-6)
    assert math.degrees(math.atan2(r[1, 0], r[0, 0])) == pytest.approx(30.0, abs=1e-4)
    with pytest.raises(ValueError, match="up axis 'x'"):
        NatNetDecoder(up_axis="x")


def test_a_connecting_client_gets_the_server_info_before_it_is_streamed_to():
    """Under stress-ng a frame once reached the `natnet` client between the emulator adding it to the stream
    and replying to its connect: the client, not yet knowing the server's version, raised TypeError on it."""
    server = NatNetEmulator(script_from_struct(SCRIPT), EmulatorOptions(command_port=0))
    addr = ("127.0.0.1", 40000)
    replies: list[tuple[int, bool]] = []
    server._reply = lambda datagram, to: replies.append((struct.unpack_from("<H", datagram)[0], to in server.clients))
    server.handle(proto.NAT_CONNECT, "", addr)
    assert replies == [(proto.NAT_SERVERINFO, False)], "the server info went out before the stream began"
    assert addr in server.clients
