"""A reference for the drive: a lattice search of base poses, slow and simple, for the steps the
motion planner rejected because every base path it tried hit something.

The planner drives along the shortest paths of a visibility roadmap, turning in place the short
way, with a few detours and raised heights. It may miss a route that works: one that turns the
other way round, leaves a corner wider, or makes a three-point manoeuvre. This module does not
follow a roadmap. From where the robot stands (after the retract before driving, which the planner
checks), it searches every pose of a lattice, LATTICE_M apart in x and y and sixteen headings
(the directions of the lattice's neighbours), by breadth-first search: turning in place by one
heading, either way, checked at steps small enough that the arm's farthest point moves at most
the drive model's TURN_ARC_M; driving forward to the neighbour it faces, checked as the swept
volume, with the base's centre kept in the free space the planner uses. Each height of the tucked
arm is searched, from the one it retracted at up to the top (DRIVE_HEIGHT_STEP_M apart), the rise
there checked where the robot stands. A lattice position is a goal when the exhaustive reference
(:mod:`tests.reference.exhaustive`) finds a clear end configuration there, approached from that
drive height, and the last turn to its heading is clear.

A route found is then replayed, as a trajectory, by the independent box checker
(tests/motion/checker.py): only a route that checker passes counts as a false "infeasible". So
"confirmed" means no lattice route exists, at this lattice's resolution, in the planner's collision
model; "false_infeasible" means a route exists that two models pass.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from dataclasses import dataclass

import numpy as np
import shapely

from services.kernel import messages as m
from services.kernel import stretch as st
from services.motion.arm import robot_queries, segment_hit, tool_queries
from services.motion.drive import TURN_ARC_M, TURN_STEP_RAD, _static_hit
from services.motion.navigation import pre_retract
from services.motion.roadmap import reachable_region
from tests.motion.checker import check_reply
from tests.reference.exhaustive import Problem, Witness, aims, candidates, clear_at, problem_of

LATTICE_M = 0.04
"""Spacing of the lattice's positions."""
DRIVE_HEIGHT_STEP_M = 0.05
"""Spacing of the tucked arm's drive heights searched."""
NEIGHBOURS = ((1, 0), (2, 1), (1, 1), (1, 2), (0, 1), (-1, 2), (-1, 1), (-2, 1),
              (-1, 0), (-2, -1), (-1, -1), (-1, -2), (0, -1), (1, -2), (1, -1), (2, -1))
"""The lattice moves, counter-clockwise; heading k faces NEIGHBOURS[k]."""
HEADINGS = tuple(math.atan2(dj, di) for di, dj in NEIGHBOURS)


@dataclass(frozen=True)
class Route:
    """A drive the reference found: the tucked arm's height, the base waypoints, the end configuration."""

    drive_m: float
    base: list[tuple[float, float, float]]
    witness: Witness


class Lattice:
    """The lattice around the start, the free space, and the checks of its moves at one drive height."""

    def __init__(self, problem: Problem, start: m.BaseState, arm: tuple[float, float]) -> None:
        self.problem, self.start, self.arm = problem, start, arm
        snap = problem.snap
        self.world = snap.derived.collision
        self.region = reachable_region(snap.derived.free_space, (start.x, start.y))
        shapely.prepare(self.region)
        self.skip = problem.exclude
        self.turn_step = min(TURN_STEP_RAD, TURN_ARC_M / _reach_m(problem, arm))
        self.disc = _turn_disc(problem, arm)
        self.open: dict[tuple[float, float], bool] = {}

    def _in_the_open(self, x: float, y: float) -> bool:
        """Whether no obstacle's bounding box comes near the disc the tucked arm turns in at (x, y): every
        heading there is clear (each pose's volumes lie inside that box, so the per-pose checks' broad phase
        finds nothing), and a turn need not be checked pose by pose. Most of the lattice is such floor."""
        if (x, y) not in self.open:
            radius, z_lo, z_hi = self.disc
            self.open[(x, y)] = not self.world.any_near(np.array([x - radius, y - radius, z_lo]),
                                                        np.array([x + radius, y + radius, z_hi]), self.skip)
        return self.open[(x, y)]

    def xy(self, i: int, j: int) -> tuple[float, float]:
        return self.start.x + i * LATTICE_M, self.start.y + j * LATTICE_M

    def _turn_clear(self, x: float, y: float, a: float, b: float) -> bool:
        """Turning in place from heading a by the signed angle b - a (not wrapped) touches nothing."""
        if self._in_the_open(x, y):
            return True
        n = max(1, math.ceil(abs(b - a) / self.turn_step))
        return all(_static_hit(self.world, m.BaseState(x, y, a + (b - a) * k / n), self.arm,
                               self.problem.carried, self.skip) is None for k in range(n + 1))

    def turn_clear(self, i: int, j: int, k: int, sign: int) -> bool:
        """From heading k to its neighbour the ``sign`` way (+1 counter-clockwise)."""
        a = HEADINGS[k]
        b = HEADINGS[(k + sign) % 16]
        delta = math.atan2(math.sin(b - a), math.cos(b - a))
        return self._turn_clear(*self.xy(i, j), a, a + delta)

    def drive_clear(self, i: int, j: int, k: int) -> bool:
        """Driving forward from (i, j) facing heading k to the neighbour there."""
        di, dj = NEIGHBOURS[k]
        (x0, y0), (x1, y1) = self.xy(i, j), self.xy(i + di, j + dj)
        if not self.region.covers(shapely.LineString([(x0, y0), (x1, y1)])):
            return False
        length = math.hypot(x1 - x0, y1 - y0)
        return _static_hit(self.world, m.BaseState(x0, y0, HEADINGS[k]), self.arm, self.problem.carried,
                           self.skip, forward_m=length) is None


