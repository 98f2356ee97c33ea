"""Pushing with a held tool (issue 19): the kinematic push, its noise, the simulator's push command, the contact rule.

The scene: a counter, a small ladle-like box on it and a stick held over the counter with its
arm pointing +y, its push tip 2 cm above the counter and 1 cm (the standoff) short of the
ladle's near side. The stick's box reaches 1.5 cm past its round tip, as a coarse scene model
of a tool does, so the held stick overlaps what it pushes and the ``pushing`` rule is needed.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
import shapely

from services.kernel import messages as m
from services.kernel.allowed_contacts import Roles, allowed_by, pushed_object
from services.kernel.pose import Frame
from services.kernel.push import PUSH_HEIGHT_M, PUSH_STANDOFF_M, PUSH_TIP_RADIUS_M
from services.kernel.robot_contacts import Overlap
from services.kernel.scene import Scene, SimFaults
from services.kernel.scene_loader import scene_from_dict
from services.kernel.solids import box_solid
from services.kernel.step import Step
from services.recorder.logfile import LoggedMessage
from services.replay.audit import audit_messages
from services.robot_bridge import checkpoint
from services.robot_bridge.base_controller import HEADING_THRESHOLD_RAD, POSITION_THRESHOLD_M
from services.robot_bridge.contact import RobotPose, pose_matrix, sim_roles
from services.robot_bridge.faults import FaultModel
from services.robot_bridge.push_model import Pushed, PushNoise, PushRun
from services.robot_bridge.sim_backend import SimStretch
from services.robot_bridge.world import SimWorld, footprint
from tests.robot_bridge.fixtures import DT_S, reach_pose, run_until_idle

R = PUSH_TIP_RADIUS_M
COUNTER_TOP_M = 0.6
LADLE_Y_M = 3.30
"""The ladle's centre; its footprint spans y 3.27..3.33 and x 0.97..1.03."""
TIP = np.array([1.0, LADLE_Y_M - 0.03 - PUSH_STANDOFF_M - R, COUNTER_TOP_M + PUSH_HEIGHT_M])
"""Where the stick's tip starts: (1.0, 3.25, 0.62)."""
GRIP = TIP + np.array([0.0, -0.235, 0.04])
"""Where the gripper holds the stick (its push affordance's obj_pose; EE is the tip minus this)."""
BASE, (LIFT_M, EXTENSION_M) = reach_pose(GRIP, math.pi, 0.1)
PUSH_STEP = Step.parse("push stick loc1 ladle")
GAP_M = PUSH_STANDOFF_M
"""The initial gap between the tip's cylinder and the ladle's side."""


def box(name: str, x: float, y: float, z: float, size: tuple[float, float, float],
        affordances: tuple[dict[str, Any], ...] = (), yaw: float = 0.0) -> dict[str, Any]:
    length, width, height = size
    return {"name": name, "pose": {"position": [float(x), float(y), float(z)], "rpy": [0.0, 0.0, float(yaw)]},
            "properties": {"length": length, "width": width, "height": height, "mass": 0.2},
            "shape": "box", "affordances": list(affordances)}


def push_scene(*extra: dict[str, Any], ladle: tuple[float, float, float] = (1.0, LADLE_Y_M, 0.0),
               **sim: Any) -> Scene:
    """The counter, the ladle (x, y, yaw) and the stick; ``extra`` more bodies; ``sim`` the faults."""
    stick_origin = TIP - np.array([0.0, 0.135, 0.01])  # its box spans y -0.15..0.15: 1.5 cm past the tip
    push = {"name": "push", "able": True, "has": False,
            "manipulation": {"obj_pose": [0.0, -0.10, 0.05], "obj_R": [[1, 0, 0], [0, 1, 0], [0, 0, 1]],
                             "EE": [0.0, 0.235, -0.04]}}
    return scene_from_dict({
        "name": "push",
        "robot": {"pose": {"x": BASE[0], "y": BASE[1], "theta": BASE[2]}},
        "environment": {"boundary": [[0, 0], [4, 0], [4, 4], [0, 4]]},
        "objects": [
            box("counter", 1.0, 3.25, 0.0, (0.8, 0.5, COUNTER_TOP_M)),
            box("ladle", ladle[0], ladle[1], COUNTER_TOP_M, (0.06, 0.06, 0.06), yaw=ladle[2]),
            box("stick", *stick_origin, (0.02, 0.30, 0.06), (push,)),
            *extra,
        ],
        "task": {"goal": ["gripped(ladle)"]},
        "sim": dict(sim),
    }, source="push")


