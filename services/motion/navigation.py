"""Algorithm 1 of the paper, the navigation controller: where the base must go so the arm reaches a point.

    F = FINDFREESPACE(Env, Obj)
    reachable, w_arm = GENERATEARMWP(x_curr, EE_pose, x_goal, Obj)      # from where the robot is
    while not reachable:
        x_sample = SAMPLEPOSE(x_curr, F)                                # Gaussian around x_curr
        reachable, w_arm = GENERATEARMWP(x_sample, EE_pose, x_goal, Obj)
    w_base = VISIBILITYROADMAP.PLANNING(x_curr, x_sample, Obj)
    w = [w_base, w_arm]

:func:`navigate_and_reach` is that loop. Around it, what the real robot needs: the arm
is retracted (out of a container if the tool is in one) before the base moves; a
grasp of a long object must have its long side along the arm; a tool dipped into a
container aims anywhere in its open volume (:mod:`services.motion.target`): the
preferred point first, then further, nearer and shallower points; turning and driving
are checked with the arm tucked, and the tucked arm is raised if that clears an
obstacle; sampling runs in bounded rounds, and when they find nothing every base
position of a lattice around the target is tried (:mod:`services.motion.base_lattice`),
so a step is called infeasible only when no lattice pose works either; and then the
verdict names the failure seen most often, with its stage.

Stages of a failure that happens where the robot stands, before it goes anywhere:
"retract" (the arm cannot retract before driving) and "base_path" (no base path from
here to any pose that reaches the target).
"""

from __future__ import annotations

import math
from collections import Counter

import numpy as np
import shapely

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible
from services.kernel.messages import BaseState, Trajectory
from services.kernel.push import is_push_tool
from services.motion.arm import (
    ARM_CLEARANCE_M,
    LIFT_OFF_M,
    ArmResult,
    Carried,
    aperture_of,
    arm_axis,
    arm_waypoints,
    extension_blocked,
    goal_joints,
    headings,
    reach_range_m,
    retract_waypoints,
    segment_hit,
    solid_vertices,
)
from services.motion.base_lattice import lattice_positions
from services.motion.drive import DriveMemo, drive_route
from services.motion.roadmap import Roadmap, reachable_region, shortest_base_path, visibility_roadmap
from services.motion.sampling import sample_base_pose
from services.motion.snapshot import Motion, Snapshot
from services.motion.target import Target

MAX_SAMPLES = 60
"""Base poses given the full arm check per round (after the cheap rejections)."""
SAMPLE_ROUNDS = 3
"""Rounds of MAX_SAMPLES base poses before a step is called infeasible. In paper mode one
"infeasible" bans the step for the rest of the episode, so a pose that exists but is rare
(a tool tip lowered into a pot from a tool held at an odd angle: about 1 batch in 20 misses
it) deserves more than one unlucky draw. Feasible steps are unaffected: they return in the
first round that finds a pose, with the same seeded draws as before."""
FURTHER_AIMS_M = (0.02, 0.04)
"""Into a container, after the preferred point: this much further from the robot (the aims of
the shipped scenes' motions), then halfway and all the way to the region's side facing the robot."""
ESCAPE_AHEAD_M = (0.2, 0.4, 0.6)
"""When the tucked arm would hit something as the base turns where it stands, it may first drive
straight ahead this far (in the free space) and turn there."""
GRASP_ALIGN_TOL_RAD = math.radians(20.0)
"""An object longer than the gripper opens is grasped across its narrow side: its long axis
must run along the arm (the fingers close along base x) within this angle."""
REACH_MARGIN_M = 0.02
"""Slack on the reach annulus when prefiltering samples (the exact test follows)."""
DRIVE_RAISE_STEP_M = 0.05
"""If the tucked arm would hit something while the base turns or drives, the drive height is
raised in these steps (up to the lift's top) before the base pose is given up."""

Path = list[tuple[float, float, float]]


