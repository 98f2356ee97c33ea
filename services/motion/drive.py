"""Checks of the base's own motion with the arm tucked: turning in place and driving straight.

The free-space alley keeps the base's disc off the objects, but the retracted gripper
still reaches ~0.38 m from the base centre on its right (and a held tool further), at
whatever height the lift is. A differential drive turns in place at each waypoint and
drives straight between them facing the direction of travel, so in the base frame a
drive is a translation along +x: the arm boxes and the held tool sweep exactly the
boxes (hulls) stretched forward. Turns are checked at steps small enough that the farthest
point of the arm (or of the held tool) moves at most TURN_ARC_M between two checks: a fixed
5 degrees let a stick reaching 0.75 m out sweep past a 3 cm ladle between checks (found by the
simulator's contact judge, issue 19). The arm's boxes are bloated to cover the headings between checks; the
held tool is exact, so it is checked over each step, as the hull of where it is at both ends.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.kernel.pose import wrap_angle
from services.motion.arm import (
    ARM_CLEARANCE_M,
    Carried,
    aperture_of,
    base_box,
    robot_queries,
    tool_queries,
    tool_turn_queries,
)
from services.motion.collision import CollisionWorld

TURN_STEP_RAD = math.radians(5.0)
"""The largest step between two checks of a turn."""
TURN_ARC_M = 2 * ARM_CLEARANCE_M
"""How far the farthest point of the arm or held tool may move between two checks of a turn: an obstacle
thinner than that (plus the arm boxes' bloat) could otherwise pass between them."""
TURN_GROUP = 8
"""Headings of a turn ruled out together by one bloated test (see turn_hit)."""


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
    hit = world.first_hit(robot_queries(base, arm, arm, forward_m, aperture_m=aperture_of(carried)), exclude)
    if hit:
        hits.append(hit)
    if carried is not None:
        tools = tool_queries(base, carried, arm, arm, forward_m)
        if tools:
            hit = world.first_hit(tools, exclude | {carried.name})
            if hit:
                hits.append(hit)
    return min(hits) if hits else None


def _turn_radius(x: float, y: float, arm: tuple[float, float], carried: Carried | None) -> tuple[float, float, float]:
    """(radius, z_lo, z_hi): the disc about (x, y) that the tucked arm and the held tool sweep turning, and
    the heights they span (their boxes at one heading, whose corners are the farthest points)."""
    base = BaseState(x, y, 0.0)
    queries = robot_queries(base, arm, arm, aperture_m=aperture_of(carried))
    if carried is not None:
        queries += tool_queries(base, carried, arm, arm)
    radius = max(float(np.hypot(cx - x, cy - y)) for q in queries for cx in (q.lo[0], q.hi[0])
                 for cy in (q.lo[1], q.hi[1]))
    return radius, min(float(q.lo[2]) for q in queries), max(float(q.hi[2]) for q in queries)


def _group_hit(world: CollisionWorld, base: BaseState, arm: tuple[float, float], carried: Carried | None,
               exclude: frozenset[str], bloat_m: float) -> bool:
    """Whether anything lies within ``bloat_m`` of the arm or the held tool's box at ``base``: a superset of
    what the headings within bloat_m / radius of it touch (a point at radius r turns by at most r * angle)."""
    if world.first_hit(robot_queries(base, arm, arm, clearance_m=ARM_CLEARANCE_M + bloat_m,
                                   aperture_m=aperture_of(carried)), exclude):
        return True
    if carried is None:
        return False
    verts = carried.vertices_m + st.gripper_in_base(arm[0], arm[1])
    lo, hi = verts.min(axis=0) - bloat_m, verts.max(axis=0) + bloat_m
    box = base_box(base, (lo[0], hi[0]), (lo[1], hi[1]), (lo[2], hi[2]))
    return world.first_hit([box], exclude | {carried.name}) is not None


def _step_hit(world: CollisionWorld, x: float, y: float, theta: float, next_theta: float | None,
              arm: tuple[float, float], carried: Carried | None, exclude: frozenset[str]) -> str | None:
    """One step of a turn: what the tucked arm hits at ``theta``, or the held tool anywhere on its way to
    ``next_theta`` (None: ``theta`` is the turn's last heading, whose tool the step before covered).

    The arm's boxes are bloated by ARM_CLEARANCE_M, half of the most they move in a step (TURN_ARC_M), so
    checked at every heading they cover the headings between. The held tool's hull is exact, not bloated:
    checked only at the headings, it passed through the corner of a table between two of them (a property
    test's world: the ladle hung beside the table top, below it, and the turn swung it 1.3 degrees into the
    corner, 9 mm of arc between checks 2 cm apart). So the tool is checked over the step.
    """
    hits = []
    hit = world.first_hit(robot_queries(BaseState(x, y, theta), arm, arm, aperture_m=aperture_of(carried)), exclude)
    if hit:
        hits.append(hit)
    if carried is not None and next_theta is not None:
        hit = world.first_hit(tool_turn_queries(x, y, theta, next_theta, carried, arm), exclude | {carried.name})
        if hit:
            hits.append(hit)
    return min(hits) if hits else None


def turn_headings(x: float, y: float, delta: float, from_theta: float, arm: tuple[float, float],
                  carried: Carried | None) -> list[float]:
    """The headings a turn is checked at: every ``step`` from ``from_theta`` (see TURN_ARC_M), both ends
    included."""
    radius = _turn_radius(x, y, arm, carried)[0]
    step = min(TURN_STEP_RAD, TURN_ARC_M / max(radius, 1e-6))
    n = max(1, math.ceil(abs(delta) / step))
    return [from_theta + delta * i / n for i in range(n + 1)]


def turn_hit(
    world: CollisionWorld,
    x: float,
    y: float,
    from_theta: float,
    to_theta: float,
    arm: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
    delta: float | None = None,
) -> str | None:
    """The obstacle the arm (or held tool) hits turning in place from one heading to another, or None.

    delta: the signed angle turned (to_theta is then ignored); default the short way to ``to_theta``.

    The turn is checked step by step (:func:`turn_headings`, :func:`_step_hit`). Nothing near the whole
    disc the turn sweeps: none needs checking. Else the steps are taken in groups of TURN_GROUP: one test of
    the group's middle heading, its boxes bloated by as far as the group's other headings move them, rules
    the whole group out when it touches nothing, so only groups near an obstacle are checked step by step.
    The answer is the one checking every step gives.
    """
    delta = _angle_diff(from_theta, to_theta) if delta is None else delta
    radius, z_lo, z_hi = _turn_radius(x, y, arm, carried)
    skip = exclude | ({carried.name} if carried is not None else frozenset())
    if not world.any_near(np.array([x - radius, y - radius, z_lo]), np.array([x + radius, y + radius, z_hi]), skip):
        return None
    headings = turn_headings(x, y, delta, from_theta, arm, carried)
    n = len(headings) - 1
    for start in range(0, n, TURN_GROUP):
        end = min(start + TURN_GROUP, n)  # the group's steps start..end-1 span headings[start]..headings[end]
        if end - start > 1:
            middle = (headings[start] + headings[end]) / 2
            bloat = radius * abs(headings[end] - headings[start]) / 2 + 1e-6
            if not _group_hit(world, BaseState(x, y, middle), arm, carried, exclude, bloat):
                continue
        for k in range(start, end):
            hit = _step_hit(world, x, y, headings[k], headings[k + 1], arm, carried, exclude)
            if hit:
                return hit
        if end == n:
            return _step_hit(world, x, y, headings[n], None, arm, carried, exclude)
    return None


DriveMemo = dict[tuple, "str | None"]
"""Answers of turn and straight-drive checks already made, by their exact inputs (see drive_route)."""


LONG_TURN_PARTS = 3
"""A turn the long way round is sent as this many turns in place, each under 180 degrees, so the robot's
controller (which turns the short way to each waypoint's heading) turns the way that was checked."""
Path = list[tuple[float, float, float]]


def drive_route(
    world: CollisionWorld,
    path: Path,
    arm: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
    memo: DriveMemo | None = None,
) -> tuple[Path, str | None]:
    """The base path as the robot should drive it, and the first obstacle the tucked arm hits on it (or None).

    The robot bridge drives a path so: at each next waypoint it turns in place to face it (the short
    way) and drives straight, then turns to the waypoint's heading (the short way). A turn the short way
    that hits something is tried the long way round; if that is clear, the path returned has waypoints
    where the base stands that make the controller turn that way (LONG_TURN_PARTS), else the hit is
    returned. Standing with the arm sticking out beside a cabinet, the robot can often turn away from it
    and not towards it (found by the drive reference, tests/reference/drive.py, on corpus seed 157).

    memo: a base-pose search checks hundreds of paths from one start, and most share their first
    turns and drives (the roadmap's edges); their answers are kept here, keyed by every input, so a
    memo gives exactly the answers checking again would.
    """
    if not path:
        return path, None

    def remembered(key: tuple, check: Callable[[], str | None]) -> str | None:
        if memo is None:
            return check()
        key = (id(world), id(carried), exclude, arm, *key)
        if key not in memo:
            memo[key] = check()
        return memo[key]

    def turn(x: float, y: float, a: float, b: float) -> tuple[list[tuple[float, float, float]], str | None]:
        """Poses to insert for the turn from heading a to b ([]: the short way), and its hit."""
        hit = remembered(("turn", x, y, a, b), lambda: turn_hit(world, x, y, a, b, arm, carried, exclude))
        if hit is None:
            return [], None
        short = _angle_diff(a, b)
        if abs(short) < 1e-9:
            return [], hit
        long = short - math.copysign(2 * math.pi, short)
        if remembered(("turn_long", x, y, a, b),
                      lambda: turn_hit(world, x, y, a, b, arm, carried, exclude, delta=long)) is not None:
            return [], hit
        return [(x, y, wrap_angle(a + long * k / LONG_TURN_PARTS)) for k in range(1, LONG_TURN_PARTS + 1)], None

    out: Path = [path[0]]
    x, y, heading = path[0]
    for index, (qx, qy, qtheta) in enumerate(path[1:], start=1):
        length = math.hypot(qx - x, qy - y)
        if length > 1e-9:
            travel = math.atan2(qy - y, qx - x)
            poses, hit = turn(x, y, heading, travel)
            if hit is None:
                hit = remembered(
                    ("drive", x, y, travel, length),
                    lambda x=x, y=y, travel=travel, length=length: _static_hit(
                        world, BaseState(x, y, travel), arm, carried, exclude, forward_m=length),
                )
            if hit:
                return path, hit
            out.extend(poses)
            x, y, heading = qx, qy, travel
        last = index == len(path) - 1
        if last or abs(_angle_diff(heading, qtheta)) > 1e-9:  # the turn to the waypoint's own heading
            poses, hit = turn(x, y, heading, qtheta)
            if hit:
                return path, hit
            if poses:
                out.append((qx, qy, heading))
                out.extend(poses[:-1])
            heading = qtheta
        out.append((qx, qy, qtheta))
    return out, None

