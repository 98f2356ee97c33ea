"""The world-state estimator: mocap frames and robot state in, WorldState and WorldEvents out.

Pure core (no bus, no wall clock): every input carries its stamp in the time
base and every decision is made on those stamps. The estimator publishes
little: a new :class:`~services.kernel.messages.WorldState` only when something
changed beyond a threshold (pose, tracking, a fact, what is held) and at a low
steady rate otherwise, and a :class:`~services.kernel.messages.WorldEvent` naming
the cause of each change. A tracking dropout shorter than the lost timeout is
not an event.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field

import numpy as np

from services.kernel import contents as c
from services.kernel import messages as m
from services.kernel.pose import angle_between, scene_pose, yaw_of
from services.kernel.scene import Scene, SceneObject
from services.kernel.stretch import gripper_position
from services.mocap import facts as f
from services.mocap.frames import ROBOT_BODY, ContentsObservation, Frame

log = logging.getLogger(__name__)

NS_PER_S = 1_000_000_000


@dataclass
class Thresholds:
    """When a change is worth telling. Distances in m, angles in rad, times in ns of the time base."""

    position_m: float = 0.02
    angle_rad: float = math.radians(5.0)
    arm_m: float = 0.02
    moved_m: float = 0.05
    moved_min_period_ns: int = NS_PER_S // 4
    lost_timeout_ns: int = NS_PER_S // 2
    steady_period_ns: int = NS_PER_S
    min_period_ns: int = NS_PER_S // 20
    at_tolerance_m: float = 0.05
    inside_margin_m: float = 0.0


@dataclass
class Update:
    """What one input produced: a state to publish (or None) and events, all stamped stamp_ns."""

    stamp_ns: int
    state: m.WorldState | None = None
    events: list[m.WorldEvent] = field(default_factory=list)


def stretch_gripper(base: m.BaseState, arm: m.ArmState) -> np.ndarray:
    """The Stretch's gripper point in the world (the kernel's model of it)."""
    return np.asarray(gripper_position(base, arm.lift_m, arm.extension_m), float)[:3]


_EVENT_ORDER = {"removed": 0, "lost": 1, "found": 2, "moved": 3, "fact_removed": 4, "fact_added": 5}


class WorldStateEstimator:
    """Keeps the world state of one scene and decides when it changed.

    gripper: (base, arm) -> world gripper point, for robot_at facts; the Stretch's by
    default. None (a test's choice) gives robot_at facts only while a tool is held.
    """

    def __init__(self, scene: Scene, thresholds: Thresholds | None = None,
                 gripper: f.GripperFn | None = stretch_gripper) -> None:
        self.scene = scene
        self.t = thresholds or Thresholds()
        self.gripper = gripper
        self.names = sorted(o.name for o in scene.objects)
        self.poses: dict[str, m.Pose] = {o.name: scene_pose(o.pose) for o in scene.objects}
        self.last_seen_ns: dict[str, int] = {}
        self.lost: set[str] = set()
        self.removed: set[str] = set()
        self.has: dict[str, set[str]] = c.scene_has(scene)
        self.observed_has: dict[str, set[str]] = {}
        self.robot = f.RobotView(base=m.BaseState(x=scene.robot.pose.x, y=scene.robot.pose.y,
                                                  theta=scene.robot.pose.theta), arm=m.ArmState())
        self.facts: list[str] = []
        self.revision = 0
        self._moved_ref: dict[str, tuple[float, float, float]] = {
            n: self.poses[n].position for n in self.names}
        self._published: m.WorldState | None = None
        self._published_structure: tuple | None = None
        self._published_poses: dict[str, m.Pose] = {}
        self._last_publish_ns: int | None = None
        self._started_ns: int | None = None
        self._frame_ns: int | None = None
        self._moving: bool | None = None
        self._feedback: tuple[str, str] | None = None
        """The (command, status) of the last feedback the bridge's state carried (None: none yet)."""
        self._settle_at_ns: list[int] = []
        """The stamps of the robot states that began or ended a command, each waiting for the first state
        whose frames are as late (a second change before the first is met must not put the first off)."""
        self._robot_stamp_ns = 0
        self._robot_seen = False
        self._found_again: set[str] = set()
        self._moved_at_ns: dict[str, int] = {}
        self._announced_removed: set[str] = set()
        # Only tools (affordances) and containers take part in facts; the rest is clutter to them.
        self._fact_names = frozenset(o.name for o in scene.objects if o.affordances or c.is_container(o))
        self._facts_inputs: tuple | None = None
        self._slack: f.FactSlack | None = None
        self._inside = f.InsideMemo(scene, self.t.inside_margin_m)
        self._points = f.PointsMemo()
        self.facts = self._compute_facts()

    # -- inputs ---------------------------------------------------------------

    def on_frame(self, frame: Frame) -> Update:
        """A filtered mocap frame: poses of tracked bodies, tracking of the rest."""
        self.absorb(frame)
        return self._evaluate(frame.stamp_ns)

    def absorb(self, frame: Frame) -> None:
        """Take a frame's poses without judging the world yet (``evaluate`` does, once for several frames)."""
        if self._started_ns is None:
            self._started_ns = frame.stamp_ns
        self._frame_ns = frame.stamp_ns
        for body in frame.bodies:
            if not body.tracked:
                continue
            if body.name == ROBOT_BODY:
                self._robot_seen = True
                p = body.pose
                self.robot.base = m.BaseState(x=p.position[0], y=p.position[1], theta=yaw_of(p.orientation))
            elif body.name in self.poses:
                self.poses[body.name] = body.pose
                self.last_seen_ns[body.name] = frame.stamp_ns

    def evaluate(self, stamp_ns: int) -> Update:
        """Judge the world as the frames absorbed so far show it, at ``stamp_ns``."""
        return self._evaluate(stamp_ns)

    def on_contents(self, obs: ContentsObservation) -> Update:
        """What perception (the simulator) says each object holds and whether it is still there."""
        for name, kinds in obs.has.items():
            if name in self.poses:
                self.observed_has[name] = set(kinds)
        for name, present in obs.present.items():
            if name in self.poses and not present:
                self.removed.add(name)
            elif name in self.removed:
                self.removed.discard(name)
                self._found_again.add(name)
        return self._evaluate(obs.stamp_ns)

    def carry_robot(self, previous: WorldStateEstimator) -> None:
        """Take over where ``previous`` had the robot and what the bridge last told it (the arm, what is
        held, its stamp): the robot did not move to the new scene file's start. A held object the new
        scene has not is dropped."""
        held = previous.robot.held if previous.robot.held in self.poses else None
        self.robot = f.RobotView(base=previous.robot.base, arm=previous.robot.arm, held=held,
                                 held_loc=previous.robot.held_loc if held is not None else None)
        self._robot_stamp_ns = previous._robot_stamp_ns
        self._moving = previous._moving
        self._feedback = previous._feedback

    def on_robot_state(self, state: m.RobotState) -> Update:
        """The bridge's robot state: arm, held object; the base too until mocap sees the robot."""
        self.robot.arm = state.arm
        self._robot_stamp_ns = state.header.stamp_ns
        self.robot.held = state.held
        self.robot.held_loc = state.held_loc
        feedback = (state.last_feedback.command_id, state.last_feedback.status) if state.last_feedback else None
        if self._moving is not None and (state.moving != self._moving or feedback != self._feedback):
            # The robot started or finished a command: publish the first state whose frames
            # are as late as this, so the planner sees where the step left the robot at once.
            # A command that moves nothing (pouring out, an arm already where it goes) never changes
            # ``moving``; its feedback does. Without it the executive, which waits for a state made after
            # the step's end (services.planner.executive.made_after), waited for the steady state, a second
            # later: demo 1 paused a second of sim time after its cease_liquid.
            self._settle_at_ns.append(state.header.stamp_ns)
        self._moving = state.moving
        self._feedback = feedback
        if not self._robot_seen:
            self.robot.base = state.base
        if self._frame_ns is None:
            # No frame yet (a mocap just started, or restarted mid-episode): every object would be published
            # where the scene file puts it, a held ladle back on its table. The first frame publishes.
            return Update(stamp_ns=state.header.stamp_ns, events=[])
        # Tracking timeouts run on the frames' time base: the bridge's state can arrive ahead of
        # the frames made from the same instant (at --speed 0 the truth stream queues up), and
        # judging frames by it would call every object lost.
        return self._evaluate(self._frame_ns if self._frame_ns is not None else state.header.stamp_ns)

    def tick(self, now_ns: int) -> Update:
        """Time passed with no input (a source went silent): timeouts and the steady rate."""
        return self._evaluate(now_ns)

    # -- internals ------------------------------------------------------------

    def _live_names(self) -> list[str]:
        return [n for n in self.names if n not in self.removed]

    def _current_has(self) -> dict[str, set[str]]:
        merged = {n: set(v) for n, v in self.has.items()}
        merged.update({n: set(v) for n, v in self.observed_has.items()})
        return merged

    def _inputs_of_facts(self, live: list[str]) -> tuple:
        """Everything :meth:`_compute_facts` reads, comparable with ==.

        Facts are recomputed on every frame (240 Hz) and every robot state, but while nothing
        they depend on changes (the robot idle, objects still, contents unchanged) they are the
        same: comparing these inputs is much cheaper than the geometry.
        """
        return (self._static_inputs(live), self.robot.base, self.robot.arm,
                self.poses.get(self.robot.held) if self.robot.held is not None else None)

    def _static_inputs(self, live: list[str]) -> tuple:
        """What the facts read except the base, the arm and the held object's pose (see FactSlack)."""
        held = self.robot.held
        return (tuple(live), [self.poses[n] for n in live if n in self._fact_names and n != held],
                held, self.robot.held_loc,
                {n: frozenset(v) for n, v in self.has.items() if v},
                {n: frozenset(v) for n, v in self.observed_has.items()})

    def _compute_facts(self, live: list[str] | None = None) -> list[str]:
        live = self._live_names() if live is None else live
        inputs = self._inputs_of_facts(live)
        if inputs == self._facts_inputs:
            # Same inputs, same result; self.has already holds what the last computation made of them.
            return list(self.facts)
        self._facts_inputs = inputs
        poses = {n: self.poses[n] for n in live}
        held = self.robot.held
        tool = self.scene.object(held) if held is not None and held in poses else None
        held_pose = poses[held] if tool is not None and tool.affordances else None
        if self._slack is not None and self._slack.holds(
                inputs[0], held_pose, lambda: f.end_effector(self.scene, poses, self.robot, self.gripper)):
            # only the robot and what it holds moved, and not far enough to cross a fact's boundary
            return list(self.facts)
        pairs = self._inside(poses)
        # derived contents are sticky: a ladle lifted out of the pot still carries the soup
        self.has = c.propagate_has(self.scene, self._current_has(), pairs, observed=self.observed_has)
        for name in self.observed_has:
            self.has[name] = set(self.observed_has[name])
        effector = f.end_effector(self.scene, poses, self.robot, self.gripper)
        at = f.robot_at_facts(self.scene, poses, effector, held, self.t.at_tolerance_m, self._points)
        self._slack = self._new_slack(inputs[0], poses, tool, held_pose, effector)
        return f.fact_strings(pairs, self.has, self.robot, at, live)

    def _new_slack(self, static: tuple, poses: dict[str, m.Pose], tool: SceneObject | None,
                   held_pose: m.Pose | None, effector: np.ndarray | None) -> f.FactSlack | None:
        """The slack of facts just computed (None while a container is held: other tools' tips then move
        relative to it, which a bound on the held body's own points does not cover)."""
        if tool is not None and c.is_container(tool):
            return None
        on_tool = f.held_tip(self.scene, poses, self.robot) is not None
        return f.FactSlack(
            static=static, held_pose=held_pose,
            reach_m=f.tool_reach(tool) if held_pose is not None else 0.0,  # type: ignore[arg-type]
            effector=None if on_tool or effector is None else tuple(effector.tolist()),
            at_m=f.robot_at_slack(self.scene, poses, effector, self.robot.held, self.t.at_tolerance_m, self._points),
            inside_m=(f.inside_slack(self.scene, poses, tool, self.t.inside_margin_m)  # type: ignore[arg-type]
                      if held_pose is not None else math.inf))

    def _event(self, kind: str, obj: str, detail: str = "") -> m.WorldEvent:
        return m.WorldEvent(kind=kind, object=obj, detail=detail)

    def _tracking_events(self, now_ns: int, live: list[str]) -> list[m.WorldEvent]:
        events = []
        start = self._started_ns if self._started_ns is not None else now_ns
        for name in live:
            seen = self.last_seen_ns.get(name, start)
            if name in self.lost and now_ns - seen <= self.t.lost_timeout_ns:
                self.lost.discard(name)
                events.append(self._event("found", name, "tracked again"))
            elif (name not in self.lost and self._started_ns is not None
                  and now_ns - seen > self.t.lost_timeout_ns):
                self.lost.add(name)
                events.append(self._event("lost", name, f"untracked for {(now_ns - seen) / 1e9:.3f} s"))
        return events

    def _moved_events(self, now_ns: int, live: list[str]) -> list[m.WorldEvent]:
        """One "moved" per object per moved_min_period_ns: a carried object is news, not a stream."""
        events = []
        for name in live:
            pos = self.poses[name].position
            if name == self.robot.held or name in self.lost:
                self._moved_ref[name] = pos  # the robot moves what it holds; that is no surprise
                continue
            if pos == self._moved_ref[name]:
                continue  # where it was last reported (the common case: most things stand still)
            last = self._moved_at_ns.get(name)
            if last is not None and now_ns - last < self.t.moved_min_period_ns:
                continue  # still moving: the displacement keeps and is reported once the period ends
            d = math.dist(pos, self._moved_ref[name])
            if d > self.t.moved_m:
                events.append(self._event("moved", name, f"{d:.3f} m"))
                self._moved_ref[name] = pos
                self._moved_at_ns[name] = now_ns
        return events

    def _snapshot(self) -> m.WorldState:
        objects = [m.ObjectState(name=n, pose=self.poses[n], tracked=n not in self.lost)
                   for n in self._live_names()]
        return m.WorldState(revision=self.revision, robot=self.robot.base, arm=self.robot.arm,
                            objects=objects, facts=list(self.facts), held=self.robot.held,
                            held_loc=self.robot.held_loc, robot_stamp_ns=self._robot_stamp_ns,
                            frame_stamp_ns=self._frame_ns or 0)

    def _structure(self, live: list[str]) -> tuple:
        """What makes a world state structurally new: what is held and where, which objects, tracked or not."""
        return (self.robot.held, self.robot.held_loc, tuple((n, n not in self.lost) for n in live))

    def _poses_changed(self, old: m.WorldState, live: list[str]) -> bool:
        """Whether the robot, the arm or an object moved past the thresholds since ``old`` was published
        (read from the estimator's own state: the candidate state is built only when it is published)."""
        ob, nb = old.robot, self.robot.base
        if math.dist((ob.x, ob.y), (nb.x, nb.y)) > self.t.position_m:
            return True
        if abs(math.remainder(ob.theta - nb.theta, math.tau)) > self.t.angle_rad:
            return True
        arm = self.robot.arm
        if (abs(old.arm.lift_m - arm.lift_m) > self.t.arm_m
                or abs(old.arm.extension_m - arm.extension_m) > self.t.arm_m
                or abs(old.arm.gripper_m - arm.gripper_m) > self.t.arm_m):
            return True
        before = self._published_poses
        for name in live:
            prev, pose = before.get(name), self.poses[name]
            if prev is None:
                return True
            if prev == pose:
                continue  # unchanged: no need for the distance and the angle
            if math.dist(prev.position, pose.position) > self.t.position_m:
                return True
            if angle_between(prev.orientation, pose.orientation) > self.t.angle_rad:
                return True
        return False

    def _evaluate(self, now_ns: int) -> Update:
        if self._frame_ns is None:
            # nothing seen yet: a world state now would give the scene file's poses as what motion capture
            # sees (a restarted mocap hearing the bridge's robot state first would say the held ladle is
            # back on its table, and the executive would plan from there); contents and robot states wait
            # for the first frame
            return Update(stamp_ns=now_ns, events=[])
        events = [self._event("found", name, "present again") for name in sorted(self._found_again)]
        self._found_again = set()
        newly_removed = sorted(self.removed - self._announced_removed)
        events += [self._event("removed", n, "no longer present") for n in newly_removed]
        self._announced_removed = set(self.removed)
        live = self._live_names()  # once per evaluation: only on_contents changes what is removed
        events += self._tracking_events(now_ns, live)
        events += self._moved_events(now_ns, live)
        facts = self._compute_facts(live)
        old, new = set(self.facts), set(facts)
        events += [self._event("fact_removed", f.fact_object(x), x) for x in sorted(old - new)]
        events += [self._event("fact_added", f.fact_object(x), x) for x in sorted(new - old)]
        self.facts = facts
        events.sort(key=lambda e: (_EVENT_ORDER[e.kind], e.object, e.detail))

        structure = self._structure(live)
        prev = self._published
        frame_ns = self._frame_ns
        settled = bool(self._settle_at_ns) and frame_ns is not None and frame_ns >= min(self._settle_at_ns)
        if settled:
            self._settle_at_ns = [t for t in self._settle_at_ns if t > frame_ns]  # type: ignore[operator]
        structural = prev is None or bool(events) or settled or structure != self._published_structure
        since = None if self._last_publish_ns is None else now_ns - self._last_publish_ns
        changed = structural or (self._poses_changed(prev, live)  # type: ignore[arg-type]
                                 and (since is None or since >= self.t.min_period_ns))
        steady = since is not None and since >= self.t.steady_period_ns
        if not (changed or steady):
            return Update(stamp_ns=now_ns, events=[])
        candidate = self._snapshot()
        self._published_structure = structure
        self._published_poses = {o.name: o.pose for o in candidate.objects}
        if changed:
            self.revision += 1
            candidate.revision = self.revision
        for event in events:
            event.revision = self.revision
        self._published = candidate
        self._last_publish_ns = now_ns
        return Update(stamp_ns=now_ns, state=candidate, events=events)

    @property
    def state(self) -> m.WorldState:
        """The current world state (what would be published now)."""
        return self._snapshot()

