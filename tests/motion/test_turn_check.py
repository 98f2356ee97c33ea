"""The grouped turn check gives the answer of checking every heading (services/motion/drive.py:turn_hit).

Random obstacles (thin posts and boxes at random heights) around a robot that turns in place with its arm
tucked at a random lift, empty-handed or holding a 0.4 m stick or a hook: turn_hit must name the obstacle the
heading-by-heading check names first, or none when it finds none.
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
from services.motion import drive
from services.motion.collision import CollisionWorld
from services.motion.geometry import build_geometry
from tests.motion.worlds import HOOK, STICK, box
from tests.tiers import examples


def every_heading(world, x, y, a, b, arm, carried, exclude):
    """The reference: every heading of the grid, in order."""
    delta = drive._angle_diff(a, b)
    step = min(drive.TURN_STEP_RAD, drive.TURN_ARC_M / max(drive._turn_radius(x, y, arm, carried)[0], 1e-6))
    n = max(1, math.ceil(abs(delta) / step))
    for i in range(n + 1):
        hit = drive._static_hit(world, BaseState(x, y, a + delta * i / n), arm, carried, exclude)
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
    expected = every_heading(world, 2.0, 2.0, a, b, arm, carried, frozenset())
    assert drive.turn_hit(world, 2.0, 2.0, a, b, arm, carried, frozenset()) == expected