JAR = box("jar", 1.0, 3.40, COUNTER_TOP_M, (0.06, 0.06, 0.10))
"""On the counter 4 cm behind the ladle (near side y 3.37)."""


def holding_stick(scene: Scene) -> SimStretch:
    """The simulator with the robot at BASE, the arm at the grip and the stick in the closed gripper."""
    sim = SimStretch(scene)
    sim.joints.lift.position_m, sim.joints.arm.position_m, sim.joints.gripper.position_m = LIFT_M, EXTENSION_M, 0.02
    sim.world.attach("stick", 1, sim.gripper_frame())
    return sim


def push_command(step: Step | None = PUSH_STEP, extension_m: float = EXTENSION_M + 0.1) -> m.RobotCommand:
    """Extend the arm: the tip sweeps +y into the ladle (10 cm of travel, the first 1 cm the gap)."""
    return m.RobotCommand(command_id="push", kind="trajectory", step=step, object="ladle",
                          trajectory=m.Trajectory(arm=[(LIFT_M, extension_m)]))


def world_holding_stick(scene: Scene) -> SimWorld:
    world = SimWorld(scene)
    world.attach("stick", 1, Frame(np.eye(3), GRIP))
    return world


def tip_distance(world: SimWorld, tip: np.ndarray, name: str = "ladle") -> float:
    """The tip's horizontal distance from the body's footprint (shapely's, not the model's own)."""
    body = world.bodies[name]
    return float(footprint(body.spec, body.frame).distance(shapely.Point(float(tip[0]), float(tip[1]))))


def sweep(world: SimWorld, start: np.ndarray, end: np.ndarray, run: PushRun | None = None,
          step_m: float = 0.002, name: str = "ladle") -> tuple[list[Pushed], list[float]]:
    """Move the tip from start to end in ticks of step_m; what moved, and the tip's distance after each tick."""
    count = max(1, math.ceil(float(np.linalg.norm(end - start)) / step_m))
    points = [start + (end - start) * i / count for i in range(count + 1)]
    moved, distances = [], []
    for before, after in zip(points, points[1:], strict=False):
        pushed = world.push(name, before, after, run)
        if pushed is not None:
            moved.append(pushed)
        distances.append(tip_distance(world, after, name))
    return moved, distances


# -- the kinematic push ---------------------------------------------------------------------------------


def test_a_tip_moving_into_the_body_slides_it_by_the_travel_past_the_gap_and_never_into_it():
    world = world_holding_stick(push_scene())
    before = world.bodies["ladle"].frame
    end = TIP + np.array([0.0, 0.10, 0.0])
    moved, distances = sweep(world, TIP, end)
    after = world.bodies["ladle"].frame
    assert moved and all(p.name == "ladle" and not p.slid_off and not p.fell for p in moved)
    assert after.t[1] - before.t[1] == pytest.approx(0.10 - GAP_M, abs=1e-6)
    assert after.t[0] == before.t[0] and after.t[2] == before.t[2] == COUNTER_TOP_M  # slides on the counter
    np.testing.assert_array_equal(after.R, before.R)
    assert min(distances) >= R - 1e-9  # never penetrated
    assert distances[-1] == pytest.approx(R, abs=1e-6)  # and still in contact
    assert world.surface_below("ladle") == pytest.approx(COUNTER_TOP_M)
    # the tip stops: so does the ladle
    assert world.push("ladle", end, end) is None
    assert world.bodies["ladle"].frame is after


