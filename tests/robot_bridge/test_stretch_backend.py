"""The stretch_body backend on the real stretch_body classes (Robot, Base, Lift, Arm, StretchGripper, Pimu).

Only the hardware under them is emulated (tests/robot_bridge/stretch_firmware.py): a method the
real API lacks, or a keyword it does not take, fails here as it would on the robot.
"""

from __future__ import annotations

import math
import os
import subprocess
import sys

import pytest
from stretch_body import robot_params_SE3

from services.kernel import messages as m
from services.kernel.pose import wrap_angle
from services.kernel.scene_loader import scene_from_dict
from services.kernel.speed_profile import SpeedProfile, travel_time_s
from services.robot_bridge.backend import BackendUnavailable
from services.robot_bridge.base_controller import HEADING_THRESHOLD_RAD, POSITION_THRESHOLD_M
from services.robot_bridge.sim_backend import SimStretch
from services.robot_bridge.stretch_backend import MocapPose, StretchBodyBackend
from services.robot_bridge.stretch_preflight import NOT_STARTED
from tests.robot_bridge.fixtures import REPO, kitchen, kitchen_dict
from tests.robot_bridge.stretch_firmware import MODE_POS_TRAJ_INCR, Hardware
from tests.robot_bridge.stretch_rig import StretchRig

SE3 = robot_params_SE3.nominal_params
SE3_DEFAULT_PROFILE = {
    f"{joint}_{unit}": SE3[joint]["motion"]["default"][key]
    for joint in ("base", "lift", "arm") for unit, key in (("m_s", "vel_m"), ("accel_m_s2", "accel_m"))}
"""stretch_body's own SE3 "default" motion profile, as a scene would declare it."""


@pytest.fixture
def rigs():
    made: list[StretchRig] = []

    def make(**hardware) -> StretchRig:
        scene = hardware.pop("scene", None)
        rig = StretchRig(Hardware(**hardware), scene)
        made.append(rig)
        return rig

    yield make
    for rig in made:
        rig.close()


def se3_default_scene():
    scene = kitchen_dict()
    scene["robot"]["speed_profile"] = SE3_DEFAULT_PROFILE
    return scene_from_dict(scene, source="kitchen")


def trajectory(**fields) -> m.RobotCommand:
    return m.RobotCommand(command_id="c", kind="trajectory", trajectory=m.Trajectory(**fields))


def test_a_base_waypoint_drives_the_wheels_at_the_profiles_explicit_speed(rigs):
    rig = rigs()
    [outcome] = rig.run(trajectory(base=[(1.0, 2.0, math.pi)]))
    assert outcome.status == "succeeded", outcome.reason
    pose = rig.backend.state().base
    assert math.hypot(pose.x - 1.0, pose.y - 2.0) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(pose.theta - math.pi)) <= HEADING_THRESHOLD_RAD
    wheel = rig.hardware.board("left-wheel")
    moves = [c for c in wheel.commands if c["mode"] == MODE_POS_TRAJ_INCR]
    assert len(moves) >= 3  # rotate_by, translate_by, rotate_by
    profile = rig.backend._profile(trajectory())
    drive = max(moves, key=lambda c: abs(c["x_des"]))  # the 1 m translate_by
    assert drive["v_des"] == pytest.approx(rig.robot.base.translate_to_motor_rad(profile.base_m_s), rel=1e-4)
    assert drive["a_des"] == pytest.approx(rig.robot.base.translate_to_motor_rad(profile.base_accel_m_s2), rel=1e-4)


def test_a_two_metre_drive_and_a_full_lift_travel_at_the_se3_default_profile_succeed(rigs):
    rig = rigs(scene=se3_default_scene())
    [outcome] = rig.run(trajectory(base=[(3.0, 1.0, 0.0)]))
    assert outcome.status == "succeeded", outcome.reason
    drive_s = rig.elapsed_s
    assert drive_s >= 0.95 * travel_time_s(2.0, 0.12, 0.12)  # it really drove at stretch_body's default 0.12 m/s
    assert rig.backend.state().base.x == pytest.approx(3.0, abs=POSITION_THRESHOLD_M)
    [outcome] = rig.run(trajectory(arm=[(1.1, 0.0)]))
    assert outcome.status == "succeeded", outcome.reason
    assert rig.elapsed_s - drive_s >= 0.95 * travel_time_s(1.1, 0.11, 0.2)
    assert rig.backend.state().arm.lift_m == pytest.approx(1.1, abs=0.005)


