"""The world state's facts from geometry: gripped, is_robot_carrying, robot_at, and their text.

Pure functions of poses and the scene, on top of :mod:`services.kernel.contents`
(inside, has_<a>), which the planner and the simulator share.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel.contents import inside_open_box, is_container, manipulation_point, tool_tip
from services.kernel.pose import to_local
from services.kernel.scene import Affordance, Scene, SceneObject

GripperFn = Callable[[m.BaseState, m.ArmState], np.ndarray]


@dataclass
class RobotView:
    """What facts need of the robot: base, arm, what it holds and where."""

    base: m.BaseState
    arm: m.ArmState
    held: str | None = None
    held_loc: int | None = None


def held_tip(scene: Scene, poses: Mapping[str, m.Pose], robot: RobotView) -> Affordance | None:
    """The affordance whose tool tip is the end effector: the held tool's at held_loc (None: the gripper is)."""
    if robot.held is not None and robot.held in poses and robot.held_loc is not None:
        affordances = scene.object(robot.held).affordances
        if 1 <= robot.held_loc <= len(affordances):
            return affordances[robot.held_loc - 1]
    return None


def end_effector(scene: Scene, poses: Mapping[str, m.Pose], robot: RobotView,
                 gripper: GripperFn | None) -> np.ndarray | None:
    """The robot's effective end effector: the held tool's tip, else the gripper point (None if unknown)."""
    tip = held_tip(scene, poses, robot)
    if tip is not None:
        return tool_tip(poses[robot.held], tip)  # type: ignore[index]
    if gripper is None:
        return None
    return np.asarray(gripper(robot.base, robot.arm), float)


def manipulation_points(obj: SceneObject, pose: m.Pose) -> list[np.ndarray]:
    """The world manipulation point of each affordance location of ``obj`` at ``pose`` (loc1 first)."""
    return [manipulation_point(pose, affordance) for affordance in obj.affordances]


PointsFn = Callable[[SceneObject, m.Pose], list[np.ndarray]]


def robot_at_facts(scene: Scene, poses: Mapping[str, m.Pose], effector: np.ndarray | None,
                   held: str | None, tolerance_m: float, points: PointsFn = manipulation_points) -> set[str]:
    """robot_at(OBJ,loc<k>) for every manipulation point within tolerance of the end effector.

    points: where an object's manipulation points are at a pose (a :class:`PointsMemo` keeps them
    for objects that stand still).
    """
    if effector is None:
        return set()
    facts = set()
    ex, ey, ez = (float(v) for v in effector)
    near_sq = (tolerance_m + NEAR_SLACK_M) ** 2
    for obj in scene.objects:
        if obj.name == held or obj.name not in poses:
            continue
        for k, point in enumerate(points(obj, poses[obj.name]), start=1):
            px, py, pz = point
            if (px - ex) ** 2 + (py - ey) ** 2 + (pz - ez) ** 2 > near_sq:
                continue  # far off: most points at most frames, told apart in floats without numpy
            gap_m = float(np.linalg.norm(point - effector))
            if gap_m <= tolerance_m:
                facts.add(f"robot_at({obj.name},loc{k})")
    return facts


NEAR_SLACK_M = 1e-9
"""robot_at_facts measures the exact distance only of points within the tolerance plus this of the end
effector by a cheaper sum of squares; the slack keeps that test's rounding on the safe side."""


class PointsMemo:
    """:func:`manipulation_points` kept per object while its pose stays the same.

    The world state recomputes facts on every frame the robot moves (240 Hz), and most
    objects stand still meanwhile: the same pose gives the same points, so they are reused.
    """

    def __init__(self) -> None:
        self._kept: dict[str, tuple[m.Pose, list[np.ndarray]]] = {}

    def __call__(self, obj: SceneObject, pose: m.Pose) -> list[np.ndarray]:
        kept = self._kept.get(obj.name)
        if kept is None or kept[0] != pose:
            kept = self._kept[obj.name] = (pose, manipulation_points(obj, pose))
        return kept[1]


def fact_strings(pairs: Iterable[tuple[str, str]], has: Mapping[str, set[str]], robot: RobotView,
                 at_facts: Iterable[str], names: Iterable[str]) -> list[str]:
    """All facts as sorted ground atoms, restricted to the objects in ``names``."""
    present = set(names)
    facts = {f"inside({t},{c})" for t, c in pairs if t in present and c in present}
    facts |= {f"has_{a}({name})" for name, kinds in has.items() if name in present for a in kinds}
    if robot.held is not None:
        facts.add(f"gripped({robot.held})")
        facts.add("is_robot_carrying")
    facts |= set(at_facts)
    return sorted(facts)


def fact_object(fact: str) -> str:
    """The first argument of a fact ("robot" for the argument-less is_robot_carrying)."""
    if "(" not in fact:
        return "robot"
    return fact[fact.index("(") + 1 :].rstrip(")").split(",")[0]



