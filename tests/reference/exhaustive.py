"""A reference for what is feasible: dense, exhaustive, slow and simple.

The motion planner samples base poses, tries a few aims and a lattice; it may miss a pose
that works and call a step infeasible. This module does not sample: for a step the planner
rejected it walks every base position of a 2 cm grid around the target (within the arm's
reach, on the floor the robot can drive to), every aim of the target (the point; for a
container every point of its open volume on a 2 cm grid), solves the heading, lift and
extension that put the end effector there (the Stretch's kinematics are a closed form),
and checks, in the same FCL collision world, the end configuration and the plain approach
to it: retracted at the travel height, raised to some lift height at 1 cm steps up to the
top, extended, lowered. If any combination is clear, the step was feasible ("false
infeasible"); if none is, the verdict is confirmed.

For a motion the planner returned, :func:`false_feasible` replays it with the independent
box checker of tests/motion/checker.py (5 mm steps, separating axes, no FCL, no bloat).

The drive to the base pose is judged by tests/reference/drive.py (a step whose only failure is
the drive) and letting go by tests/reference/release.py. Not modelled: "no base path" (stage
base_path), grip/do/cease (they do not search: they hold still where the previous step ended) and push;
those are reported as "unchecked".
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import shapely

from services.kernel import messages as m
from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible
from services.motion.arm import ArmResult, Carried, goal_joints, headings, reach_range_m, segment_hit
from services.motion.roadmap import reachable_region
from services.motion.snapshot import Snapshot
from services.motion.target import Target, above_target, tip_target
from services.motion.world_model import derive_world
from tests.motion.checker import check_reply, slabs

GRID_M = 0.02
"""Spacing of the base positions and of the aims across a container's volume."""
LIFT_STEP_M = 0.01
"""Spacing of the approach heights tried."""


@dataclass(frozen=True)
class Witness:
    """A configuration the reference found clear: base (x, y, theta), lift, extension, approach height."""

    x: float
    y: float
    theta: float
    lift_m: float
    extension_m: float
    approach_m: float
    aim: tuple[float, float, float]


@dataclass
class Problem:
    """One search: what must reach where, what may be touched, from where the arm starts."""

    snap: Snapshot
    target: Target
    case: str  # "reach", "above" or "place"
    carried: Carried | None
    exclude: frozenset[str]
    travel_m: float

    @property
    def tip(self) -> np.ndarray:
        return self.carried.tip_m if self.carried else np.zeros(3)


def problem_of(request: m.MotionRequest) -> Problem | None:
    """The search a gofromto or move asks for (None for the steps that do not search)."""
    derived = derive_world(request.world)
    snap = Snapshot(request, derived)
    step = request.step
    kind = step.kind
    if kind == "gofromto":
        geom = snap.geom(step.args[2])
        k = snap.loc(geom, step.args[3])
        if geom.is_container and not snap.can_carry(geom.name):
            target, case = above_target(geom, k), "above"
        else:
            target, case = Target(geom.name, snap.grasp_point(geom, k)), "reach"
    elif kind == "move":
        geom = snap.geom(step.args[2])
        target, case = tip_target(geom, snap.loc(geom, step.args[3])), "place"
    else:
        return None
    carried = snap.carried()
    exclude = frozenset({carried.name}) if carried else frozenset()
    travel = max(request.world.arm.lift_m, 0.0)
    return Problem(snap, target, case, carried, exclude, travel)


def aims(problem: Problem) -> list[np.ndarray]:
    """Every aim of the target: the point, or a container's volume on a GRID_M grid (all depths)."""
    region = problem.target.region
    if region is None:
        return [problem.target.preferred]
    depths = [region.z[1], *np.arange(region.z[1] - GRID_M, region.z[0] - 1e-9, -GRID_M).tolist()]
    out = [problem.target.preferred]
    for z in depths:  # shallowest first: a clear configuration is found sooner (all are tried anyway)
        out.extend(region.layer(z, GRID_M))
    return out


