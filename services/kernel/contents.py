"""What objects have: the scene file's ``has`` plus what geometry gives, the same for every service.

The planner's initial state, the simulator's initial contents and the world state
all start from :func:`initial_has`, so they agree on demo 2's ladle (its tip starts in
the pot of soup, so it has soup). Conventions (scene model): an object's pose is the
centre of its bottom face; an affordance's manipulation point is ``obj_pose`` in the
object's frame and the tool tip it gives is ``obj_pose + EE``. Affordance names are
used as the scene spells them, like the planner's PDDL (``has_<name>``).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence

import numpy as np

from services.kernel import messages as m
from services.kernel.pose import scene_pose, to_local, transform_point
from services.kernel.scene import Affordance, Scene, SceneObject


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


def inside_open_box(box_pose: m.Pose, length_m: float, width_m: float, height_m: float,
                    point: Sequence[float], margin_m: float = 0.0) -> bool:
    """Whether a world point lies in the interior of an open-top box.

    The box's pose is the centre of its bottom face (the scene convention); its
    interior spans x in +-length/2, y in +-width/2 and z from the floor to the rim.
    ``margin_m`` grows the volume (positive) or shrinks it (negative) on every side.
    """
    local = to_local(box_pose, point)
    return bool(abs(local[0]) <= length_m / 2 + margin_m
                and abs(local[1]) <= width_m / 2 + margin_m
                and -margin_m <= local[2] <= height_m + margin_m)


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


def initial_has(scene: Scene) -> dict[str, set[str]]:
    """What each object has at the scene's start: the file's ``has`` plus what geometry gives.

    A tool whose tip starts inside a container that has an affordance it is able to hold
    has it too (demo 2: the ladle in the pot of soup). The planner's initial state, the
    simulator's initial contents and the world state all start from this, so they agree.
    """
    poses = {o.name: scene_pose(o.pose) for o in scene.objects}
    return propagate_has(scene, scene_has(scene), inside_pairs(scene, poses))
