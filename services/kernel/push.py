"""Pushing with a held tool (beyond the paper, issue 19): what the planner and the simulator share.

A tool with a ``push`` affordance pushes with the end effector of that affordance (its
``EE``). The tip is modelled as a vertical cylinder of radius PUSH_TIP_RADIUS_M; it touches
the pushed object's side at PUSH_HEIGHT_M above the surface the object rests on, and the
object slides on that surface, translating without turning, as long as the tip pushes
into it. Both the motion planner (which plans the push) and the simulated Stretch
(which carries it out) use these numbers, so they agree on where contact is.
"""

from __future__ import annotations

from services.kernel.scene import Scene, SceneObject
from services.kernel.step import PUSH

PUSH_TIP_RADIUS_M = 0.01
"""Radius of the pushing tip."""
PUSH_HEIGHT_M = 0.02
"""Height of the tip above the surface the pushed object rests on (below any object's top)."""
PUSH_STANDOFF_M = 0.03
"""The gap between the tip and the object's side before the push starts, and after it ends: more than the
base's stopping error moves the tip sideways of its line (0.75 m out, 0.03 rad: 2 cm), so the lowered tip
does not land on the object."""


def push_tools(scene: Scene) -> list[SceneObject]:
    """Objects with a push affordance (sorted by name)."""
    return sorted((o for o in scene.objects if any(a.name == PUSH for a in o.affordances)), key=lambda o: o.name)


def is_push_tool(obj: SceneObject) -> bool:
    """Whether ``obj`` has a push affordance (it may then be laid down anywhere it rests)."""
    return any(a.name == PUSH for a in obj.affordances)


def is_pushable(obj: SceneObject, can_carry: bool) -> bool:
    """Whether a tool may push ``obj``: its ``pushable`` field, else whether the robot could carry it."""
    return can_carry if obj.pushable is None else obj.pushable