def navigate_and_reach(snap: Snapshot, target: Target, case: str) -> Motion:
    """Algorithm 1: the end effector to ``target``.

    case "reach": the open gripper to a grasp point (the target may be between the fingers);
    "above": the open gripper to a point above a container (touching nothing); "place": the
    held tool's tip to the target (the target container may be entered by the tip only).
    Tries the current base position first, then sampled ones, then the lattice; raises
    StepInfeasible with the most frequent failure when no base pose works.
    """
    search = BasePoseSearch(snap, target, case)
    motion = search.from_current() or search.from_samples() or search.from_lattice()
    if motion is None:
        raise search.verdict()
    return motion


class Tally:
    """Why base poses failed: counts by (stage, obstacle) and the first reason of each."""

    def __init__(self) -> None:
        self.counts: Counter[tuple[str, str]] = Counter()
        self.reasons: dict[tuple[str, str], str] = {}

    def note(self, stage: str, obstacle: str, reason: str) -> None:
        self.counts[(stage, obstacle)] += 1
        self.reasons.setdefault((stage, obstacle), reason)


class BasePoseSearch:
    """One run of Algorithm 1: the state the tries share (the retract before driving, the failures)."""

    def __init__(self, snap: Snapshot, target: Target, case: str) -> None:
        self.snap, self.target, self.case = snap, target, case
        self.goal = target.preferred
        self.carried = snap.carried()
        self.exclude = frozenset({self.carried.name}) if self.carried else frozenset()
        self.tip = self.carried.tip_m if self.carried else np.zeros(3)
        self._check_lift_range()
        self.pre = pre_retract(snap, self.carried, self.exclude)
        self.start_arm = self.pre.waypoints[-1] if self.pre.waypoints else snap.arm
        self.tally = Tally()
        self.rise_memo: dict[float, str | None] = {}
        self.detours: dict[str, Roadmap | None] = {}
        self.drive_memo: DriveMemo = {}
        self.rise_hits: dict[tuple[float, float], str | None] = {}
        target_geom = snap.derived.geoms.get(target.name)
        reach = case == "reach" and target_geom is not None
        self.long_axis = snap.grasp_axis(target_geom) if reach else None  # type: ignore[arg-type]
        self.goal_used = self.goal
        self.tried = 0
        self._solid: np.ndarray | None = None

    def _check_lift_range(self) -> None:
        """A target no lift height reaches (a ladle on a shelf above the lift's top) fails from anywhere."""
        region = self.target.region
        zs = [float(self.goal[2])] if region is None else [region.world_z(z) for z in region.z]
        lifts = [z - st.GRIPPER_Z_OFFSET_M - float(self.tip[2]) for z in zs]
        if all(lift > st.LIFT_MAX_M + 1e-9 for lift in lifts) or all(lift < st.LIFT_MIN_M - 1e-9 for lift in lifts):
            z_goal, lift = float(self.goal[2]), lifts[0]
            raise StepInfeasible(
                "joint_limit",
                f"{self.target.name}'s point at z={z_goal:.3f} m needs lift {lift:.3f} m "
                f"outside [{st.LIFT_MIN_M}, {st.LIFT_MAX_M}]",
                self.target.name,
            )

    # -- GENERATEARMWP from one base position ---------------------------------------------

    def aligned(self, xy: np.ndarray) -> np.ndarray:
        """Which base positions (N, 2) put a long object's long side along the arm."""
        if self.long_axis is None:
            return np.ones(len(xy), dtype=bool)
        theta = headings(xy, self.tip, self.goal)
        with np.errstate(invalid="ignore"):
            return np.abs(arm_axis(theta) @ self.long_axis) >= math.cos(GRASP_ALIGN_TOL_RAD)

    def aims(self, base: BaseState, wide: bool = False) -> list[np.ndarray]:
        """Where to aim from ``base``: the preferred point; into a container also points further from
        the robot, and (``wide``) nearer to it and the same at the region's shallowest depth."""
        region = self.target.region
        if region is None:
            return [self.goal]
        away = np.array([self.goal[0] - base.x, self.goal[1] - base.y, 0.0])
        away /= max(float(np.linalg.norm(away)), 1e-9)
        points = [self.goal] + [self.goal + s * away for s in FURTHER_AIMS_M]
        if wide:
            near = region.exit_along(self.goal, -away)
            points += [self.goal - near / 2 * away, self.goal - near * away]
        points = [p for p in points if region.contains(p)]
        if wide:
            points += [region.at_top(p) for p in points]
        out: list[np.ndarray] = []
        for p in points:  # np.allclose(p, q, atol=1e-4), without its overhead (a hot loop)
            if not any(bool(np.all(np.abs(p - q) <= 1e-4 + 1e-5 * np.abs(q))) for q in out):
                out.append(p)
        return out

    def reach_from(self, base: BaseState, rise_base: BaseState | None = None,
                   aims: list[np.ndarray] | None = None, clear_from: int | None = None) -> ArmResult:
        """GENERATEARMWP at ``base``, aim by aim until one works.

        aims None: the preferred point and the points further from the robot, the next one tried only
        while the gripper hits the target container (the first pass); else exactly ``aims``, all tried.
        clear_from: the aims from this index on have had their goal configuration found clear
        (``_clear_aims``), so GENERATEARMWP need not check it again.
        """
        if not self.aligned(np.array([[base.x, base.y]]))[0]:
            reason = f"{self.target.name}'s long side does not run along the arm from here"
            self.tally.note("reach", "", reason)
            return ArmResult(False, [], self.tally.reasons[("reach", "")], base.theta, "reach")
        first: ArmResult | None = None
        blocked: np.ndarray | None = None
        for index, aim_at in enumerate(aims if aims is not None else self.aims(base)):
            if first is not None and aims is not None:
                # only the first failure is tallied: of the others, only whether one works matters
                if blocked is None:
                    blocked = self._surely_fail(base, aims)
                if blocked[index]:
                    continue
            goal_clear = clear_from is not None and index >= clear_from
            res = self._arm(base, aim_at, self.start_arm, rise_base, goal_clear)
            if res.reachable:
                self.goal_used = aim_at
                return res
            first = first or res
            if aims is None and (res.stage != "arm_collision" or res.obstacle != self.target.name):
                break
        assert first is not None
        self.tally.note(first.stage, first.obstacle, first.reason)
        return first

    def _surely_fail(self, base: BaseState, aims: list[np.ndarray]) -> np.ndarray:
        """For each aim, whether GENERATEARMWP at ``base`` fails for sure, told cheaply: its goal is out of
        the joints' reach, or the held tool's extension over it is blocked at every height the lift search
        would try (arm.extension_blocked)."""
        out = np.zeros(len(aims), dtype=bool)
        if self.carried is None:
            return out
        goals: list[tuple[float, float, float]] = []
        index: list[int] = []
        for n, aim_at in enumerate(aims):
            goal = goal_joints(base, self.tip, aim_at)
            if isinstance(goal, ArmResult):
                out[n] = True
            else:
                goals.append(goal)
                index.append(n)
        if self._solid is None:
            self._solid = solid_vertices(self.carried)
        out[index] = extension_blocked(self.snap.derived.collision, base.x, base.y, goals, self.start_arm,
                                       self._solid, self.exclude | {self.carried.name})
        return out

    def _arm(self, base: BaseState, aim_at: np.ndarray, start_arm: tuple[float, float],
             rise_base: BaseState | None = None, goal_clear: bool = False) -> ArmResult:
        return arm_waypoints(
            base, self.tip, aim_at, self.snap.derived.collision, "place" if self.case == "place" else "reach",
            start_arm=start_arm, carried=self.carried, target=None if self.case == "above" else self.target.name,
            exclude=self.exclude, rise_base=rise_base, rise_memo=self.rise_memo if rise_base else None,
            goal_clear=goal_clear,
        )

    # -- driving there with the arm tucked --------------------------------------------------

    def drive_to(self, res: ArmResult, path: Path) -> Motion | None:
        """The motion along ``path`` then the arm's waypoints, if turning and driving are clear."""
        current = self.snap.base
        end_base = BaseState(*path[-1])
        pre_arm, arm = list(self.pre.waypoints), list(res.waypoints)
        drives = math.hypot(end_base.x - current.x, end_base.y - current.y) > 1e-9
        if drives and arm and abs(arm[0][1] - self.start_arm[1]) < 1e-9:
            pre_arm.append(arm.pop(0))  # the rise to the clear height happens before driving
        drive_arm = pre_arm[-1] if pre_arm else self.start_arm
        collision = self.snap.derived.collision
        route, hit = drive_route(collision, path, drive_arm, self.carried, self.exclude, self.drive_memo)
        if hit is not None and drives:
            raised = self._raised_drive(path, drive_arm[0], end_base)
            if raised is not None:
                pre_arm, arm, route = raised
                hit = None
        if hit is not None and drives:  # no height clears it: drive around it instead
            for other in (self._detour(hit, path), *self._escapes(path)):
                if other is None:
                    continue
                other_route, other_hit = drive_route(collision, other, drive_arm, self.carried, self.exclude,
                                                     self.drive_memo)
                if other_hit is None:
                    route, hit = other_route, None
                    break
        if hit is not None:
            self.tally.note("drive", hit, f"turning or driving with the arm tucked hits {hit}")
            return None
        end_arm = arm[-1] if arm else drive_arm
        return Motion(Trajectory(base=route, arm=arm, pre_arm=pre_arm), end_base, end_arm, self.snap.gripper_m,
                      self.snap.samples)

    def _detour(self, obstacle: str, path: Path) -> Path | None:
        """The base path with ``obstacle`` given a berth as wide as the tucked arm's (and held tool's)
        reach: the alley's clearance keeps the base's disc off it, not the arm sticking out to the
        right, which hits it where the shortest path hugs it. None if no such path exists."""
        if obstacle not in self.detours:
            geom = self.snap.derived.geoms.get(obstacle)
            self.detours[obstacle] = None
            if geom is not None:
                berth = geom.footprint().buffer(self.arm_reach_m(), join_style="mitre")
                free = self.snap.derived.free_space.difference(berth)
                if not free.is_empty:
                    self.detours[obstacle] = visibility_roadmap(free)
        roadmap = self.detours[obstacle]
        if roadmap is None:
            return None
        start, end = path[0], path[-1]
        free = roadmap.free_space
        if not free.covers(shapely.Point(end[0], end[1])):
            return None
        return shortest_base_path(start, end, roadmap)

    def _escapes(self, path: Path) -> list[Path | None]:
        """Paths that first drive straight ahead (no turn where the robot stands: the arm or the held
        tool sticking out would sweep the furniture next to it), then take the roadmap from there."""
        x, y, theta = path[0]
        free = self.snap.derived.free_space
        out: list[Path | None] = []
        for ahead in ESCAPE_AHEAD_M:
            px, py = x + ahead * math.cos(theta), y + ahead * math.sin(theta)
            if not free.covers(shapely.LineString([(x, y), (px, py)])):
                break
            rest = shortest_base_path((px, py, theta), path[-1], self.snap.derived.roadmap)
            out.append(None if rest is None else [(x, y, theta), *rest])
        return out

    def arm_reach_m(self) -> float:
        """How far from the base centre the tucked arm (and the held tool) reach, with the clearance."""
        reach = st.gripper_reach_m(aperture_of(self.carried))
        if self.carried is not None:
            grip = st.gripper_in_base(self.start_arm[0], self.start_arm[1])
            verts = self.carried.vertices_m[:, :2] + grip[:2]
            reach = max(reach, float(np.max(np.hypot(verts[:, 0], verts[:, 1]))))
        return reach + 2 * ARM_CLEARANCE_M

    def _raised_drive(self, path: Path, z_drive: float, end_base: BaseState
                      ) -> tuple[list[tuple[float, float]], list[tuple[float, float]], Path] | None:
        """(pre_arm, arm, route) with the tucked arm raised to a height where turning and driving are clear."""
        collision, current = self.snap.derived.collision, self.snap.base
        while z_drive < st.LIFT_MAX_M - 1e-9:
            z_drive = min(round(z_drive + DRIVE_RAISE_STEP_M, 6), st.LIFT_MAX_M)  # the top is tried too
            cfg = (z_drive, self.start_arm[1])
            if cfg not in self.rise_hits:  # the same rise where the robot stands, for every path tried
                self.rise_hits[cfg] = segment_hit(collision, current, self.start_arm, cfg, self.carried, self.exclude)
            if self.rise_hits[cfg]:
                continue
            route, hit = drive_route(collision, path, cfg, self.carried, self.exclude, self.drive_memo)
            if hit:
                continue
            lowered = self._arm(end_base, self.goal_used, cfg)
            if lowered.reachable:
                return [*self.pre.waypoints, cfg], list(lowered.waypoints), route
        return None

    # -- the loop of Algorithm 1 ------------------------------------------------------------

    def from_current(self) -> Motion | None:
        """Reach from where the base is (turning in place only)."""
        current = self.snap.base
        res = self.reach_from(current)
        if not res.reachable:
            return None
        return self.drive_to(res, [(current.x, current.y, current.theta), (current.x, current.y, res.theta)])

    def from_samples(self) -> Motion | None:
        """SAMPLEPOSE around the base, GENERATEARMWP there, VISIBILITYROADMAP to it; rounds until one works.

        Into a container the samples are tried twice: with the preferred point (and points further
        away), then, if none worked, with aims all over the container's opening.
        """
        snap, current = self.snap, self.snap.base
        region = reachable_region(snap.derived.free_space, (current.x, current.y))
        lo, hi = self.reach_band(spread=False)
        drawn: list[tuple[float, float]] = []
        for _ in range(SAMPLE_ROUNDS):
            candidates = sample_base_pose(
                (current.x, current.y), region, (float(self.goal[0]), float(self.goal[1])), snap.rng,
                MAX_SAMPLES, (lo, hi), accept=self.aligned,
            )
            self.tried += len(candidates)
            for cx, cy in candidates:
                drawn.append((float(cx), float(cy)))
                motion = self.from_position(float(cx), float(cy))
                if motion is not None:
                    return motion
            if len(candidates) < MAX_SAMPLES:
                break  # the region offered no more: another round would draw the same scarcity
        if self.target.region is None:
            return None
        for cx, cy in drawn:
            motion = self.from_position(cx, cy, self.aims(BaseState(cx, cy, current.theta), wide=True))
            if motion is not None:
                return motion
        return None

    def reach_band(self, spread: bool = True) -> tuple[float, float]:
        """Distances from the preferred point at which a base position may reach the target (spread:
        anywhere in a container's opening; else the preferred point, where sampling looks first)."""
        lo, hi = reach_range_m(self.tip)
        spread_m = self.target.region.radius_m() if spread and self.target.region is not None else 0.0
        return max(lo - REACH_MARGIN_M - spread_m, 0.0), hi + REACH_MARGIN_M + spread_m

    def from_lattice(self) -> Motion | None:
        """Every base position of the lattice around the target, nearest first, each with every aim
        (a container's whole opening at its shallowest depth): what sampling may have missed."""
        snap, current = self.snap, self.snap.base
        region = reachable_region(snap.derived.free_space, (current.x, current.y))
        positions = lattice_positions(region, self.goal, self.reach_band(), (current.x, current.y))
        positions = positions[self.aligned(positions)] if len(positions) else positions
        layer = None if self.target.region is None else self.target.region.layer(self.target.region.top_z())
        for x, y in positions:
            self.tried += 1
            aims, clear_from = self._clear_aims(BaseState(float(x), float(y), current.theta), layer)
            if not aims:
                continue
            motion = self.from_position(float(x), float(y), aims, clear_from)
            if motion is not None:
                return motion
        return None

    def _clear_aims(self, base: BaseState, layer: np.ndarray | None) -> tuple[list[np.ndarray], int]:
        """The aims from ``base`` whose end configuration is within the joints' ranges and touches
        nothing it may not (a cheap test before the lift search; the preferred point always stays),
        and the index from which on they are the layer's points this test found clear.

        The test is GENERATEARMWP's first check for a "place" or "above" and stricter than it for a
        "reach" (which also ignores the target): the lift search is told, and does not repeat it
        (half the checks of a lattice search that fails everywhere, corpus seed 1011's)."""
        if layer is None:
            return [self.goal], 1
        out = self.aims(base, wide=True)
        clear_from = len(out)
        tip_only = self.target.name if self.case == "place" else None
        for aim_at in layer:
            goal = goal_joints(base, self.tip, aim_at)
            if isinstance(goal, ArmResult):
                continue
            theta, z, d = goal
            if segment_hit(self.snap.derived.collision, BaseState(base.x, base.y, theta), (z, d), (z, d),
                           self.carried, self.exclude, tip_only=tip_only) is None:
                out.append(aim_at)
        return out, clear_from

    def from_position(self, x: float, y: float, aims: list[np.ndarray] | None = None,
                      clear_from: int | None = None) -> Motion | None:
        current = self.snap.base
        res = self.reach_from(BaseState(x, y, current.theta), rise_base=current, aims=aims, clear_from=clear_from)
        self.snap.samples.append((x, y, res.theta))
        if not res.reachable:
            return None
        path = shortest_base_path((current.x, current.y, current.theta), (x, y, res.theta),
                                  self.snap.derived.roadmap)
        if path is None:
            self.tally.note("base_path", "", "no base path from here to the poses that reach the target")
            return None
        return self.drive_to(res, path)

    def verdict(self) -> StepInfeasible:
        """Why no base pose worked: the failure seen most often (ties by stage, then obstacle)."""
        sampled = {k: v for k, v in self.tally.counts.items() if k[0] != "reach"}
        name = self.target.name
        if not sampled:
            lo, hi = reach_range_m(self.tip)
            return StepInfeasible(
                "base_pose",
                f"no free base pose within the arm's reach ({lo:.2f}-{hi:.2f} m) "
                f"of {name}'s point ({self.tried} candidates)",
                name,
            )
        (stage, obstacle), _ = sorted(sampled.items(), key=lambda kv: (-kv[1], kv[0]))[0]
        reason = self.tally.reasons[(stage, obstacle)]
        if stage == "base_path":
            return StepInfeasible("base_path", f"{reason} ({self.tried} candidates)", name)
        return StepInfeasible(stage, f"{reason} (from every one of {self.tried} base poses tried)", obstacle or name)


def pre_retract(snap: Snapshot, carried: Carried | None, exclude: frozenset[str]) -> ArmResult:
    """Raise/retract at the current pose before driving (out of a container the tip is in)."""
    if snap.arm[1] <= st.RETRACTED_EXTENSION_M + 1e-6:
        return ArmResult(True, [], "", snap.base.theta)
    # a push tool is lifted off what it touched (the object it pushed, measured a few mm into it), as a
    # grasped object is lifted off its support: the first LIFT_OFF_M of the rise is not checked
    lift_off = LIFT_OFF_M if carried is not None and is_push_tool(snap.geom(carried.name).obj) else 0.0
    res = retract_waypoints(snap.base, snap.arm, snap.derived.collision, carried=carried, exclude=exclude,
                            rise_tip_only=snap.container_of_tip(carried), min_rise_m=lift_off,
                            unchecked_rise_m=lift_off)
    if not res.reachable:
        raise StepInfeasible("retract", f"cannot retract before driving: {res.reason}", res.obstacle)
    return res
