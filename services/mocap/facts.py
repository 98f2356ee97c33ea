"""The symbolic facts geometry gives: inside, has_<a>, gripped, is_robot_carrying, robot_at.

Pure functions of poses and the scene. Conventions (scene model): an object's
pose is the centre of its bottom face; an affordance's manipulation point is
``obj_pose`` in the object's frame and the tool tip it gives is
``obj_pose + EE`` (EE is the offset from the grasp point to the tip).
Affordance names are used as the scene spells them, like the planner's PDDL
(``has_<name>``), so the two always agree.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from services.bus import messages as m
from services.mocap.geometry import inside_open_box, transform_point
from services.scene.model import Affordance, Scene, SceneObject

GripperFn = Callable[[m.BaseState, m.ArmState], np.ndarray]

def is_container(obj: SceneObject) -> bool:
    """Whether the object has an interior volume things can be inside of."""
    return obj.shape == "container"


def manipulation_point(pose: m.Pose, affordance: Affordance) -> np.ndarray:
    """Where the gripper goes for this affordance location, in the world frame."""
    return transform_point(pose, affordance.manipulation.obj_pose)


def tool_tip(pose: m.Pose, affordance: Affordance) -> np.ndarray:
    """The new end effector when held at this location: grasp point plus EE, in the world frame."""
    manip = affordance.manipulation
    local = np.asarray(manip.obj_pose, float) + np.asarray(manip.EE, float)
    return transform_point(pose, local)


def scene_has(scene: Scene) -> dict[str, set[str]]:
    """The affordances each object has in the scene file (``has: true``)."""
    return {obj.name: {a.name for a in obj.affordances if a.has} for obj in scene.objects}


def able(obj: SceneObject) -> set[str]:
    """The affordances an object is able to hold."""
    return {a.name for a in obj.affordances if a.able}


def inside_pairs(scene: Scene, poses: Mapping[str, m.Pose], margin_m: float = 0.0) -> set[tuple[str, str]]:
    """(tool, container) pairs where some tool tip of the tool lies in the container's interior."""
    containers = [o for o in scene.objects if is_container(o) and o.name in poses]
    pairs: set[tuple[str, str]] = set()
    for tool in scene.objects:
        if tool.name not in poses or not tool.affordances:
            continue
        tips = [tool_tip(poses[tool.name], a) for a in tool.affordances]
        for box in containers:
            if box.name == tool.name:
                continue
            p = box.properties
            box_pose = poses[box.name]
            if any(inside_open_box(box_pose, p.length, p.width, p.height, tip, margin_m) for tip in tips):
                pairs.add((tool.name, box.name))
    return pairs


def propagate_has(scene: Scene, has: Mapping[str, set[str]], pairs: Iterable[tuple[str, str]],
                  observed: Iterable[str] = ()) -> dict[str, set[str]]:
    """``has`` after tools take what the containers their tips are in have (demo 2: ladle in pot).

    Objects in ``observed`` have their contents from perception and are left alone.
    """
    out = {name: set(v) for name, v in has.items()}
    fixed = set(observed)
    for tool_name, box_name in sorted(pairs):
        if tool_name in fixed:
            continue
        gained = out.get(box_name, set()) & able(scene.object(tool_name))
        out.setdefault(tool_name, set()).update(gained)
    return out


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


def robot_at_facts(scene: Scene, poses: Mapping[str, m.Pose], effector: np.ndarray | None,
                   held: str | None, tolerance_m: float) -> set[str]:
    """robot_at(OBJ,loc<k>) for every manipulation point within tolerance of the end effector."""
    if effector is None:
        return set()
    facts = set()
    for obj in scene.objects:
        if obj.name == held or obj.name not in poses:
            continue
        for k, affordance in enumerate(obj.affordances, start=1):
            gap_m = float(np.linalg.norm(manipulation_point(poses[obj.name], affordance) - effector))
            if gap_m <= tolerance_m:
                facts.add(f"robot_at({obj.name},loc{k})")
    return facts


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


def initial_has(scene: Scene) -> dict[str, set[str]]:
    """What each object has at the scene's start: the file's ``has`` plus what geometry gives.

    A tool whose tip starts inside a container that has an affordance it is able to hold
    has it too (demo 2: the ladle in the pot of soup). The planner's initial state, the
    simulator's initial contents and the world state all start from this, so they agree.
    """
    from services.mocap.geometry import quat_from_rpy

    poses = {o.name: m.Pose(position=tuple(o.pose.position), orientation=quat_from_rpy(*o.pose.rpy))
             for o in scene.objects}
    return propagate_has(scene, scene_has(scene), inside_pairs(scene, poses))
