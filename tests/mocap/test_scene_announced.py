"""A scene announced on tamp/scene in the middle of an episode (a restarted planner's) does not make mocap
forget what the bridge said about the robot.

The fault it guards: a planner restarted in step 3 of demo 1 announced the scene again; mocap started a new
estimator from the scene file and published, on the next frame, a state holding nothing (robot_stamp_ns 0).
The planner planned from it to reach for the ladle in its gripper and ended infeasible (CI, 2026-12-17).
"""

from __future__ import annotations

import msgspec

from services.kernel import messages as m
from services.kernel.scene import Scene
from services.mocap.pipeline import MocapPipeline
from tests.fakebus import FakeBus
from tests.mocap.helpers import MS, robot_state, scene_frame
from tests.mocap.scenes import demo1, demo2

LIFTED = (1.2, 3.1, 0.9)
"""Where the held ladle is, off its table."""


def holding_the_ladle(scene: Scene) -> tuple[FakeBus, MocapPipeline]:
    """A pipeline that has seen frames, and the bridge's word that it holds the ladle at loc 2."""
    bus = FakeBus("mocap")
    pipeline = MocapPipeline(bus, scene, gripper=None)
    pipeline.on_frame(scene_frame(scene, 1 * MS, 0, moved={"ladle": LIFTED}))
    pipeline.on_robot_state(robot_state(2 * MS, held="ladle", held_loc=2))
    pipeline.on_frame(scene_frame(scene, 3 * MS, 1, moved={"ladle": LIFTED}))
    assert bus.of(m.WORLD_STATE)[-1].held == "ladle"
    return bus, pipeline


def states_after(bus: FakeBus, count: int) -> list[m.WorldState]:
    return bus.of(m.WORLD_STATE)[count:]


def test_the_scene_it_estimates_announced_again_changes_nothing():
    scene = demo1()
    bus, pipeline = holding_the_ladle(scene)
    before = len(bus.of(m.WORLD_STATE))
    estimator = pipeline.estimator
    pipeline.set_scene(msgspec.convert(msgspec.to_builtins(scene), Scene))  # as decoded from tamp/scene
    pipeline.on_frame(scene_frame(scene, 400 * MS, 2, moved={"ladle": LIFTED}))
    pipeline.on_frame(scene_frame(scene, 1400 * MS, 3, moved={"ladle": LIFTED}))
    assert pipeline.estimator is estimator
    after = states_after(bus, before)
    assert after, "the steady rate publishes"
    assert all(s.held == "ladle" and s.held_loc == 2 and s.robot_stamp_ns == 2 * MS for s in after), after


def test_a_new_scene_keeps_what_the_bridge_said_about_the_robot():
    bus, pipeline = holding_the_ladle(demo1())
    before = len(bus.of(m.WORLD_STATE))
    other = demo2()
    pipeline.set_scene(other)
    pipeline.on_frame(scene_frame(other, 4 * MS, 2, moved={"ladle": LIFTED}))
    [first, *_] = states_after(bus, before)
    assert (first.held, first.held_loc, first.robot_stamp_ns) == ("ladle", 2, 2 * MS)
    assert first.revision > bus.of(m.WORLD_STATE)[before - 1].revision, "revisions never go back"


def test_a_new_scene_without_the_held_object_holds_nothing():
    bus, pipeline = holding_the_ladle(demo1())
    before = len(bus.of(m.WORLD_STATE))
    data = msgspec.to_builtins(demo1())
    data["objects"] = [o for o in data["objects"] if o["name"] != "ladle"]
    data["task"]["goal"] = []
    other = msgspec.convert(data, Scene)
    pipeline.set_scene(other)
    pipeline.on_frame(scene_frame(other, 4 * MS, 2))
    [first, *_] = states_after(bus, before)
    assert (first.held, first.held_loc) == (None, None)
    assert first.robot_stamp_ns == 2 * MS
