"""The motion primitives of the paper's plan steps, and ``plan_motion``, the motion planner's one entry point.

``plan_motion(request)`` is pure: its reply depends only on the request (the world
snapshot and the seed). Each step form maps to one primitive:

- ``gofromto FROM fl TO tl``: drive (Alg. 1) so the open gripper reaches TO's point.
- ``grip OBJ loc``: close on OBJ (gripper already there), lift off, retract holding it.
- ``move HELD hl DEST dl``: retract, drive so the held tool's tip reaches DEST's point.
- ``do_A RECV rl SEND sl`` / ``cease_A SEND sl RECV rl``: hold while the tip is at the
  other object's point.
- ``ungrip OBJ``: open, rise off the object and retract.

Malformed steps and unknown names give an infeasible reply, never an exception.

What a trajectory means (the robot bridge executes it so): ``pre_arm`` [z, d] waypoints
first (rise/retract before driving); then ``base`` [x, y, theta]: the first is the
current pose, at each next one the base turns in place to face it and drives straight,
and at the last it turns to the last theta (the heading the arm needs); then
``gripper_m`` and ``arm`` [z, d] (gripper first when ``gripper_first``). Consecutive arm
waypoints differ in one joint only, and every segment was checked as a swept volume,
so any interpolation between two waypoints is collision-free.
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np
import shapely

from services.bus.messages import ArmState, BaseState, MotionReply, MotionRequest, Trajectory
from services.motion import stretch as st
from services.motion.arm import (
    ArmResult,
    Carried,
    arm_axis,
    arm_waypoints,
    headings,
    reach_range_m,
    retract_waypoints,
    segment_hit,
    tip_world,
)
from services.motion.drive import drive_hit
from services.motion.geometry import (
    ObjectGeometry,
    parse_location,
    target_point,
    tool_tip_local,
)
from services.motion.roadmap import reachable_region, shortest_base_path
from services.motion.sampling import sample_base_pose
from services.motion.world_model import DerivedWorld, WorldError, cached_world

MAX_SAMPLES = 60
"""Base poses given the full arm check per round (after the cheap rejections)."""
SAMPLE_ROUNDS = 3
"""Rounds of MAX_SAMPLES base poses before a step is called infeasible. In paper mode one
"infeasible" bans the step for the rest of the episode, so a pose that exists but is rare
(a tool tip lowered into a pot from a tool held at an odd angle: about 1 batch in 20 misses
it) deserves more than one unlucky draw. Feasible steps are unaffected: they return in the
first round that finds a pose, with the same seeded draws as before."""
AT_TARGET_TOL_M = 0.05
"""How close the end effector must already be for grip / do / cease."""
FINGER_CLEARANCE_M = 0.03
"""A grasp point is raised to at least this above the object's bottom so the fingers
(1.8 cm below the grasp centre) stay above the surface the object rests on."""
GRIP_LIFT_M = 0.02
"""How far a grasped object is lifted before the arm retracts."""
CONTAINER_AIM_SHIFTS_M = (0.0, 0.02, 0.04)
"""A tip aimed into a container whose wall the gripper would hit may aim this much further
from the robot (still within AT_TARGET_TOL_M of the point, so do/cease accept it)."""
CONTAINER_AIM_MARGIN_M = 0.03
"""A shifted aim must stay this far inside the container's walls."""
GRASP_ALIGN_TOL_RAD = math.radians(20.0)
"""An object longer than the gripper opens is grasped across its narrow side: its long axis
must run along the arm (the fingers close along base x) within this angle."""
REACH_MARGIN_M = 0.02
"""Slack on the reach annulus when prefiltering samples (the exact test follows)."""
DRIVE_RAISE_STEP_M = 0.05
"""If the tucked arm would hit something while the base turns or drives, the drive height is
raised in these steps (up to the lift's top) before the base pose is given up."""
IDLE = "idle"
"""The pseudo-object of the robot's start (FROM of the first gofromto)."""


class StepFailure(Exception):
    """An infeasible step: stage, reason, and the object it failed on."""

    def __init__(self, stage: str, reason: str, obj: str = "") -> None:
        super().__init__(reason)
        self.stage, self.reason, self.obj = stage, reason, obj