def test_the_simulator_takes_as_long_as_the_robot_at_the_same_profile(rigs):
    rig = rigs(scene=se3_default_scene())
    cmd = trajectory(base=[(2.5, 1.0, 0.0)], arm=[(0.8, 0.3)])  # short of the pot on the floor at (3, 1)
    [outcome] = rig.run(cmd)
    assert outcome.status == "succeeded", outcome.reason
    sim, sim_s = SimStretch(se3_default_scene()), 0.0
    sim.execute(cmd)
    while sim.busy:
        sim.step(0.02)
        sim_s += 0.02
    assert [o.status for o in sim.outcomes()] == ["succeeded"]
    assert sim_s == pytest.approx(rig.elapsed_s, rel=0.25)


def test_an_unhomed_robot_is_not_ready_and_refuses_before_anything_moves(rigs):
    rig = rigs(homed=False)
    assert "not homed: run stretch_robot_home.py" in rig.backend.not_ready
    cmd = trajectory(arm=[(0.9, 0.0)])
    assert rig.backend.refusal(cmd) == "robot not ready: not homed: run stretch_robot_home.py"
    [outcome] = rig.run(cmd)
    assert (outcome.status, outcome.reason) == ("failed", "robot not ready: not homed: run stretch_robot_home.py")
    assert rig.hardware.board("lift").target_rad is None


def test_a_target_outside_a_soft_limit_is_refused_before_anything_moves(rigs):
    rig = rigs()
    rig.robot.lift.set_soft_motion_limit_max(0.9)  # a user soft limit, as stretch_body applies it
    cmd = trajectory(arm=[(0.5, 0.1), (1.0, 0.1)])
    assert rig.backend.refusal(cmd) == ("trajectory.arm[1]: lift 1.000 m is outside the robot's soft limits "
                                        "0.000..0.900 m")
    [outcome] = rig.run(cmd)
    assert outcome.status == "failed" and "soft limits" in outcome.reason
    assert rig.hardware.board("lift").target_rad is None and rig.hardware.board("arm").target_rad is None


def test_a_runstop_during_a_motion_ends_it_stopped_with_the_reason(rigs):
    rig = rigs()
    rig.backend.execute(trajectory(base=[(3.0, 1.0, 0.0)]))
    for _ in range(100):
        rig.tick()
    rig.hardware.runstop = True  # someone pressed the button
    for _ in range(10):
        rig.tick()
    assert not rig.backend.busy
    [outcome] = rig.backend.outcomes()
    assert (outcome.status, outcome.reason) == ("stopped", "runstop")
    for _ in range(60):  # idle: the preflight runs again and finds the runstop
        rig.tick()
    assert any(r.startswith("runstop") for r in rig.backend.not_ready)
    rig.hardware.runstop = False
    for _ in range(60):
        rig.tick()
    assert rig.backend.not_ready == []


@pytest.mark.parametrize(("board", "knob", "expected"), [
    ("lift", {"stuck": True}, "lift move to 0.900 m: the joint did not start moving"),
    ("lift", {"contact_at_rad": None}, "lift move to 0.900 m: stopped on contact at 0.5"),
])
def test_a_joint_that_does_not_move_or_hits_something_fails_from_its_own_flags(rigs, board, knob, expected):
    rig = rigs()
    if "contact_at_rad" in knob:
        knob = {"contact_at_rad": rig.robot.lift.translate_m_to_motor_rad(0.5)}
    for name, value in knob.items():
        setattr(rig.hardware.board(board), name, value)
    [outcome] = rig.run(trajectory(arm=[(0.9, 0.0)]))
    assert outcome.status == "failed"
    assert expected in outcome.reason
    assert rig.elapsed_s < 10.0  # from the flags, not after a timeout


def gripper_ticks(rig: StretchRig, aperture_m: float) -> float:
    gripper = rig.robot.end_of_arm.get_joint("stretch_gripper")
    pct = gripper.gripper_conversion.aperture_to_robotis(aperture_m)
    return gripper.world_rad_to_ticks(gripper.pct_to_world_rad(pct))


