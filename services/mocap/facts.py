"""The world state's facts from geometry: gripped, is_robot_carrying, robot_at, and their text.

Pure functions of poses and the scene, on top of :mod:`services.kernel.contents`
(inside, has_<a>), which the planner and the simulator share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel.contents import inside_open_box, is_container, manipulation_point, tool_tip
from services.kernel.scene import Scene, SceneObject

GripperFn = Callable[[m.BaseState, m.ArmState], np.ndarray]


@dataclass
class RobotView:
    """What facts need of the robot: base, arm, what it holds and where."""

    base: m.BaseState
    arm: m.ArmState
    held: str | None = None
    held_loc: int | None = None


def end_effector(scene: Scene, poses: Mapping[str, m.Pose], robot: RobotView,
                 gripper: GripperFn | None) -> np.ndarray | None:
    """The robot's effective end effector: the held tool's tip, else the gripper point (None if unknown)."""
    if robot.held is not None and robot.held in poses and robot.held_loc is not None:
        affordances = scene.object(robot.held).affordances
        if 1 <= robot.held_loc <= len(affordances):
            return tool_tip(poses[robot.held], affordances[robot.held_loc - 1])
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