def base_grid(problem: Problem, aim: np.ndarray, origin: tuple[float, float] = (0.0, 0.0),
              spacing: float = GRID_M) -> np.ndarray:
    """Base positions (N, 2) on the grid (``spacing`` apart through ``origin``) within the arm's reach of
    ``aim``, on drivable floor."""
    snap = problem.snap
    lo, hi = reach_range_m(problem.tip)
    ox, oy = origin
    xs = ox + np.arange(math.floor((aim[0] - hi - ox) / spacing), math.ceil((aim[0] + hi - ox) / spacing) + 1) * spacing
    ys = oy + np.arange(math.floor((aim[1] - hi - oy) / spacing), math.ceil((aim[1] + hi - oy) / spacing) + 1) * spacing
    grid = np.array(np.meshgrid(xs, ys, indexing="ij")).reshape(2, -1).T
    dist = np.hypot(grid[:, 0] - aim[0], grid[:, 1] - aim[1])
    grid = grid[(dist >= lo - 1e-9) & (dist <= hi + 1e-9)]
    floor = reachable_region(snap.derived.free_space, (snap.base.x, snap.base.y))
    if floor.is_empty or len(grid) == 0:
        return np.zeros((0, 2))
    shapely.prepare(floor)
    return grid[shapely.contains_xy(floor, grid[:, 0], grid[:, 1])]


def _end_exempt(problem: Problem) -> tuple[frozenset[str], str | None]:
    """What the final lowering may touch: the object between the fingers (reach), the destination
    entered by the tip only (place), nothing (above)."""
    name = problem.target.name
    if problem.case == "reach":
        return problem.exclude | {name}, None
    return problem.exclude, name if problem.case == "place" else None


def clear_at(problem: Problem, x: float, y: float, aim: np.ndarray) -> Witness | None:
    """The configuration putting the end effector on ``aim`` from base (x, y), if it and an approach are clear."""
    goal = goal_joints(m.BaseState(x, y, 0.0), problem.tip, aim)
    if isinstance(goal, ArmResult):  # a joint out of its range
        return None
    theta, z, d = goal
    base = m.BaseState(x, y, theta)
    world, carried = problem.snap.derived.collision, problem.carried
    end_exclude, tip_only = _end_exempt(problem)
    if segment_hit(world, base, (z, d), (z, d), carried, end_exclude, tip_only) is not None:
        return None
    heights = np.arange(z, st.LIFT_MAX_M + 1e-9, LIFT_STEP_M)
    for z_up in heights:
        z_up = float(z_up)
        if segment_hit(world, base, (problem.travel_m, 0.0), (z_up, 0.0), carried, problem.exclude) is not None:
            continue
        if segment_hit(world, base, (z_up, 0.0), (z_up, d), carried, problem.exclude) is not None:
            continue
        if segment_hit(world, base, (z_up, d), (z, d), carried, end_exclude, tip_only) is None:
            return Witness(x, y, theta, z, d, z_up, (float(aim[0]), float(aim[1]), float(aim[2])))
    return None


def _solids(problem: Problem) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """The solid boxes the bare arm must not touch at the end (centre, yaw, half sizes), upright ones
    only (a tilted box is left to FCL): the checker's slabs, without the exempt objects."""
    world = problem.snap.request.world
    exempt = problem.exclude | ({problem.target.name} if problem.case == "reach" else set())
    out = []
    for obj in world.scene.objects:
        if obj.name in exempt:
            continue
        for part in slabs(world.scene, world, obj.name):
            if abs(part.axes[2, 2] - 1.0) < 1e-9:
                out.append((part.centre, math.atan2(part.axes[1, 0], part.axes[0, 0]), part.half))
    return out


ARM_BOXES = (  # base-frame x range, y range as (far offset, near offset) from the extension, z offsets
    (st.GRIPPER_BOX_X_M, (st.GRIPPER_BOX_Y_M[1], st.GRIPPER_BOX_Y_M[0]), st.GRIPPER_BOX_Z_OFFSET_M),
    (st.ARM_TUBE_X_M, (st.ARM_TUBE_FRONT_Y_M, None), st.ARM_TUBE_Z_OFFSET_M),
)


def surely_hit(problem: Problem, xy: np.ndarray, theta: np.ndarray, z: float, d: np.ndarray) -> np.ndarray:
    """Configurations (vectorised) whose unbloated gripper box or arm tube overlaps a solid: they
    collide in any model, so FCL need not look at them (exact separating axes in the plane)."""
    hit = np.zeros(len(xy), dtype=bool)
    c, s_ = np.cos(theta), np.sin(theta)
    for (x0, x1), (far, near), (z0, z1) in ARM_BOXES:
        y_lo = -(far + d)
        y_hi = -(near + d) if near is not None else np.full_like(d, -st.ARM_TUBE_BACK_Y_M)
        bx, by = (x0 + x1) / 2, (y_lo + y_hi) / 2
        centre = np.stack([xy[:, 0] + c * bx - s_ * by, xy[:, 1] + s_ * bx + c * by], axis=1)
        half = np.stack([np.full_like(d, (x1 - x0) / 2), (y_hi - y_lo) / 2], axis=1)
        for o_centre, o_yaw, o_half in _solids(problem):
            if z + z1 <= o_centre[2] - o_half[2] or z + z0 >= o_centre[2] + o_half[2]:
                continue
            hit |= _overlap_2d(centre, theta, half, o_centre[:2], o_yaw, o_half[:2])
    return hit


