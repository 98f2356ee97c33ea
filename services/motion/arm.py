"""GENERATEARMWP (paper section III-E): lift and extension waypoints that reach a point without collision.

The base turns so the goal lies on the arm's line (base -y), then the lift is searched
in 1 cm steps from the goal height upward until the arm, the gripper and the held tool
can extend above the goal; the arm then lowers to it (a goal configuration that touches something fails
before the search: the lowering would end in it). Every waypoint-to-waypoint
segment moves one joint, and each segment is checked as the swept volume of the arm
tube, the gripper box (both bloated by ARM_CLEARANCE_M) and the held tool, so nothing
between waypoints is left unchecked. Retraction (after a grasp, after releasing, before
driving) is the same search with the goal "arm retracted".
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import fcl
import numpy as np

from services.kernel import stretch as st
from services.kernel.messages import BaseState
from services.motion.collision import (
    CollisionWorld,
    Hull,
    HullShape,
    Query,
    capsule_query,
    convex_hull,
    hull_at,
    hull_of,
    hull_query,
    hull_shape,
)

Z_STEP_M = 0.01
"""Lift search step (the paper's 1 cm)."""
ARM_CLEARANCE_M = 0.01
"""Bloat of the arm tube and gripper boxes (the paper bloats the objects by the arm's volume;
we model the arm's volume itself, so this is only a safety margin)."""
TIP_RADIUS_M = 0.005
"""Radius of the sphere standing for a tool tip where only the tip may touch the destination."""
LIFT_OFF_M = 0.02
"""After a grasp the first 2 cm of lift separate the object from what it rests on (not checked)."""

SHAPE_REUSE_MIN_M = 1e-3
"""A held object's sweep along one axis reuses the hull's shape from a sweep in the same direction when it
is at least this long (a shorter one is left to Qhull: its points nearly coincide, so which of them it
keeps is a matter of its tolerance)."""

Case = Literal["reach", "place", "retract"]


@dataclass(frozen=True)
class Carried:
    """The held object as part of the arm, relative to the gripper point in the base frame.

    vertices_m: (N, 3) vertices of its geometry; tip_m: (3,) the tool tip (t_x, t_y, t_z);
    aperture_m: how far the fingers are open around it; pieces_m: its convex pieces' vertices, each
    swept as a hull of its own (empty: one piece, the hull of vertices_m). A hook is two pieces, a
    handle and a tine: one hull of both would be a wedge over what lies in the hook's bend.
    """

    name: str
    vertices_m: np.ndarray
    tip_m: np.ndarray
    aperture_m: float = st.GRIPPER_MAX_M
    """The fingers' aperture closed on it (its grip width)."""
    pieces_m: tuple[np.ndarray, ...] = ()
    sweeps: dict[tuple[int, float, float, float], Hull | None] = field(
        default_factory=dict, compare=False, repr=False
    )
    shapes: dict[tuple[int, int, bool], HullShape | None] = field(default_factory=dict, compare=False, repr=False)

    def pieces(self) -> tuple[np.ndarray, ...]:
        """The vertices of each convex piece."""
        return self.pieces_m or (self.vertices_m,)

    def sweep(self, delta_z_m: float, delta_d_m: float, forward_m: float = 0.0, piece: int = 0) -> Hull | None:
        """The hull piece ``piece`` of the object sweeps for an arm move by (dz, dd) (and a base drive
        forward_m along base +x), relative to the start's gripper point.

        The same move swept from any start is the same shape, so hulls are reused across the
        lift search (the world-frame placement is a transform).
        """
        key = (piece, round(delta_z_m, 6), round(delta_d_m, 6), round(forward_m, 6))
        if key not in self.sweeps:
            vertices = self.pieces()[piece]
            shift = np.array([key[3], -key[2], key[1]])
            points = np.vstack([vertices, vertices + shift])
            moving = [(i, v) for i, v in enumerate(shift) if v != 0.0]
            if len(moving) != 1 or abs(moving[0][1]) < SHAPE_REUSE_MIN_M:
                self.sweeps[key] = convex_hull(points)
            else:
                # Along one axis, every length of move sweeps a hull with the same vertices (of the
                # points, by index) and faces: those of the object facing against the move, those
                # facing along it moved, and its silhouette's edges stretched. Qhull once per direction.
                direction = (piece, moving[0][0], moving[0][1] > 0)
                if direction not in self.shapes:
                    self.shapes[direction] = hull_shape(points)
                shape = self.shapes[direction]
                self.sweeps[key] = None if shape is None else hull_of(shape, points)
        return self.sweeps[key]


class ArmResult(NamedTuple):
    """What GENERATEARMWP answers.

    theta: the base heading the waypoints are for; stage on failure: "reach" (goal out of
    the arm's horizontal range from this base position), "joint_limit", "arm_collision";
    obstacle: what was hit.
    """

    reachable: bool
    waypoints: list[tuple[float, float]]
    reason: str
    theta: float
    stage: str = ""
    obstacle: str = ""


def aim(base: BaseState, tip_offset: np.ndarray, goal_xyz: np.ndarray) -> tuple[float, float, float] | None:
    """(heading, lift, extension) that put the end effector on ``goal_xyz`` from the base position.

    The end effector sits at (gx + t_x, -(r0 + d) + t_y, z + z0 + t_z) in the base frame, so
    its distance from the base origin fixes d and the bearing fixes the heading. None if the
    goal is too close to the base's centre for any heading.
    """
    ex = st.GRIPPER_OFFSET_X_M + float(tip_offset[0])
    vx, vy = float(goal_xyz[0]) - base.x, float(goal_xyz[1]) - base.y
    rho_sq = vx * vx + vy * vy
    if rho_sq < ex * ex:
        return None
    ey = -math.sqrt(rho_sq - ex * ex)
    extension = float(tip_offset[1]) - st.GRIPPER_RETRACTED_Y_M - ey
    theta = math.atan2(vy, vx) - math.atan2(ey, ex)
    theta = math.atan2(math.sin(theta), math.cos(theta))
    lift = float(goal_xyz[2]) - st.GRIPPER_Z_OFFSET_M - float(tip_offset[2])
    return theta, lift, extension


def headings(xy: np.ndarray, tip_offset: np.ndarray, goal_xyz: np.ndarray) -> np.ndarray:
    """Vectorised ``aim`` heading for base positions xy (N, 2); NaN where no heading works."""
    ex = st.GRIPPER_OFFSET_X_M + float(tip_offset[0])
    vx, vy = float(goal_xyz[0]) - xy[:, 0], float(goal_xyz[1]) - xy[:, 1]
    rho_sq = vx * vx + vy * vy
    with np.errstate(invalid="ignore"):
        ey = -np.sqrt(rho_sq - ex * ex)
    theta = np.arctan2(vy, vx) - np.arctan2(ey, ex)
    return np.where(rho_sq >= ex * ex, np.arctan2(np.sin(theta), np.cos(theta)), np.nan)


def arm_axis(theta: np.ndarray | float) -> np.ndarray:
    """World direction(s) the arm extends in for base heading(s) theta: base -y."""
    theta = np.asarray(theta, dtype=float)
    return np.stack([np.sin(theta), -np.cos(theta)], axis=-1)


def reach_range_m(tip_offset: np.ndarray) -> tuple[float, float]:
    """Horizontal distances from the base origin at which the end effector can be (min, max)."""
    ex = st.GRIPPER_OFFSET_X_M + float(tip_offset[0])
    near = st.GRIPPER_RETRACTED_Y_M + st.ARM_MIN_M - float(tip_offset[1])
    far = st.GRIPPER_RETRACTED_Y_M + st.ARM_MAX_M - float(tip_offset[1])
    return math.hypot(ex, max(near, 0.0)), math.hypot(ex, max(far, 0.0))


def base_box(
    base: BaseState, x: tuple[float, float], y: tuple[float, float], z: tuple[float, float]
) -> Query:
    """A base-frame axis-aligned box (ranges) as a world query.

    The hottest function of a base-pose search (hundreds of thousands of calls in a long one), so its
    world AABB is worked out in plain floats; the FCL box is built only if the broad phase needs it."""
    c, s = math.cos(base.theta), math.sin(base.theta)
    cx, cy, cz = (x[0] + x[1]) / 2, (y[0] + y[1]) / 2, (z[0] + z[1]) / 2
    ex, ey, ez = x[1] - x[0], y[1] - y[0], z[1] - z[0]
    wx, wy = base.x + c * cx - s * cy, base.y + s * cx + c * cy
    hx, hy = abs(c) * (ex / 2) + abs(s) * (ey / 2), abs(s) * (ex / 2) + abs(c) * (ey / 2)
    lo = np.array([wx - hx, wy - hy, cz - ez / 2])
    hi = np.array([wx + hx, wy + hy, cz + ez / 2])

    def make() -> fcl.CollisionObject:
        rotation = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return fcl.CollisionObject(fcl.Box(ex, ey, ez), fcl.Transform(rotation, np.array([wx, wy, cz])))

    return Query(lo, hi, make)


ROBOT_PARTS = len(st.arm_parts(st.GRIPPER_MAX_M))
"""How many volumes robot_queries gives: the arm tube, the wrist mount, the gripper, its fingers."""


def aperture_of(carried: Carried | None) -> float:
    """The fingers' aperture while the arm moves: closed on the held object, else open (every step
    without one opens the gripper before it moves)."""
    return carried.aperture_m if carried is not None else st.GRIPPER_MAX_M


def robot_queries(
    base: BaseState, a: tuple[float, float], b: tuple[float, float], forward_m: float = 0.0,
    clearance_m: float = ARM_CLEARANCE_M, aperture_m: float = st.GRIPPER_MAX_M,
) -> list[Query]:
    """Swept volumes of the arm tube, the wrist mount, the gripper and its fingers (open to ``aperture_m``)
    moving from (lift, ext) a to b (or, with forward_m, held at a while the base drives forward_m
    along its +x), bloated by clearance_m."""
    return [_part_query(base, part, a, b, forward_m, clearance_m) for part in st.arm_parts(aperture_m)]


def robot_part_query(
    base: BaseState, index: int, a: tuple[float, float], b: tuple[float, float],
    aperture_m: float = st.GRIPPER_MAX_M,
) -> Query:
    """``robot_queries(base, a, b, aperture_m=aperture_m)[index]`` alone (the lift search's bisection asks for
    one part at a time)."""
    return _part_query(base, st.arm_parts(aperture_m)[index], a, b, 0.0, ARM_CLEARANCE_M)


def _part_query(base: BaseState, part: st.ArmPart, a: tuple[float, float], b: tuple[float, float],
                forward_m: float, clearance_m: float) -> Query:
    c = clearance_m
    z_lo, z_hi = min(a[0], b[0]), max(a[0], b[0])
    d_lo, d_hi = min(a[1], b[1]), max(a[1], b[1])
    far, near = part.y
    y_hi = -st.ARM_TUBE_BACK_Y_M if near is None else -(near + d_lo) + c
    return base_box(base, (part.x[0] - c, part.x[1] + c + forward_m), (-(far + d_hi) - c, y_hi),
                    (z_lo + part.z[0] - c, z_hi + part.z[1] + c))


def tool_queries(
    base: BaseState, carried: Carried, a: tuple[float, float], b: tuple[float, float], forward_m: float = 0.0
) -> list[Query]:
    """The held object's swept hulls (one per convex piece) for an arm move a -> b (or a base drive of
    forward_m at a); a piece with no volume has none."""
    out = [tool_piece_query(base, carried, a, b, piece, forward_m) for piece in range(len(carried.pieces()))]
    return [q for q in out if q is not None]


def tool_piece_query(
    base: BaseState, carried: Carried, a: tuple[float, float], b: tuple[float, float], piece: int,
    forward_m: float = 0.0,
) -> Query | None:
    """One convex piece of ``tool_queries`` (None: it has no volume)."""
    hull = carried.sweep(b[0] - a[0], b[1] - a[1], forward_m, piece)
    if hull is None:
        return None
    c, s = math.cos(base.theta), math.sin(base.theta)
    tf = np.eye(4)
    tf[:3, :3] = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]
    tf[:3, 3] = st.base_to_world(base, st.gripper_in_base(a[0], a[1]))
    return hull_at(hull, tf)


