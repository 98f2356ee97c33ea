"""The grouped turn check gives the answer of checking every step (services/motion/drive.py:turn_hit), and a
held tool is checked between the headings, not only at them.

Random obstacles (thin posts and boxes at random heights) around a robot that turns in place with its arm
tucked at a random lift, empty-handed or holding a 0.4 m stick or a hook: turn_hit must name the obstacle the
step-by-step check names first, or none when it finds none.
"""

from __future__ import annotations

import math

import msgspec
import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st_

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.kernel.pose import Frame
from services.kernel.scene import SceneObject
from services.motion import drive
from services.motion.arm import Carried
from services.motion.collision import CollisionWorld
from services.motion.geometry import build_geometry
from tests.motion.worlds import HOOK, STICK, _block, box
from tests.tiers import examples


def every_step(world, x, y, a, b, arm, carried, exclude):
    """The reference: every step of the grid, in order (the arm at each heading, the tool over each step)."""
    headings = drive.turn_headings(x, y, drive._angle_diff(a, b), a, arm, carried)
    for i, theta in enumerate(headings):
        hit = drive._step_hit(world, x, y, theta, headings[i + 1] if i + 1 < len(headings) else None, arm,
                              carried, exclude)
        if hit:
            return hit
    return None


obstacle = st_.tuples(st_.floats(-1.0, 1.0), st_.floats(-1.0, 1.0), st_.floats(0.01, 0.3), st_.floats(0.01, 0.3),
                      st_.floats(0.0, 1.0), st_.floats(0.05, 0.5), st_.floats(0.0, math.pi))


@settings(max_examples=examples(150), deadline=None)
@given(obstacles=st_.lists(obstacle, min_size=1, max_size=5), a=st_.floats(-math.pi, math.pi),
       b=st_.floats(-math.pi, math.pi), lift=st_.floats(st.LIFT_MIN_M, st.LIFT_MAX_M),
       holding=st_.sampled_from(["", "stick", "hook"]))
def test_the_grouped_turn_check_names_what_every_heading_names(obstacles, a, b, lift, holding) -> None:
    objects = [box(f"o{i}", 2.0 + dx, 2.0 + dy, (sx, sy, h), z=z, yaw=yaw)
               for i, (dx, dy, sx, sy, z, h, yaw) in enumerate(obstacles)]
    specs = [msgspec.convert(o, SceneObject) for o in objects]
    world = CollisionWorld([build_geometry(o, Frame.from_object_pose(o.pose).matrix()) for o in specs])
    carried = {"stick": STICK, "hook": HOOK}.get(holding)
    arm = (lift, st.RETRACTED_EXTENSION_M)
    expected = every_step(world, 2.0, 2.0, a, b, arm, carried, frozenset())
    assert drive.turn_hit(world, 2.0, 2.0, a, b, arm, carried, frozenset()) == expected


def test_a_held_tool_is_checked_between_the_headings_of_a_turn() -> None:
    """The world test_property's Hypothesis found (2026-12-18): the robot holds a 5.5 cm box-shaped ladle, arm
    retracted and lowered to 0.274 m, beside the corner of a 0.5 m table it hangs below the top of. Turning the
    long way from 2.154 rad (the drive's first turn, -3.55 rad) swings it through the corner between 2.127 and
    2.105 rad: 1.3 degrees, 9 mm of arc, while the headings checked are 2 cm of arc apart, and none of them
    lands in it. The step between two of them does overlap the table.
    """
    table = box("table", 1.20703125, 1.8984375, (0.5625, 0.5625, 0.5), yaw=1.5)
    world = CollisionWorld([build_geometry(o, Frame.from_object_pose(o.pose).matrix())
                            for o in [msgspec.convert(table, SceneObject)]])
    half, heading = 0.0546875 / 2, 2.1541
    c, s = math.cos(-heading), math.sin(-heading)  # lying square to the world: turned against the base
    block = _block((-half, half), (-half, half), (-0.04, 0.085)) @ np.array([[c, s, 0.0], [-s, c, 0.0], [0, 0, 1]])
    ladle = Carried("ladle", block, np.array([0.0, 0.0, -0.04]), aperture_m=2 * half)
    x, y, arm, delta = 0.56995, 1.451931, (0.274, 0.0), -1.397116 - heading
    headings = drive.turn_headings(x, y, delta, heading, arm, ladle)
    assert not any(drive._static_hit(world, BaseState(x, y, theta), arm, ladle, frozenset()) for theta in headings)
    assert drive.turn_hit(world, x, y, heading, 0.0, arm, ladle, frozenset(), delta=delta) == "table"
