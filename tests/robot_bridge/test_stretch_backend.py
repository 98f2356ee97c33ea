"""The stretch_body backend against a recording fake of stretch_body, and its absence on this machine."""

from __future__ import annotations

import math
import subprocess
import sys

import pytest

from services.bus import messages as m
from services.robot_bridge.backend import BackendUnavailable
from services.robot_bridge.base_controller import HEADING_THRESHOLD_RAD, POSITION_THRESHOLD_M
from services.robot_bridge.geometry import wrap_angle
from services.robot_bridge.sim_backend import SimStretch
from services.robot_bridge.stretch_backend import (
    GRIP_SQUEEZE_M,
    MocapPose,
    StretchBodyBackend,
    aperture_to_pct,
)
from tests.robot_bridge.fake_stretch_body import FakeStretch
from tests.robot_bridge.fixtures import DT_S, REPO, kitchen


def run(backend, cmd: m.RobotCommand, max_ticks: int = 20000):
    backend.execute(cmd)
    for _ in range(max_ticks):
        if not backend.busy:
            return backend.outcomes()
        backend.step(DT_S)
    raise AssertionError("still busy")


def stretch(**fake) -> tuple[StretchBodyBackend, FakeStretch]:
    robot = FakeStretch(**fake)
    backend = StretchBodyBackend(robot, kitchen())
    backend.start()
    return backend, robot


def names(robot: FakeStretch) -> list[str]:
    return [c[0] for c in robot.calls if c[0] != "push_command"]


def test_base_waypoint_becomes_rotate_translate_rotate_in_radians_and_metres():
    backend, robot = stretch()
    start = backend.state().base  # the scene's start pose (1, 1, 0)
    [outcome] = run(backend, m.RobotCommand(command_id="c", kind="trajectory",
                                            trajectory=m.Trajectory(base=[(1.0, 2.0, math.pi)])))
    assert outcome.status == "succeeded", outcome.reason
    assert names(robot) == ["base.rotate_by", "base.translate_by", "base.rotate_by"]
    assert robot.calls[0][1] == pytest.approx(math.pi / 2)
    assert robot.calls[2][1] == pytest.approx(1.0)  # 1 m, not 100 cm
    assert robot.calls[4][1] == pytest.approx(math.pi / 2)
    assert not robot.violations
    pose = backend.state().base
    assert (start.x, start.y) == (1.0, 1.0)
    assert math.hypot(pose.x - 1.0, pose.y - 2.0) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(pose.theta - math.pi)) <= HEADING_THRESHOLD_RAD


def test_a_slide_while_rotating_is_measured_and_corrected():
    backend, robot = stretch(slide_m_per_rad=0.03)
    [outcome] = run(backend, m.RobotCommand(command_id="c", kind="trajectory",
                                            trajectory=m.Trajectory(base=[(2.0, 1.0, math.pi / 2)])))
    assert outcome.status == "succeeded", outcome.reason
    assert names(robot).count("base.translate_by") >= 2  # a correction drive after the final turn slid it
    pose = backend.state().base
    assert math.hypot(pose.x - 2.0, pose.y - 1.0) <= POSITION_THRESHOLD_M
    assert not robot.violations


def test_arm_gripper_and_speed_caps_in_stretch_body_units():
    backend, robot = stretch()
    [outcome] = run(backend, m.RobotCommand(command_id="c", kind="trajectory", speeds={"lift_m_s": 0.1},
                                            trajectory=m.Trajectory(arm=[(0.9, 0.0), (0.9, 0.4)],
                                                                    gripper_m=0.05)))
    assert outcome.status == "succeeded", outcome.reason
    assert ("lift.move_to", 0.9, ("v_m", 0.1)) in robot.calls
    assert ("arm.move_to", 0.4, ("v_m", None)) in robot.calls
    assert ("end_of_arm.move_to", "stretch_gripper", pytest.approx(aperture_to_pct(0.05))) in robot.calls
    state = backend.state()
    assert (state.arm.lift_m, state.arm.extension_m) == (0.9, 0.4)
    assert state.arm.gripper_m == pytest.approx(0.05)
    assert not robot.violations