def tool_turn_queries(x: float, y: float, theta0: float, theta1: float, carried: Carried,
                      arm: tuple[float, float]) -> list[Query]:
    """The held object turning in place about (x, y) from heading theta0 to theta1 (a small step), arm at
    ``arm``: per convex piece, the hull of the piece at both headings.

    The hull of the two placements is the sweep but for the arc's bulge past its chord, r (1 - cos(a / 2))
    for a point at radius r turned by a: a turn's steps move the farthest point by at most 2 cm
    (services.motion.drive.TURN_ARC_M), so at most 0.2 mm for anything 0.3 m or more from the centre.
    """
    grip = st.gripper_in_base(arm[0], arm[1])
    out = []
    for piece in carried.pieces():
        points = piece + grip
        placed = []
        for theta in (theta0, theta1):
            c, s = math.cos(theta), math.sin(theta)
            placed.append(points @ np.array([[c, s, 0.0], [-s, c, 0.0], [0.0, 0.0, 1.0]]) + np.array([x, y, 0.0]))
        query = hull_query(np.vstack(placed))
        if query is not None:
            out.append(query)
    return out


def tip_world(base: BaseState, carried: Carried | None, arm: tuple[float, float]) -> np.ndarray:
    """World position of the end effector (the held tool's tip, or the gripper point)."""
    tip = np.zeros(3) if carried is None else carried.tip_m
    return st.base_to_world(base, st.gripper_in_base(arm[0], arm[1]) + tip)


