"""`tamp replay --verify`: recompute logged outputs, compare exactly, report the first difference."""

from __future__ import annotations

import json

import pytest
from mcap.writer import Writer

from services.cli import main
from services.kernel import messages as m
from services.kernel.step import Step
from services.recorder.logfile import read_messages
from services.replay import verify
from services.replay.verify import first_difference, verify_messages
from tests.recorder.harness import REPO
from tests.replay.logs import SEC, motion_log, toy_motion_reply, write_log


def _toy(reply: m.MotionReply, context: verify.VerifyContext) -> m.MotionReply:
    return toy_motion_reply(reply.request)


@pytest.fixture
def toy_verifier(monkeypatch):
    monkeypatch.setitem(verify.VERIFIERS, m.MOTION_REPLY.key, _toy)


def test_first_difference_names_the_path():
    logged = {"a": [1.0, {"b": 2.0}], "c": "x"}
    assert first_difference(logged, json.loads(json.dumps(logged))) is None
    changed = {"a": [1.0, {"b": 2.0000000001}], "c": "x"}
    assert first_difference(logged, changed) == ("$.a[1].b", 2.0, 2.0000000001)
    assert first_difference({"a": [1, 2]}, {"a": [1, 2, 3]}) == ("$.a.length", 2, 3)
    assert first_difference({"a": 1}, {"a": 1.0}) == ("$.a", 1, 1.0)
    assert first_difference({"a": 1}, {}) == ("$.a", 1, "<absent>")


def test_unaltered_log_verifies(tmp_path, toy_verifier, capsys):
    log = motion_log(tmp_path / "ok.mcap", n=5)
    assert main(["replay", str(log), "--verify"]) == 0
    out = capsys.readouterr().out
    assert "compared 5, identical 5, different 0" in out


def test_one_altered_message_fails_with_a_readable_diff(tmp_path, toy_verifier, capsys):
    log = motion_log(tmp_path / "bad.mcap", n=5, alter=3)
    assert main(["replay", str(log), "--verify"]) == 1
    out = capsys.readouterr().out
    assert "compared 5, identical 4, different 1" in out
    diff_lines = [line for line in out.splitlines() if line.startswith("DIFFERENT")]
    assert len(diff_lines) == 1
    assert "tamp/motion/reply seq 3" in diff_lines[0] and "$.trajectory.base[1][0]" in diff_lines[0]
    assert "t=3.000 s" in diff_lines[0]


def test_verify_after_a_killed_recorder(tmp_path, toy_verifier, capsys):
    whole = motion_log(tmp_path / "whole.mcap", n=6, finish=False)  # flushed, never finished: no footer
    assert main(["replay", str(whole), "--verify"]) == 0
    captured = capsys.readouterr()
    assert "compared 6, identical 6" in captured.out
    assert "log ends early" in captured.err


def test_old_schema_version_is_a_clear_error(tmp_path, capsys):
    path = tmp_path / "old.mcap"
    schema = m.json_schema(m.MotionReply)
    schema["$id"] = "tamp.MotionReply/v0"
    with path.open("wb") as f:
        w = Writer(f)
        w.start()
        sid = w.register_schema("tamp.MotionReply", "jsonschema", json.dumps(schema).encode())
        cid = w.register_channel("tamp/motion/reply", "json", sid)
        w.add_message(cid, 1, b'{"request_id": "x"}', 1, 0)
        w.finish()
    for argv in (["replay", str(path), "--verify"], ["replay", str(path), "--rate", "0"],
                 ["view", str(path), "--save", str(tmp_path / "x.rrd")]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert "v0" in err and f"reads v{m.SCHEMA_VERSION}" in err and "Traceback" not in err


def test_missing_and_non_mcap_logs_exit_2(tmp_path, capsys):
    junk = tmp_path / "junk.mcap"
    junk.write_text("not a log")
    assert main(["replay", str(tmp_path / "nope.mcap"), "--verify"]) == 2
    assert main(["replay", str(junk)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and "no such file" in err[0] and "not an MCAP file" in err[1]


def test_crashing_verifier_is_a_difference_not_a_crash(tmp_path, monkeypatch):
    def boom(reply, context):
        raise ZeroDivisionError("bad")

    monkeypatch.setitem(verify.VERIFIERS, m.MOTION_REPLY.key, boom)
    report = verify_messages(read_messages(motion_log(tmp_path / "x.mcap", n=2)))
    assert report.different == 2 and "ZeroDivisionError" in report.differences[0].recomputed


def _real_motion_log(path, *, alter: bool = False):
    """Requests on a real scene answered by the real plan_motion (one reply changed if alter)."""
    from services.kernel.scene_loader import load_scene
    from services.motion.motion_planner import plan_motion

    scene = load_scene(REPO / "scenes" / "soup_demo1.json")
    robot = m.BaseState(scene.robot.pose.x, scene.robot.pose.y, scene.robot.pose.theta)
    arm = m.ArmState()
    entries = []
    steps = ["gofromto idle loc1 ladle loc1", "gofromto idle loc1 ladle loc1", "grip ladle loc1"]
    for i, step in enumerate(steps):
        world = m.MotionWorld(scene=scene, robot=robot, arm=arm, objects=[])
        request = m.MotionRequest(request_id=f"r{i}", step=Step.parse(step), mode="simulate", seed=i, world=world)
        reply = plan_motion(request)
        if i == 0:
            assert reply.feasible, reply.reason  # the next requests start where this one ends
            robot, arm = reply.end_robot, reply.end_arm
        if alter and i == 0:
            reply.end_robot = m.BaseState(reply.end_robot.x, reply.end_robot.y + 0.001, reply.end_robot.theta)
        entries.append((m.MOTION_REQUEST.key, request, "planner", i * SEC, i * SEC))
        entries.append((m.MOTION_REPLY.key, reply, "motion", i * SEC + 1, i * SEC + 1))
    return write_log(path, entries)


def test_motion_replies_of_plan_motion_verify(tmp_path, capsys):
    assert main(["replay", str(_real_motion_log(tmp_path / "m.mcap")), "--verify"]) == 0, capsys.readouterr()
    assert "compared 3, identical 3, different 0" in capsys.readouterr().out


def test_altered_plan_motion_reply_fails(tmp_path, capsys):
    assert main(["replay", str(_real_motion_log(tmp_path / "m.mcap", alter=True)), "--verify"]) == 1
    out = capsys.readouterr().out
    assert "compared 3, identical 2, different 1" in out and "$.end_robot.y" in out
