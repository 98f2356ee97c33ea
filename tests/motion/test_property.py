"""Property: whatever the world, a trajectory the planner calls feasible is collision-free and within limits.

Checked by tests.motion.checker, which shares no collision code with the planner.
"""

from __future__ import annotations

import math

import shapely
from hypothesis import HealthCheck, assume, example, given, settings
from hypothesis import strategies as hs

from services.kernel import messages as m
from services.motion.motion_planner import plan_motion
from tests.motion.checker import check_reply
from tests.motion.worlds import after, box, ladle, request, world
from tests.tiers import examples


@hs.composite
def worlds(draw):
    tx, ty = draw(hs.floats(1.2, 2.8)), draw(hs.floats(1.2, 2.8))
    tl, tw, th = draw(hs.floats(0.4, 0.9)), draw(hs.floats(0.4, 0.9)), draw(hs.floats(0.4, 0.8))
    tyaw = draw(hs.floats(0.0, math.pi / 2))
    table = box("table", tx, ty, (tl, tw, th), yaw=tyaw)
    # the tool lies on the table top, somewhere within its inner half
    u, v = draw(hs.floats(-0.25, 0.25)), draw(hs.floats(-0.25, 0.25))
    c, s = math.cos(tyaw), math.sin(tyaw)
    ox, oy = tx + c * u * tl - s * v * tw, ty + s * u * tl + c * v * tw
    if draw(hs.booleans()):
        tool = ladle(ox, oy, th, yaw=draw(hs.floats(-math.pi, math.pi)))
    else:
        size = draw(hs.floats(0.05, 0.08))
        tool = box(
            "ladle",
            ox,
            oy,
            (size, size, draw(hs.floats(0.06, 0.15))),
            z=th,
            mass=0.2,
            affordances=[{"name": "liquid", "manipulation": {"obj_pose": [0, 0, 0.04], "EE": [0, 0, 0.0]}}],
        )
    px, py = draw(hs.floats(0.8, 3.2)), draw(hs.floats(0.8, 3.2))
    pz = draw(hs.sampled_from([0.0, 0.3]))
    pot = box(
        "pot",
        px,
        py,
        (0.4, 0.4, draw(hs.floats(0.1, 0.3))),
        z=pz,
        shape="container",
        affordances=[{"name": "liquid", "has": True}],
    )
    objects = [table, tool, pot]
    if pz > 0:
        objects.append(box("stand", px, py, (0.45, 0.45, pz)))
    feet = [
        shapely.box(
            o["pose"]["position"][0] - 0.5,
            o["pose"]["position"][1] - 0.5,
            o["pose"]["position"][0] + 0.5,
            o["pose"]["position"][1] + 0.5,
        )
        for o in (table, pot)
    ]
    assume(not feet[0].intersects(feet[1]))
    start = shapely.Point(0.5, 0.5)  # the robot's start must itself be free
    assume(all(f.distance(start) > 0.3 for f in feet))
    return objects


TOOL_THROUGH_A_TABLE_CORNER = [
    box("table", 1.20703125, 1.8984375, (0.5625, 0.5625, 0.5), yaw=1.5),
    box("ladle", 1.2771676162455976, 1.8934637905077396, (0.0546875, 0.0546875, 0.125), z=0.5, mass=0.2,
        affordances=[{"name": "liquid", "manipulation": {"obj_pose": [0, 0, 0.04], "EE": [0, 0, 0.0]}}]),
    box("pot", 1.0, 3.0, (0.4, 0.4, 0.25), shape="container", affordances=[{"name": "liquid", "has": True}]),
]
"""Found by this test (2026-12-18): the move's first turn swung the held ladle through the table's corner
between two checked headings (services/motion/drive.py:_step_hit; tests/motion/test_turn_check.py)."""


@settings(max_examples=examples(12), deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(objects=worlds(), seed=hs.integers(0, 2**16))
@example(objects=TOOL_THROUGH_A_TABLE_CORNER, seed=1357)
def test_feasible_trajectories_are_collision_free_and_within_limits(objects, seed):
    w: m.MotionWorld = world(objects, robot=(0.5, 0.5, 0.0))
    for i, step in enumerate(
        ["gofromto idle loc1 ladle loc1", "grip ladle loc1", "move ladle loc1 pot loc1", "ungrip ladle"]
    ):
        reply = plan_motion(request(step, w, seed=seed + i))
        if not reply.feasible:
            assert reply.stage in {"base_pose", "arm_collision", "drive", "joint_limit", "not_at_target"}, reply.reason
            break
        assert check_reply(reply) == [], (step, reply.trajectory)
        w = after(w, reply)