def test_grip_squeezes_to_the_objects_width_and_holds_it():
    width = kitchen().object("ladle").properties.width
    backend, robot = stretch(gripper_stops_at_pct=aperture_to_pct(width))  # the fingers stop on the ladle
    [outcome] = run(backend, m.RobotCommand(command_id="g", kind="grip", object="ladle", grasp_loc=2))
    assert outcome.status == "succeeded", outcome.reason
    [call] = [c for c in robot.calls if c[0] == "end_of_arm.move_to"]
    assert call[2] == pytest.approx(aperture_to_pct(width - GRIP_SQUEEZE_M))
    assert (backend.state().held, backend.state().held_loc) == ("ladle", 2)
    run(backend, m.RobotCommand(command_id="u", kind="ungrip", object="ladle"))
    assert backend.state().held is None
    assert not robot.violations


def test_stop_zeroes_the_base_and_holds_the_joints():
    backend, robot = stretch(lag_polls=50)  # motions take a while
    cmd = m.RobotCommand(command_id="c", kind="trajectory", trajectory=m.Trajectory(arm=[(0.9, 0.3)]))
    backend.execute(cmd)
    backend.step(DT_S)
    assert backend.busy
    backend.execute(m.RobotCommand(command_id="s", kind="stop"))
    assert [(o.command_id, o.status) for o in backend.outcomes()] == [("c", "stopped"), ("s", "succeeded")]
    assert ("base.set_velocity", 0.0, 0.0) in robot.calls
    assert robot.calls[-1] == ("push_command",)
    backend.close()
    assert robot.stopped


@pytest.mark.parametrize("make", [lambda: SimStretch(kitchen()), lambda: stretch()[0]],
                         ids=["sim", "stretch"])
def test_every_backend_executes_the_same_command_to_the_same_end(make):
    backend = make()
    cmd = m.RobotCommand(command_id="c", kind="trajectory",
                         trajectory=m.Trajectory(base=[(1.5, 1.5, 0.5)], arm=[(0.7, 0.2)], gripper_m=0.06))
    [outcome] = run(backend, cmd)
    assert outcome.status == "succeeded", outcome.reason
    state = backend.state()
    assert math.hypot(state.base.x - 1.5, state.base.y - 1.5) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(state.base.theta - 0.5)) <= HEADING_THRESHOLD_RAD
    assert state.arm.lift_m == pytest.approx(0.7) and state.arm.extension_m == pytest.approx(0.2)
    assert state.arm.gripper_m == pytest.approx(0.06)
    assert not backend.busy and state.command_id == ""


def test_without_stretch_body_the_backend_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stretch_body", None)  # not importable, even on a robot
    monkeypatch.setitem(sys.modules, "stretch_body.robot", None)
    with pytest.raises(BackendUnavailable) as err:
        StretchBodyBackend.from_installed(None)
    assert "pip install" in str(err.value)


def test_tamp_bridge_backend_stretch_fails_at_once_with_one_line():
    proc = subprocess.run([sys.executable, "-m", "services.cli", "bridge", "--backend", "stretch",
                           "-e", "tcp/127.0.0.1:1"], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode != 0
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "stretch_body" in lines[0] and "pip install" in lines[0]


def test_the_base_is_measured_with_the_pose_source_when_it_has_one():
    backend, robot = stretch()
    assert backend.state().base == m.BaseState(x=1.0, y=1.0, theta=0.0)  # odometry from the start pose

    def mocap() -> m.BaseState:  # the robot really started turned by 0.1 rad
        odo = robot.get_status()["base"]
        return m.BaseState(x=1.0 + odo["x"], y=1.0 + odo["y"], theta=0.1 + odo["theta"])

    backend.pose_source = mocap
    [outcome] = run(backend, m.RobotCommand(command_id="c", kind="trajectory",
                                            trajectory=m.Trajectory(base=[(1.0, 1.0, 0.6)])))
    assert outcome.status == "succeeded", outcome.reason
    [turn] = [c[1] for c in robot.calls if c[0] == "base.rotate_by"]
    assert turn == pytest.approx(0.5)  # computed from the measured heading, not odometry's


def test_mocap_pose_is_used_only_while_fresh():
    now = [0.0]
    mocap = MocapPose(max_age_s=0.5, monotonic=lambda: now[0])
    assert mocap() is None
    seen = m.BaseState(x=1.1, y=0.95, theta=0.1)
    mocap.update(m.WorldState(revision=1, robot=seen, arm=m.ArmState(), objects=[], facts=[]))
    assert mocap() == seen
    now[0] = 0.4
    assert mocap() == seen
    now[0] = 0.6
    assert mocap() is None