@dataclass
class Motion:
    """A primitive's result before it becomes a reply."""

    trajectory: Trajectory
    end_base: BaseState
    end_arm: tuple[float, float]
    gripper_m: float
    samples: list[tuple[float, float, float]] = field(default_factory=list)


class _Step:
    """One request being planned: the derived world plus the robot's state."""

    def __init__(self, request: MotionRequest, derived: DerivedWorld) -> None:
        self.request = request
        self.world = request.world
        self.derived = derived
        self.base = self.world.robot
        self.arm = (self.world.arm.lift_m, self.world.arm.extension_m)
        self.gripper_m = self.world.arm.gripper_m
        if request.seed < 0:  # numpy refuses negative seeds with a bare ValueError
            raise WorldError(f"seed {request.seed} must be >= 0")
        self.rng = np.random.default_rng(request.seed)
        self.samples: list[tuple[float, float, float]] = []

    # -- lookups ------------------------------------------------------------

    def geom(self, name: str) -> ObjectGeometry:
        geom = self.derived.geoms.get(name)
        if geom is None:
            raise StepFailure("unknown_object", f"no object {name!r} in the scene", name)
        return geom

    def loc(self, geom: ObjectGeometry, loc: str) -> int:
        k = parse_location(loc)
        if k is None:
            raise StepFailure("bad_step", f"{loc!r} is not a location (loc1, loc2, ...)", geom.name)
        if k > len(geom.obj.affordances):
            raise StepFailure(
                "unknown_object",
                f"{geom.name} has no location {loc} ({len(geom.obj.affordances)} affordances)",
                geom.name,
            )
        return k

    def carried(self) -> Carried | None:
        """The held object as part of the arm, from the snapshot (None when nothing is held)."""
        if self.world.held is None:
            return None
        geom = self.geom(self.world.held)
        grip = st.gripper_in_base(*self.arm)
        verts = np.array([st.world_to_base(self.base, v) for v in geom.vertices()]) - grip
        if self.world.held_loc is not None:
            k = self.loc(geom, f"loc{self.world.held_loc}")
            tip = st.world_to_base(self.base, geom.to_world(tool_tip_local(geom.obj, k))) - grip
        else:
            tip = np.zeros(3)
        return Carried(geom.name, verts, tip)

    def grasp_point(self, geom: ObjectGeometry, k: int) -> np.ndarray:
        point = target_point(geom, k)
        if not geom.is_container:
            point[2] = max(
                point[2], geom.bottom_z() + min(FINGER_CLEARANCE_M, geom.top_z() - geom.bottom_z())
            )
        return point

    def grasp_axis(self, geom: ObjectGeometry) -> np.ndarray | None:
        """World direction of the object's long side if the gripper cannot close across it, else None."""
        props = geom.obj.properties
        if max(props.length, props.width) <= st.GRIPPER_MAX_M:
            return None
        axis = geom.transform[:2, 0] if props.length >= props.width else geom.transform[:2, 1]
        norm = float(np.linalg.norm(axis))
        return None if norm < 1e-6 else axis / norm

    def container_of_tip(self, carried: Carried | None) -> str | None:
        """The container the end effector is in now (entered by the tip only), if any."""
        return self.container_at(tip_world(self.base, carried, self.arm), self.world.held)

    def container_at(self, point: np.ndarray, ignore: str | None) -> str | None:
        """The (first by name) container whose outer box holds ``point``, other than ``ignore``."""
        for name, geom in sorted(self.derived.geoms.items()):
            if (
                geom.is_container
                and name != ignore
                and geom.bottom_z() <= point[2] <= geom.top_z()
                and geom.footprint().covers(shapely.Point(point[0], point[1]))
            ):
                return name
        return None

    # -- Alg. 1 -------------------------------------------------------------

    def navigate_and_reach(self, goal: np.ndarray, case: str, target: str) -> Motion:
        """Retract if extended, try the current base position, else sample; drive; reach."""
        carried = self.carried()
        exclude = frozenset({carried.name}) if carried else frozenset()
        tip = carried.tip_m if carried else np.zeros(3)
        z_goal = float(goal[2]) - st.GRIPPER_Z_OFFSET_M - float(tip[2])
        if not st.LIFT_MIN_M - 1e-9 <= z_goal <= st.LIFT_MAX_M + 1e-9:
            raise StepFailure(
                "joint_limit",
                f"{target}'s point at z={goal[2]:.3f} m needs lift {z_goal:.3f} m "
                f"outside [{st.LIFT_MIN_M}, {st.LIFT_MAX_M}]",
                target,
            )
        pre = self._pre_retract(carried, exclude)
        start_arm = pre.waypoints[-1] if pre.waypoints else self.arm
        failures: Counter[tuple[str, str]] = Counter()
        reasons: dict[tuple[str, str], str] = {}

        rise_memo: dict[float, str | None] = {}

        target_geom = self.derived.geoms.get(target)
        shifts = (
            CONTAINER_AIM_SHIFTS_M
            if (case == "place" and target_geom and target_geom.is_container)
            else (0.0,)
        )

        long_axis = self.grasp_axis(target_geom) if case == "reach" and target_geom else None

        def aligned(xy: np.ndarray) -> np.ndarray:
            if long_axis is None:
                return np.ones(len(xy), dtype=bool)
            theta = headings(xy, tip, goal)
            with np.errstate(invalid="ignore"):
                return np.abs(arm_axis(theta) @ long_axis) >= math.cos(GRASP_ALIGN_TOL_RAD)

        goal_used = [goal]

        def attempt(base: BaseState, rise_base: BaseState | None = None) -> ArmResult:
            if not aligned(np.array([[base.x, base.y]]))[0]:
                key = ("reach", "")
                failures[key] += 1
                reasons.setdefault(key, f"{target}'s long side does not run along the arm from here")
                return ArmResult(False, [], reasons[key], base.theta, "reach")
            away = np.array([goal[0] - base.x, goal[1] - base.y, 0.0])
            away /= max(float(np.linalg.norm(away)), 1e-9)
            for shift in shifts:
                aim_at = goal + shift * away
                if shift and not target_geom.footprint().buffer(-CONTAINER_AIM_MARGIN_M).covers(  # type: ignore[union-attr]
                    shapely.Point(aim_at[0], aim_at[1])
                ):
                    break
                res = arm_waypoints(
                    base,
                    tip,
                    aim_at,
                    self.derived.collision,
                    case,  # type: ignore[arg-type]
                    start_arm=start_arm,
                    carried=carried,
                    target=target,
                    exclude=exclude,
                    rise_base=rise_base,
                    rise_memo=rise_memo if rise_base else None,
                )
                if res.reachable or res.stage != "arm_collision" or res.obstacle != target:
                    goal_used[0] = aim_at
                    break
            if not res.reachable:
                failures[(res.stage, res.obstacle)] += 1
                reasons.setdefault((res.stage, res.obstacle), res.reason)
            return res

        current = self.base

        def plan_drive(res: ArmResult, path: list[tuple[float, float, float]]) -> Motion | None:
            """Check turning and driving with the arm tucked; raise the arm for the drive if that helps."""
            end_base = BaseState(*path[-1])
            pre_arm, arm = list(pre.waypoints), list(res.waypoints)
            drives = math.hypot(end_base.x - current.x, end_base.y - current.y) > 1e-9
            if drives and arm and abs(arm[0][1] - start_arm[1]) < 1e-9:
                pre_arm.append(arm.pop(0))  # the rise to the clear height happens before driving
            drive_arm = pre_arm[-1] if pre_arm else start_arm
            hit = drive_hit(self.derived.collision, path, drive_arm, carried, exclude)
            z_drive = drive_arm[0]
            while hit is not None and drives:
                z_drive = round(z_drive + DRIVE_RAISE_STEP_M, 6)
                if z_drive > st.LIFT_MAX_M + 1e-9:
                    break
                cfg = (z_drive, start_arm[1])
                if segment_hit(
                    self.derived.collision, current, start_arm, cfg, carried, exclude
                ) or drive_hit(self.derived.collision, path, cfg, carried, exclude):
                    continue
                lowered = arm_waypoints(
                    end_base,
                    tip,
                    goal_used[0],
                    self.derived.collision,
                    case,  # type: ignore[arg-type]
                    start_arm=cfg,
                    carried=carried,
                    target=target,
                    exclude=exclude,
                )
                if lowered.reachable:
                    pre_arm, arm, hit = [*pre.waypoints, cfg], list(lowered.waypoints), None
            if hit is not None:
                key = ("arm_collision", hit)
                failures[key] += 1
                reasons.setdefault(key, f"turning or driving with the arm tucked hits {hit}")
                return None
            end_arm = arm[-1] if arm else drive_arm
            return Motion(
                Trajectory(base=path, arm=arm, pre_arm=pre_arm),
                end_base,
                end_arm,
                self.gripper_m,
                self.samples,
            )

        res = attempt(current)
        if res.reachable:
            motion = plan_drive(
                res, [(current.x, current.y, current.theta), (current.x, current.y, res.theta)]
            )
            if motion is not None:
                return motion
        region = reachable_region(self.derived.free_space, (current.x, current.y))
        lo, hi = reach_range_m(tip)
        tried = 0
        for _ in range(SAMPLE_ROUNDS):
            candidates = sample_base_pose(
                (current.x, current.y),
                region,
                (float(goal[0]), float(goal[1])),
                self.rng,
                MAX_SAMPLES,
                (max(lo - REACH_MARGIN_M, 0.0), hi + REACH_MARGIN_M),
                accept=aligned,
            )
            tried += len(candidates)
            for cx, cy in candidates:
                res = attempt(BaseState(float(cx), float(cy), current.theta), rise_base=current)
                self.samples.append((float(cx), float(cy), res.theta))
                if not res.reachable:
                    continue
                path = shortest_base_path(
                    (current.x, current.y, current.theta), (float(cx), float(cy), res.theta), self.derived.roadmap
                )
                if path is None:
                    failures[("base_pose", "")] += 1
                    reasons.setdefault(("base_pose", ""), "no base path to the sampled pose")
                    continue
                motion = plan_drive(res, path)
                if motion is not None:
                    return motion
            if len(candidates) < MAX_SAMPLES:
                break  # the region offered no more: another round would draw the same scarcity
        raise self._failure(failures, reasons, target, tried)

    def _pre_retract(self, carried: Carried | None, exclude: frozenset[str]) -> ArmResult:
        """Raise/retract at the current pose before driving (out of a container the tip is in)."""
        if self.arm[1] <= st.RETRACTED_EXTENSION_M + 1e-6:
            return ArmResult(True, [], "", self.base.theta)
        res = retract_waypoints(
            self.base,
            self.arm,
            self.derived.collision,
            carried=carried,
            exclude=exclude,
            rise_tip_only=self.container_of_tip(carried),
        )
        if not res.reachable:
            raise StepFailure(res.stage, f"cannot retract before driving: {res.reason}", res.obstacle)
        return res

    def _failure(self, failures: Counter, reasons: dict, target: str, n_candidates: int) -> StepFailure:
        sampled = {k: v for k, v in failures.items() if k[0] != "reach"}
        if not sampled:
            lo, hi = reach_range_m(self.carried().tip_m if self.world.held else np.zeros(3))
            return StepFailure(
                "base_pose",
                f"no free base pose within the arm's reach ({lo:.2f}-{hi:.2f} m) "
                f"of {target}'s point ({n_candidates} candidates)",
                target,
            )
        (stage, obstacle), _ = sorted(sampled.items(), key=lambda kv: (-kv[1], kv[0]))[0]
        reason = reasons[(stage, obstacle)]
        if stage == "base_pose":
            return StepFailure("base_pose", f"{reason} ({n_candidates} candidates)", target)
        return StepFailure(
            stage, f"{reason} (from every one of {n_candidates} sampled base poses)", obstacle or target
        )

    # -- primitives -----------------------------------------------------------

    def gofromto(self, args: list[str]) -> Motion:
        from_obj, from_loc, to_obj, to_loc = args
        if from_obj != IDLE:
            self.loc(self.geom(from_obj), from_loc)
        if self.world.held is not None:
            raise StepFailure(
                "bad_step", f"gofromto while carrying {self.world.held} (use move)", self.world.held
            )
        geom = self.geom(to_obj)
        goal = self.grasp_point(geom, self.loc(geom, to_loc))
        motion = self.navigate_and_reach(goal, "reach", to_obj)
        motion.trajectory.gripper_m = st.GRIPPER_MAX_M
        motion.trajectory.gripper_first = True
        motion.gripper_m = st.GRIPPER_MAX_M
        return motion

    def move(self, args: list[str]) -> Motion:
        held, held_loc, dest, dest_loc = args
        geom = self.geom(held)
        k = self.loc(geom, held_loc)
        if self.world.held != held:
            raise StepFailure(
                "bad_step", f"move {held} but the robot holds {self.world.held or 'nothing'}", held
            )
        if self.world.held_loc is not None and self.world.held_loc != k:
            raise StepFailure("bad_step", f"{held} is held at loc{self.world.held_loc}, not {held_loc}", held)
        dest_geom = self.geom(dest)
        goal = target_point(dest_geom, self.loc(dest_geom, dest_loc))
        return self.navigate_and_reach(goal, "place", dest)

    def grip(self, args: list[str]) -> Motion:
        name, loc = args
        geom = self.geom(name)
        k = self.loc(geom, loc)
        if self.world.held is not None:
            raise StepFailure("bad_step", f"grip {name} while holding {self.world.held}", name)
        size = min(geom.obj.properties.width, geom.obj.properties.length)
        if size > st.GRIPPER_MAX_M:
            raise StepFailure(
                "joint_limit", f"{name} is {size:.3f} m wide, the gripper opens {st.GRIPPER_MAX_M} m", name
            )
        point = self.grasp_point(geom, k)
        gripper = st.gripper_position(self.base, *self.arm)
        miss = float(np.linalg.norm(gripper - point))
        if miss > AT_TARGET_TOL_M:
            raise StepFailure(
                "not_at_target",
                f"gripper is {miss:.3f} m from {name}'s {loc} (tolerance {AT_TARGET_TOL_M} m)",
                name,
            )
        grip = st.gripper_in_base(*self.arm)
        verts = np.array([st.world_to_base(self.base, v) for v in geom.vertices()]) - grip
        tip = st.world_to_base(self.base, geom.to_world(tool_tip_local(geom.obj, k))) - grip
        carried = Carried(name, verts, tip)
        res = retract_waypoints(
            self.base,
            self.arm,
            self.derived.collision,
            carried=carried,
            exclude=frozenset({name}),
            min_rise_m=GRIP_LIFT_M,
            unchecked_rise_m=GRIP_LIFT_M,
            # an object lifted out of a container (a ladle in the pot) may lean on its walls: it rises
            # out checked at its tip only, and must clear the rim before the arm retracts
            rise_tip_only=self.container_at(geom.to_world((0.0, 0.0, geom.obj.properties.height / 2)), name),
        )
        if not res.reachable:
            raise StepFailure(res.stage, f"retract holding {name}: {res.reason}", res.obstacle or name)
        gripper_m = max(size, st.GRIPPER_MIN_M)
        return Motion(
            Trajectory(arm=list(res.waypoints), gripper_m=gripper_m, gripper_first=True),
            self.base,
            res.waypoints[-1] if res.waypoints else self.arm,
            gripper_m,
        )

    def ungrip(self, args: list[str]) -> Motion:
        (name,) = args
        self.geom(name)
        if self.world.held != name:
            raise StepFailure(
                "bad_step", f"ungrip {name} but the robot holds {self.world.held or 'nothing'}", name
            )
        res = retract_waypoints(
            self.base,
            self.arm,
            self.derived.collision,
            min_rise_m=GRIP_LIFT_M,
            rise_exclude=frozenset({name}),
        )
        if not res.reachable:
            raise StepFailure(res.stage, f"rise off {name}: {res.reason}", res.obstacle or name)
        return Motion(
            Trajectory(arm=list(res.waypoints), gripper_m=st.GRIPPER_MAX_M, gripper_first=True),
            self.base,
            res.waypoints[-1] if res.waypoints else self.arm,
            st.GRIPPER_MAX_M,
        )

    def affordance(self, kind: str, args: list[str]) -> Motion:
        """do_A RECV rl SEND sl / cease_A SEND sl RECV rl: the tip must be at the other object's point."""
        first, first_loc, second, second_loc = args
        geoms = {first: self.geom(first), second: self.geom(second)}
        locs = {first: self.loc(geoms[first], first_loc), second: self.loc(geoms[second], second_loc)}
        other = second if self.world.held == first else first if self.world.held == second else second
        carried = self.carried() if self.world.held in (first, second) else None
        point = target_point(geoms[other], locs[other])
        tip = tip_world(self.base, carried, self.arm)
        miss = float(np.linalg.norm(tip - point))
        if miss > AT_TARGET_TOL_M:
            raise StepFailure(
                "not_at_target",
                f"{kind}: end effector is {miss:.3f} m from {other}'s point (tolerance {AT_TARGET_TOL_M} m)",
                other,
            )
        hold = (round(self.arm[0], 6), round(self.arm[1], 6))
        return Motion(Trajectory(arm=[hold, hold]), self.base, self.arm, self.gripper_m)


