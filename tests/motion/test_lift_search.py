"""The lift search that skips heights gives the answer of the paper's scan of every height
(services/motion/arm.py:clear_height).

Random boxes and open containers at random heights in front of the arm, a random start configuration
and goal, empty-handed or holding a 0.4 m stick or a hook, with and without a separate rise base: clear_height
must return the height (or the failure, with the same obstacle) that checking every 1 cm from the
goal's height up returns (tests/reference/lift_scan.py).
"""

from __future__ import annotations

import math

import msgspec
from hypothesis import given, settings
from hypothesis import strategies as st_

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.kernel.pose import Frame
from services.kernel.scene import SceneObject
from services.motion import arm
from services.motion.arm import ArmResult
from services.motion.collision import CollisionWorld
from services.motion.geometry import build_geometry
from tests.motion.worlds import HOOK, STICK, box
from tests.reference.lift_scan import scan_clear_height
from tests.tiers import examples

obstacle = st_.tuples(st_.floats(-0.3, 0.3), st_.floats(-1.0, 0.0), st_.floats(0.02, 0.4), st_.floats(0.02, 0.4),
                      st_.floats(0.0, 1.0), st_.floats(0.02, 0.4), st_.floats(0.0, math.pi), st_.booleans())


def _world(obstacles) -> CollisionWorld:
    objects = []
    for i, (dx, dy, sx, sy, z, h, yaw, hollow) in enumerate(obstacles):
        objects.append(box(f"o{i}", 2.0 + dx, 2.0 + dy, (sx, sy, h), z=z, yaw=yaw,
                           shape="container" if hollow else "box"))
    specs = [msgspec.convert(o, SceneObject) for o in objects]
    return CollisionWorld([build_geometry(o, Frame.from_object_pose(o.pose).matrix()) for o in specs])


@settings(max_examples=examples(300), deadline=None)
@given(obstacles=st_.lists(obstacle, min_size=1, max_size=6), z_goal=st_.floats(st.LIFT_MIN_M, st.LIFT_MAX_M),
       d_goal=st_.floats(st.ARM_MIN_M, st.ARM_MAX_M), z0=st_.floats(st.LIFT_MIN_M, st.LIFT_MAX_M),
       holding=st_.sampled_from(["", "stick", "hook"]), rise_elsewhere=st_.booleans(), theta=st_.floats(-0.3, 0.3))
def test_the_lift_search_finds_what_scanning_every_height_finds(
    obstacles, z_goal, d_goal, z0, holding, rise_elsewhere, theta
) -> None:
    world = _world(obstacles)
    z_goal = round(z_goal, 3)
    turned = BaseState(2.0, 2.0, theta)
    rise_base = BaseState(1.7, 2.1, theta + 0.4) if rise_elsewhere else None
    carried = {"stick": STICK, "hook": HOOK}.get(holding)
    start = (z0, st.RETRACTED_EXTENSION_M)
    expected = scan_clear_height(world, turned, start, z_goal, d_goal, carried, frozenset(), rise_base)
    got = arm.clear_height(world, turned, start, z_goal, d_goal, carried, frozenset(), rise_base,
                           {} if rise_elsewhere else None)
    assert _answer(got) == _answer(expected)


def _answer(result: float | ArmResult) -> float | tuple[str, str]:
    """The height found, or the failure and the obstacle it names."""
    return ("fail", result.obstacle) if isinstance(result, ArmResult) else result


tall_obstacle = st_.tuples(st_.floats(-0.4, 0.4), st_.floats(-1.0, 0.0), st_.floats(0.02, 0.6), st_.floats(0.02, 0.6),
                           st_.floats(0.4, 1.2), st_.floats(0.02, 0.6), st_.floats(0.0, math.pi), st_.booleans())
"""Obstacles in the arm's way up to 1.8 m high: some the held tool cannot rise over."""


@settings(max_examples=examples(400), deadline=None)
@given(obstacles=st_.lists(tall_obstacle, min_size=1, max_size=6), z_goal=st_.floats(0.6, st.LIFT_MAX_M),
       d_goal=st_.floats(st.ARM_MIN_M, st.ARM_MAX_M), z0=st_.floats(st.LIFT_MIN_M, st.LIFT_MAX_M),
       holding=st_.sampled_from(["stick", "hook"]), theta=st_.floats(-0.3, 0.3))
def test_an_extension_called_blocked_has_no_clear_height_in_a_scan_of_every_height(
    obstacles, z_goal, d_goal, z0, holding, theta
) -> None:
    """arm.extension_blocked lets the lattice search skip an aim's lift search: whenever it says blocked, the
    paper's scan of every height finds none clear (the rise is checked at the same base, so only the
    extension can be what it found)."""
    world = _world(obstacles)
    z_goal = round(z_goal, 3)
    turned = BaseState(2.0, 2.0, theta)
    carried = {"stick": STICK, "hook": HOOK}[holding]
    start = (z0, st.RETRACTED_EXTENSION_M)
    [blocked] = arm.extension_blocked(world, turned.x, turned.y, [(turned.theta, z_goal, d_goal)], start,
                                      arm.solid_vertices(carried), frozenset({carried.name}))
    if blocked:
        assert isinstance(scan_clear_height(world, turned, start, z_goal, d_goal, carried, frozenset(), None),
                          ArmResult)


def test_a_wall_above_the_lifts_reach_across_the_arms_way_blocks_the_extension() -> None:
    """A 1.5 m wall between the retracted gripper and the goal, the stick held across it: blocked (and the scan
    agrees); the same wall 0.9 m high lets the stick pass over it higher up, and is not called blocked."""
    turned = BaseState(2.0, 2.0, 0.0)
    start = (0.9, st.RETRACTED_EXTENSION_M)
    y_wall = 2.0 - st.GRIPPER_RETRACTED_Y_M - 0.25  # halfway out along the arm (base -y)
    for top, blocked in ((1.5, True), (0.9, False)):
        wall = box("wall", 2.1, y_wall, (1.0, 0.05, top - 0.4), z=0.4)
        world = CollisionWorld([build_geometry(o, Frame.from_object_pose(o.pose).matrix())
                                for o in [msgspec.convert(wall, SceneObject)]])
        [said] = arm.extension_blocked(world, turned.x, turned.y, [(turned.theta, 0.9, 0.5)], start,
                                       arm.solid_vertices(STICK), frozenset({STICK.name}))
        assert said == blocked, top
        scanned = scan_clear_height(world, turned, start, 0.9, 0.5, STICK, frozenset(), None)
        assert isinstance(scanned, ArmResult) is blocked, (top, scanned)