def _reach_m(problem: Problem, arm: tuple[float, float]) -> float:
    """The farthest point of the tucked arm (and held tool) from the base centre, for the turn steps."""
    aperture = problem.carried.aperture_m if problem.carried is not None else st.GRIPPER_MAX_M
    reach = st.gripper_reach_m(aperture, arm[1])
    if problem.carried is not None:
        verts = problem.carried.vertices_m[:, :2] + st.gripper_in_base(*arm)[:2]
        reach = max(reach, float(np.max(np.hypot(verts[:, 0], verts[:, 1]))))
    return max(reach, 1e-3)


def _turn_disc(problem: Problem, arm: tuple[float, float]) -> tuple[float, float, float]:
    """(radius, z_lo, z_hi): the tucked arm's and the held tool's volumes (as _static_hit checks them, at
    heading 0 about the origin) lie within this radius of the base centre at any heading, between these
    heights: the farthest corner of their bounding boxes."""
    base = m.BaseState(0.0, 0.0, 0.0)
    carried = problem.carried
    aperture = carried.aperture_m if carried is not None else st.GRIPPER_MAX_M
    queries = robot_queries(base, arm, arm, aperture_m=aperture)
    if carried is not None:
        queries += tool_queries(base, carried, arm, arm)
    corners = [math.hypot(x, y) for q in queries for x in (q.lo[0], q.hi[0]) for y in (q.lo[1], q.hi[1])]
    return max(corners), min(float(q.lo[2]) for q in queries), max(float(q.hi[2]) for q in queries)


def goal_aims(problem: Problem, start: m.BaseState) -> dict[tuple[int, int], list[np.ndarray]]:
    """The aims each lattice position may reach: those whose end configuration there is within the
    joints' limits and not surely colliding (exhaustive.candidates; it does not depend on the drive)."""
    out: dict[tuple[int, int], list[np.ndarray]] = {}
    for aim in aims(problem):
        for x, y in candidates(problem, aim, origin=(start.x, start.y), spacing=LATTICE_M):
            out.setdefault((round((x - start.x) / LATTICE_M), round((y - start.y) / LATTICE_M)), []).append(aim)
    return out


class Goals:
    """Which lattice positions have a clear end configuration (exhaustive.clear_at, approached from the
    drive height), worked out when the search first gets there."""

    def __init__(self, problem: Problem, lattice: Lattice,
                 by_position: dict[tuple[int, int], list[np.ndarray]]) -> None:
        self.problem, self.lattice, self.by_position = problem, lattice, by_position
        self.found: dict[tuple[int, int], Witness | None] = {}

    def at(self, i: int, j: int) -> Witness | None:
        if (i, j) not in self.found:
            x, y = self.lattice.xy(i, j)
            self.found[(i, j)] = next((w for aim in self.by_position.get((i, j), [])
                                       if (w := clear_at(self.problem, x, y, aim)) is not None), None)
        return self.found[(i, j)]


def search(problem: Problem, start: m.BaseState, arm: tuple[float, float],
           by_position: dict[tuple[int, int], list[np.ndarray]]) -> Route | None:
    """Breadth-first search of the lattice at one drive height, to a goal position; its route or None."""
    if not by_position:
        return None
    lattice = Lattice(problem, start, arm)
    goals = Goals(problem, lattice, by_position)
    # the start's heading is not a lattice heading: turn to the nearest one either way
    ccw = min(range(16), key=lambda k: _ccw(start.theta, HEADINGS[k]))
    cw = min(range(16), key=lambda k: _ccw(HEADINGS[k], start.theta))
    parent: dict[tuple[int, int, int], tuple[int, int, int] | None] = {}
    for k, target in ((ccw, start.theta + _ccw(start.theta, HEADINGS[ccw])),
                      (cw, start.theta - _ccw(HEADINGS[cw], start.theta))):
        if (0, 0, k) not in parent and lattice._turn_clear(start.x, start.y, start.theta, target):
            parent[(0, 0, k)] = None
    queue = deque(parent)
    while queue:
        state = queue.popleft()
        i, j, k = state
        witness = goals.at(i, j) if (i, j) in by_position else None
        if witness is not None and _final_turn_clear(lattice, i, j, k, witness.theta):
            return Route(arm[0], _waypoints(start, state, parent, lattice, witness), witness)
        di, dj = NEIGHBOURS[k]
        moves = (((i, j, (k + 1) % 16), "ccw"), ((i, j, (k + 15) % 16), "cw"), ((i + di, j + dj, k), "drive"))
        for nxt, move in moves:
            if nxt in parent:
                continue
            if move == "drive":
                clear = lattice.drive_clear(i, j, k)
            else:
                clear = lattice.turn_clear(i, j, k, +1 if move == "ccw" else -1)
            if clear:
                parent[nxt] = state
                queue.append(nxt)
    return None


