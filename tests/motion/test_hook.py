"""A held tool of several convex pieces (issue 19): a hook rakes what lies beyond the arm's reach.

The hook (scenes/meshes/hook.obj) is a handle and a tine, two bodies in one mesh file. The planner
holds each connected piece of a mesh as a hull of its own: one hull of both would be a wedge over the
bend, where the raked object lies while the tine pulls it. The rake scene is planned and every step's
trajectory is judged by the independent box checker (tests/motion/checker.py), which boxes each piece
from the mesh file itself.
"""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
import shapely

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.pose import Frame
from services.kernel.scene import SceneObject
from services.kernel.scene_loader import load_scene
from services.motion import arm
from services.motion.arm import Carried
from services.motion.collision import CollisionWorld
from services.motion.geometry import build_geometry
from services.motion.motion_planner import plan_motion
from services.planner.feasibility import motion_check, plan_feasible
from tests.motion.checker import check_reply
from tests.motion.worlds import HOOK, after, box, initial_world, request
from tests.tiers import spread

SCENES = Path(__file__).resolve().parents[2] / "scenes"
RAKE = SCENES / "rake_ladle_off_counter.json"


def test_the_shipped_hook_is_two_pieces_a_handle_and_a_tine() -> None:
    hook = load_scene(RAKE).object("stick")  # a stick with a hooked end
    geom = build_geometry(hook, np.eye(4))
    pieces = sorted(geom.pieces(), key=len)
    assert len(pieces) == 2
    bounds = sorted((tuple(np.round(p.min(axis=0), 3)), tuple(np.round(p.max(axis=0), 3))) for p in pieces)
    assert bounds == [((-0.3, -0.015, 0.0), (0.3, 0.015, 0.03)), ((0.275, 0.005, 0.0), (0.295, 0.21, 0.03))]
    tip = np.add(hook.affordances[0].manipulation.obj_pose, hook.affordances[0].manipulation.EE)
    assert shapely.box(0.275, 0.005, 0.295, 0.21).contains(shapely.Point(tip[:2])), "the tip is on the tine"
    assert st.grip_width_m(hook) == pytest.approx(0.03), "gripped across its handle, not its box"


def _world_with(obstacle: dict) -> CollisionWorld:
    spec = msgspec.convert(obstacle, SceneObject)
    return CollisionWorld([build_geometry(spec, Frame.from_object_pose(spec.pose).matrix())])


def test_what_lies_in_the_bend_is_clear_of_the_hook_but_not_of_its_one_hull() -> None:
    base, at = m.BaseState(2.0, 2.0, 0.0), (0.8, 0.3)
    grip = [float(v) for v in st.base_to_world(base, st.gripper_in_base(*at))]
    # a 10 x 8 cm box in the bend, at the hook's height: 6 cm from the handle and from the tine
    world = _world_with(box("ladle", grip[0] + 0.2, grip[1] + 0.105, (0.1, 0.08, 0.03), z=grip[2] - 0.03))
    assert world.first_hit(arm.robot_queries(base, at, at), frozenset()) is None, "the arm itself is clear of it"
    assert arm.segment_hit(world, base, at, at, HOOK, frozenset()) is None
    one_hull = Carried("hook", HOOK.vertices_m, HOOK.tip_m)
    assert arm.segment_hit(world, base, at, at, one_hull, frozenset()) == "ladle"
    # and either piece still hits what it truly touches: the box moved onto the tine
    world = _world_with(box("ladle", grip[0] + 0.39, grip[1] + 0.105, (0.1, 0.08, 0.03), z=grip[2] - 0.03))
    assert arm.segment_hit(world, base, at, at, HOOK, frozenset()) == "ladle"


@pytest.fixture(scope="module")
def rake():
    scene = load_scene(RAKE)
    result = plan_feasible(scene, motion_check(plan_motion))
    assert result.status == "solved", result.reason
    w = initial_world(scene)
    replies = []
    for i, step in enumerate(result.plan):
        reply = plan_motion(request(step, w, seed=i))
        assert reply.feasible, (str(step), reply.stage, reply.reason)
        replies.append(reply)
        w = after(w, reply)
    return scene, result, replies


def test_the_rake_is_planned_with_the_hook_and_then_the_ladle_is_taken(rake) -> None:
    _, result, _ = rake
    steps = [str(s) for s in result.plan]
    assert steps[:5] == ["gofromto idle loc1 stick loc1", "grip stick loc1", "push stick loc1 ladle", "ungrip stick",
                         "gofromto stick loc1 ladle loc1"], steps
    assert steps[-1] == "ungrip ladle"
    assert ["unreachable", "ladle"] in result.constraints, "out of reach at first"


def test_the_rake_pulls_the_ladle_towards_the_robot_and_keeps_it_on_the_counter(rake) -> None:
    scene, _, replies = rake
    [push] = [r for r in replies if r.step.kind == "push"]
    start = np.array(scene.object("ladle").pose.position)
    [moved] = push.moved
    end = np.array(moved.pose.position)
    robot = push.end_robot
    assert robot is not None
    assert np.hypot(*(end[:2] - (robot.x, robot.y))) < np.hypot(*(start[:2] - (robot.x, robot.y))) - 0.05
    arm_path = push.trajectory.arm
    assert arm_path[-2][1] < arm_path[-3][1], "the arm retracts to rake"
    counter = scene.object("counter")
    cx, cy, _ = counter.pose.position
    top = shapely.box(cx - counter.properties.length / 2, cy - counter.properties.width / 2,
                      cx + counter.properties.length / 2, cy + counter.properties.width / 2)
    ladle = scene.object("ladle").properties  # turned 90 degrees: its length along y
    assert top.contains(shapely.box(end[0] - ladle.width / 2, end[1] - ladle.length / 2,
                                    end[0] + ladle.width / 2, end[1] + ladle.length / 2))
    assert end[2] == pytest.approx(start[2])


def test_every_step_of_the_rake_is_collision_free_by_the_independent_checker(rake) -> None:
    _, _, replies = rake
    for reply in spread(replies, 4):  # the independent check is 0.5 s a step: make test-fast checks four
        assert check_reply(reply) == [], str(reply.step)


def test_the_checker_sees_a_push_whose_object_stayed_where_the_tool_goes_back(rake) -> None:
    """The check of a push can fail: were the ladle not raked, the tine going back would run through it."""
    scene, _, replies = rake
    [push] = [r for r in replies if r.step.kind == "push"]
    stayed = msgspec.structs.replace(push, moved=[m.ObjectState(
        name="ladle", pose=Frame.from_object_pose(scene.object("ladle").pose).pose())])
    problems = check_reply(stayed)
    assert problems and "ladle (where the push left it)" in problems[0], problems