def segment_hit(
    world: CollisionWorld,
    base: BaseState,
    a: tuple[float, float],
    b: tuple[float, float],
    carried: Carried | None,
    exclude: frozenset[str],
    tip_only: str | None = None,
    unbloated: frozenset[str] = frozenset(),
) -> str | None:
    """The obstacle the arm (and held tool) hits moving from a to b, or None.

    tip_only: an obstacle the held tool may overlap except at its tip (the container it
    dips into: a real tool enters tilted; we hold it rigid, so only its tip is checked).
    unbloated: obstacles the arm is checked against without ARM_CLEARANCE_M (see margin_contacts).
    """
    hits = []
    aperture = aperture_of(carried)
    hit = world.first_hit(robot_queries(base, a, b, aperture_m=aperture), exclude | unbloated)
    if hit:
        hits.append(hit)
    for name in sorted(unbloated - exclude):
        if world.first_hit(robot_queries(base, a, b, clearance_m=0.0, aperture_m=aperture), only=name):
            hits.append(name)
    if carried is not None:
        tools = tool_queries(base, carried, a, b)
        tool_exclude = exclude | {carried.name} | ({tip_only} if tip_only else set())
        if tools:
            hit = world.first_hit(tools, frozenset(tool_exclude))
            if hit:
                hits.append(hit)
        if tip_only and tip_only not in exclude:
            tip = capsule_query(tip_world(base, carried, a), tip_world(base, carried, b), TIP_RADIUS_M)
            hit = world.first_hit([tip], only=tip_only)
            if hit:
                hits.append(hit)
    return min(hits) if hits else None


