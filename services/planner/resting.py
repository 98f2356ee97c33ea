"""Where a held object may be let go, and where the empty gripper may go: static facts of a scene.

The paper's skills let ``ungrip`` happen anywhere and ``gofromto`` go to any object's
point. Geometrically that lowers a tool onto another tool's grasp point and lets go of
it there, or puts the open fingers into a container. The planner's domain therefore
asks, from these facts:

- ``receives(C, O)``: container C takes held object O's tip, and O may be left resting
  in it (a ladle in the bowl it just filled, a spoon in the mug). O must be something the
  robot can carry, C another object whose opening is wider than O's narrow side.
- ``approachable(T)``: the empty gripper may go to T - to its grasp point when the robot
  can carry T, to a pose above it when T is a container. Any other object (a pot too
  heavy to lift, a tap) is only ever reached with a held tool's tip.

Nothing here depends on names or the order of objects in the file.
"""

from __future__ import annotations

from services.kernel.scene import CONTAINER_WALL_M, Scene, SceneObject
from services.kernel.scene_loader import derive_can_carry

FIT_MARGIN_M = 0.01
"""A held object's narrow side must be this much narrower than a container's opening to rest in it."""


def _opening_m(container: SceneObject) -> float:
    """The narrower side of a container's opening, inside its walls."""
    props = container.properties
    return min(props.length, props.width) - 2 * CONTAINER_WALL_M


def _narrow_side_m(obj: SceneObject) -> float:
    props = obj.properties
    return min(props.length, props.width, props.height)


def receives(scene: Scene) -> set[tuple[str, str]]:
    """(container, held object) pairs where the object may be let go with its tip in the container."""
    carry = derive_can_carry(scene)
    held = [o for o in scene.objects if o.affordances and carry.get(o.name)]
    out = set()
    for box in scene.objects:
        if box.shape != "container" or not box.affordances:
            continue
        for obj in held:
            if obj.name != box.name and _narrow_side_m(obj) + FIT_MARGIN_M <= _opening_m(box):
                out.add((box.name, obj.name))
    return out


def approachable(scene: Scene) -> set[str]:
    """Objects the empty gripper may go to: carryable ones (to grasp) and containers (above them)."""
    carry = derive_can_carry(scene)
    return {o.name for o in scene.objects if o.affordances and (carry.get(o.name) or o.shape == "container")}
