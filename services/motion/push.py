"""The push primitive (beyond the paper, issue 19): slide an object with the held tool until it can be reached.

``push TOOL tl OBJ``: TOOL is held at its ``push`` affordance, whose EE is the pushing tip
(:mod:`services.kernel.push`). There are infinitely many pushes; this samples a few and
checks each:

- **Where to.** Square on one of OBJ's four sides, at its middle (a push at a slant slides along the
  side, one off the middle turns the object), wide sides first and then the direction nearest the
  drivable floor; and a distance (PUSH_DISTANCES_M), shortest first. OBJ must end
  fully on the surface it rests on (SUPPORT_MARGIN_M inside its edge), its swept
  footprint clear of every body that stands on or above that surface, and its grasp point
  reachable by the open gripper from a free base pose: Algorithm 1 on the world after the
  push, with the tool lying where the push leaves it.
- **How.** The Stretch moves a held tip along a straight line only by telescoping its
  arm, so the base stands on OBJ's line of push, heading so that the arm runs along it.
  The tip is brought to the contact point (PUSH_STANDOFF_M short of OBJ's side,
  PUSH_HEIGHT_M above the surface) by Algorithm 1 itself (retract, drive, rise, extend,
  lower: every segment checked, OBJ an obstacle like any other). Then the arm extends
  (the push goes away from the base) or retracts (it rakes OBJ towards the base) by the
  standoff plus the distance, and goes back to where it started: however short the object ended (a
  push has no fixed outcome), the tool is then laid down clear of it. While the tip pushes, OBJ
  moves rigidly with the tool, so the robot and the tool are checked against everything
  but OBJ, and OBJ's sweep against everything but its support.

A rigid tool pushes only with its tip: a stick held along the arm pushes away from the
robot (raking towards it would drag the stick through the object, and the check says
so), a stick held across the arm rakes towards it.
"""

from __future__ import annotations

import math

import numpy as np
import shapely
from shapely import affinity
from shapely.ops import nearest_points

from services.kernel import stretch as st
from services.kernel.errors import StepInfeasible
from services.kernel.messages import ArmState, BaseState, MotionRequest, MotionWorld, ObjectState, Pose
from services.kernel.pose import Frame, wrap_angle, yaw_matrix
from services.kernel.push import PUSH_HEIGHT_M, PUSH_STANDOFF_M, PUSH_TIP_RADIUS_M, is_pushable
from services.kernel.step import PUSH, Step, loc_name
from services.motion.arm import reach_range_m, segment_hit
from services.motion.geometry import ObjectGeometry
from services.motion.navigation import BasePoseSearch, Tally, navigate_and_reach
from services.motion.snapshot import Motion, Snapshot
from services.motion.target import Target
from services.motion.world_model import cached_world

MIN_SIDE_M = 0.08
"""A side narrower than this is pushed only when no wider one can be: the base stops up to 2 cm off,
so the tip may miss a narrow end or only graze its corner."""
PUSH_DISTANCES_M = (0.05, 0.1, 0.15, 0.2, 0.25, 0.3, 0.35, 0.4)
"""Distances of push tried, shortest first: the smallest push that makes the object reachable."""
EXTENSIONS = 5
"""Arm extensions at contact tried per direction: each puts the base at another point of the line."""
SUPPORT_MARGIN_M = 0.01
"""The pushed object's footprint must end this far inside its support's edge."""
REST_TOLERANCE_M = 0.02
"""A box whose top is this close to the object's bottom is the surface it rests (and slides) on."""
HEADING_TOL_RAD = math.radians(1.0)
"""How far the heading Algorithm 1 solves may be from the push's line."""
PUSH_EXTRA_M = 0.05
"""Pushed this much further than the shortest push found, when that is allowed too: an executed push ends
short when the base stops off its pose (within 2 cm and 0.03 rad, a tip 0.75 m out by up to 4 cm)."""
MAX_REACH_CHECKS = 8
"""Pushes given the full reachability check (Algorithm 1 after the push) before giving up."""
LIFT_AFTER_M = 0.05
"""How high the gripper is taken to be above the laid-down tool when reachability is checked."""