def test_a_rotated_body_is_pushed_without_turning_and_the_tip_stays_at_its_side():
    world = world_holding_stick(push_scene(ladle=(1.0, 3.31, 0.5)))
    before = world.bodies["ladle"].frame
    start = TIP + np.array([0.005, -0.01, 0.0])
    _, distances = sweep(world, start, start + 1.4 * np.array([0.03, 0.09, 0.0]), step_m=0.003)
    after = world.bodies["ladle"].frame
    np.testing.assert_array_equal(after.R, before.R)
    assert after.t[2] == before.t[2]
    assert np.linalg.norm(after.t[:2] - before.t[:2]) > 0.04
    touching = [d for d in distances if d < R + 1e-6]
    assert touching and all(d == pytest.approx(R, abs=1e-6) for d in touching)


@pytest.mark.parametrize(("start", "end"), [
    (TIP + np.array([0.0, 0.01, 0.0]), TIP),  # at the side, moving away
    (TIP + np.array([-0.045, 0.0, 0.0]), TIP + np.array([-0.045, 0.10, 0.0])),  # beside it, 5 mm off its side
    (TIP + np.array([0.0, 0.0, 0.06]), TIP + np.array([0.0, 0.10, 0.06])),  # above its top
], ids=["away", "beside", "above"])
def test_a_tip_that_does_not_move_into_the_body_leaves_it(start, end):
    world = world_holding_stick(push_scene())
    before = world.bodies["ladle"].frame
    moved, _ = sweep(world, start, end)
    assert moved == [] and world.bodies["ladle"].frame is before


def test_a_push_that_would_drive_the_body_into_another_stays_put():
    world = world_holding_stick(push_scene(JAR))
    moved, distances = sweep(world, TIP, TIP + np.array([0.0, 0.10, 0.0]))
    ladle = world.bodies["ladle"].frame.t
    jar_near_side = 3.37
    far_side = ladle[1] + 0.03
    assert 0.0 <= jar_near_side - far_side <= 0.002 + 1e-9  # stopped within one tick's travel of the jar
    assert world.bodies["jar"].frame.t[1] == 3.40  # the jar was not pushed either
    assert distances[-1] == 0.0  # the tip went into the blocked ladle: the contact check's to report
    assert world.blocked_by("ladle", Frame(np.eye(3), ladle + np.array([0.0, 0.01, 0.0]))) == "jar"
    assert len(moved) < 45


def test_a_body_slides_along_a_neighbour_it_only_touches():
    beside = box("jar", 1.06, LADLE_Y_M, COUNTER_TOP_M, (0.06, 0.06, 0.10))  # touching the ladle's +x side
    world = world_holding_stick(push_scene(beside))
    sweep(world, TIP, TIP + np.array([0.0, 0.05, 0.0]))
    assert world.bodies["ladle"].frame.t[1] == pytest.approx(LADLE_Y_M + 0.05 - GAP_M, abs=1e-6)


def test_a_body_pushed_over_its_supports_edge_falls():
    world = world_holding_stick(push_scene(ladle=(1.0, 3.44, 0.0)))  # 1 cm from the counter's back edge
    start = np.array([1.0, 3.39, TIP[2]])
    moved, _ = sweep(world, start, start + np.array([0.0, 0.08, 0.0]))
    assert moved[-1].fell and not any(p.fell for p in moved[:-1])
    ladle = world.bodies["ladle"].frame.t
    assert ladle[1] > 3.5 and ladle[2] == 0.0


# -- push noise -----------------------------------------------------------------------------------------