def margin_contacts(
    world: CollisionWorld, base: BaseState, arm: tuple[float, float], exclude: frozenset[str],
    aperture_m: float = st.GRIPPER_MAX_M,
) -> frozenset[str]:
    """Obstacles the arm at rest at ``arm`` is within ARM_CLEARANCE_M of, but does not touch.

    A planned configuration keeps the margin; a measured one may not: the base controller stops
    within its heading threshold (0.03 rad), which moves a gripper 0.6 m out by up to 2 cm, so
    a gripper lowered next to a pot's wall can end a few millimetres inside the margin. Checked
    with the margin, every way out of that pose "hits" the pot, and the robot could never leave
    a pose it was sent to. Moves out of such a pose are checked against these obstacles without
    the margin: still against the arm's real volume, so an arm truly in contact stays stuck.
    """
    found: set[str] = set()
    while hit := world.first_hit(robot_queries(base, arm, arm, aperture_m=aperture_m), exclude | found):
        found.add(hit)
    touching = {name for name in found
                if world.first_hit(robot_queries(base, arm, arm, clearance_m=0.0, aperture_m=aperture_m), only=name)}
    return frozenset(found - touching)


def _dedupe(points: list[tuple[float, float]], start: tuple[float, float]) -> list[tuple[float, float]]:
    out: list[tuple[float, float]] = []
    last = start
    for p in points:
        p = (round(p[0], 6), round(p[1], 6))
        if abs(p[0] - last[0]) > 1e-9 or abs(p[1] - last[1]) > 1e-9:
            out.append(p)
            last = p
    return out


