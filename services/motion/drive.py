"""Checks of the base's own motion with the arm tucked: turning in place and driving straight.

The free-space alley keeps the base's disc off the objects, but the retracted gripper
still reaches ~0.38 m from the base centre on its right (and a held tool further), at
whatever height the lift is. A differential drive turns in place at each waypoint and
drives straight between them facing the direction of travel, so in the base frame a
drive is a translation along +x: the arm boxes and the held tool sweep exactly the
boxes (hulls) stretched forward. Turns are checked at steps small enough that the farthest
point of the arm (or of the held tool) moves at most TURN_ARC_M between two checks: a fixed
5 degrees let a stick reaching 0.75 m out sweep past a 3 cm ladle between checks (found by the
simulator's contact judge, issue 19).
"""

from __future__ import annotations

import math

import numpy as np

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.motion.arm import ARM_CLEARANCE_M, Carried, robot_queries, tool_query
from services.motion.collision import CollisionWorld

TURN_STEP_RAD = math.radians(5.0)
"""The largest step between two checks of a turn."""
TURN_ARC_M = 2 * ARM_CLEARANCE_M
"""How far the farthest point of the arm or held tool may move between two checks of a turn: an obstacle
thinner than that (plus the arm boxes' bloat) could otherwise pass between them."""


def reach_m(arm: tuple[float, float], carried: Carried | None) -> float:
    """How far from the base centre the arm (gripper box) and the held tool reach at ``arm``."""
    reach = math.hypot(max(abs(v) for v in st.GRIPPER_BOX_X_M), st.GRIPPER_BOX_Y_M[1] + arm[1])
    if carried is not None:
        verts = carried.vertices_m[:, :2] + st.gripper_in_base(arm[0], arm[1])[:2]
        reach = max(reach, float(np.max(np.hypot(verts[:, 0], verts[:, 1]))))
    return reach


def _angle_diff(a: float, b: float) -> float:
    return math.atan2(math.sin(b - a), math.cos(b - a))


def _static_hit(
    world: CollisionWorld,
    base: BaseState,
    arm: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
    forward_m: float = 0.0,
) -> str | None:
    hits = []
    hit = world.first_hit(robot_queries(base, arm, arm, forward_m), exclude)
    if hit:
        hits.append(hit)
    if carried is not None:
        tool = tool_query(base, carried, arm, arm, forward_m)
        if tool is not None:
            hit = world.first_hit([tool], exclude | {carried.name})
            if hit:
                hits.append(hit)
    return min(hits) if hits else None


def turn_hit(
    world: CollisionWorld,
    x: float,
    y: float,
    from_theta: float,
    to_theta: float,
    arm: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
) -> str | None:
    """The obstacle the arm (or held tool) hits turning in place from one heading to another, or None."""
    delta = _angle_diff(from_theta, to_theta)
    step = min(TURN_STEP_RAD, TURN_ARC_M / max(reach_m(arm, carried), 1e-6))
    n = max(1, math.ceil(abs(delta) / step))
    for i in range(n + 1):
        hit = _static_hit(world, BaseState(x, y, from_theta + delta * i / n), arm, carried, exclude)
        if hit:
            return hit
    return None


def drive_hit(
    world: CollisionWorld,
    path: list[tuple[float, float, float]],
    arm: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
) -> str | None:
    """The first obstacle the tucked arm hits along a base path (turns and straight drives), or None."""
    if not path:
        return None
    x, y, heading = path[0]
    for qx, qy, _ in path[1:]:
        length = math.hypot(qx - x, qy - y)
        if length > 1e-9:
            travel = math.atan2(qy - y, qx - x)
            hit = turn_hit(world, x, y, heading, travel, arm, carried, exclude) or _static_hit(
                world, BaseState(x, y, travel), arm, carried, exclude, forward_m=length
            )
            if hit:
                return hit
            x, y, heading = qx, qy, travel
    return turn_hit(world, x, y, heading, path[-1][2], arm, carried, exclude)