def test_a_slipping_push_ends_short_and_leaves_the_tips_path():
    world = world_holding_stick(push_scene())
    end = TIP + np.array([0.0, 0.10, 0.0])
    approach = TIP + np.array([0.3, 0.4, 0.1])  # a waypoint of the approach, off the push's line: not its end
    run = PushRun(noise=PushNoise(slip=0.5), tip_ends=[approach, end, end - np.array([0.0, 0.01, 0.0])])
    moved, distances = sweep(world, TIP, end, run)
    ladle = world.bodies["ladle"].frame.t
    assert run.length_m == pytest.approx(0.10 - GAP_M, abs=1e-9)
    assert ladle[1] - LADLE_Y_M == pytest.approx(0.5 * (0.10 - GAP_M), abs=1e-9)  # half the push
    assert ladle[0] == pytest.approx(1.0 - 0.03 - R, abs=1e-6)  # to the left of +y: the tip passes beside it
    assert ladle[2] == COUNTER_TOP_M
    assert [p.slid_off for p in moved].count(True) == 1 and moved[-1].slid_off  # then it stays
    assert min(distances) >= R - 1e-9


@pytest.mark.parametrize(("ladle_x", "extra"), [
    (1.0, (box("jar", 0.93, 3.36, COUNTER_TOP_M, (0.06, 0.06, 0.10)),)),  # a jar where it would slide to
    (0.63, ()),  # 3 cm from the counter's edge (x 0.6): it would slide off the counter
], ids=["into a jar", "off the counter"])
def test_a_slip_off_that_would_hit_another_body_or_leave_the_support_is_not_made(ladle_x, extra):
    world = world_holding_stick(push_scene(*extra, ladle=(ladle_x, LADLE_Y_M, 0.0)))
    start = TIP + np.array([ladle_x - 1.0, 0.0, 0.0])
    end = start + np.array([0.0, 0.10, 0.0])
    run = PushRun(noise=PushNoise(slip=0.5), tip_ends=[end])
    sweep(world, start, end, run)
    assert not run.slid_off
    assert world.bodies["ladle"].frame.t[1] - LADLE_Y_M == pytest.approx(0.10 - GAP_M, abs=1e-6)


def test_an_angle_error_drifts_the_body_sideways_by_its_tangent():
    world = world_holding_stick(push_scene())
    run = PushRun(noise=PushNoise(angle_rad=0.2))
    _, distances = sweep(world, TIP, TIP + np.array([0.0, 0.05, 0.0]), run)
    ladle = world.bodies["ladle"].frame.t
    along = ladle[1] - LADLE_Y_M
    assert along == pytest.approx(0.05 - GAP_M, abs=1e-6)  # along the push it keeps contact
    assert ladle[0] - 1.0 == pytest.approx(-math.tan(0.2) * along, abs=1e-6)  # a positive angle turns left
    assert min(distances) >= R - 1e-9


def test_push_noise_is_drawn_from_the_seed_and_nothing_is_drawn_without_it():
    def draws(**faults: Any) -> FaultModel:
        return FaultModel(SimFaults(**faults), POSITION_THRESHOLD_M, HEADING_THRESHOLD_RAD)

    quiet = draws(seed=4)
    assert quiet.push_noise() == PushNoise()
    assert quiet.rng.bit_generator.state == draws(seed=4).rng.bit_generator.state
    noisy = [draws(push_slip=0.4, push_angle_error_rad=0.1, seed=4).push_noise() for _ in range(2)]
    assert noisy[0] == noisy[1]
    assert 0.0 < noisy[0].slip <= 0.4 and 0.0 < abs(noisy[0].angle_rad) <= 0.1


# -- the simulator's push command -----------------------------------------------------------------------


