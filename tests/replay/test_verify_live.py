"""--verify on a log recorded from the real motion service: every reply it made is reproduced."""

from __future__ import annotations

import pytest

from services.cli import main
from services.kernel import messages as m
from services.kernel.scene_loader import load_scene
from services.kernel.step import Step
from services.recorder.logfile import read_messages
from tests.recorder.harness import REPO, client_bus, router, start_recorder, stop, tamp, wait_until

pytestmark = pytest.mark.integration


def _logged_replies(path) -> int:
    return sum(1 for x in read_messages(path) if x.topic == m.MOTION_REPLY.key)


def test_replies_of_the_live_motion_service_verify(tmp_path, capsys):
    scene = load_scene(REPO / "scenes" / "soup_demo1.json")
    robot = m.BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta)
    world = m.MotionWorld(scene=scene, robot=robot, arm=m.ArmState(), objects=[])
    log = tmp_path / "live.mcap"
    replies: list[m.MotionReply] = []
    with router() as endpoint, client_bus("planner", endpoint) as planner:
        recorder = start_recorder(endpoint, log, planner)
        motion = tamp("motion", "-e", endpoint)
        try:
            assert not planner.wait_for_services({"motion"}, timeout_s=30), "motion service never came up"
            planner.subscribe(m.MOTION_REPLY, replies.append)
            steps = ["gofromto idle loc1 ladle loc1", "gofromto idle loc1 pot loc1", "grip ladle loc1"]
            for i, step in enumerate(steps):
                request = m.MotionRequest(request_id=f"r{i}", step=Step.parse(step), mode="simulate", seed=i,
                                          world=world)
                planner.publish(m.MOTION_REQUEST, request)
            assert wait_until(lambda: len(replies) == len(steps), timeout_s=60), replies
            assert wait_until(lambda: _logged_replies(log) == len(steps), timeout_s=10)
        finally:
            motion.terminate()
            motion.communicate(timeout=30)
        code, err = stop(recorder)
    assert code == 0, err
    assert main(["replay", str(log), "--verify"]) == 0, capsys.readouterr()
    assert "compared 3, identical 3, different 0" in capsys.readouterr().out