def arm_waypoints(
    base: BaseState,
    tip_offset: np.ndarray,
    goal_xyz: np.ndarray,
    collision_world: CollisionWorld,
    case: Case,
    *,
    start_arm: tuple[float, float] = (0.2, 0.0),
    carried: Carried | None = None,
    target: str | None = None,
    exclude: frozenset[str] = frozenset(),
    rise_base: BaseState | None = None,
    rise_memo: dict[float, str | None] | None = None,
    goal_clear: bool = False,
) -> ArmResult:
    """GENERATEARMWP from the base position ``base`` (its heading is replaced by the one returned).

    case "reach": the bare gripper reaches a grasp point; ``target`` (the object to grasp)
    is ignored while lowering onto it. case "place": the held tool's tip goes to the goal;
    ``target`` (the destination) may be entered by the tip only while lowering. case
    "retract": rise from ``start_arm`` and retract (goal_xyz is ignored). Waypoints are
    [[lift_m, extension_m], ...] from ``start_arm`` on.

    rise_base: where the first waypoint (the rise to the clear height at the start
    extension) happens when that is not ``base``: the robot raises the arm before it
    drives, so the rise is checked there and the raised arm is checked on arrival.
    rise_memo: a dict the caller passes to every sample with the same rise_base and
    start_arm; rise checks do not depend on the sample, so they are computed once.
    goal_clear: the caller has found the goal configuration clear with ``exclude`` (and, for a
    "place", the target entered by the tip only), a check at least as strict as the first one here.
    """
    if case == "retract":
        return retract_waypoints(base, start_arm, collision_world, carried=carried, exclude=exclude)
    goal = goal_joints(base, tip_offset, goal_xyz)
    if isinstance(goal, ArmResult):
        return goal
    theta, z_goal, d_goal = goal
    turned = BaseState(base.x, base.y, theta)
    lower_exclude = frozenset(exclude | {target} if (case == "reach" and target) else exclude)
    tip_only = target if case == "place" else None
    # The lowering ends in the goal configuration: if that touches something, no lift height helps, and
    # the lift search (most of a failing sample's time: a tool too long for a pot fails so at most base
    # poses around it) is not needed to say so.
    hit = None if goal_clear else segment_hit(collision_world, turned, (z_goal, d_goal), (z_goal, d_goal),
                                              carried, lower_exclude, tip_only=tip_only)
    if hit is not None:
        return ArmResult(False, [], f"lowering to {z_goal:.2f} m hits {hit}", theta, "arm_collision", hit)
    z_clear = clear_height(collision_world, turned, start_arm, z_goal, d_goal, carried, exclude, rise_base,
                           rise_memo)
    if isinstance(z_clear, ArmResult):
        return z_clear
    hit = segment_hit(collision_world, turned, (z_clear, d_goal), (z_goal, d_goal), carried,
                      lower_exclude, tip_only=tip_only)
    if hit is not None:
        return ArmResult(False, [], f"lowering from {z_clear:.2f} m to {z_goal:.2f} m hits {hit}", theta,
                         "arm_collision", hit)
    z0, d0 = start_arm
    waypoints = _dedupe([(z_clear, d0), (z_clear, d_goal), (z_goal, d_goal)], (z0, d0))
    return ArmResult(True, waypoints, "", theta)


def goal_joints(base: BaseState, tip_offset: np.ndarray, goal_xyz: np.ndarray
                ) -> tuple[float, float, float] | ArmResult:
    """(heading, lift, extension) that put the end effector on the goal, or the failure saying which limit."""
    aimed = aim(base, tip_offset, goal_xyz)
    if aimed is None:
        return ArmResult(False, [], "goal is at the base's centre", base.theta, "reach")
    theta, z_goal, d_goal = aimed
    if not st.LIFT_MIN_M - 1e-9 <= z_goal <= st.LIFT_MAX_M + 1e-9:
        return ArmResult(False, [], f"goal height needs lift {z_goal:.3f} m outside [{st.LIFT_MIN_M}, "
                         f"{st.LIFT_MAX_M}]", theta, "joint_limit")
    if not st.ARM_MIN_M - 1e-9 <= d_goal <= st.ARM_MAX_M + 1e-9:
        return ArmResult(False, [], f"goal needs extension {d_goal:.3f} m outside [{st.ARM_MIN_M}, "
                         f"{st.ARM_MAX_M}]", theta, "reach")
    return theta, min(max(z_goal, st.LIFT_MIN_M), st.LIFT_MAX_M), min(max(d_goal, st.ARM_MIN_M), st.ARM_MAX_M)