def test_a_push_command_slides_the_object_and_the_tool_against_it_is_no_collision():
    sim = holding_stick(push_scene())
    [outcome] = run_until_idle(sim, push_command())
    assert outcome.status == "succeeded", outcome.reason
    assert sim.collisions() == []
    ladle = sim.world.bodies["ladle"].frame.t
    assert tuple(ladle) == pytest.approx((1.0, LADLE_Y_M + 0.10 - GAP_M, COUNTER_TOP_M), abs=1e-6)
    assert sim.pushed and tip_distance(sim.world, sim.world.tip_point()) == pytest.approx(R, abs=1e-6)
    # the stick's box reaches past its tip into the ladle: allowed, as pushing
    state = sim.state()
    roles = sim_roles(sim.world, sim._last_command)
    overlaps = sim.contact.contacts.overlaps(RobotPose.of(state.base, state.arm), roles)
    [touch] = [o for o in overlaps if (o.link, o.object) == ("stick", "ladle")]
    assert allowed_by(touch, roles, sim.contact.contacts.solids).name == "pushing"


def test_the_same_trajectory_without_the_push_step_is_a_collision_of_the_tool():
    sim = holding_stick(push_scene())
    [outcome] = run_until_idle(sim, push_command(step=None))
    assert outcome.status == "failed" and outcome.reason == "collision: stick (held) with ladle"
    assert sim.world.bodies["ladle"].frame.t[1] == LADLE_Y_M
    assert sim.pushed == []


def test_a_blocked_push_is_a_collision():
    sim = holding_stick(push_scene(JAR))
    [outcome] = run_until_idle(sim, push_command())
    assert outcome.status == "failed" and outcome.reason == "collision: stick (held) with ladle"
    assert sim.world.bodies["ladle"].frame.t[1] + 0.03 <= 3.37


def test_the_base_driving_pushes_too():
    """The arm points +y; the base drives forward (-x) and the tip slides a ladle beside it along -x."""
    ladle_x = TIP[0] - R - GAP_M - 0.03
    sim = holding_stick(push_scene(ladle=(ladle_x, TIP[1], 0.0)))
    drive = m.RobotCommand(command_id="drive", kind="trajectory", step=PUSH_STEP, object="ladle",
                           trajectory=m.Trajectory(base=[(BASE[0] - 0.10, BASE[1], BASE[2])]))
    [outcome] = run_until_idle(sim, drive)
    assert outcome.status == "succeeded", outcome.reason
    assert sim.collisions() == []
    ladle = sim.world.bodies["ladle"].frame.t
    travelled = BASE[0] - sim.state().base.x
    assert ladle[0] == pytest.approx(ladle_x - (travelled - GAP_M), abs=0.005)
    assert ladle[1] == pytest.approx(TIP[1], abs=0.005) and ladle[2] == COUNTER_TOP_M
    assert tip_distance(sim.world, sim.world.tip_point()) >= R - 1e-9


@pytest.mark.parametrize("seed", [3, 11])
def test_push_noise_in_the_simulator_ends_short_and_the_seed_gives_the_same_end(seed):
    ends = []
    for _ in range(2):
        sim = holding_stick(push_scene(push_slip=0.6, seed=seed))
        [outcome] = run_until_idle(sim, push_command())
        assert outcome.status == "succeeded", outcome.reason
        assert sim.collisions() == []
        ends.append(tuple(sim.world.bodies["ladle"].frame.t))
        assert tip_distance(sim.world, sim.world.tip_point()) >= R - 1e-9
    assert ends[0] == ends[1]
    faults = FaultModel(SimFaults(push_slip=0.6, seed=seed), POSITION_THRESHOLD_M, HEADING_THRESHOLD_RAD)
    slip = faults.push_noise().slip  # the simulator's one draw for its one push command
    assert ends[0][1] - LADLE_Y_M == pytest.approx((1.0 - slip) * (0.10 - GAP_M), abs=1e-6)
    assert ends[0][1] - LADLE_Y_M < 0.10 - GAP_M - 1e-3  # short of the noise-free end
    assert ends[0][0] == pytest.approx(1.0 - 0.03 - R, abs=1e-6)  # slid off to the left of the push


