"""The emulator's command and log input, the log source inside the service, viewer poses."""

from __future__ import annotations

import subprocess
import sys
import threading

import natnet
import pytest

from services.bus.viz import decode_transforms
from services.kernel import messages as m
from services.mocap.log_source import read_log
from services.mocap.natnet_emulator import script_from_frames
from services.mocap.pipeline import MocapPipeline
from services.mocap.service import MocapConfig, run_log
from services.mocap.sim_source import NS_PER_S
from tests.fakebus import FakeBus
from tests.mocap.helpers import scene_frame
from tests.mocap.scenes import demo2
from tests.mocap.test_log_source import mocap_frame, write_log
from tests.mocap.test_natnet import free_udp_port, wait_until


@pytest.mark.integration
def test_emulator_command_serves_a_pose_file(tmp_path):
    poses = tmp_path / "poses.json"
    poses.write_text('{"frames": [{"t_s": 0, "bodies": {"ladle": {"position": [1.5, 2.5, 0.5]}}}]}')
    port = free_udp_port()
    proc = subprocess.Popen([sys.executable, "-m", "services.cli", "natnet-emulator", "--poses", str(poses),
                             "--command-port", str(port), "--natnet-version", "4.0"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        ready = proc.stdout.readline()  # printed once the socket is bound
        assert "NatNet 4.0" in ready, proc.stderr.read()
        frames, descs = [], []
        client = natnet.NatNetClient(command_port=port, use_multicast=False)
        client.on_data_frame_received_event.handlers.append(frames.append)
        client.on_data_description_received_event.handlers.append(descs.append)
        with client:
            client.request_modeldef()

            def enough() -> bool:
                client.update_sync()
                return bool(frames and descs)

            assert wait_until(enough)
    finally:
        proc.terminate()
        proc.wait(10)
    assert descs[0].rigid_bodies[0].name == "ladle"
    assert frames[-1].rigid_bodies[0].pos == pytest.approx((1.5, 2.5, 0.5))


def test_emulator_script_from_a_log_keeps_names_ids_and_timing(tmp_path):
    path = tmp_path / "ep.mcap"
    frames = [mocap_frame(i, NS_PER_S + i * NS_PER_S // 240, 0.01 * i) for i in range(5)]
    write_log(path, [(m.MOCAP_FRAME, f) for f in frames])
    script = script_from_frames(f for f in read_log(path))
    assert [(d.name, d.id) for d in script.descriptions] == [("ladle", 2), ("stretch", 1)]
    assert [t for t, _ in script.frames] == pytest.approx([i / 240 for i in range(5)], abs=1e-9)
    assert script.frames[3][1][1].position == pytest.approx((1.0, 0.03, 0.75))


def test_log_source_in_the_service_publishes_recorded_frames(tmp_path):
    path = tmp_path / "ep.mcap"
    sent = [mocap_frame(i, NS_PER_S + i * NS_PER_S // 240, 0.01 * i) for i in range(30)]
    write_log(path, [(m.MOCAP_FRAME, f) for f in sent])
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, None, gripper=None)
    stop = threading.Event()
    run_log(pipeline, bus, MocapConfig(source="log", log_path=str(path), speed=0.0), stop)
    try:
        assert wait_until(lambda: ("info", f"log {path} played to its end") in bus.logs)
    finally:
        stop.set()
    got = bus.of(m.MOCAP_FRAME)
    assert [(g.frame, g.header.stamp_ns, g.bodies) for g in got] == [(s.frame, s.header.stamp_ns, s.bodies)
                                                                     for s in sent]


def test_viewer_poses_at_about_30_hz_with_robot_and_every_object():
    scene = demo2()
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None)
    for i in range(240):
        pipeline.on_frame(scene_frame(scene, i * NS_PER_S // 240 + 1, i))
    assert len(bus.raw) == 30
    assert all(key == m.VIZ_TRANSFORMS_KEY for key, _ in bus.raw)
    tf = decode_transforms(bus.raw[-1][1])
    assert sorted(t.child_frame_id for t in tf.transforms) == ["bowl", "ladle", "pot", "stretch"]
    assert {t.parent_frame_id for t in tf.transforms} == {"world"}
    assert len(bus.of(m.MOCAP_FRAME)) == 240


def test_emulator_script_from_a_scene_streams_every_object_and_the_robot():
    from services.mocap.natnet_emulator import script_from_scene

    scene = demo2()
    script = script_from_scene(scene)
    names = {d.id: d.name for d in script.descriptions}
    assert sorted(names.values()) == ["bowl", "ladle", "pot", "stretch"]
    positions = {names[s.id]: s.position for s in script.frames[0][1]}
    assert positions["ladle"] == tuple(scene.object("ladle").pose.position)
    assert positions["stretch"] == (scene.robot.pose.x, scene.robot.pose.y, 0.0)
