"""The world the executive plans the next step from shows where the last one left things, exactly, whatever the
phase of mocap's 240 Hz frame grid against the 50 Hz truth the step ended on.

Found in a full-suite run: two runs of demo 1 planned "move ladle loc1 pot loc1" from a held ladle 0.1 mm
apart, and sent different commands. The grip had ended on the same truth in both, at another phase of the
frame grid in each (the first command was accepted a tick later in one run). One run took the world judged
on the ending sample's contents: stamped at the sample, it showed the frame 3.3 ms before it, interpolated
towards the ladle's rest pose. Here the real simulated mocap and pipeline see a ladle come to rest at each of
the five phases a 20 ms tick takes on the grid, and the first world state the executive accepts as made
after the end (``made_after``) must show the rest pose.
"""

from __future__ import annotations

import pytest

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.mocap.pipeline import MocapPipeline
from services.mocap.sim_source import SimMocap
from services.planner.executive import made_after
from tests.fakebus import FakeBus
from tests.mocap.helpers import MS
from tests.mocap.scenes import demo1

TICK_NS = 20 * MS
"""The simulator's tick: 50 Hz of truth, each a whole number of ms, so the 240 Hz grid (4.1667 ms) meets a
tick every fifth one only."""
REST_TICK = 12
STEP_M = 0.002
"""How far the ladle moves per tick until it stops (0.1 m/s)."""


def truth(scene: Scene, stamp_ns: int, ladle_x: float) -> m.SimTruth:
    bodies = [m.TruthBody(name=o.name, pose=m.Pose(
        position=(ladle_x, o.pose.position[1], o.pose.position[2]) if o.name == "ladle" else tuple(o.pose.position),
        orientation=(0.0, 0.0, 0.0, 1.0))) for o in scene.objects]
    msg = m.SimTruth(robot=m.Pose(position=(scene.robot.pose.x, scene.robot.pose.y, 0.0),
                                  orientation=(0.0, 0.0, 0.0, 1.0)), bodies=bodies)
    msg.header = m.Header(sender="bridge", seq=0, stamp_ns=stamp_ns)
    return msg


def robot_state(stamp_ns: int, tick: int) -> m.RobotState:
    """The bridge's state: the arm retracting as it carries the ladle (1 cm a tick), at rest from REST_TICK."""
    arm = m.ArmState(lift_m=0.6, extension_m=0.3 - 0.01 * min(tick, REST_TICK))
    msg = m.RobotState(base=m.BaseState(x=0.5, y=0.5, theta=0.0), arm=arm, moving=tick < REST_TICK)
    msg.header = m.Header(sender="bridge", seq=0, stamp_ns=stamp_ns)
    return msg


@pytest.mark.parametrize("robot_first", [True, False], ids=["robot-state-first", "truth-first"])
@pytest.mark.parametrize("phase", range(5))
def test_the_first_world_made_after_a_step_shows_where_it_left_the_ladle(phase: int, robot_first: bool) -> None:
    scene = demo1()
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None)
    sim = SimMocap(drops=pipeline.drops)
    start_ns = 1000 * MS + phase * TICK_NS
    x0 = scene.object("ladle").pose.position[0]
    rest_x = x0 + REST_TICK * STEP_M
    for tick in range(REST_TICK + 6):
        stamp = start_ns + tick * TICK_NS
        sample = truth(scene, stamp, x0 + min(tick, REST_TICK) * STEP_M)
        state = robot_state(stamp, tick)
        if robot_first:
            pipeline.on_robot_state(state)
        pipeline.on_sim_output(*sim.push(sample))
        if not robot_first:
            pipeline.on_robot_state(state)
    ended_ns = start_ns + REST_TICK * TICK_NS  # the tick the bridge reports the step succeeded in
    after = [w for w in bus.of(m.WORLD_STATE) if made_after(ended_ns)(w)]
    assert after, "no world state made after the step's end"
    [ladle] = [o for o in after[0].objects if o.name == "ladle"]
    assert ladle.pose.position[0] == rest_x, (
        f"the world shows the ladle {1000 * (rest_x - ladle.pose.position[0]):.4f} mm short of where it stopped "
        f"(its frames at {after[0].frame_stamp_ns / MS:.4f} ms, the step ended at {ended_ns / MS:.0f} ms)")


def feedback_state(stamp_ns: int, feedback: tuple[str, str] | None) -> m.RobotState:
    """The bridge's state with the robot at rest throughout (``moving`` never set) and its last feedback."""
    last = m.RobotFeedback(command_id=feedback[0], status=feedback[1]) if feedback else None
    msg = m.RobotState(base=m.BaseState(x=0.5, y=0.5, theta=0.0), arm=m.ArmState(lift_m=0.6, extension_m=0.2),
                       last_feedback=last)
    msg.header = m.Header(sender="bridge", seq=0, stamp_ns=stamp_ns)
    return msg


@pytest.mark.parametrize("robot_first", [True, False], ids=["robot-state-first", "truth-first"])
def test_a_step_that_moves_nothing_is_followed_by_a_world_made_after_it_within_a_tick(robot_first: bool) -> None:
    """A command that moves nothing (demo 1's cease_liquid pours with the arm still) never sets ``moving``. The
    bridge reports it accepted at tick 10 and succeeded at tick 11, as its state's last feedback one tick later
    each time. The executive waits for a world made after the success: it must come at the next tick, not a
    second later with the steady state (as it did: demo 1 stood still a second after its pour)."""
    scene = demo1()
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None)
    sim = SimMocap(drops=pipeline.drops)
    start_ns = 1000 * MS
    x = scene.object("ladle").pose.position[0]
    for tick in range(70):
        stamp = start_ns + tick * TICK_NS
        feedback = ("s0", "succeeded") if tick < 11 else ("s1", "accepted") if tick == 11 else ("s1", "succeeded")
        state = feedback_state(stamp, feedback)
        if robot_first:
            pipeline.on_robot_state(state)
        pipeline.on_sim_output(*sim.push(truth(scene, stamp, x)))
        if not robot_first:
            pipeline.on_robot_state(state)
    succeeded_ns = start_ns + 11 * TICK_NS
    after = [w for w in bus.of(m.WORLD_STATE) if made_after(succeeded_ns)(w)]
    assert after, "no world state made after the step's end"
    assert after[0].header.stamp_ns <= succeeded_ns + TICK_NS, (
        f"the first world made after the step came {(after[0].header.stamp_ns - succeeded_ns) / MS:.0f} ms after it")