def test_a_grip_that_stops_on_the_object_holds_it(rigs):
    rig = rigs()
    width = kitchen().object("ladle").properties.width
    rig.hardware.gripper.blocked_at_ticks = gripper_ticks(rig, width)  # the ladle between the fingers
    [outcome] = rig.run(m.RobotCommand(command_id="g", kind="grip", object="ladle", grasp_loc=2))
    assert outcome.status == "succeeded", outcome.reason
    assert (rig.backend.state().held, rig.backend.state().held_loc) == ("ladle", 2)
    assert rig.backend.state().arm.gripper_m == pytest.approx(width, abs=0.003)
    rig.hardware.gripper.blocked_at_ticks = None
    [outcome] = rig.run(m.RobotCommand(command_id="u", kind="ungrip", object="ladle"))
    assert outcome.status == "succeeded", outcome.reason
    assert rig.backend.state().held is None


@pytest.mark.parametrize(("setup", "why"), [
    ("stuck", "the fingers did not move"),
    ("empty", "they closed past its width"),
], ids=["gripper never moves", "nothing between the fingers"])
def test_a_grip_that_does_not_close_on_the_object_fails_with_the_reason(rigs, setup, why):
    rig = rigs()
    if setup == "stuck":
        rig.hardware.gripper.stuck = True  # unpowered or jammed: takes the command, does not move
    [outcome] = rig.run(m.RobotCommand(command_id="g", kind="grip", object="ladle"))
    assert outcome.status == "failed"
    assert outcome.reason.startswith("gripper did not close on ladle: " + why), outcome.reason
    assert rig.backend.state().held is None


def test_stop_zeroes_the_base_and_holds_the_joints(rigs):
    rig = rigs()
    rig.backend.execute(trajectory(arm=[(0.9, 0.3)]))
    for _ in range(50):
        rig.tick()
    assert rig.backend.busy
    rig.backend.execute(m.RobotCommand(command_id="s", kind="stop"))
    assert [(o.command_id, o.status) for o in rig.backend.outcomes()] == [("c", "stopped"), ("s", "succeeded")]
    for _ in range(100):
        rig.tick()
    lift = rig.backend.state().arm.lift_m
    assert 0.0 < lift < 0.9
    for _ in range(100):
        rig.tick()
    assert rig.backend.state().arm.lift_m == pytest.approx(lift, abs=1e-3)  # held, not drifting to 0.9
    assert rig.hardware.board("left-wheel").vel_target_rad_s == 0.0


@pytest.mark.parametrize("backend", ["sim", "stretch"])
def test_every_backend_executes_the_same_command_to_the_same_end(rigs, backend):
    rig = rigs() if backend == "stretch" else None
    robot = rig.backend if rig is not None else SimStretch(kitchen())
    robot.execute(trajectory(base=[(1.5, 1.5, 0.5)], arm=[(0.7, 0.2)], gripper_m=0.06))
    for _ in range(20000):
        if not robot.busy:
            break
        if rig is not None:
            rig.tick()
        else:
            robot.step(0.02)
    [outcome] = robot.outcomes()
    assert outcome.status == "succeeded", outcome.reason
    state = robot.state()
    assert math.hypot(state.base.x - 1.5, state.base.y - 1.5) <= POSITION_THRESHOLD_M
    assert abs(wrap_angle(state.base.theta - 0.5)) <= HEADING_THRESHOLD_RAD
    assert state.arm.lift_m == pytest.approx(0.7, abs=0.005) and state.arm.extension_m == pytest.approx(0.2, abs=0.005)
    assert state.arm.gripper_m == pytest.approx(0.06, abs=0.005)


def test_the_base_is_measured_with_the_pose_source_when_it_has_one(rigs):
    rig = rigs()
    assert rig.backend.state().base == m.BaseState(x=1.0, y=1.0, theta=0.0)  # odometry from the start pose

    def mocap() -> m.BaseState:  # the robot really started turned by 0.1 rad
        odo = rig.robot.get_status()["base"]
        return m.BaseState(x=1.0 + odo["x"], y=1.0 + odo["y"], theta=wrap_angle(0.1 + odo["theta"]))

    rig.backend.pose_source = mocap
    [outcome] = rig.run(trajectory(base=[(1.0, 1.0, 0.6)]))
    assert outcome.status == "succeeded", outcome.reason
    turned = rig.robot.get_status()["base"]["theta"]
    assert turned == pytest.approx(0.5, abs=HEADING_THRESHOLD_RAD)  # from the measured heading, not odometry's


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


def test_the_speed_profile_comes_from_the_scene_and_command_caps_only_lower_it():
    profile = SpeedProfile.of_scene(se3_default_scene())
    assert (profile.base_m_s, profile.lift_accel_m_s2) == (0.12, 0.2)
    assert profile.base_rad_s == SpeedProfile().base_rad_s  # not declared: the planner's
    capped = profile.capped({"base_m_s": 0.1, "lift_m_s": 0.5})
    assert (capped.base_m_s, capped.lift_m_s) == (0.1, 0.11)