class InsideMemo:
    """:func:`services.kernel.contents.inside_pairs`, each (tool, container) pair kept while both stand still.

    While the robot carries a tool its pose changes at every frame (240 Hz), and every other tool
    and container stands still: only the pairs of the moving tool need the geometry again.
    """

    def __init__(self, scene: Scene, margin_m: float) -> None:
        self.tools = [o for o in scene.objects if o.affordances]
        self.containers = [o for o in scene.objects if is_container(o)]
        self.margin_m = margin_m
        self._pairs: dict[tuple[str, str], tuple[m.Pose, m.Pose, bool]] = {}

    def __call__(self, poses: Mapping[str, m.Pose]) -> set[tuple[str, str]]:
        out: set[tuple[str, str]] = set()
        for tool in self.tools:
            tool_pose = poses.get(tool.name)
            if tool_pose is None:
                continue
            tips: list[np.ndarray] | None = None
            for box in self.containers:
                box_pose = poses.get(box.name)
                if box.name == tool.name or box_pose is None:
                    continue
                kept = self._pairs.get((tool.name, box.name))
                if kept is not None and kept[0] == tool_pose and kept[1] == box_pose:
                    inside = kept[2]
                else:
                    if tips is None:
                        tips = [tool_tip(tool_pose, a) for a in tool.affordances]
                    p = box.properties
                    inside = any(inside_open_box(box_pose, p.length, p.width, p.height, tip, self.margin_m)
                                 for tip in tips)
                    self._pairs[(tool.name, box.name)] = (tool_pose, box_pose, inside)
                if inside:
                    out.add((tool.name, box.name))
        return out


SLACK_SAFETY_M = 1e-6
"""Taken off every slack: the distances and the rotation bound are computed in floats (sqrt(1 - d^2) loses
about 1e-8 near a zero rotation), the guarantee is about real numbers."""


@dataclass
class FactSlack:
    """How far the end effector and the held tool may move before any fact can change.

    While the robot drives or moves its arm, the inputs of the facts that change at every 240 Hz
    frame are the base, the arm and the held tool's pose, and they reach the facts only through
    two kinds of point: the end effector (robot_at: within a tolerance of a manipulation point)
    and the held tool's tips (inside: within a container's open box). A point that moved less
    than its distance to every such boundary cannot have crossed one, so the facts of the last
    computation stand without the geometry. ``static`` is everything else the facts read; any
    change to it means computing again.
    """

    static: tuple
    held_pose: m.Pose | None
    """The held tool's pose (None: no tool held); its tips, and the effector when it is one, move with it."""
    reach_m: float
    """The farthest of the held tool's tips from its origin."""
    effector: tuple[float, float, float] | None
    """The gripper point, when the effector is the gripper (None: the held tool's tip, or no effector)."""
    at_m: float
    inside_m: float

    def holds(self, static: tuple, held_pose: m.Pose | None, gripper: Callable[[], np.ndarray | None]) -> bool:
        """Whether the facts computed at this slack are still the facts; ``gripper`` gives the gripper point
        now (called only when the effector is the gripper)."""
        if static != self.static:
            return False
        tool_moved = 0.0
        if self.held_pose is not None and held_pose is not None:
            tool_moved = rigid_motion_bound(self.held_pose, held_pose, self.reach_m)
            if tool_moved >= self.inside_m:
                return False
        if self.effector is None:
            return tool_moved < self.at_m  # the tip the effector is (or no effector: an infinite slack)
        point = gripper()
        return point is not None and math.dist(self.effector, point.tolist()) < self.at_m


def rigid_motion_bound(before: m.Pose, after: m.Pose, reach_m: float) -> float:
    """The most any point within ``reach_m`` of a body's origin moved between two of its poses: the origin's
    displacement plus the chord 2 r sin(theta / 2) of the rotation theta between them (the relative
    rotation's quaternion has the scalar part q0 . q1 = cos(theta / 2))."""
    q0, q1 = before.orientation, after.orientation
    dot = sum(a * b for a, b in zip(q0, q1, strict=True)) / math.sqrt(sum(a * a for a in q0) * sum(b * b for b in q1))
    return math.dist(before.position, after.position) + 2.0 * reach_m * math.sqrt(max(0.0, 1.0 - dot * dot))


def tool_reach(obj: SceneObject) -> float:
    """The farthest tool tip of ``obj`` from its origin (its frame's tip offsets: grasp point plus EE)."""
    return max((float(np.linalg.norm(np.asarray(a.manipulation.obj_pose, float) + np.asarray(a.manipulation.EE, float)))
                for a in obj.affordances), default=0.0)


def robot_at_slack(scene: Scene, poses: Mapping[str, m.Pose], effector: np.ndarray | None, held: str | None,
                   tolerance_m: float, points: PointsFn = manipulation_points) -> float:
    """How far the effector can move before a robot_at fact of :func:`robot_at_facts` can change:
    the smallest gap between its distance to a manipulation point and the tolerance."""
    if effector is None:
        return math.inf
    e = effector.tolist()
    gaps = [abs(math.dist(point.tolist(), e) - tolerance_m)
            for obj in scene.objects if obj.name != held and obj.name in poses
            for point in points(obj, poses[obj.name])]
    return min(gaps, default=math.inf) - SLACK_SAFETY_M


def inside_slack(scene: Scene, poses: Mapping[str, m.Pose], tool: SceneObject, margin_m: float) -> float:
    """How far each tip of ``tool`` (held) can move before an inside(tool, box) fact can change: the smallest
    distance, along any of a box's axes, from a tip to a face of a container's open box (a rigid box's local
    coordinates change by at most the distance the point moved)."""
    tips = [tool_tip(poses[tool.name], a) for a in tool.affordances]
    slack = math.inf
    for box in scene.objects:
        if box.name == tool.name or box.name not in poses or not is_container(box):
            continue
        p = box.properties
        for tip in tips:
            lx, ly, lz = to_local(poses[box.name], tip).tolist()
            slack = min(slack, abs(p.length / 2 + margin_m - abs(lx)), abs(p.width / 2 + margin_m - abs(ly)),
                        abs(lz + margin_m), abs(p.height + margin_m - lz))
    return slack - SLACK_SAFETY_M