_ARITY = {"gofromto": 4, "move": 4, "grip": 2, "ungrip": 1}


def _run(step: _Step, tokens: list[str]) -> Motion:
    if not tokens:
        raise StepFailure("bad_step", "empty step")
    kind, args = tokens[0], tokens[1:]
    if kind.startswith(("do_", "cease_")) and len(kind.split("_", 1)[1]) > 0:
        if len(args) != 4:
            raise StepFailure("bad_step", f"{kind} takes 4 arguments (obj loc obj loc), got {len(args)}")
        return step.affordance(kind, args)
    if kind not in _ARITY:
        raise StepFailure(
            "bad_step", f"unknown step kind {kind!r} (gofromto, move, grip, ungrip, do_*, cease_*)"
        )
    if len(args) != _ARITY[kind]:
        raise StepFailure("bad_step", f"{kind} takes {_ARITY[kind]} arguments, got {len(args)}")
    return getattr(step, kind)(args)


START_TOLERANCE_M = 0.005
"""How far outside its range a measured joint may be (encoder and mocap noise) before the start is refused."""


def _check_start(step: _Step) -> None:
    """The robot must start where it can be: inside the room, with its joints in their ranges.

    A trajectory from an impossible start would be refused by the bridge (or worse, not),
    so the answer is "infeasible from here" with the reason, not a trajectory.
    """
    base = step.base
    boundary = step.derived.scene.environment.boundary
    if not shapely.Polygon(boundary).buffer(START_TOLERANCE_M).contains(shapely.Point(base.x, base.y)):
        raise StepFailure("start", f"the robot at ({base.x:.3f}, {base.y:.3f}) is outside the environment "
                          "boundary")
    lift_m, extension_m = step.arm
    if not st.within_limits(lift_m, extension_m, tol_m=START_TOLERANCE_M):
        limits = st.joint_limits()
        (lo_z, hi_z), (lo_d, hi_d) = limits["lift_m"], limits["extension_m"]
        raise StepFailure("start", f"the arm at lift {lift_m:.3f} m, extension {extension_m:.3f} m is outside "
                          f"its ranges (lift {lo_z}..{hi_z} m, extension {lo_d}..{hi_d} m)")