# -- the command line ---------------------------------------------------------------------------


def tamp_on_emulated_stretch(*args: str, emulation: str = "", **env_extra: str) -> subprocess.CompletedProcess:
    env = dict(os.environ, STRETCH_EMULATION=emulation, **env_extra)
    return subprocess.run([sys.executable, "-m", "tests.robot_bridge.stretch_cli", *args], cwd=REPO, env=env,
                          capture_output=True, text=True, timeout=120)


@pytest.mark.parametrize(("emulation", "code", "says"), [
    ("", 0, "ready"),
    ("homed=0", 1, "not homed: run stretch_robot_home.py"),
    ("runstop=1", 1, "runstop: the runstop is active: press the runstop button to release it"),
    ("voltage_v=10.1", 1, "battery low: 10.1 V, below 10.5 V: plug in the charger"),
], ids=["ready", "unhomed", "runstop", "battery"])
@pytest.mark.integration
def test_tamp_bridge_check_reports_the_robot_and_exits_0_or_1(emulation, code, says):
    proc = tamp_on_emulated_stretch("bridge", "--backend", "stretch", "--check", emulation=emulation)
    assert proc.returncode == code, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert says in lines
    assert lines[-1] == ("ready" if code == 0 else "not ready")
    # stretch_body's collision child shares stdout and may print first ("Unable to load URDF ... Disabling
    # collision system.", CI 2026-12-18): the version line is there, not necessarily the first
    assert any(x.startswith("stretch_body") and "0.7" in x for x in lines[:-1]), lines
    assert "Traceback" not in proc.stdout + proc.stderr


@pytest.mark.integration
def test_the_verdict_stays_the_last_line_when_stretch_bodys_collision_child_prints_as_it_is_stopped():
    """The child loads the URDF's meshes for about 2 s; stopped in the middle, it can print "Unable to load
    URDF ..." (seen once in a full suite, after the verdict). The robot is released before the report."""
    says = "Unable to load URDF: (the collision child, stopped)"
    proc = tamp_on_emulated_stretch("bridge", "--backend", "stretch", "--check", emulation="homed=0",
                                    STRETCH_COLLISION_SAYS=says)
    assert proc.returncode == 1, proc.stdout + proc.stderr
    lines = proc.stdout.splitlines()
    assert says in lines, "the child was stopped while it ran, so it spoke"
    assert lines.index(says) < lines.index(next(x for x in lines if x.startswith("stretch_body")))
    assert lines[-1] == "not ready"


@pytest.mark.integration
def test_tamp_bridge_check_with_bad_arguments_exits_2():
    proc = tamp_on_emulated_stretch("bridge", "--check")
    assert proc.returncode == 2
    assert proc.stderr.strip() == ("tamp bridge: --check needs --backend stretch "
                                   "(it checks the real robot through stretch_body)")


def test_without_stretch_body_the_backend_says_what_to_install(monkeypatch):
    monkeypatch.setitem(sys.modules, "stretch_body", None)  # not importable, even on a robot
    monkeypatch.setitem(sys.modules, "stretch_body.robot_params", None)
    with pytest.raises(BackendUnavailable) as err:
        StretchBodyBackend.from_installed(None)
    assert "pip install" in str(err.value)


@pytest.mark.integration
def test_tamp_bridge_backend_stretch_without_stretch_body_fails_at_once_with_one_line():
    code = ("import sys; sys.modules['stretch_body'] = None; from services.cli import main; "
            "sys.exit(main(['bridge', '--backend', 'stretch', '-e', 'tcp/127.0.0.1:1']))")
    proc = subprocess.run([sys.executable, "-c", code], cwd=REPO, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 1
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert "stretch_body" in lines[0] and "pip install" in lines[0]


def test_a_robot_stretch_body_cannot_start_is_not_ready_and_says_what_to_do():
    hardware = Hardware()
    del hardware.boards["/dev/hello-pimu"]  # the power board does not answer (robot off, cable out)
    rig = StretchRig(hardware)
    try:
        assert rig.backend.not_ready == [NOT_STARTED]
        assert rig.backend.refusal(trajectory(arm=[(0.5, 0.0)])) == f"robot not ready: {NOT_STARTED}"
    finally:
        rig.close()