def test_a_restored_checkpoint_keeps_the_pushed_pose(tmp_path):
    sim = holding_stick(push_scene())
    run_until_idle(sim, push_command())
    path = tmp_path / "state.json"
    checkpoint.save(path, checkpoint.capture(sim, 1_000_000_000, 0))
    fresh = SimStretch(push_scene())
    checkpoint.restore(fresh, checkpoint.load(path, fresh.scene))
    np.testing.assert_array_equal(fresh.world.bodies["ladle"].frame.t, sim.world.bodies["ladle"].frame.t)
    assert fresh.state().held == "stick"


# -- the pushing contact ----------------------------------------------------------------------------------


def test_the_pushing_rule_covers_the_tool_at_the_side_of_what_a_push_command_pushes():
    ladle = box_solid("ladle", (0.06, 0.06, 0.06))
    ladle.pose = pose_matrix(np.eye(3), np.array([1.0, LADLE_Y_M, COUNTER_TOP_M]))
    solids = {"ladle": ladle}
    touch = Overlap("stick", "ladle", 0.005, (1.0, 3.27, 0.62), held=True)
    at_side = TIP + np.array([0.0, GAP_M, 0.0])
    pushing = Roles(held="stick", tip=at_side, pushing="ladle")
    assert allowed_by(touch, pushing, solids).name == "pushing"
    assert allowed_by(touch, Roles(held="stick", tip=at_side), solids) is None  # no push command runs
    assert allowed_by(touch, Roles(held="stick", tip=at_side + np.array([0, 0.008, 0]), pushing="ladle"),
                      solids) is None  # the tip went into it
    assert allowed_by(touch, Roles(held="stick", tip=at_side - np.array([0, 0.05, 0]), pushing="ladle"),
                      solids) is None  # the tool touches it away from the tip
    arm = Overlap("link_arm_l0", "ladle", 0.005, (1.0, 3.27, 0.7))
    assert allowed_by(arm, pushing, solids) is None  # only the held tool
    assert pushed_object(PUSH_STEP, "ladle") == "ladle"
    assert pushed_object(Step.parse("move stick loc1 ladle loc1"), "ladle") is None
    assert pushed_object(None, "ladle") is None


def _logged(topic: str, msg: m.Message, t_ns: int, seq: int) -> LoggedMessage:
    return LoggedMessage(topic=topic, sender="bridge", seq=seq, log_time_ns=t_ns, publish_time_ns=t_ns,
                         schema_name=type(msg).__name__, data=m.encode(msg))


def _push_log(command: m.RobotCommand) -> tuple[list[LoggedMessage], SimStretch]:
    """The bridge's messages of a push, tick by tick: the command, then robot state and truth."""
    sim = holding_stick(push_scene())
    log = [_logged(m.ROBOT_COMMAND.key, command, 0, 0)]
    sim.execute(command)
    for tick in range(1, 400):
        sim.step(DT_S)
        state = sim.state()
        robot, bodies = sim.truth()
        t_ns = tick * 20_000_000
        log.append(_logged(m.ROBOT_STATE.key, m.RobotState(base=state.base, arm=state.arm, held=state.held,
                                                          held_loc=state.held_loc, command_id=state.command_id),
                           t_ns, tick))
        log.append(_logged(m.SIM_TRUTH.key, m.SimTruth(robot=robot, bodies=bodies), t_ns, tick))
        if not sim.busy:
            break
    return log, sim


def test_the_audit_allows_the_tool_against_what_a_push_command_pushes():
    log, sim = _push_log(push_command())
    assert sim.outcomes()[0].status == "succeeded"
    assert audit_messages(log, sim.scene).overlaps == []
    # the same poses under a command that is no push: the tool in the ladle is an overlap
    plain = _logged(m.ROBOT_COMMAND.key, push_command(step=None), 0, 0)
    spans = audit_messages([plain, *log[1:]], sim.scene).overlaps
    assert [(s.part, s.object) for s in spans] == [("stick (held)", "ladle")]