def clear_height(
    collision_world: CollisionWorld,
    turned: BaseState,
    start_arm: tuple[float, float],
    z_goal: float,
    d_goal: float,
    carried: Carried | None,
    exclude: frozenset[str],
    rise_base: BaseState | None,
    rise_memo: dict[float, str | None] | None,
) -> float | ArmResult:
    """The paper's lift search: from the goal's height up in Z_STEP_M until rising there and extending
    over the goal hit nothing (or the failure naming the first obstacle hit).

    The answer is the linear scan's, found with fewer checks (it was most of a motion check's time:
    a tool lowered into a pot scans ~25 heights per base pose and aim). Two facts about the volumes
    let heights be skipped without being checked:

    - The extension at height z is the extension at the goal's height moved up by z - z_goal. A
      convex part of the arm (a box, the tool's hull) touches a convex obstacle part (a box) over
      one interval of heights, so where a pair touches at z, bisection finds the last height it
      touches, and every height up to the highest such end is blocked by a pair that touches at z.
      (A mesh obstacle is not convex: past one of those, heights are checked one by one.)
    - Above the start height, the rise to a higher z sweeps a superset of the rise to a lower one:
      once the rise hits, every higher height hits too.
    """
    z0, d0 = start_arm
    first_hit = ""
    rise_hits: dict[float, str | None] = {} if rise_memo is None else rise_memo
    levels = lift_levels(z_goal)

    tool_exclude = exclude | {carried.name} if carried is not None else exclude
    aperture = aperture_of(carried)

    pieces = len(carried.pieces()) if carried is not None else 0

    def volume(z: float, index: int) -> Query | None:
        """Volume ``index`` of those segment_hit checks for the extension at height z: the arm tube,
        the wrist, the gripper, the fingers, then the held tool's pieces (None: the piece has no volume)."""
        if index < ROBOT_PARTS:
            return robot_part_query(turned, index, (z, d0), (z, d_goal), aperture)
        assert carried is not None
        return tool_piece_query(turned, carried, (z, d0), (z, d_goal), index - ROBOT_PARTS)

    def extension(z: float) -> tuple[list[tuple[Query, frozenset[str]]], list[int]]:
        """The volumes at height z, each with what it ignores, and each one's ``volume`` index."""
        out = [(q, exclude) for q in robot_queries(turned, (z, d0), (z, d_goal), aperture_m=aperture)]
        ids = list(range(ROBOT_PARTS))
        for index in range(ROBOT_PARTS, ROBOT_PARTS + pieces):
            if (tool := volume(z, index)) is not None:
                out.append((tool, tool_exclude))
                ids.append(index)
        return out, ids

    def last_blocked(k: int, query: Query, index: int, part: int) -> int:
        """The last level index the pair (volume ``index``, part), touching at level k, still touches at."""
        if not collision_world.convex[part]:
            return k
        lo, hi = k, len(levels)
        bottom = float(query.lo[2]) - levels[k]
        top = hi - 1
        if top > k and bottom + levels[top] <= collision_world.top_of(part) + 1e-9 and (
                (moved := volume(levels[top], index)) is not None and collision_world.touches(moved, part)):
            return top  # touching at both ends of the interval: at every height between
        while hi - lo > 1:  # past where the volume's bottom clears the part's top nothing touches
            mid = (lo + hi) // 2
            if bottom + levels[mid] > collision_world.top_of(part) + 1e-9:
                hi = mid
            elif (moved := volume(levels[mid], index)) is not None and collision_world.touches(moved, part):
                lo = mid
            else:
                hi = mid
        return lo

    k = 0
    while k < len(levels):
        z_clear = levels[k]
        volumes, ids = extension(z_clear)
        pairs = collision_world.contacts(volumes)
        if pairs:
            first_hit = first_hit or min(collision_world.names[part] for _, part in pairs)
            k = 1 + max(last_blocked(k, volumes[index][0], ids[index], part) for index, part in pairs)
            continue
        if rise_base is None:
            hit = segment_hit(collision_world, turned, (z0, d0), (z_clear, d0), carried, exclude)
        else:
            hit = rise_hits.get(z_clear, "?")
            if hit == "?":
                hit = rise_hits[z_clear] = segment_hit(
                    collision_world, rise_base, (z0, d0), (z_clear, d0), carried, exclude
                )
        if hit is None:
            return z_clear
        first_hit = first_hit or hit
        if z_clear >= z0 - 1e-9:
            break
        k += 1
    return ArmResult(False, [], f"no lift height up to {st.LIFT_MAX_M} m lets the arm extend without hitting "
                     f"{first_hit}", turned.theta, "arm_collision", first_hit)