def _ccw(a: float, b: float) -> float:
    """The counter-clockwise angle from a to b, in [0, 2 pi)."""
    return (b - a) % (2 * math.pi)


def _final_turn_clear(lattice: Lattice, i: int, j: int, k: int, theta: float) -> bool:
    """The short turn from heading k to the end configuration's heading (the controller turns the short
    way at the last waypoint) is clear."""
    a = HEADINGS[k]
    return lattice._turn_clear(*lattice.xy(i, j), a, a + math.atan2(math.sin(theta - a), math.cos(theta - a)))


def _waypoints(start: m.BaseState, end: tuple[int, int, int], parent: dict, lattice: Lattice,
               witness: Witness) -> list[tuple[float, float, float]]:
    """The route as trajectory base waypoints: the start, then every lattice pose of the route (a turn in
    place by one lattice heading is a waypoint where the base stands, which the controller turns to the
    short way, as searched), then the end configuration's heading."""
    chain = []
    state: tuple[int, int, int] | None = end
    while state is not None:
        chain.append(state)
        state = parent[state]
    chain.reverse()
    out = [(start.x, start.y, start.theta)]
    for i, j, k in chain:  # a turn in place is a waypoint where the base stands, with the new heading
        out.append((*lattice.xy(i, j), HEADINGS[k]))
    out.append((witness.x, witness.y, witness.theta))
    return out


def drive_heights(problem: Problem, start: m.BaseState, arm: tuple[float, float]) -> list[float]:
    """The tucked arm's heights to search: where it is, then every DRIVE_HEIGHT_STEP_M up to the top,
    those whose rise where the robot stands is clear."""
    z0 = arm[0]
    ups = np.arange(z0 + DRIVE_HEIGHT_STEP_M, st.LIFT_MAX_M, DRIVE_HEIGHT_STEP_M).tolist() + [st.LIFT_MAX_M]
    out = [z0]
    for z in ups:
        if segment_hit(problem.snap.derived.collision, start, arm, (z, arm[1]), problem.carried,
                       problem.exclude) is None:
            out.append(float(z))
    return out


def find_route(request: m.MotionRequest) -> Route | None:
    """A lattice route to a clear end configuration for the step of ``request``, checked by the independent
    box checker, or None when the lattice has none (at any drive height)."""
    problem = problem_of(request)
    if problem is None:
        return None
    snap = problem.snap
    pre = pre_retract(snap, problem.carried, problem.exclude)
    arm0 = pre.waypoints[-1] if pre.waypoints else snap.arm
    start = snap.base
    by_position = goal_aims(problem, start)
    for z in drive_heights(problem, start, arm0):
        arm = (z, arm0[1])
        at_height = dataclasses.replace(problem, travel_m=z)
        route = search(at_height, start, arm, by_position)
        if route is None:
            continue
        pre_arm = [*pre.waypoints, arm] if z != arm0[0] else list(pre.waypoints)
        if not check_reply(route_reply(request, route, pre_arm)):
            return route
    return None


def route_reply(request: m.MotionRequest, route: Route, pre_arm: list[tuple[float, float]]) -> m.MotionReply:
    """The route as a feasible reply (drive, then the plain approach: rise, extend, lower) for the checker."""
    w = route.witness
    arm = [(w.approach_m, pre_arm[-1][1] if pre_arm else request.world.arm.extension_m),
           (w.approach_m, w.extension_m), (w.lift_m, w.extension_m)]
    trajectory = m.Trajectory(base=route.base, arm=arm, pre_arm=pre_arm)
    return m.MotionReply(request_id=request.request_id, step=request.step, feasible=True, trajectory=trajectory,
                         end_robot=m.BaseState(w.x, w.y, w.theta),
                         end_arm=m.ArmState(lift_m=w.lift_m, extension_m=w.extension_m,
                                            gripper_m=request.world.arm.gripper_m),
                         request=request)