def plan_motion(request: MotionRequest) -> MotionReply:
    """The motion planner: a trajectory for ``request.step`` in ``request.world``, or why not.

    Pure and deterministic (depends only on the request, including its seed).
    """
    step: _Step | None = None
    try:
        step = _Step(request, cached_world(request.world))
        _check_start(step)
        motion = _run(step, request.step.split())
    except WorldError as exc:
        return MotionReply(
            request_id=request.request_id,
            step=request.step,
            feasible=False,
            reason=str(exc),
            stage="bad_step",
            request=request,
        )
    except StepFailure as exc:
        samples = step.samples if step is not None else []
        return MotionReply(
            request_id=request.request_id,
            step=request.step,
            feasible=False,
            reason=exc.reason,
            stage=exc.stage,
            object=exc.obj,
            request=request,
            samples=_rounded(samples),
        )
    z, d = motion.end_arm
    return MotionReply(
        request_id=request.request_id,
        step=request.step,
        feasible=True,
        trajectory=_rounded_trajectory(motion.trajectory),
        end_robot=BaseState(
            round(motion.end_base.x, 6), round(motion.end_base.y, 6), round(motion.end_base.theta, 6)
        ),
        end_arm=ArmState(lift_m=round(z, 6), extension_m=round(d, 6), gripper_m=motion.gripper_m),
        request=request,
        samples=_rounded(motion.samples),
    )


def _rounded(points: list[tuple[float, ...]]) -> list:
    return [tuple(round(v, 6) for v in p) for p in points]


def _rounded_trajectory(traj: Trajectory) -> Trajectory:
    """Micrometre rounding: the wire form is stable across platforms' last-bit differences."""
    traj.base = _rounded(traj.base)
    traj.arm = _rounded(traj.arm)
    traj.pre_arm = _rounded(traj.pre_arm)
    return traj