def _overlap_2d(ca: np.ndarray, ta: np.ndarray, ha: np.ndarray, cb: np.ndarray, tb: float,
                hb: np.ndarray) -> np.ndarray:
    """Rectangles A (N of them) and one B overlap (touching is apart): separating axis test."""
    axes_a = [np.stack([np.cos(ta), np.sin(ta)], 1), np.stack([-np.sin(ta), np.cos(ta)], 1)]
    axes_b = [np.array([math.cos(tb), math.sin(tb)]), np.array([-math.sin(tb), math.cos(tb)])]
    t = cb[None, :] - ca
    apart = np.zeros(len(ca), dtype=bool)
    for axis in [*axes_a, *(np.broadcast_to(a, ca.shape) for a in axes_b)]:
        ra = ha[:, 0] * np.abs(np.sum(axes_a[0] * axis, 1)) + ha[:, 1] * np.abs(np.sum(axes_a[1] * axis, 1))
        rb = hb[0] * np.abs(axis @ axes_b[0]) + hb[1] * np.abs(axis @ axes_b[1])
        apart |= np.abs(np.sum(t * axis, 1)) >= ra + rb - 1e-9
    return ~apart


def candidates(problem: Problem, aim: np.ndarray, origin: tuple[float, float] = (0.0, 0.0),
               spacing: float = GRID_M) -> np.ndarray:
    """The grid's base positions (N, 2) from which the end configuration on ``aim`` is within the
    joints' limits and not surely colliding: the ones FCL is asked about."""
    grid = base_grid(problem, aim, origin, spacing)
    if len(grid) == 0:
        return grid
    tip = problem.tip
    ex = st.GRIPPER_OFFSET_X_M + float(tip[0])
    rho = np.hypot(aim[0] - grid[:, 0], aim[1] - grid[:, 1])
    with np.errstate(invalid="ignore"):
        d = float(tip[1]) - st.GRIPPER_RETRACTED_Y_M + np.sqrt(rho**2 - ex**2)
    z = float(aim[2]) - st.GRIPPER_Z_OFFSET_M - float(tip[2])
    ok = (d >= st.ARM_MIN_M - 1e-9) & (d <= st.ARM_MAX_M + 1e-9)
    if not st.LIFT_MIN_M - 1e-9 <= z <= st.LIFT_MAX_M + 1e-9 or not ok.any():
        return np.zeros((0, 2))
    grid, d = grid[ok], d[ok]
    theta = headings(grid, tip, aim)
    return grid[~surely_hit(problem, grid, theta, z, d)]


def find_configuration(request: m.MotionRequest) -> Witness | None:
    """A clear configuration for the step of ``request``, or None when the exhaustive search finds none."""
    problem = problem_of(request)
    if problem is None:
        return None
    for aim in aims(problem):
        for x, y in candidates(problem, aim):
            witness = clear_at(problem, float(x), float(y), aim)
            if witness is not None:
                return witness
    return None


def judge_infeasible(request: m.MotionRequest, stage: str) -> str:
    """The reference's word on a step the planner rejected at ``stage``: "confirmed" (nothing clear
    found), "false_infeasible" (a clear motion exists), "unchecked" (a failure it does not model).

    Reaching (gofromto, move): this module's exhaustive search; a drive failure (stage "drive"): the
    lattice search of tests/reference/drive.py; letting go (ungrip): every rise height, by the box
    checker (tests/reference/release.py).
    """
    from tests.reference.drive import find_route
    from tests.reference.release import find_release

    kind = request.step.kind
    try:
        if kind == "ungrip" and stage == "arm_collision":
            return "confirmed" if find_release(request) is None else "false_infeasible"
        if kind not in ("gofromto", "move") or stage == "base_path":
            return "unchecked"
        if stage == "drive":
            return "confirmed" if find_route(request) is None else "false_infeasible"
        witness = find_configuration(request)
    except StepInfeasible:  # the step names something the world does not have: nothing to reach
        return "confirmed"
    return "confirmed" if witness is None else "false_infeasible"


def false_feasible(reply: m.MotionReply) -> list[str]:
    """What is wrong with a motion the planner returned (empty: collision-free and within the limits)."""
    return check_reply(reply)