def push(snap: Snapshot, step: Step) -> Motion:
    """Slide ``step``'s object with the held tool's tip until its grasp point can be reached."""
    tool, tool_loc, name = step.args
    tool_geom = snap.geom(tool)
    k = snap.loc(tool_geom, tool_loc)
    if snap.held != tool:
        raise StepInfeasible("bad_step", f"push with {tool} but the robot holds {snap.held or 'nothing'}", tool)
    if tool_geom.obj.affordances[k - 1].name != PUSH:
        raise StepInfeasible("bad_step", f"{tool}'s {tool_loc} is not a {PUSH} affordance", tool)
    if snap.world.held_loc is not None and snap.world.held_loc != k:
        raise StepInfeasible("bad_step", f"{tool} is held at loc{snap.world.held_loc}, not {tool_loc}", tool)
    geom = snap.geom(name)
    if name == tool or not is_pushable(geom.obj, snap.can_carry(name)):
        raise StepInfeasible("bad_step", f"{name} may not be pushed", name)
    support = support_under(snap, geom)
    if support is None:
        raise StepInfeasible("push", f"{name} rests on no surface it could slide along", name)
    return PushSearch(snap, tool, geom, support).run()


def support_under(snap: Snapshot, geom: ObjectGeometry) -> ObjectGeometry | None:
    """The box whose top ``geom`` rests on (the highest under its footprint's centre), or None."""
    centre = geom.footprint().centroid
    best: ObjectGeometry | None = None
    for name, other in sorted(snap.derived.geoms.items()):
        if name in (geom.name, snap.held) or other.is_container:
            continue
        if abs(other.top_z() - geom.bottom_z()) <= REST_TOLERANCE_M and other.footprint().covers(centre):
            if best is None or other.top_z() > best.top_z():
                best = other
    return best


