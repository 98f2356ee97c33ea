"""The world state's facts from geometry: gripped, is_robot_carrying, robot_at, and their text.

Pure functions of poses and the scene, on top of :mod:`services.kernel.contents`
(inside, has_<a>), which the planner and the simulator share.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from services.kernel import messages as m
from services.kernel.contents import manipulation_point, tool_tip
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
    for obj in scene.objects:
        if obj.name == held or obj.name not in poses:
            continue
        for k, point in enumerate(points(obj, poses[obj.name]), start=1):
            gap_m = float(np.linalg.norm(point - effector))
            if gap_m <= tolerance_m:
                facts.add(f"robot_at({obj.name},loc{k})")
    return facts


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