def lift_levels(z_goal: float) -> list[float]:
    """The heights the lift search tries: the goal's, then every Z_STEP_M up to the lift's top."""
    levels = [z_goal]
    while (z := round(levels[-1] + Z_STEP_M, 6)) <= st.LIFT_MAX_M + 1e-9:
        levels.append(z)
    return [] if levels[0] > st.LIFT_MAX_M + 1e-9 else levels


BLOCKED_DEPTH_M = 1e-3
"""How far inside a box obstacle extension_blocked wants a point of the held tool's sweep, every way."""


def solid_vertices(carried: Carried) -> np.ndarray:
    """The vertices (N, 3) of the held object's pieces that have a volume (each sweeps a hull; a flat or
    thinner piece may have none), for extension_blocked."""
    solid = [piece for piece in carried.pieces()
             if len(piece) >= 4 and np.linalg.matrix_rank(piece - piece.mean(axis=0), tol=1e-6) == 3]
    return np.vstack(solid) if solid else np.zeros((0, 3))


def extension_blocked(
    world: CollisionWorld, x: float, y: float, goals: list[tuple[float, float, float]],
    start_arm: tuple[float, float], vertices_m: np.ndarray, skip: frozenset[str],
) -> np.ndarray:
    """For each goal configuration (heading, lift, extension) from base position (x, y): whether clear_height
    surely finds no height for a held object with these solid_vertices. A sufficient test without FCL, made
    for all of a base pose's aims at once (numpy's cost is per call: one aim at a time cost as much as the
    search it stands in for).

    At every height z the search tries, each held piece sweeps the hull of itself at the start extension and
    at the goal's, at z: the hull at the goal's height raised by z - z_goal. It holds the segment from each
    vertex of the piece at the start to the same vertex at the goal. If one such segment runs through an
    upright box obstacle (not in ``skip``: the extension's own exclusions and the held object) with a point
    BLOCKED_DEPTH_M inside its footprint at a height that stays that far inside the box's bottom and top
    for every z, every height's extension overlaps the box: FCL finds the pair, and no height is clear.
    Corpus seed 1011: a cup that cannot rise above the rim of the container it is to go in, at 612 base
    poses, each with two dozen aims over the opening.
    """
    out = np.zeros(len(goals), dtype=bool)
    boxes = world.upright
    tops = [lift_levels(z) for _, z, _ in goals]
    todo = [n for n, levels in enumerate(tops) if levels]
    if not todo or len(boxes.part) == 0 or len(vertices_m) == 0:
        return out
    theta = np.array([goals[n][0] for n in todo])[:, None]
    z_goal = np.array([goals[n][1] for n in todo])[:, None]
    dd = np.array([goals[n][2] for n in todo])[:, None] - start_arm[1]
    rise = np.array([tops[n][-1] - tops[n][0] for n in todo])[:, None]
    c, s = np.cos(theta), np.sin(theta)
    grip = st.gripper_in_base(0.0, start_arm[1])
    vx, vy = vertices_m[None, :, 0] + grip[0], vertices_m[None, :, 1] + grip[1]
    ax, ay = x + c * vx - s * vy, y + s * vx + c * vy  # (aims, vertices): each vertex at the start extension
    az = z_goal + grip[2] + vertices_m[None, :, 2]
    qx, qy = s * dd, -c * dd  # (aims, 1): the extension, along the base's -y
    lo, hi = world.bounds(boxes.part)
    near = np.flatnonzero(
        (lo[:, 0] <= max(ax.max(), (ax + qx).max())) & (hi[:, 0] >= min(ax.min(), (ax + qx).min()))
        & (lo[:, 1] <= max(ay.max(), (ay + qy).max())) & (hi[:, 1] >= min(ay.min(), (ay + qy).min()))
        & (lo[:, 2] <= (az + rise).max()) & (hi[:, 2] >= az.min()))
    near = [k for k in near if world.names[boxes.part[k]] not in skip]
    if not near:
        return out
    k = np.array(near)
    bc, bs = boxes.cos[k][:, None, None], boxes.sin[k][:, None, None]  # (boxes, 1, 1)
    rx, ry = ax[None] - boxes.centre[k, 0][:, None, None], ay[None] - boxes.centre[k, 1][:, None, None]
    # the start points and the steps in each box's frame: (boxes, aims, vertices)
    px, py = bc * rx + bs * ry, -bs * rx + bc * ry
    sx, sy = bc * qx[None] + bs * qy[None], -bs * qx[None] + bc * qy[None]
    half_x = boxes.half[k, 0][:, None, None] - BLOCKED_DEPTH_M
    half_y = boxes.half[k, 1][:, None, None] - BLOCKED_DEPTH_M
    t0, t1 = np.zeros(px.shape), np.ones(px.shape)
    for p, q, half in ((px, sx, half_x), (py, sy, half_y)):  # Liang-Barsky against the footprint shrunk
        q = np.broadcast_to(q, p.shape)
        moving = np.abs(q) > 1e-12
        with np.errstate(divide="ignore", invalid="ignore", over="ignore"):  # where(moving) keeps the finite
            ta, tb = np.where(moving, (-half - p) / q, -np.inf), np.where(moving, (half - p) / q, np.inf)
        t0 = np.maximum(t0, np.minimum(ta, tb))
        t1 = np.where(~moving & (np.abs(p) > half), -1.0, np.minimum(t1, np.maximum(ta, tb)))
    # the segments are level (the extension moves the arm horizontally): inside the box's height at every
    # level the search tries
    bottom = boxes.z[k, 0][:, None, None] + BLOCKED_DEPTH_M
    top = boxes.z[k, 1][:, None, None] - BLOCKED_DEPTH_M
    deep = (t1 - t0 > 1e-9) & (half_x > 0) & (half_y > 0) & (az[None] >= bottom) & ((az + rise)[None] <= top)
    out[todo] = deep.any(axis=(0, 2))
    return out