class PushSearch:
    """The pushes of one request, tried in order until one is feasible; the failures tallied for the verdict."""

    def __init__(self, snap: Snapshot, tool: str, geom: ObjectGeometry, support: ObjectGeometry) -> None:
        self.snap, self.tool, self.geom, self.support = snap, tool, geom, support
        carried = snap.carried()
        assert carried is not None
        self.carried = carried
        self.footprint = geom.footprint()
        self.centre = np.array(self.footprint.centroid.coords[0])
        self.surface_z = support.top_z()
        self.on_support = support.footprint().buffer(-SUPPORT_MARGIN_M)
        self.blockers = [g for n, g in sorted(snap.derived.geoms.items())
                         if n not in (geom.name, support.name, tool) and g.top_z() > self.surface_z + 1e-3
                         and g.bottom_z() < geom.top_z()]
        self.tally = Tally()
        self.reach_checks = 0
        aim = np.array([self.centre[0], self.centre[1], self.surface_z + PUSH_HEIGHT_M])
        self.search = BasePoseSearch(snap, Target(geom.name, aim), "above")  # aims are given per push
        self.search.tally = self.tally

    def directions(self) -> list[np.ndarray]:
        """Unit push directions: the normals of the object's four sides, so the tip pushes a side at its
        middle, square on. Sides at least MIN_SIDE_M wide first (a narrow end is easily missed when the
        base stops a little off), then the direction nearest to the one towards the drivable floor."""
        free = self.snap.derived.free_space
        towards = np.array(nearest_points(free, shapely.Point(*self.centre))[0].coords[0]) - self.centre
        towards = towards / max(float(np.linalg.norm(towards)), 1e-9)
        axes = self.geom.transform[:2, :2]
        props = self.geom.obj.properties
        sides = []
        for axis, side_m in ((axes[:, 0], props.width), (axes[:, 1], props.length)):
            unit = axis / max(float(np.linalg.norm(axis)), 1e-9)
            sides += [(unit, side_m), (-unit, side_m)]
        sides.sort(key=lambda u: (u[1] < MIN_SIDE_M, -round(float(np.dot(u[0], towards)), 9),
                                  round(math.atan2(u[0][1], u[0][0]), 9)))
        return [unit for unit, _ in sides]

    def run(self) -> Motion:
        for s in PUSH_DISTANCES_M:
            for d in self.directions():
                why = self.slide_problem(d, s)
                if why:
                    self.tally.note("push", "", why)
                    continue
                motion = self.push_motion(d, s)
                if motion is not None:
                    further = self.push_motion(d, s + PUSH_EXTRA_M) if not self.slide_problem(
                        d, s + PUSH_EXTRA_M) else None
                    return further or motion
                if self.reach_checks >= MAX_REACH_CHECKS:
                    return self.give_up()
        return self.give_up()

    def give_up(self) -> Motion:
        if not self.tally.counts:
            raise StepInfeasible("push", f"no push of {self.geom.name} was found to try", self.geom.name)
        (stage, obstacle), _ = sorted(self.tally.counts.items(), key=lambda kv: (-kv[1], kv[0]))[0]
        raise StepInfeasible("push", f"no push makes {self.geom.name} reachable: "
                             f"{self.tally.reasons[(stage, obstacle)]}", obstacle or self.geom.name)

    # -- the object's slide -------------------------------------------------------------

    def slide_problem(self, d: np.ndarray, s: float) -> str:
        """Why sliding the object s along d is not allowed ("" when it is); cheap, before any arm search."""
        moved = affinity.translate(self.footprint, float(d[0] * s), float(d[1] * s))
        if not self.on_support.covers(moved):
            return f"{self.geom.name} would leave {self.support.name}"
        swept = shapely.union(self.footprint, moved).convex_hull
        for other in self.blockers:
            if swept.intersects(other.footprint()):
                return f"{self.geom.name} would hit {other.name}"
        lo, hi = reach_range_m(np.zeros(3))
        grasp = self.end_grasp_points(d, s)
        if min(self.snap.derived.free_space.distance(shapely.Point(p[0], p[1])) for p in grasp) > hi:
            return f"{self.geom.name} would still be beyond the arm's reach ({hi:.2f} m) of the floor"
        return ""

    def end_grasp_points(self, d: np.ndarray, s: float) -> list[np.ndarray]:
        shift = np.array([d[0] * s, d[1] * s, 0.0])
        return [self.snap.grasp_point(self.geom, k) + shift for k in range(1, len(self.geom.obj.affordances) + 1)]

    # -- the robot's push -------------------------------------------------------------

    def contact_point(self, d: np.ndarray) -> np.ndarray:
        """Where the tip starts: on the line through the object's centre along d (so the push has no
        lever arm to turn it), behind the object, its cylinder PUSH_STANDOFF_M from the footprint."""
        gap = PUSH_TIP_RADIUS_M + PUSH_STANDOFF_M
        lo, hi = 0.0, float(math.hypot(*np.ptp(np.array(self.footprint.exterior.coords), axis=0))) + gap
        for _ in range(40):  # the distance to the footprint grows along the ray once it is out
            mid = (lo + hi) / 2
            point = self.centre - d * mid
            if self.footprint.distance(shapely.Point(*point)) < gap:
                lo = mid
            else:
                hi = mid
        return self.centre - d * hi

    def push_motion(self, d: np.ndarray, s: float) -> Motion | None:
        """The robot's motion for a slide of s along d, extending or retracting the arm, if one is clear."""
        contact = self.contact_point(d)
        aim = np.array([contact[0], contact[1], self.surface_z + PUSH_HEIGHT_M])
        travel = s + PUSH_STANDOFF_M
        for sense in (1.0, -1.0):  # +1: the arm extends along d; -1: it retracts, raking towards the base
            arm_dir = d * sense
            theta = math.atan2(float(arm_dir[0]), float(-arm_dir[1]))
            lo, hi = (st.ARM_MIN_M, st.ARM_MAX_M - travel) if sense > 0 else (st.ARM_MIN_M + travel, st.ARM_MAX_M)
            if hi < lo:
                continue
            for e in np.linspace(lo, hi, EXTENSIONS):
                motion = self._from_extension(aim, theta, float(e), sense * travel, d, s)
                if motion is not None:
                    return motion
                if self.reach_checks >= MAX_REACH_CHECKS:
                    return None
        return None

    def _from_extension(self, aim: np.ndarray, theta: float, e: float, delta: float, d: np.ndarray,
                        s: float) -> Motion | None:
        tip_base = st.gripper_in_base(0.0, e) + self.carried.tip_m
        c, sn = math.cos(theta), math.sin(theta)
        x = float(aim[0] - (c * tip_base[0] - sn * tip_base[1]))
        y = float(aim[1] - (sn * tip_base[0] + c * tip_base[1]))
        approach = self.search.from_position(x, y, aims=[aim])
        if approach is None:
            return None
        z, e_at = approach.end_arm
        end = approach.end_base
        if abs(wrap_angle(end.theta - theta)) > HEADING_TOL_RAD or abs(e_at - e) > 1e-3:
            self.tally.note("push", "", f"the arm does not run along the push to {self.geom.name} from there")
            return None
        touched = (z, round(e_at + delta, 6))
        back = (z, round(e_at, 6))  # all the way back: the tool is laid down clear of where the object went
        exclude = frozenset({self.tool, self.geom.name})
        hit = segment_hit(self.snap.derived.collision, end, (z, e_at), touched, self.carried, exclude)
        if hit is not None:
            self.tally.note("arm_collision", hit, f"pushing {self.geom.name} hits {hit}")
            return None
        moved = self._moved_pose(d, s)
        tool_pose = self._tool_pose_after(end, back)
        self.reach_checks += 1
        if not self._reachable_after(end, back, moved, tool_pose):
            self.tally.note("push", "", f"{self.geom.name} pushed {s:.2f} m is still not reachable")
            return None
        approach.trajectory.arm += [touched, back]
        approach.end_arm = back
        approach.moved = [ObjectState(name=self.geom.name, pose=moved)]
        return approach

    # -- the world after the push ------------------------------------------------------

    def _pose_of(self, name: str) -> Pose:
        for obj in self.snap.world.objects:
            if obj.name == name:
                return obj.pose
        return Frame.from_object_pose(self.snap.world.scene.object(name).pose).pose()  # where the scene puts it

    def _moved_pose(self, d: np.ndarray, s: float) -> Pose:
        pose = self._pose_of(self.geom.name)
        x, y, z = pose.position
        return Pose(position=(round(x + float(d[0]) * s, 6), round(y + float(d[1]) * s, 6), z),
                    orientation=pose.orientation)

    def _tool_pose_after(self, base: BaseState, arm: tuple[float, float]) -> Pose:
        """The held tool's pose with the gripper at ``arm`` from ``base`` (it moves rigidly with it)."""
        now = Frame(yaw_matrix(self.snap.base.theta),
                    np.asarray(st.gripper_position(self.snap.base, *self.snap.arm), dtype=float))
        then = Frame(yaw_matrix(base.theta), np.asarray(st.gripper_position(base, *arm), dtype=float))
        return then.compose(now.inverse()).compose(Frame.from_pose(self._pose_of(self.tool))).pose()

    def _reachable_after(self, base: BaseState, arm: tuple[float, float], moved: Pose, tool_pose: Pose) -> bool:
        """Whether the open gripper can reach the pushed object once the tool is laid down where it ends."""
        world = self.snap.world
        poses = {o.name: o.pose for o in world.objects}
        poses.update({self.geom.name: moved, self.tool: tool_pose})
        lift = min(arm[0] + LIFT_AFTER_M, st.LIFT_MAX_M)
        after = MotionWorld(scene=world.scene, robot=base,
                            arm=ArmState(lift_m=lift, extension_m=st.RETRACTED_EXTENSION_M, gripper_m=st.GRIPPER_MAX_M),
                            objects=[ObjectState(name=n, pose=p) for n, p in sorted(poses.items())])
        for k in range(1, len(self.geom.obj.affordances) + 1):
            step = Step("gofromto", ("idle", "loc1", self.geom.name, loc_name(k)))
            request = MotionRequest(request_id="push-reach", step=step, mode="simulate",
                                    seed=self.snap.request.seed, world=after)
            snap = Snapshot(request, cached_world(after))
            try:
                navigate_and_reach(snap, Target(self.geom.name, snap.grasp_point(snap.geom(self.geom.name), k)),
                                   "reach")
            except StepInfeasible:
                continue
            return True
        return False