def retract_waypoints(
    base: BaseState,
    start_arm: tuple[float, float],
    collision_world: CollisionWorld,
    *,
    carried: Carried | None = None,
    exclude: frozenset[str] = frozenset(),
    min_rise_m: float = 0.0,
    rise_exclude: frozenset[str] = frozenset(),
    unchecked_rise_m: float = 0.0,
    rise_tip_only: str | None = None,
) -> ArmResult:
    """Rise (at least ``min_rise_m``) and retract to RETRACTED_EXTENSION_M without collision.

    rise_exclude: obstacles ignored while rising only (a just-released object the fingers
    slide up along); unchecked_rise_m: the start of the rise not checked (lift-off);
    rise_tip_only: the container the held tool's tip is in, entered by the tip only.
    """
    z0, d0 = start_arm
    d_safe = st.RETRACTED_EXTENSION_M
    if d0 <= d_safe + 1e-9 and min_rise_m <= 0.0:
        return ArmResult(True, [], "", base.theta)
    z_r = round(z0 + min_rise_m, 6)
    if z_r > st.LIFT_MAX_M + 1e-9:
        return ArmResult(
            False, [], f"cannot rise {min_rise_m:.2f} m above lift {z0:.2f} m", base.theta, "joint_limit"
        )
    first_hit = ""
    rise_from = (min(z0 + unchecked_rise_m, z_r), d0)
    unbloated = margin_contacts(collision_world, base, rise_from, exclude | rise_exclude, aperture_of(carried))
    while z_r <= st.LIFT_MAX_M + 1e-9:
        hit = segment_hit(collision_world, base, (z_r, d0), (z_r, d_safe), carried, exclude) or segment_hit(
            collision_world,
            base,
            rise_from,
            (z_r, d0),
            carried,
            exclude | rise_exclude,
            tip_only=rise_tip_only,
            unbloated=unbloated,
        )
        if hit is None:
            return ArmResult(True, _dedupe([(z_r, d0), (z_r, d_safe)], (z0, d0)), "", base.theta)
        first_hit = first_hit or hit
        z_r = round(z_r + Z_STEP_M, 6)
    return ArmResult(
        False,
        [],
        f"no lift height lets the arm retract without hitting {first_hit}",
        base.theta,
        "arm_collision",
        first_hit,
    )
